"""What protocol 2's latency fields cost the 30 Hz loop, per session and tick (issue 24).

    .venv/bin/python bench/latency_fields.py

Times, in one process and interleaved, the two halves of a session's work that the fields
touch: receiving an ``input`` (``ParticipantProtocol.client_text``: parse, validate, store) in
protocol 1's form ``{"type":"input","u":[...]}`` against protocol 2's (with ``seq``, ``t``,
``rtt``, ``fps``), and a tick's own part (``begin_tick`` + ``end_tick``: the state frame, now with
``seq``/``echo``/``held``/``last``, plus the stored row's encoding) with an input of each form.
The batched step itself is outside both. Prints µs per call, the difference, and the bytes of
a state frame and of a stored tick (the layout of records/ticks.py, unchanged by this issue).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from types import SimpleNamespace

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from core.batch import step_many  # noqa: E402
from core.expert import ExpertModel  # noqa: E402
from core.plant import PlanarQuadrotor  # noqa: E402
from records import ticks  # noqa: E402
from server.session.protocol import ParticipantProtocol  # noqa: E402
from server.settings import Settings  # noqa: E402
from studies import plan  # noqa: E402
from studies.protocol import coerce  # noqa: E402
from studies.study import LoadedStudy  # noqa: E402

V1 = '{"type":"input","u":[0.125,-0.25]}'
V2 = '{"type":"input","u":[0.125,-0.25],"seq":12345,"t":48213.402,"rtt":101.735,"fps":59.94}'
N = 5000


def session():
    plant = PlanarQuadrotor()
    proto = coerce(plan.default_protocol(trials_per_condition=1, trial_steps=10**6, countdown=0.0, conditions=["manual"],
                                         practice_trials=0))
    study = LoadedStudy(1, "bench", proto, plant, ExpertModel.default(plant), "v0")
    health = SimpleNamespace(ok=True, write_error=None, message=lambda: "")
    p = ParticipantProtocol({"id": 1, "study_id": 1, "token": "t", "role": "novice", "condition_order": ["manual"],
                             "seed": 1}, study, Settings.build(environ={}, rate_limit=1e9, rate_burst=10**9), health)
    p.loaded([], 0)
    p.announce(p.next_planned(), {"id": 1, "attempt": 1})
    p.client_text('{"type":"ready"}', time.monotonic())
    p.begin_tick(time.monotonic(), time.monotonic())  # the countdown is 0 ticks: running from here
    p.actions.clear()
    return p


def per_call(fn, n: int = N) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


def main() -> None:
    p = session()
    now = time.monotonic
    recv = {"protocol 1 input": lambda: p.client_text(V1, now()), "protocol 2 input": lambda: p.client_text(V2, now())}
    batch = step_many([p.run], [(0.0, 0.0)])
    (row,) = batch.rows()

    def tick(text):
        def go():
            p.client_text(text, now())
            t = now()
            p.begin_tick(t, t)
            frame, kept = p.end_tick(row, 0.001)
            ticks.encode_batch(batch, [kept.t], [kept.lateness], [kept.stale], [kept.rtt_ms], [kept.input_age_ms])
            p.actions.clear()
            return frame
        return go

    ticking = {"tick after a protocol 1 input": tick(V1), "tick after a protocol 2 input": tick(V2)}
    best: dict[str, float] = {}
    for _ in range(15):  # interleaved rounds, the best of each (the least disturbed by the machine)
        for name, fn in {**recv, **ticking}.items():
            best[name] = min(best.get(name, np.inf), per_call(fn))
    print(f"{'per session':<34}{'µs':>8}")
    for name, us in best.items():
        print(f"{name:<34}{us:>8.2f}")
    d_in = best["protocol 2 input"] - best["protocol 1 input"]
    d_tick = best["tick after a protocol 2 input"] - best["tick after a protocol 1 input"]
    print(f"difference: input {d_in:+.2f} µs, tick {d_tick:+.2f} µs (a 30 Hz session sends ~60 inputs and has "
          f"30 ticks a second: {(2 * d_in + d_tick) * 30:.0f} µs of CPU a second; 300 sessions "
          f"{(2 * d_in + d_tick) * 30 * 300 / 1e3:.1f} ms a second)")
    v1 = len(tick(V1)())
    v2 = len(tick(V2)())
    print(f"state frame: {v1} bytes after a protocol 1 input, {v2} after a protocol 2 input; "
          f"stored tick: {ticks.BYTES} bytes ({ticks.WIDTH} float64, the layout already on main)")
    print(json.dumps({"best_us": best}))


if __name__ == "__main__":
    main()
