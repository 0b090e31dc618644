"""The hybrid controller on seeded simulated novices (skills 0.0 / 0.5 / 0.9): the original
family (scaled copies of the expert's gain) and novices who come down too fast, with a
130 ms reaction delay and tremor (the failure the task-aware loss exists for)."""

from pathlib import Path

import numpy as np
import pytest

from core.arbiter import HybridSharedController, Manual
from core.expert import ExpertModel
from core.humans import FAST_DESCENT_FACTORS, NoviceProfile, SimulatedNovice
from core.plant import PlanarQuadrotor
from core.trial import run_trial

PLANT = PlanarQuadrotor()
EXPERT = ExpertModel.default(PLANT)
SKILLS = (0.0, 0.5, 0.9)
SEEDS = range(9000, 9016)  # 16 trials per skill, disjoint from the tuning seeds 5000-5015 / 7000-7015
ARTIFACT = Path(__file__).resolve().parents[2] / "artifacts" / "core_table.txt"
#: Too-fast descent: weak vertical damping (0.3 of the expert's at skill 0, about half at 0.5),
#: 130 ms reaction delay, AR(1) tremor. Seeds 9100-9115 were not used to tune anything.
FAST = NoviceProfile(kind="fast-descent", shape=FAST_DESCENT_FACTORS, vertical_damping=0.3, delay=0.13,
                     tremor_std=0.05, tremor_corr=0.9)
FAST_SEEDS = range(9100, 9116)
FAST_ARTIFACT = ARTIFACT.with_name("core_table_fast_descent.txt")

pytestmark = pytest.mark.slow


def trials(make_arbiter, skill, profile=None, seeds=SEEDS):
    out = []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        x0 = PLANT.sample_initial_state(rng)
        human = SimulatedNovice(PLANT, EXPERT.K, skill, rng, profile=profile)
        out.append(run_trial(PLANT, make_arbiter(), human, x0).summary(EXPERT))
    return out


def row(summaries):
    return dict(theta_avg=float(np.mean([s.theta_avg for s in summaries])),
                j_ratio_median=float(np.median([s.j_ratio for s in summaries])),
                switches_max=int(max(s.mode_switches for s in summaries)),
                switches_mean=float(np.mean([s.mode_switches for s in summaries])),
                landed=int(sum(s.landed for s in summaries)),
                crashed=int(sum(s.crashed for s in summaries)))


ARBITERS = {
    "manual": lambda: Manual(PLANT),
    "hybrid default": lambda: HybridSharedController(PLANT, EXPERT),
    # the previous default: loss (16) and an estimator lag of 3 steps
    "hybrid quadratic": lambda: HybridSharedController(PLANT, EXPERT, loss="quadratic", lag=3),
    "hybrid paper": lambda: HybridSharedController(PLANT, EXPERT, preset="paper"),
}


def build_table(title, artifact, profile=None, seeds=SEEDS):
    tab = {name: {s: row(trials(make, s, profile, seeds)) for s in SKILLS} for name, make in ARBITERS.items()}
    lines = [title,
             f"{'arbiter':<18}{'skill':>6}{'theta_avg':>11}{'med J_ratio':>13}{'max sw':>8}"
             f"{'mean sw':>9}{'landed':>8}{'crashed':>9}"]
    for name, rows in tab.items():
        for s, r in rows.items():
            lines.append(f"{name:<18}{s:>6.1f}{r['theta_avg']:>11.3f}{r['j_ratio_median']:>13.3f}"
                         f"{r['switches_max']:>8d}{r['switches_mean']:>9.2f}{r['landed']:>8d}{r['crashed']:>9d}")
    for name in ("hybrid default", "hybrid quadratic", "hybrid paper"):
        r0, m0 = tab[name][0.0]["j_ratio_median"], tab["manual"][0.0]["j_ratio_median"]
        lines.append(f"{name}: skill-0 median J_ratio / manual = {r0 / m0:.3f}")
    text = "\n".join(lines)
    print("\n" + text)
    artifact.parent.mkdir(parents=True, exist_ok=True)
    artifact.write_text(text + "\n")
    return tab


@pytest.fixture(scope="module")
def table():
    return build_table(f"core behavioural table: {len(SEEDS)} trials per skill, seeds {SEEDS.start}-{SEEDS.stop - 1}, "
                       "SimulatedNovice defaults (the original family), ExpertModel.default, T = 300", ARTIFACT)


@pytest.fixture(scope="module")
def fast_table():
    return build_table(f"too-fast descent: {len(FAST_SEEDS)} trials per skill, seeds {FAST_SEEDS.start}-"
                       f"{FAST_SEEDS.stop - 1}, {FAST}", FAST_ARTIFACT, FAST, FAST_SEEDS)


def test_theta_rises_strictly_with_skill(table):
    th = [table["hybrid default"][s]["theta_avg"] for s in SKILLS]
    assert th[0] < th[1] < th[2]


def test_near_expert_keeps_authority(table):
    assert table["hybrid default"][0.9]["theta_avg"] >= 0.6


def test_mode_switches_bounded(table):
    for s in SKILLS:
        assert table["hybrid default"][s]["switches_max"] <= 12


def test_poorest_novice_cost_halved_vs_manual(table):
    assert table["hybrid default"][0.0]["j_ratio_median"] <= 0.5 * table["manual"][0.0]["j_ratio_median"]


def test_hybrid_helps_poorest_novice_at_all(table):
    assert table["hybrid default"][0.0]["j_ratio_median"] < table["manual"][0.0]["j_ratio_median"]


def test_paper_preset_table_finite(table):
    for s in SKILLS:
        r = table["hybrid paper"][s]
        assert np.isfinite(r["theta_avg"]) and np.isfinite(r["j_ratio_median"])
        assert 0.0 <= r["theta_avg"] <= 1.0


def test_medium_novice_cost_below_manual(table):
    """The original family's medium novice: hybrid below manual (the quadratic loss was not)."""
    assert table["hybrid default"][0.5]["j_ratio_median"] < table["manual"][0.5]["j_ratio_median"]


def test_fast_descent_crashes_cut_to_a_third(fast_table):
    for s in (0.0, 0.5):
        manual, hybrid = fast_table["manual"][s]["crashed"], fast_table["hybrid default"][s]["crashed"]
        assert manual >= 3, "the population must crash in manual for this test to mean anything"
        assert hybrid <= manual / 3, (s, manual, hybrid)


def test_fast_descent_poorest_cost_halved(fast_table):
    assert fast_table["hybrid default"][0.0]["j_ratio_median"] <= 0.5 * fast_table["manual"][0.0]["j_ratio_median"]


def test_fast_descent_authority_rises_with_skill(fast_table):
    th = [fast_table["hybrid default"][s]["theta_avg"] for s in SKILLS]
    assert th[0] < th[1] < th[2] and th[2] >= 0.8


def test_fast_descent_few_switches(fast_table):
    for s in SKILLS:
        assert fast_table["hybrid default"][s]["switches_mean"] <= 6
