"""The load bench's baseline (bench/load.py): a bare 30 Hz echo loop, one task per connection.

Absolute deadlines, a state-sized frame each tick, no arbiter, no storage, no garbage
collection: what the platform's ceiling is compared with. Its frames have the platform's fields
(the bots of bench/load_client.py read ``trial.id`` and a state's ``last``, ``echo``, ``held``). ``/api/stats`` gives its p99 lateness
as the platform's does.
"""

from __future__ import annotations

import asyncio
import json
import time

DT = 0.033


def echo_app():
    from starlette.applications import Starlette
    from starlette.responses import JSONResponse
    from starlette.routing import Route, WebSocketRoute

    lateness: list[float] = []

    async def ws_endpoint(ws):
        await ws.accept()
        latest = [0.0, 0.0]

        async def receive():
            while True:
                m = await ws.receive()
                if m["type"] == "websocket.disconnect":
                    return
                latest[:] = json.loads(m["text"]).get("u", latest)

        rx = asyncio.create_task(receive())
        await ws.send_text(json.dumps({"type": "trial", "trial": {"id": 0, "index": 0}}))
        start, k = time.monotonic(), 0
        try:
            while not rx.done():
                deadline = start + k * DT
                delay = deadline - time.monotonic()
                if delay > 0:
                    await asyncio.sleep(delay)
                now = time.monotonic()
                lateness.append(now - deadline)
                await ws.send_text(json.dumps({"type": "state", "k": k, "t": now - start, "x": [0.1] * 6,
                                               "u": latest, "u_h": latest, "u_a": [0, 0], "theta": 1.0,
                                               "mode": 0, "stale": False, "seq": None, "echo": None,
                                               "held": None, "last": False}))
                k += 1
        except Exception:
            pass
        rx.cancel()

    async def stats(request):
        s = sorted(lateness)
        lateness.clear()
        return JSONResponse({"lateness": {"ticks": len(s), "p99": s[int(len(s) * 0.99)] if s else None}})

    return Starlette(routes=[WebSocketRoute("/ws/participant/{token}", ws_endpoint), Route("/api/stats", stats)])


def run_echo(port: int) -> None:
    import gc

    import uvicorn

    gc.collect()
    gc.freeze()  # as the platform does (server.runtime.Runtime.start)
    gc.disable()  # the baseline at its best: no collector pauses at all (the platform paces its own)

    uvicorn.run(echo_app(), host="127.0.0.1", port=port, ws_per_message_deflate=False, loop="uvloop",
                log_level="warning")
