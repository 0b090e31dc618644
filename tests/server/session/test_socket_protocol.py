"""The session fast paths on uvicorn's protocol (server.session.socket_protocol), against the real
server: state frames are the bytes websockets would write and take the ASGI send whenever
uvicorn's would wait; tapped input frames are handled in arrival order, with those that
arrived before the tap."""

from __future__ import annotations

import asyncio
import json
import time

import pytest
from websockets.asyncio.client import connect
from websockets.frames import Frame, Opcode

from server.session.socket_protocol import SessionSocketProtocol, frame_header


@pytest.mark.parametrize("n", [0, 1, 125, 126, 127, 300, 65535, 65536, 70000])
def test_frame_header_is_what_websockets_writes(n):
    payload = bytes(range(256)) * (n // 256) + bytes(range(n % 256))
    expected = Frame(Opcode.TEXT, payload).serialize(mask=False, extensions=[])
    assert frame_header(n) + payload == expected


def test_other_servers_keep_the_asgi_path():
    async def send(message):  # any ASGI send that is not the platform's protocol
        pass

    assert SessionSocketProtocol.of(send) is None


def test_states_go_direct_and_queue_behind_a_paused_uvicorn_transport(live):
    """When uvicorn pauses writing, states take the ASGI send, wait in the bounded outbox
    (oldest dropped) and arrive in order once writing resumes."""
    study = live.study("direct-frames", conditions=["manual"], trials_per_condition=1, trial_steps=150, countdown=0)
    p = live.enroll(study["id"])

    async def scenario():
        ks, session = [], None
        async with connect(f"{live.ws}/ws/participant/{p['token']}", compression=None) as ws:
            async for raw in ws:
                m = json.loads(raw)
                if m["type"] == "trial":
                    await ws.send('{"type": "ready"}')
                elif m["type"] == "state":
                    ks.append(m["k"])
                    if m["k"] == 20:
                        session = live.rt.sessions[p["token"]]
                        proto = session.frames.socket
                        assert proto is not None, "the platform's uvicorn config: the fast paths are on"
                        proto.loop.call_soon_threadsafe(proto.pause_writing)
                        await asyncio.sleep(0.5)  # ~15 ticks while "paused"
                        assert session.frames.sending, "the paused send waits in the send task"
                        assert len(session.frames.outbox) == live.rt.settings.send_queue_states  # full: oldest dropped
                        proto.loop.call_soon_threadsafe(proto.resume_writing)
                elif m["type"] == "trial_end":
                    break
        return ks, session

    t0 = time.monotonic()
    ks, session = asyncio.run(scenario())
    assert time.monotonic() - t0 < 30
    assert ks == sorted(ks) and len(set(ks)) == len(ks), "in order, none twice"
    assert session.frames.outbox.dropped_states > 0
    missing = set(range(ks[0], ks[-1] + 1)) - set(ks)
    assert len(missing) == session.frames.outbox.dropped_states, "only the dropped states are missing"
    assert min(missing) > 20


def test_input_frames_are_handled_in_order_across_the_tap(live):
    """Frames sent before the session has even said hello (queued by uvicorn) and after
    (tapped) get their answers in the order sent; a binary frame in between keeps its path."""
    study = live.study("tapped-input", conditions=["manual"], trials_per_condition=1, trial_steps=30, countdown=0)
    p = live.enroll(study["id"])

    async def scenario():
        async with connect(f"{live.ws}/ws/participant/{p['token']}", compression=None) as ws:
            for i in range(30):  # at once, before reading anything
                await ws.send(json.dumps({"type": f"bogus{i}"}))
            answers = []
            while len([a for a in answers if a.get("code") == "unknown_type"]) < 30:
                answers.append(json.loads(await asyncio.wait_for(ws.recv(), 10)))
            session = live.rt.sessions[p["token"]]
            assert session.frames.socket.on_text is not None, "the tap is in place"
            for i in range(30, 40):
                await ws.send(json.dumps({"type": f"bogus{i}"}))
            await ws.send(b"\x00binary")
            for i in range(40, 45):
                await ws.send(json.dumps({"type": f"bogus{i}"}))
            while len([a for a in answers if a["type"] == "error"]) < 46:
                answers.append(json.loads(await asyncio.wait_for(ws.recv(), 10)))
            return answers

    answers = asyncio.run(scenario())
    unknown = [a["message"].split("'")[1] for a in answers if a.get("code") == "unknown_type"]
    assert unknown == [f"bogus{i}" for i in range(45)]
    assert [a["code"] for a in answers if a["type"] == "error"].count("binary_frame") == 1
