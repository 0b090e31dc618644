"""The live registry (server/session/registry.py): one session per token, released only by its holder."""

from server.session.registry import LiveSessions


def test_one_session_per_token_released_only_by_its_holder():
    live, a, b = LiveSessions(), object(), object()
    assert live.claim("t", a) and not live.claim("t", b)  # a second tab is refused
    assert "t" in live and live["t"] is a and len(live) == 1 and list(live) == [a]
    live.release("t", b)  # not the holder: nothing happens
    assert live["t"] is a
    live.release("t", a)
    assert "t" not in live and len(live) == 0
    assert live.claim("t", b) and list(live) == [b]
    for s in live:  # a snapshot: releasing while iterating is fine
        live.release("t", s)
    assert len(live) == 0
