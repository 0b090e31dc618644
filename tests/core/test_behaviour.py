"""Acceptance 6: the hybrid controller on seeded simulated novices (skills 0.0 / 0.5 / 0.9)."""

from pathlib import Path

import numpy as np
import pytest

from core.arbiter import HybridSharedController, Manual
from core.expert import ExpertModel
from core.humans import SimulatedNovice
from core.plant import PlanarQuadrotor
from core.trial import run_trial

PLANT = PlanarQuadrotor()
EXPERT = ExpertModel.default(PLANT)
SKILLS = (0.0, 0.5, 0.9)
SEEDS = range(9000, 9016)  # 16 trials per skill, disjoint from the tuning seeds 5000-5015 / 7000-7015
ARTIFACT = Path(__file__).resolve().parents[2] / "artifacts" / "core_table.txt"

pytestmark = pytest.mark.slow


def trials(make_arbiter, skill):
    out = []
    for seed in SEEDS:
        rng = np.random.default_rng(seed)
        x0 = PLANT.sample_initial_state(rng)
        human = SimulatedNovice(PLANT, EXPERT.K, skill, rng)
        out.append(run_trial(PLANT, make_arbiter(), human, x0).summary(EXPERT))
    return out


def row(summaries):
    return dict(theta_avg=float(np.mean([s.theta_avg for s in summaries])),
                j_ratio_median=float(np.median([s.j_ratio for s in summaries])),
                switches_max=int(max(s.mode_switches for s in summaries)),
                switches_mean=float(np.mean([s.mode_switches for s in summaries])),
                landed=int(sum(s.landed for s in summaries)),
                crashed=int(sum(s.crashed for s in summaries)))


@pytest.fixture(scope="module")
def table():
    arbiters = {
        "manual": lambda: Manual(PLANT),
        "hybrid default": lambda: HybridSharedController(PLANT, EXPERT),
        "hybrid paper": lambda: HybridSharedController(PLANT, EXPERT, preset="paper"),
    }
    tab = {name: {s: row(trials(make, s)) for s in SKILLS} for name, make in arbiters.items()}
    lines = [f"core behavioural table: {len(SEEDS)} trials per skill, seeds {SEEDS.start}-{SEEDS.stop - 1}, "
             "SimulatedNovice defaults, ExpertModel.default, T = 300",
             f"{'arbiter':<16}{'skill':>6}{'theta_avg':>11}{'med J_ratio':>13}{'max sw':>8}"
             f"{'mean sw':>9}{'landed':>8}{'crashed':>9}"]
    for name, rows in tab.items():
        for s, r in rows.items():
            lines.append(f"{name:<16}{s:>6.1f}{r['theta_avg']:>11.3f}{r['j_ratio_median']:>13.3f}"
                         f"{r['switches_max']:>8d}{r['switches_mean']:>9.2f}{r['landed']:>8d}{r['crashed']:>9d}")
    for name in ("hybrid default", "hybrid paper"):
        r0, m0 = tab[name][0.0]["j_ratio_median"], tab["manual"][0.0]["j_ratio_median"]
        lines.append(f"{name}: skill-0 median J_ratio / manual = {r0 / m0:.3f} "
                     f"(excess over 1: {(r0 - 1) / (m0 - 1):.3f})")
    text = "\n".join(lines)
    print("\n" + text)
    ARTIFACT.parent.mkdir(parents=True, exist_ok=True)
    ARTIFACT.write_text(text + "\n")
    return tab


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
