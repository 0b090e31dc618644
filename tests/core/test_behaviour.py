"""The hybrid controller on seeded simulated novices (skills 0.0 / 0.5 / 0.9): the original
family (scaled copies of the expert's gain), novices who come down too fast (130 ms reaction
delay, tremor: the failure the task-aware loss exists for) and novices who over-react (gains
above the expert's, inputs pinned at the bounds: the failure the saturated prediction and the
recoverability test exist for, issue 21). Every trial of a row is stepped together
(core.batch.step_many, the server's path)."""

from pathlib import Path

import numpy as np
import pytest

from core import over_reaction
from core.arbiter import HybridSharedController, Manual
from core.batch import step_many
from core.expert import ExpertModel
from core.humans import SimulatedHumans
from core.novices import FAST_DESCENT_FACTORS, NoviceProfile
from core.plant import PlanarQuadrotor
from core.trial import TrialRun, expert_references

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
#: Over-reacting novices (core.over_reaction): the issue's three families and one of our own,
#: 12 trials per skill on seeds 9400-9411 (the guard was tuned on 5000-5011).
OVER_REACT = {
    "toward the pad and in height": NoviceProfile(kind="over-react", shape=over_reaction.PAD_AND_HEIGHT, delay=0.13,
                                                  tremor_std=0.05),
    "bang-bang toward the pad": NoviceProfile(kind="over-react", shape=over_reaction.BANG_BANG, delay=0.13,
                                              tremor_std=0.05),
    "over-steers, hard descent": NoviceProfile(kind="over-react", shape=over_reaction.STEER_AND_DESCENT, delay=0.13,
                                               tremor_std=0.05),
    "eager toward the pad (ours)": NoviceProfile(kind="over-react", shape=over_reaction.EAGER_TOWARD_PAD, delay=0.1,
                                                 tremor_std=0.05),
}
OVER_SEEDS = range(9400, 9412)

pytestmark = pytest.mark.slow

ARBITERS = {
    "manual": lambda: Manual(PLANT),
    "hybrid default": lambda: HybridSharedController(PLANT, EXPERT),
    # the previous default: the linear task-aware prediction, no recoverability test, the robust estimator
    "hybrid task": lambda: HybridSharedController(PLANT, EXPERT, loss="task", estimator="robust", switch_floor=0.0),
    # the one before: loss (16) and an estimator lag of 3 steps
    "hybrid quadratic": lambda: HybridSharedController(PLANT, EXPERT, loss="quadratic", lag=3, estimator="robust",
                                                       switch_floor=0.0),
    "hybrid paper": lambda: HybridSharedController(PLANT, EXPERT, preset="paper"),
}


def trials(make_arbiter, skill, profile, seeds, expert_alone=False):
    """One trial per seed (x0 and the human's streams from it), all stepped together."""
    rngs = [np.random.default_rng(seed) for seed in seeds]
    x0s = np.array([PLANT.sample_initial_state(rng) for rng in rngs])
    S = len(x0s)
    if expert_alone:  # the expert's own gain, no delay, no tremor
        humans = SimulatedHumans(PLANT, np.repeat(EXPERT.K[None], S, 0), rngs, 0.0, 0.0, 0.0, x0s, 300)
    else:
        humans = SimulatedHumans(PLANT, np.repeat(profile.gain(EXPERT.K, skill)[None], S, 0), rngs, profile.delay,
                                 profile.tremor_std, profile.tremor_corr, x0s, 300)
    runs = [TrialRun(PLANT, make_arbiter(), x0) for x0 in x0s]
    active, X = np.arange(S), x0s
    while active.size:
        live = [runs[s] for s in active]
        rec = step_many(live, humans.act(X, active))
        going = np.array([not r.done for r in live])
        active, X = active[going], rec.x_next[going]
    return [run.summary(EXPERT, ref) for run, ref in zip(runs, expert_references(PLANT, EXPERT, x0s))]


def row(summaries):
    return dict(theta_avg=float(np.mean([s.theta_avg for s in summaries])),
                j_ratio_median=float(np.median([s.j_ratio for s in summaries])),
                switches_max=int(max(s.mode_switches for s in summaries)),
                switches_mean=float(np.mean([s.mode_switches for s in summaries])),
                landed=int(sum(s.landed for s in summaries)),
                crashed=int(sum(s.crashed for s in summaries)))


HEADER = (f"{'arbiter':<18}{'skill':>6}{'theta_avg':>11}{'med J_ratio':>13}{'max sw':>8}"
          f"{'mean sw':>9}{'landed':>8}{'crashed':>9}")


def lines(name, rows):
    return [f"{name:<18}{s:>6.1f}{r['theta_avg']:>11.3f}{r['j_ratio_median']:>13.3f}{r['switches_max']:>8d}"
            f"{r['switches_mean']:>9.2f}{r['landed']:>8d}{r['crashed']:>9d}" for s, r in rows.items()]


def build_table(title, artifact, profile, seeds, arbiters=ARBITERS):
    tab = {name: {s: row(trials(make, s, profile, seeds)) for s in SKILLS} for name, make in arbiters.items()}
    text = "\n".join([title, HEADER] + [line for name, rows in tab.items() for line in lines(name, rows)])
    print("\n" + text)
    artifact.parent.mkdir(parents=True, exist_ok=True)
    artifact.write_text(text + "\n")
    return tab


@pytest.fixture(scope="module")
def table():
    return build_table(f"core behavioural table: {len(SEEDS)} trials per skill, seeds {SEEDS.start}-{SEEDS.stop - 1}, "
                       "NoviceProfile defaults (the original family), ExpertModel.default, T = 300", ARTIFACT,
                       NoviceProfile(), SEEDS)


@pytest.fixture(scope="module")
def fast_table():
    return build_table(f"too-fast descent: {len(FAST_SEEDS)} trials per skill, seeds {FAST_SEEDS.start}-"
                       f"{FAST_SEEDS.stop - 1}, {FAST}", ARTIFACT.with_name("core_table_fast_descent.txt"), FAST,
                       FAST_SEEDS)


@pytest.fixture(scope="module")
def over_react_tables():
    """Per family: the expert alone, manual, the default guard and the previous default."""
    out, text = {}, []
    for name, profile in OVER_REACT.items():
        tab = {"expert alone": {s: row(trials(ARBITERS["manual"], s, profile, OVER_SEEDS, expert_alone=True))
                                for s in SKILLS}}
        for arb in ("manual", "hybrid default", "hybrid task"):
            tab[arb] = {s: row(trials(ARBITERS[arb], s, profile, OVER_SEEDS)) for s in SKILLS}
        out[name] = tab
        text += [f"over-reacts: {name}, {len(OVER_SEEDS)} trials per skill, seeds {OVER_SEEDS.start}-"
                 f"{OVER_SEEDS.stop - 1}, factors {profile.shape}, delay {profile.delay} s", HEADER]
        text += [line for arb, rows in tab.items() for line in lines(arb, rows)] + [""]
    print("\n" + "\n".join(text))
    ARTIFACT.parent.mkdir(parents=True, exist_ok=True)
    ARTIFACT.with_name("core_table_over_react.txt").write_text("\n".join(text) + "\n")
    return out


# -- the original family -----------------------------------------------------------------------

def test_theta_rises_strictly_with_skill(table):
    th = [table["hybrid default"][s]["theta_avg"] for s in SKILLS]
    assert th[0] < th[1] < th[2]


def test_near_expert_keeps_authority(table):
    assert table["hybrid default"][0.9]["theta_avg"] >= 0.9  # measured 0.94


def test_mode_switches_bounded(table):
    for s in SKILLS:
        assert table["hybrid default"][s]["switches_max"] <= 5  # measured at most 4
        assert table["hybrid default"][s]["switches_mean"] <= 2.5  # measured 2.1 at most


def test_poorest_novice_cost_halved_vs_manual(table):
    assert table["hybrid default"][0.0]["j_ratio_median"] <= 0.5 * table["manual"][0.0]["j_ratio_median"]


def test_the_default_lands_every_poorest_and_medium_novice(table):
    assert table["manual"][0.0]["crashed"] >= 5  # the premise: alone they crash
    for s in (0.0, 0.5):
        assert table["hybrid default"][s]["landed"] == len(SEEDS)


def test_paper_preset_chatters(table):
    """The paper preset (alpha = 10 with DMD estimates): 10-17 switches a trial on average,
    however skilled the novice; its authority does not follow the skill."""
    for s in SKILLS:
        r = table["hybrid paper"][s]
        assert r["switches_mean"] >= 12, r  # measured 16.8-17.2
        assert 0.3 <= r["theta_avg"] <= 0.5, r  # measured 0.35-0.42
    assert table["hybrid paper"][0.9]["theta_avg"] < table["hybrid default"][0.9]["theta_avg"] - 0.4


def test_medium_novice_cost_below_manual(table):
    """The original family's medium novice: hybrid below manual (the quadratic loss was not)."""
    assert table["hybrid default"][0.5]["j_ratio_median"] < table["manual"][0.5]["j_ratio_median"]


# -- too-fast descent (issue 11) ----------------------------------------------------------------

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
        assert fast_table["hybrid default"][s]["switches_mean"] <= 3  # measured 2.1 at most


def test_the_quadratic_loss_lets_fast_descents_crash(fast_table):
    """Why the loss departs from eq. (16): with it the medium novices keep authority into a crash."""
    assert fast_table["hybrid quadratic"][0.5]["crashed"] == len(FAST_SEEDS)
    assert fast_table["hybrid quadratic"][0.5]["theta_avg"] >= 0.9


# -- over-reaction (issue 21) -------------------------------------------------------------------

def test_over_reacting_novices_are_not_let_crash(over_react_tables):
    """Acceptance 1: at every skill where the expert alone crashes none, the default guard
    crashes at most 1 of 12 (the previous default let most of them crash)."""
    checked = 0
    for name, tab in over_react_tables.items():
        for s in SKILLS:
            if tab["expert alone"][s]["crashed"]:
                continue
            checked += 1
            assert tab["hybrid default"][s]["crashed"] <= 1, (name, s)
        assert tab["manual"][0.0]["crashed"] >= 10, name  # the premise: alone the poorest crash
    assert checked == len(OVER_REACT) * len(SKILLS)
    previous = sum(tab["hybrid task"][s]["crashed"] for tab in over_react_tables.values() for s in (0.0, 0.5))
    assert previous >= 70  # measured 78 of 96: the failure this guard exists for


def test_over_reacting_novices_authority_does_not_fall_with_skill(over_react_tables):
    for name, tab in over_react_tables.items():
        th = [tab["hybrid default"][s]["theta_avg"] for s in SKILLS]
        assert th[0] <= th[1] <= th[2], (name, th)
        assert th[2] - th[0] >= 0.4, (name, th)  # measured 0.49 at least


def test_near_experts_who_land_alone_keep_authority(over_react_tables):
    """Where the near-expert lands on their own (all but at most one trial), the guard leaves
    them theta_avg >= 0.8."""
    landing = [name for name, tab in over_react_tables.items() if tab["manual"][0.9]["landed"] >= len(OVER_SEEDS) - 1]
    assert landing  # the premise: such a family is in the table
    for name in landing:
        assert over_react_tables[name]["hybrid default"][0.9]["theta_avg"] >= 0.8, name
