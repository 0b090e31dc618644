"""The load bench's client process (bench/load.py): K bot sessions over the real protocol.

Each bot readies every trial, answers each state with an input (protocol 2: sequence number,
send time, the last round trip) and sends the page's latency summary after a trial's last
state. Per session it measures the state rate and the gaps in k after the warm-up; over all,
the pause between a ``trial_end`` and the next trial's first state.
"""

from __future__ import annotations

import asyncio
import json
import random
import time
from pathlib import Path

DT = 0.033


async def client_main(url: str, tokens: list[str], duration: float, warmup: float) -> dict:
    from websockets.asyncio.client import connect

    t_measure = time.monotonic() + warmup
    t_end = t_measure + duration
    results = []

    rng = random.Random(len(tokens))
    pauses: list[float] = []

    async def one(token: str, offset: float):
        arrivals, gaps, last_k = [], 0, None
        first = True
        seq, rtt, rtts = 0, "null", []  # protocol 2: each input's sequence, send time and round trip
        ended_at = None  # trial_end arrival: the pause until the next trial's first state
        try:
            async with connect(f"{url}/ws/participant/{token}", compression=None, open_timeout=60) as ws:
                async for raw in ws:
                    now = time.monotonic()
                    if now > t_end:
                        break
                    m = json.loads(raw)
                    if m["type"] == "trial":
                        last_k, trial_id = None, m["trial"]["id"]
                        if first:  # participants do not all start at the same instant
                            first = False
                            await asyncio.sleep(offset)
                        await ws.send('{"type":"ready"}')
                    elif m["type"] == "trial_end":
                        ended_at = now
                    elif m["type"] == "state":
                        if ended_at is not None:
                            pauses.append(now - ended_at)
                            ended_at = None
                        if now >= t_measure:
                            arrivals.append(now)
                            if last_k is not None and m["k"] != last_k + 1:
                                gaps += m["k"] - last_k - 1
                        last_k = m["k"]
                        if m["last"]:  # the trial's last tick: the page's latency summary
                            r, n, rtts = sorted(rtts) or [None], len(rtts), []
                            await ws.send(json.dumps({"type": "latency", "trial": trial_id, "samples": n,
                                                      "rtt_ms_median": r[len(r) // 2],
                                                      "rtt_ms_p95": r[int(len(r) * 0.95)]}))
                            continue
                        if m.get("echo") is not None:
                            rtts.append(max(0.0, now * 1e3 - m["echo"] - m["held"]))
                            rtt = f"{rtts[-1]:.3f}"
                        seq += 1
                        await ws.send(f'{{"type":"input","u":[0.0,0.0],"seq":{seq},"t":{time.monotonic() * 1e3:.3f},'
                                      f'"rtt":{rtt}}}')
        except Exception as exc:  # counted as not held
            results.append({"ok": False, "error": repr(exc)})
            return
        rate = (len(arrivals) - 1) / (arrivals[-1] - arrivals[0]) if len(arrivals) > 10 else 0.0
        results.append({"ok": True, "rate": rate, "gaps": gaps, "n": len(arrivals)})

    # Start offsets spread over one trial length (300 ticks): trial ends and the next trial's
    # preparation are spread out as they are in a real study, not all on one tick.
    await asyncio.gather(*(one(t, rng.uniform(0.0, min(warmup, 300 * DT))) for t in tokens))
    pauses.sort()
    between = {"n": len(pauses), **({"p50": pauses[len(pauses) // 2], "p99": pauses[int(len(pauses) * 0.99)],
                                      "max": pauses[-1]} if pauses else {})}
    return {"sessions": results, "between_trials": between}


def run_client(args) -> None:
    import gc

    import uvloop

    gc.disable()  # a collector pause here would show as a server's late ticks (runs are short)

    tokens = json.loads(Path(args.tokens).read_text())
    out = uvloop.run(client_main(args.client, tokens, args.duration, args.warmup))
    print(json.dumps(out))
