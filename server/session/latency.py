"""The newest input of a session and what it says about the participant's path (docs/latency.md).

Client messages write the holder (:meth:`InputHolder.receive`, with the server's receipt time);
the tick reads it (:meth:`InputHolder.sample`). Every figure is a difference on one clock:

* ``input_age_ms`` - receipt -> the tick that applied it (server clock);
* ``held_ms`` - receipt -> the state frame of that tick going out (server clock), sent in the
  frame with the input's ``seq`` and its ``echo`` (the page's own send time, returned as sent);
* ``rtt`` - the page's round trip: ``received - echo`` (page clock) minus ``held_ms``: the
  network's two halves without the wait for the tick; the page reports it in its inputs and the
  tick stores the value the applied input carried (``rtt_ms``).

No clock offset between page and server enters any of them. :class:`LatencyMessages` is the
protocol's half of the page's latency messages: ``ping`` (answered ``pong`` at once, for the
device check's round trip) and ``latency`` (the page's summary of the trial that just ended,
stored in its row).
"""

from __future__ import annotations

import math

from .actions import Send, StoreCall
from .messages import pong

ZERO = (0.0, 0.0)
NAN = math.nan
#: Client messages the protocol hands to a method of the same name (this module's and
#: :mod:`server.session.screening`'s), with the message's data.
PATH_MESSAGES = frozenset({"ping", "latency", "device_check"})


class InputHolder:
    """The newest ``input`` message: ``u`` with its receipt time ``at`` (server monotonic s),
    ``level`` (a released keyboard's horizontal axis, levelled by the tick), the page's ``seq``,
    send time ``sent`` (page ms), newest round trip ``rtt`` (ms) and frame rate ``fps``."""

    __slots__ = ("u", "at", "level", "seq", "sent", "rtt", "fps")

    def __init__(self) -> None:
        self.rtt = self.fps = None  # the page's, kept across trials (the live view shows them)
        self.reset()

    def reset(self) -> None:
        """A trial is announced: no input carries over from the last one."""
        self.u, self.at, self.level, self.seq, self.sent = ZERO, -math.inf, False, None, None

    def receive(self, m, now: float) -> None:
        """An ``input`` message (:class:`server.session.messages.ClientMessage`) received at ``now``."""
        self.u, self.at, self.level, self.seq, self.sent = m.u, now, m.level, m.seq, m.sent
        if m.rtt is not None:
            self.rtt = m.rtt
        if m.fps is not None:
            self.fps = m.fps

    def fresh(self, now: float, since: float, stale_after: float, hidden: bool) -> bool:
        """The stale rule: the input arrived within ``stale_after`` s of ``now`` (counted from the
        later of its arrival and ``since``, the trial start) and the page is not hidden."""
        return (not hidden) and now - max(self.at, since) <= stale_after

    def tick_figures(self, now: float, fresh: bool) -> tuple[float, float]:
        """``(input_age_ms, rtt_ms)`` of a tick sampled at ``now`` (NaN: no input applied / not known)."""
        if not fresh:
            return NAN, NAN
        return (now - self.at) * 1e3, (NAN if self.rtt is None else self.rtt)

    def ack(self, fresh: bool, sent_at: float) -> tuple:
        """The state frame's ``(seq, echo, held)`` for a frame sent at ``sent_at`` (server s):
        which input the tick applied, its page send time as received, and how long the server
        held it (ms); ``(None, None, None)`` when the tick applied none."""
        if not fresh or self.sent is None:
            return None, None, None
        return self.seq, self.sent, round((sent_at - self.at) * 1e3, 3)


class LatencyMessages:
    """Mixed into :class:`server.session.protocol.ParticipantProtocol` (its ``actions``, ``tell``,
    ``pid``, ``summary_in`` and ``latency_for``: the trial that ended last, whose summary may come once)."""

    def ping(self, data: dict) -> None:
        """Answered at once with the same ``id`` and ``t``: the page times the round trip on its clock."""
        self.actions.append(Send(pong(data)))

    def latency(self, summary: dict) -> None:
        """The page's latency summary of the trial that just ended: stored in its row (once)."""
        tid = summary.pop("trial")
        if tid is None or tid != self.latency_for:
            self.tell("unexpected_latency", "\"latency\" is only accepted once, for the trial that ended last "
                      f"({self.latency_for}); found trial {tid}")
            return
        self.latency_for = None
        self.actions.append(StoreCall("set_trial_latency", (tid, self.pid, summary)))
        self.summary_in()  # done, if it waited for this
