"""Fuzzer: 10,000 malformed frames of the defect classes of issue 12, from 20 connections,
while 20 well-behaved sessions play their protocol on the same server.

Each malformed frame is built to be wrong in a known way, so the error code the server must
answer is known without asking the server (the reference); the frames of each connection are
answered in order. The well-behaved sessions must finish untouched: no error, every tick
stored under its own trial. The server must log no exception, and every participant's
``/events`` must still be readable.
"""

from __future__ import annotations

import asyncio
import time
import json
import logging
import math
import random
import threading

import httpx
import pytest
from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosed

from server.session.messages import META_MAX_BYTES, META_MAX_DEPTH
from server.settings import Settings
from server.devtools.loopback import free_port, running_app

from reliability_helpers import ADMIN, AUTH, Timed, check_ticks_are_their_trials, study_and_people, timed_play

pytestmark = [pytest.mark.reliability, pytest.mark.slow]
FUZZERS, FRAMES_EACH, PLAYERS = 20, 500, 20
RATE = 150.0  # frames a second per fuzzing connection: under the limit (200/s), so each is parsed


def _nest(depth: int, rng: random.Random) -> str:
    o, c = rng.choice([("[", "]"), ('{"a":', "}")])
    depth = min(depth, 60_000 // (len(o) + len(c)))  # the frame stays under the 64 KiB frame limit
    return o * depth + "0" + c * depth


def _huge(rng: random.Random) -> str:
    """Finite, beyond 1e300 (at e308 the mantissa stays under 1.797: float's largest is 1.7976e308)."""
    e = rng.randint(301, 308)
    return f"{rng.choice(['', '-'])}{rng.uniform(1, 1.79 if e == 308 else 9.99):.3f}e{e}"


def _inf(rng: random.Random) -> str:
    return rng.choice(["NaN", "Infinity", "-Infinity", "1e999", "-2e400", "1" + "0" * 400 + ".0"])


def malformed(rng: random.Random) -> tuple[str | bytes, set[str]]:
    """One frame of a defect class, and the error codes that are right for it."""
    kind = rng.randrange(12)
    if kind == 0:  # deep meta: json.dumps recursed; at >= ~990 a RecursionError, no reply
        d = rng.choice([META_MAX_DEPTH, rng.randint(9, 300), rng.randint(300, 1100), rng.randint(1100, 20000)])
        frame = '{"type": "meta", "v": ' + _nest(d, rng) + "}"
        return frame, {"too_deep"} | ({"too_large"} if len(frame) > META_MAX_BYTES else set())
    if kind == 1:  # finite but huge inputs were answered non_finite
        u = [_huge(rng), "0"] if rng.random() < 0.5 else ["0.5", _huge(rng)]
        return '{"type": "input", "u": [%s, %s]}' % tuple(u), {"out_of_range"}
    if kind == 2:  # non-finite anywhere, in any message type
        t = rng.choice(["input", "meta", "visibility", "ready", "jump"])
        where = rng.choice(['"u": [%s, 0]', '"extra": %s', '"deep": {"a": [1, %s]}'])
        return '{"type": "%s", %s}' % (t, where % _inf(rng)), {"non_finite"}
    if kind == 3:  # visibility with an unknown field (1e999 there was accepted silently)
        extra = rng.choice(['"x": 1', '"t": "now"', '"hidden2": false', '"reason2": "blur"'])
        return '{"type": "visibility", "hidden": %s, %s}' % (rng.choice(["true", "false"]), extra), {"bad_message"}
    if kind == 4:  # meta above the size cap
        n = rng.randint(META_MAX_BYTES, 60_000)
        return '{"type": "meta", "blob": "' + "m" * n + '"}', {"too_large"}
    if kind == 5:  # wrong shapes and types
        return rng.choice(['{"type": "input", "u": "up"}', '{"type": "input", "u": [0.1]}',
                           '{"type": "input", "u": [true, 0]}', '{"type": "input", "u": [[0], 0]}',
                           '{"type": "input"}', '{"type": "visibility", "hidden": 1}', '[1, 2]', '"input"',
                           '{"u": [0, 0]}', '{"type": 7}', 'null',
                           '{"type": "visibility", "hidden": true, "reason": "%s"}' % ("r" * 50)]), {"bad_message"}
    if kind == 6:  # unknown message types
        return '{"type": "%s"}' % rng.choice(["jump", "READY", "inputs", "", "x" * 300]), {"unknown_type"}
    if kind == 7:  # not JSON: truncated, garbage, lone surrogates, empty
        base = '{"type": "input", "u": [0.25, -0.5]}'
        return rng.choice([base[:rng.randint(0, len(base) - 1)], "{not json", "\x00\x01", '"\\ud800"',
                           '{"type": "meta", "s": "\\udfff"}', "", " ", "[" * 2000]), {"invalid_json", "too_deep"}
    if kind == 8:  # out-of-range inputs
        return '{"type": "input", "u": [%g, 0]}' % rng.choice([1.0001, -1.5, 3, 1e9]), {"out_of_range"}
    if kind == 9:  # ready when no trial waits for it
        return '{"type": "ready"}', {"unexpected_ready"}
    if kind == 10:  # binary frames
        return bytes(rng.randrange(256) for _ in range(rng.randint(0, 64))), {"binary_frame"}
    # kind 11: duplicated and conflicting keys, numbers as strings, the wrong case
    return rng.choice(['{"type": "input", "u": ["0", "0"]}', '{"type": "input", "u": [0, 0], "u": "x"}',
                       '{"type": "Input", "u": [0, 0]}']), {"bad_message", "unknown_type"}


async def fuzz(url: str, seed: int) -> tuple[int, list[tuple[set[str], str]]]:
    """Start the trial, then send FRAMES_EACH malformed frames; pair each error with its frame."""
    rng = random.Random(seed)
    frames = [malformed(rng) for _ in range(FRAMES_EACH)]
    answers: list[str] = []
    async with connect(url, compression=None, max_size=2**22) as ws:
        assert json.loads(await ws.recv())["type"] == "hello"
        assert json.loads(await ws.recv())["type"] == "trial"
        await ws.send('{"type": "ready"}')

        async def read():
            async for raw in ws:
                m = json.loads(raw)
                if m["type"] == "error":
                    answers.append(m["code"])

        reader = asyncio.ensure_future(read())
        for frame, _ in frames:
            await ws.send(frame)
            await asyncio.sleep(1 / RATE)
        deadline = time.monotonic() + 60  # every frame is answered; on a busy machine the answers lag
        while len(answers) < len(frames) and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        reader.cancel()
    # Text frames are answered in order; a binary frame takes the WebSocket layer's own path, so
    # its answer may come before or after those of the text frames around it.
    texts = [want for frame, want in frames if isinstance(frame, str)]
    binary = len(frames) - len(texts)
    text_answers = [a for a in answers if a != "binary_frame"]
    assert len(answers) - len(text_answers) == binary, "every binary frame is answered binary_frame"
    return len(frames), list(zip(texts, text_answers)) + [({"binary_frame"}, "binary_frame")] * binary


class Errors(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.ERROR)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)


def test_ten_thousand_malformed_frames_beside_twenty_sessions(tmp_path):
    s = Settings.build(environ={}, data_dir=tmp_path, port=free_port(), admin_token=ADMIN, expert_demos=3)
    errors = Errors()
    logging.getLogger().addHandler(errors)
    try:
        with running_app(s):
            url = f"http://127.0.0.1:{s.port}"
            _, players = study_and_people(url, "fuzz-players", PLAYERS, conditions=["manual", "hybrid"],
                                          trials_per_condition=1, trial_steps=150)
            # The fuzzed trial outlasts the fuzzing (a minute) even on a busy machine: its end would close the link.
            _, targets = study_and_people(url, "fuzz-targets", FUZZERS, conditions=["manual"], trials_per_condition=1,
                                          trial_steps=1800)
            runs = [Timed() for _ in players]

            async def everyone():
                return await asyncio.gather(
                    *(timed_play(url, p["token"], r) for p, r in zip(players, runs)),
                    *(fuzz(f"ws://127.0.0.1:{s.port}/ws/participant/{t['token']}", seed)
                      for seed, t in enumerate(targets)))

            out: dict = {}
            t = threading.Thread(target=lambda: out.update(r=asyncio.run(everyone())), daemon=True)
            t.start()
            t.join(timeout=180)
            assert not t.is_alive(), "the fuzz run hung"
            fuzzed = out["r"][PLAYERS:]
            # A frame above the 64 KiB limit closes only its own connection (1009).
            big = asyncio.run(too_big(f"ws://127.0.0.1:{s.port}/ws/participant/{targets[0]['token']}"))
            with httpx.Client(base_url=url, headers=AUTH, timeout=30) as c:
                for p in players + targets:
                    assert c.get(f"/api/participants/{p['id']}/events").status_code == 200
                assert c.get("/api/health").json()["status"] == "ok"
    finally:
        logging.getLogger().removeHandler(errors)
    sent = sum(n for n, _ in fuzzed)
    pairs = [p for _, ps in fuzzed for p in ps]
    wrong = [(want, got) for want, got in pairs if got not in want]
    print(f"{sent} malformed frames, {len(pairs)} answered; {len(wrong)} with an unexpected code")
    assert sent >= 10_000 and len(pairs) == sent, "every malformed frame is answered with one error"
    assert not wrong, wrong[:10]
    assert big == 1009
    for r in runs:
        assert r.result.done and not r.result.errors, r.result.errors
        assert all(math.isfinite(v) for _, m in r.log if m["type"] == "state" for v in m["x"])
    assert check_ticks_are_their_trials(s.db_path, runs) >= PLAYERS * 2 * 100
    assert not errors.records, [f"{r.name}: {r.getMessage()}" for r in errors.records[:5]]


async def too_big(url: str) -> int:
    async with connect(url, compression=None, max_size=2**22) as ws:
        await ws.recv()
        await ws.send('{"type": "meta", "x": "' + "y" * (70 * 1024) + '"}')
        try:
            async for _ in ws:
                pass
        except ConnectionClosed:
            pass
    return ws.close_code
