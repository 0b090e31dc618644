"""Simulated-study speed as a multiple of real time, with its baseline measured in the same run.

    python bench/simulate.py [--participants 6] [--seed 0]

Runs ``studies.simulate.simulate_study`` (the paper's protocol, storage included; every trial
of every participant stepped together through ``core.batch.step_many``) into a temporary
store, then prints: the simulated trial time (the stored ticks x dt, = what the same trials
stepped at real time would take), the wall-clock time, their ratio, and the per-tick cost
against the 33 ms tick budget; also the stepping-only share (humans, arbiters, plant and the
trial summaries, no storage). Targets: >= 1000x for 6 participants, >= 2000x for 60.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from records.store import Store  # noqa: E402
from studies.protocol import load  # noqa: E402
from studies.simulate import simulate_study  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--participants", type=int, default=6)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--protocol", default="paper")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        store = Store(Path(d) / "hsc.sqlite3")
        t0 = time.perf_counter()
        res = simulate_study(store, load(args.protocol), participants=args.participants, seed=args.seed)
        wall = time.perf_counter() - t0
        store.close()
    dt_budget = 1 / 30
    per_tick = wall / res.ticks
    print(f"simulated study: {res.participants} participants, {res.trials} trials, {res.ticks} ticks")
    print(f"  at real time (30 Hz) these trials take   {res.simulated_s:8.1f} s  (baseline)")
    print(f"  simulated, with storage, wall clock      {wall:8.2f} s  -> {res.simulated_s / wall:6.0f}x real time")
    print(f"  stepping only (arbiter + plant + metrics) {res.step_s:8.2f} s  -> {res.simulated_s / res.step_s:6.0f}x")
    target = 1000 if args.participants <= 6 else 2000
    print(f"  per tick: {per_tick * 1e6:.0f} us of the {dt_budget * 1e3:.1f} ms budget "
          f"({per_tick / dt_budget:.2%}); target >= {target}x: "
          f"{'met' if res.simulated_s / wall >= target else 'NOT met'}")


if __name__ == "__main__":
    main()
