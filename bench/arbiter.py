"""Cost of one HybridSharedController.step against a naive reference, measured in one run.

Ours: estimator update, closed-form loss (16) of every mode (stacked doubling, cached
theta = 0 term), guard. Naive reference: the same estimator and guard, with the loss of
each mode summed term by term as eq. (16) is written - a plain Python loop over the
N + 1 predicted states with numpy matrix-vector products
(x^T Q x + u^^T R u^ + alpha (1 - theta)^2 u_a^T R u_a, then x <- (A + B K_s) x).

Usage: python bench/arbiter.py [--steps 2000] [--seed 0]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from core.arbiter import HybridSharedController
from core.expert import ExpertModel
from core.humans import SimulatedNovice
from core.plant import PlanarQuadrotor


def naive_losses(x, A, B, Q, R, K_e, K_n, thetas, alpha, N):
    out = []
    for theta in thetas:
        K_s = theta * K_n + (1.0 - theta) * K_e
        Phi = A + B @ K_s
        xi, total = x.copy(), 0.0
        for _ in range(N + 1):
            u_hat = K_s @ xi
            u_a = K_e @ xi
            total += xi @ Q @ xi + u_hat @ R @ u_hat + alpha * (1.0 - theta) ** 2 * (u_a @ R @ u_a)
            xi = Phi @ xi
        out.append(total)
    return np.array(out)


class NaiveController(HybridSharedController):
    """The same controller with the loss computed by :func:`naive_losses`."""

    def __init__(self, plant, expert, **params):
        super().__init__(plant, expert, **params)
        p = self.params
        thetas = self.thetas
        self.losses = lambda x, K_n: naive_losses(
            x, plant.A, plant.B, expert.Q, expert.R, expert.K, K_n, thetas, p.alpha, p.horizon)


def inputs(plant, expert, steps, seed):
    """A recorded novice trajectory (states and inputs) to replay into both controllers."""
    rng = np.random.default_rng(seed)
    xs, us = [], []
    while len(xs) < steps:
        x = plant.sample_initial_state(rng)
        human = SimulatedNovice(plant, expert.K, 0.3, rng)
        human.reset(x)
        for _ in range(200):
            u = human.act(x)
            xs.append(x)
            us.append(u)
            res = plant.step(x, u)
            if res.touchdown:
                break
            x = res.x
    return xs[:steps], us[:steps]


def time_steps(ctrl, xs, us, warm):
    ctrl.reset()
    for x, u in zip(xs[:warm], us[:warm]):  # past the warm-up: the loss runs every step
        ctrl.step(x, u)
    times = []
    for x, u in zip(xs[warm:], us[warm:]):
        t0 = time.perf_counter_ns()
        ctrl.step(x, u)
        times.append(time.perf_counter_ns() - t0)
    return statistics.median(times) / 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    plant = PlanarQuadrotor()
    expert = ExpertModel.default(plant)
    ours = HybridSharedController(plant, expert)
    naive = NaiveController(plant, expert)
    warm = ours._warmup_steps + 1
    xs, us = inputs(plant, expert, args.steps + warm, args.seed)
    naive_steps = max(200, args.steps // 10)
    # Same decisions: the two loss computations agree (checked on the replay).
    for x, u in zip(xs[warm:warm + 50], us[warm:warm + 50]):
        a = ours.losses(x, ours.estimator.K)
        b = naive.losses(x, ours.estimator.K)
        assert np.allclose(a, b, rtol=1e-9), (a, b)
    t_ours = time_steps(ours, xs, us, warm)
    t_naive = time_steps(naive, xs[: warm + naive_steps], us[: warm + naive_steps], warm)
    print(f"HybridSharedController.step, median over {args.steps} steps (N={ours.params.horizon}, "
          f"modes={list(ours.params.modes)})")
    print(f"  ours  (closed-form loss) : {t_ours:9.1f} us")
    print(f"  naive (eq. 16 loop)      : {t_naive:9.1f} us   ({naive_steps} steps)")
    print(f"  speed-up                 : {t_naive / t_ours:9.1f}x   (target >= 50x)")
    print(f"  session-ticks per core-second at 30 Hz: ours {1e6 / t_ours / 30:.0f} sessions, "
          f"naive {1e6 / t_naive / 30:.0f} sessions")


if __name__ == "__main__":
    main()
