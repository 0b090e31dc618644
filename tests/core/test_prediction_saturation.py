"""What each part of the default guard buys on novices who over-react (the decision
docs/arbitration.md records): the linear task-aware prediction (the previous default), the
same prediction with the plant's input saturation (walls, ceiling) but no recoverability test,
and the default (saturated prediction and the recoverability test), on the same trials, with
the robust and the censored estimator."""

import numpy as np
import pytest

from core import over_reaction
from core.arbiter import HybridSharedController
from core.novices import NoviceProfile
from test_behaviour import EXPERT, PLANT, trials

pytestmark = pytest.mark.slow

VARIANTS = {
    "linear, no test (previous)": dict(loss="task", estimator="robust", switch_floor=0.0),
    "saturated, no test": dict(recovery_steps=0, estimator="robust"),
    "saturated + test, robust estimator": dict(estimator="robust"),
    "saturated + test (default)": dict(),
}
FAMILIES = {name: NoviceProfile(kind="over-react", shape=shape, delay=0.13, tremor_std=0.05)
            for name, shape in (("pad+height", over_reaction.PAD_AND_HEIGHT), ("bang-bang", over_reaction.BANG_BANG),
                                ("steer+descent", over_reaction.STEER_AND_DESCENT))}
SEEDS = range(9420, 9428)  # 8 trials per family and skill, not used for tuning


def test_saturation_and_the_recoverability_test_each_cut_crashes():
    crashes, theta = {}, {}
    for name, params in VARIANTS.items():
        c, th = 0, []
        for profile in FAMILIES.values():
            for skill in (0.0, 0.5, 0.9):
                rows = trials(lambda: HybridSharedController(PLANT, EXPERT, **params), skill, profile, SEEDS)
                c += sum(r.crashed for r in rows)
                if skill == 0.9:
                    th += [r.theta_avg for r in rows]
        crashes[name], theta[name] = c, float(np.mean(th))
    n = len(FAMILIES) * 3 * len(SEEDS)
    print("\n" + "\n".join(f"{name:<38} crashed {crashes[name]:>3} of {n}, near-expert theta_avg {theta[name]:.2f}"
                           for name in VARIANTS))
    previous, saturated, tested, default = (crashes[k] for k in VARIANTS)
    assert previous >= 40  # measured 47 of 72: the failure
    assert saturated <= 22  # the saturated prediction alone sees part of it (measured 17)
    assert tested <= 4  # the recoverability test most of the rest (measured 2, with the robust estimator)
    assert default <= 1  # and the censored estimate the rest (measured 0)
    # measured 0.73 against 0.62: the censored estimate leaves near-experts more authority
    assert theta["saturated + test (default)"] >= theta["saturated + test, robust estimator"] + 0.08
