"""Landings of simulated pilots per device and skill: the keyboard before and after levelling.

    .venv/bin/python bench/keyboard_pilots.py --trials 100

core.pilots' three skills (first-timer, learning, practiced) fly manual trials through
core.flight's model of the participant page (60 Hz frames, 30 Hz ticks, the renderer one tick
behind, a network delay each way) on three devices: the keys as they were (no levelling), the
keys with web/keyboard.json's levelling on release, and a gamepad (the stick as it is, the
paper's joystick). Each cell: landed / crashed / reached a wall, out of the trials; x0 and the
pilots' seeds are the same in every cell of a row ([seed, i]; the levelling gains were chosen
on seeds [7, i], so the default seed is held out). The table in docs/participant.md is this
script's output.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from core.flight import PagePath, fly  # noqa: E402
from core.keyboard import Keyboard, Ramp  # noqa: E402
from core.pilots import SKILLS, Pilot, skill  # noqa: E402
from core.plant import PlanarQuadrotor  # noqa: E402

PLANT = PlanarQuadrotor()


def cell(name: str, keyboard: Keyboard | None, path: PagePath, n: int, seed: int) -> tuple[int, int, int]:
    landed = crashed = wall = 0
    for i in range(n):
        rng = np.random.default_rng([seed, i])
        x0 = PLANT.sample_initial_state(rng)
        run = fly(PLANT, Pilot(skill(name), rng, keyboard.ramps if keyboard else None, PLANT), x0, 300, keyboard,
                  path=path)
        td = run.touchdown
        landed += bool(td and td.landed)
        crashed += bool(td and td.crashed)
        wall += bool(np.any(np.abs(np.array(run.xs)[:, 0]) >= PLANT.params.x_bounds[1] - 1e-9))
    return landed, crashed, wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--seed", type=int, default=2022)
    ap.add_argument("--rtt-ms", type=float, nargs="+", default=[0.0, 50.0, 100.0, 200.0],
                    help="network round trips to model (the page adds its frame and the renderer's tick)")
    ap.add_argument("--ramp", type=float, nargs=4, metavar=("START", "RISE_S", "CAP", "FALL_S"),
                    help="fly the keys with this ramp on both axes instead of web/keyboard.json's")
    ap.add_argument("--level-on", choices=["server", "page"], default="server",
                    help="where the levelling reads the state (page: the newest state the page has received)")
    ap.add_argument("--skills", nargs="+", default=list(SKILLS), choices=list(SKILLS))
    args = ap.parse_args()
    levelled = Keyboard.from_dict(json.loads((ROOT / "web" / "keyboard.json").read_text()))
    if args.ramp:
        levelled = Keyboard(levelled.keys, (Ramp(*args.ramp),) * 2, levelled.levelling)
    devices = {"keys (before)": Keyboard(levelled.keys, levelled.ramps, None), "keys levelled (after)": levelled,
               "gamepad": None}
    print(f"landed / crashed / reached a wall, of {args.trials} manual trials a cell (seed {args.seed}); "
          f"levelling {vars(levelled.levelling)} on the {args.level_on}; ramps {[vars(r) for r in levelled.ramps]}")
    print("| skill | round trip | " + " | ".join(devices) + " |")
    print("|---|---|" + "---|" * len(devices))
    for name in args.skills:
        for rtt in args.rtt_ms:
            path = PagePath(latency_s=rtt / 2000.0, level_on=args.level_on)
            cells = [cell(name, kb, path, args.trials, args.seed) for kb in devices.values()]
            print(f"| {name} | {rtt:.0f} ms | " + " | ".join(f"{a} / {b} / {c}" for a, b, c in cells) + " |", flush=True)
        if name == "practiced":  # the offline figure: no renderer, no network
            cells = [cell(name, kb, PagePath(drawn=False), args.trials, args.seed) for kb in devices.values()]
            print(f"| {name} | none, no renderer | " + " | ".join(f"{a} / {b} / {c}" for a, b, c in cells) + " |")


if __name__ == "__main__":
    main()
