"""A connection's outgoing frames (server/session/frames.py): the bounded outbox, state frames
sent at once or queued behind a paused transport."""

from __future__ import annotations

import asyncio

from server.session.frames import Outbox


def test_outbox_keeps_control_frames_and_the_newest_states():
    async def run():
        box = Outbox(max_states=3)
        box.put("hello")
        for k in range(10):
            box.put(f"s{k}", state=True)
            if k == 4:
                box.put("trial_end")
        got = [await box.get() for _ in range(len(box))]
        assert got == ["hello", "trial_end", "s7", "s8", "s9"]
        assert box.dropped_states == 7
        waiter = asyncio.create_task(box.get())
        await asyncio.sleep(0)
        assert not waiter.done()
        box.put("s10", state=True)  # wakes the waiting send task
        assert await asyncio.wait_for(waiter, 1) == "s10"

    asyncio.run(run())


def test_state_frames_go_out_at_once_and_queue_behind_a_paused_transport():
    """FrameSender.state against an ASGI send that waits while "paused", as uvicorn's does
    (``await writable.wait()``) when a client stops reading."""
    from server.session.frames import FrameSender

    async def run():
        sent, writable = [], asyncio.Event()
        writable.set()

        async def asgi_send(message):
            await writable.wait()
            sent.append(message["text"])

        s = FrameSender(asgi_send, max_states=2)
        assert s.socket is None  # not the platform's uvicorn protocol: the ASGI path
        sender = asyncio.create_task(s.run())
        s.state(b"s0")
        assert sent == ["s0"], "sent within the call, no task switch"
        writable.clear()  # the transport pauses
        for k in range(1, 6):
            s.state(f"s{k}".encode())
        assert sent == ["s0"] and s.sending
        await asyncio.sleep(0.01)
        assert sent == ["s0"], "nothing overtakes the waiting send"
        writable.set()
        for _ in range(50):
            await asyncio.sleep(0.001)
            if not s.sending and not len(s.outbox):
                break
        assert sent == ["s0", "s1", "s4", "s5"] and s.outbox.dropped_states == 2  # s2, s3 dropped
        s.state(b"s6")
        assert sent[-1] == "s6"
        sender.cancel()

    asyncio.run(run())
