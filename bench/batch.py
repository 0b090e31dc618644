"""A phase group's tick: core.batch.step_many against stepping each trial alone, same run.

    .venv/bin/python bench/batch.py [--sizes 1 12 48 96] [--ticks 400]

Groups of the paper's condition mix (a third each manual, MDA, hybrid) with random stick
input and trials restarted at touchdown, as the server's shared clock steps them. Prints the
CPU time per session-tick of ``step_many(runs, u_hs)`` (plus the rows the server streams) and
of ``[run.step(u_h) for ...]`` on copies of the same trials, and their ratio.

Then a group of 48 hybrid sessions whose guards all need losses (past warm-up, no dwell),
stepped by ``step_many``, against the same sessions' guards evaluated by the literal
per-session rollout loop (``bench/arbiter.py``), each loss (the default saturated one, the
task-aware and the quadratic).
"""

from __future__ import annotations

import argparse
import copy
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from core.arbiter import HybridSharedController, Manual, MaxwellsDemon  # noqa: E402
from core.batch import step_many  # noqa: E402
from core.expert import ExpertModel  # noqa: E402
from core.plant import PlanarQuadrotor  # noqa: E402
from core.trial import TrialRun  # noqa: E402

from arbiter import LiteralController  # noqa: E402  (bench/arbiter.py)


def make_group(plant, expert, n: int, rng) -> list[TrialRun]:
    kinds = [lambda: Manual(plant), lambda: MaxwellsDemon(plant, expert), lambda: HybridSharedController(plant, expert)]
    return [TrialRun(plant, kinds[i % 3](), plant.sample_initial_state(rng), 300) for i in range(n)]


def per_session_tick(runs, plant, ticks: int, seed: int, batched: bool) -> float:
    rng = np.random.default_rng(seed)
    best = []
    for _ in range(3):
        t0 = time.process_time()
        for _ in range(ticks):
            for i, r in enumerate(runs):
                if r.done:
                    runs[i] = TrialRun(plant, r.arbiter, plant.sample_initial_state(rng), 300)
            u = rng.uniform(-1, 1, (len(runs), 2))
            if batched:
                step_many(runs, u).rows()
            else:
                for r, u_h in zip(runs, u):
                    r.step(u_h)
        best.append((time.process_time() - t0) / (ticks * len(runs)))
    return min(best)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 12, 48, 96])
    ap.add_argument("--ticks", type=int, default=400)
    args = ap.parse_args()
    plant = PlanarQuadrotor()
    expert = ExpertModel.default(plant)
    print(f"{'group size':>10}{'step_many us':>14}{'one by one us':>15}{'speed-up':>10}   (CPU per session-tick)")
    for n in args.sizes:
        runs = make_group(plant, expert, n, np.random.default_rng(n))
        alone = copy.deepcopy(runs)
        b = per_session_tick(runs, plant, args.ticks, 1, batched=True)
        a = per_session_tick(alone, plant, args.ticks, 1, batched=False)
        print(f"{n:>10}{b * 1e6:>14.1f}{a * 1e6:>15.1f}{a / b:>9.1f}x", flush=True)
    print(f"\n{'48 hybrid':>10}{'step_many us':>14}{'literal us':>15}{'speed-up':>10}   (guards all need losses)")
    for loss in ("saturated", "task", "quadratic"):
        b, lit = hybrid_group(plant, expert, 48, args.ticks, loss)
        print(f"{loss:>10}{b * 1e6:>14.1f}{lit * 1e6:>15.1f}{lit / b:>9.1f}x", flush=True)


def hybrid_group(plant, expert, n: int, ticks: int, loss: str) -> tuple[float, float]:
    """CPU s per session-tick: ``step_many`` of n hybrid trials that evaluate their losses every
    tick, and the literal loop deciding one such session's ticks."""
    rng = np.random.default_rng(7)

    def fresh(make):
        run = TrialRun(plant, make(), plant.sample_initial_state(rng), 300)
        run.arbiter.k = run.arbiter._warmup_steps  # past warm-up from the first tick
        return run

    make = lambda: HybridSharedController(plant, expert, loss=loss, min_dwell=0.0, recovery_after=0.5)  # noqa: E731
    runs = [fresh(make) for _ in range(n)]
    best = np.inf
    for _ in range(3):
        t0 = time.process_time()
        for _ in range(ticks // 4):
            for i, r in enumerate(runs):
                if r.done:
                    runs[i] = fresh(make)
            step_many(runs, rng.uniform(-1, 1, (n, 2)) * 0.3).rows()
        best = min(best, (time.process_time() - t0) / (ticks // 4 * n))
    literal = fresh(lambda: LiteralController(plant, expert, loss=loss, min_dwell=0.0, recovery_after=0.5))
    t0, count = time.process_time(), 0
    while count < 30:
        if literal.done:
            literal = fresh(lambda: LiteralController(plant, expert, loss=loss, min_dwell=0.0, recovery_after=0.5))
        literal.step(rng.uniform(-1, 1, 2) * 0.3)
        count += 1
    return best, (time.process_time() - t0) / count


if __name__ == "__main__":
    main()
