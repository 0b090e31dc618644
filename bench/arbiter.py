"""The hybrid guard's cost against the literal per-session rollout loop, measured in one run.

Ours: the estimator update, the evaluation of every mode (the compiled saturated prediction
and recoverability test of the default guard; the compiled task-aware kernel; the stacked
doubling of the quadratic loss) and the guard. The literal reference: the same estimator and
guard, with each mode's loss rolled out step by step as it is written - a plain Python loop
over the N + 1 predicted states with numpy matrix-vector products. For the default
(``saturated``): ``u = clip(theta clip(K_n x) + (1 - theta) clip(K_e x))``, per step
x^T Q x + u^T R u + alpha (1 - theta)^2 u_a^T R u_a, then the plant's own step (walls,
ceiling), stopping at the first y <= 0 and charging the rest of the horizon by the trial's
touchdown rule; then the expert alone from the state after the mode's commitment, step by
step, until it touches down (the recoverability test). For the task-aware and quadratic
losses the linear prediction ``x <- (A + B K_s) x`` (the task-aware one stops at y <= 0).

Two measurements, each for the three losses:

1. one session: ``HybridSharedController.step`` (median per step);
2. a phase group of 48 hybrid sessions whose guards all evaluate their modes:
   ``HybridSharedController.decide_many`` (CPU time per session).

Usage: python bench/arbiter.py [--steps 2000] [--group 48] [--seed 0]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from core.arbiter import HybridSharedController  # noqa: E402
from core.expert import ExpertModel  # noqa: E402
from core.humans import SimulatedNovice  # noqa: E402
from core.plant import PlanarQuadrotor  # noqa: E402


def literal_losses(x, c_start, plant, Q, R, K_e, K_n, thetas, alpha, N, task):
    """Each mode's loss rolled out step by step (the reference both losses are timed against)."""
    A, B, p = plant.A, plant.B, plant.params
    out = []
    for theta in thetas:
        K_s = theta * K_n + (1.0 - theta) * K_e
        Phi = A + B @ K_s
        xi, total = np.array(x, float), 0.0
        for i in range(N + 1):
            if task and i > 0 and xi[1] <= 0.0:  # the prediction reaches the ground at step i
                xi[1] = 0.0
                speed, tilt = max(-xi[3], 0.0), abs(xi[4])
                ramp = (speed - p.soft_landing_speed) / (2.0 * (p.max_landing_speed - p.soft_landing_speed))
                f = 1.0 if tilt > p.max_landing_tilt else min(max(ramp, 0.0), 1.0)
                c_td = xi @ Q @ xi
                total += c_td + (N - i) * ((1.0 - f) * c_td + f * c_start)
                break
            u_hat = K_s @ xi
            u_a = K_e @ xi
            total += xi @ Q @ xi + u_hat @ R @ u_hat + alpha * (1.0 - theta) ** 2 * (u_a @ R @ u_a)
            xi = Phi @ xi
        out.append(total)
    return np.array(out)


def literal_saturated(x, c_start, plant, Q, R, K_e, K_n, thetas, alpha, N, look, budget):
    """Each mode's saturated loss and recoverability, rolled out step by step (the plant's own
    ``step``; see the module docstring)."""
    losses, recoverable = [], []
    for theta in thetas:
        xi, total, x_look, landed = np.array(x, float), 0.0, None, None
        for i in range(N + 1):
            if i == look:
                x_look = xi.copy()
            u_a = plant.clip_input(K_e @ xi)
            u = plant.clip_input(theta * plant.clip_input(K_n @ xi) + (1.0 - theta) * u_a)
            total += xi @ Q @ xi + u @ R @ u + alpha * (1.0 - theta) ** 2 * (u_a @ R @ u_a)
            res = plant.step(xi, u)
            xi = res.x
            if res.touchdown is not None and i + 1 <= N:  # the trial's rule for the rest
                c, f = i + 1, res.touchdown.forfeit
                c_td = xi @ Q @ xi
                total += c_td + (N - c) * ((1.0 - f) * c_td + f * c_start)
                if c <= look:
                    landed = res.touchdown.landed
                break
        if landed is None:  # the expert alone after the commitment
            landed, w = False, x_look
            for _ in range(budget):
                res = plant.step(w, K_e @ w)
                w = res.x
                if res.touchdown is not None:
                    landed = res.touchdown.landed
                    break
        losses.append(total)
        recoverable.append(landed)
    return np.array(losses), np.array(recoverable)


class _LiteralLosses:
    """The interface of ``HybridSharedController.losses`` (``evaluate``), computed literally."""

    def __init__(self, ctrl, plant, expert):
        self.ctrl, self.plant, self.expert = ctrl, plant, expert
        self.key = ("literal", id(self))

    def __call__(self, x, K_n, c_start):
        p = self.ctrl.params
        if p.loss == "saturated":
            return literal_saturated(x, c_start, self.plant, self.expert.Q, self.expert.R, self.expert.K, K_n,
                                     self.ctrl.thetas, p.alpha, p.horizon, 1, p.recovery_steps)[0]
        return literal_losses(x, c_start, self.plant, self.expert.Q, self.expert.R, self.expert.K, K_n,
                              self.ctrl.thetas, p.alpha, p.horizon, p.loss == "task")

    def evaluate(self, xs, K_ns, c_starts, looks=None, left=None):
        p, out, rec = self.ctrl.params, [], []
        for s, (x, K_n, c) in enumerate(zip(xs, K_ns, c_starts)):
            if p.loss == "saturated":
                look = 1 if looks is None else int(looks[s][0])
                budget = p.recovery_steps if left is None else int(min(max(left[s] - look, 0), p.recovery_steps))
                L, r = literal_saturated(x, c, self.plant, self.expert.Q, self.expert.R, self.expert.K, K_n,
                                         self.ctrl.thetas, p.alpha, p.horizon, look, budget)
                out.append(L)
                rec.append(r)
            else:
                out.append(self(x, K_n, c))
        return np.array(out), (np.array(rec) if rec else None)


class LiteralController(HybridSharedController):
    """The same controller with each mode evaluated literally (:func:`literal_saturated`,
    :func:`literal_losses`)."""

    def __init__(self, plant, expert, **params):
        super().__init__(plant, expert, **params)
        self.losses = _LiteralLosses(self, plant, expert)


def inputs(plant, expert, steps, seed):
    """A recorded novice trajectory (states and inputs) to replay into the controllers."""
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
    ctrl.reset(xs[0])
    for x, u in zip(xs[:warm], us[:warm]):  # past the warm-up: the loss runs every step
        ctrl.step(x, u)
    times = []
    for x, u in zip(xs[warm:], us[warm:]):
        t0 = time.perf_counter_ns()
        ctrl.step(x, u)
        times.append(time.perf_counter_ns() - t0)
    return statistics.median(times) / 1e3


def group_decide(plant, expert, size, xs, us, loss, ticks=60):
    """CPU us per session of ``decide_many`` over a group whose guards all need losses."""
    group = [HybridSharedController(plant, expert, loss=loss, min_dwell=0.0, recovery_after=0.5) for _ in range(size)]
    starts = np.arange(size) * 7 % (len(xs) - ticks - 20)
    for a, s in zip(group, starts):
        a.reset(xs[s])
        a.k = a._warmup_steps  # past warm-up, out of the dwell: every guard evaluates its losses
    # The group's stacked states and inputs of each tick, built before the clock starts (the
    # server stacks them in core.batch.step_many, outside the arbiter).
    Xs = [np.array([xs[s + k] for s in starts]) for k in range(ticks)]
    Us = [np.array([us[s + k] for s in starts]) for k in range(ticks)]
    best = np.inf
    for _ in range(3):
        t0 = time.process_time()
        for X, U in zip(Xs, Us):
            _, commit = HybridSharedController.decide_many(group, X, U)
            commit()
        best = min(best, (time.process_time() - t0) / (ticks * size))
    return best * 1e6


def group_literal(plant, expert, xs, us, loss, count=40):
    """us per session of the literal loop deciding for the same kind of sessions (one by one)."""
    ctrl = LiteralController(plant, expert, loss=loss, min_dwell=0.0, recovery_after=0.5)
    ctrl.reset(xs[0])
    ctrl.k = ctrl._warmup_steps
    t0 = time.process_time()
    for x, u in zip(xs[:count], us[:count]):
        ctrl.step(x, u)
    return (time.process_time() - t0) / count * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--group", type=int, default=48)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    plant = PlanarQuadrotor()
    expert = ExpertModel.default(plant)
    probe = HybridSharedController(plant, expert)
    warm = probe._warmup_steps + 1
    xs, us = inputs(plant, expert, args.steps + warm, args.seed)
    literal_steps = max(100, args.steps // 20)
    print(f"hybrid guard, N = {probe.params.horizon}, modes = {list(probe.params.modes)}")
    for loss in ("saturated", "task", "quadratic"):
        ours = HybridSharedController(plant, expert, loss=loss)
        literal = LiteralController(plant, expert, loss=loss)
        # Same numbers: the two evaluations agree on the replay (checked, not assumed).
        c_start = float(xs[0] @ expert.Q @ xs[0])
        for x in xs[warm:warm + 50]:
            given = (x[None], ours.estimator.K[None], np.array([c_start]), np.full((1, ours.thetas.size), ours._recovery_after), np.array([200]))
            (a, ra), (b, rb) = ours.losses.evaluate(*given), literal.losses.evaluate(*given)
            assert np.allclose(a, b, rtol=1e-9), (loss, a, b)
            assert (ra is None and rb is None) or np.array_equal(ra, rb), (loss, ra, rb)
        t_ours = time_steps(ours, xs, us, warm)
        t_lit = time_steps(literal, xs[: warm + literal_steps], us[: warm + literal_steps], warm)
        g_ours = group_decide(plant, expert, args.group, xs, us, loss)
        g_lit = group_literal(plant, expert, xs, us, loss)
        print(f"\n{loss} loss")
        print(f"  one session, step (median)        ours {t_ours:8.1f} us   literal loop {t_lit:8.1f} us"
              f"   {t_lit / t_ours:6.1f}x  (target >= 50x)")
        print(f"  group of {args.group}, decide_many per session  ours {g_ours:8.1f} us   literal loop "
              f"{g_lit:8.1f} us   {g_lit / g_ours:6.1f}x  (target <= 10 us a session)")
        print(f"  sessions a core decides at 30 Hz: one by one {1e6 / t_ours / 30:.0f}, "
              f"in groups {1e6 / g_ours / 30:.0f}, literal {1e6 / g_lit / 30:.0f}")


if __name__ == "__main__":
    main()
