"""One session's device and connection check, sans I/O (docs/protocol.md, *Device check*).

The protocol's ``[requirements]`` (:mod:`studies.requirements`) apply to novices. When the
check is due (not passed in an earlier connection, not screened out), it is the participant's
first step: the server sends ``check``, the page measures and answers ``device_check``, the
server judges it (:meth:`studies.requirements.Requirements.judge`) and answers ``check_result``.
The attempts are stored (``screenings``), so a reload does not give more of them; after the
last one failed the participant is screened out and gets ``screened_out`` (the protocol's
``[screened_out]`` code or redirect), now and on every later connection.
"""

from __future__ import annotations

from dataclasses import asdict

from records.status import Role
from studies.requirements import Check, Requirements, ScreenedOut

from .actions import Close, Send, StoreCall
from . import messages
from .states import CloseCode, SessionState


class DeviceCheck:
    """The check's state for ``participant`` under ``requirements`` (None: the protocol has none).

    ``stored``: the participant's stored attempts (``records.screening``), oldest first.
    """

    def __init__(self, requirements: Requirements | None, participant: dict, stored: list[dict] = ()) -> None:
        self.requirements = requirements if participant.get("role") == Role.NOVICE else None
        self.screened_out = participant.get("screened_out_at") is not None
        self.load(stored)

    def load(self, stored: list[dict]) -> None:
        self.passed = any(s["passed"] for s in stored)
        self.failed = sum(not s["passed"] for s in stored)
        self.reasons: list[dict] = list(stored[-1]["reasons"]) if stored else []

    @property
    def due(self) -> bool:
        """The check is the next step."""
        return self.requirements is not None and not self.passed and not self.screened_out

    def step(self) -> "Check | ScreenedOut | None":
        """The participant's first step while the check is due (or they were screened out)."""
        if self.screened_out:
            return ScreenedOut(self.reasons)
        return Check(self.requirements, self.attempt) if self.due else None

    @property
    def attempt(self) -> int:
        return self.failed + 1

    def request(self) -> str:
        """The ``check`` message: what the page measures against, and which attempt this is."""
        r = self.requirements
        return messages.check(r.to_dict(), self.attempt, r.attempts)

    def judge(self, figures: dict) -> tuple[list[dict], bool]:
        """``(reasons, final)`` of the page's figures: no reasons = passed; ``final``: this
        failure screens the participant out. Updates the counts."""
        reasons = [asdict(r) for r in self.requirements.judge(figures)]
        self.reasons = reasons
        if not reasons:
            self.passed = True
            return reasons, False
        self.failed += 1
        final = self.failed >= self.requirements.attempts
        self.screened_out = final
        return reasons, final

    def result(self, reasons: list[dict]) -> str:
        """The ``check_result`` message of a judged attempt (not the final failure)."""
        left = 0 if not reasons else self.requirements.attempts - self.failed
        return messages.check_result(not reasons, self.failed + (not reasons), left, reasons)

    def screened_out_message(self, completion: dict | None) -> str:
        """The ``screened_out`` message: the last attempt's reasons and the end screen's completion."""
        return messages.screened_out(self.reasons, completion)


class CheckSteps:
    """The check's steps of :class:`server.session.protocol.ParticipantProtocol` (mixed in: its
    ``check``, ``state``, ``_to``, ``actions``, ``tell``, ``quiet``, ``pid``, ``p``, ``study``)."""

    def take_step(self, step) -> None:
        """A step that is not a trial: the device check, the screened-out end, or a questionnaire."""
        if isinstance(step, Check):
            self.ask_check()
        elif isinstance(step, ScreenedOut):
            self.screened_out()
        else:
            self.ask(step)

    def ask_check(self) -> None:
        """The device and connection check is due: send ``check`` and wait for ``device_check``."""
        self._to(SessionState.AWAITING_CHECK)
        self.actions.append(Send(self.check.request()))

    def device_check(self, figures: dict) -> None:
        """The page's figures: judged and stored; passed: the next step follows; failed: a retry,
        or after the last attempt screened out (only the reasons and the figures are kept)."""
        if self.state is not SessionState.AWAITING_CHECK:
            self.tell("unexpected_check", "\"device_check\" is only accepted after a \"check\" message; "
                      f"the session is {self.state.value}")
            return
        attempt = self.check.attempt
        reasons, final = self.check.judge(figures)
        if final:
            self.quiet = True  # the events so far are erased with the screening out; no more are stored
            self._to(SessionState.FINISHING)
            self.actions.append(StoreCall("screen_out", (self.pid, attempt, reasons, figures), then_next=True))
            return
        if not reasons:
            self._to(SessionState.FINISHING)
        self.actions.append(StoreCall("save_screening", (self.pid, attempt, reasons, figures), then_next=not reasons))
        self.actions.append(Send(self.check.result(reasons)))

    def screened_out(self) -> None:
        """The participant is screened out: ``screened_out`` (the protocol's code or redirect), close 1000."""
        self._to(SessionState.DONE)
        completion = self.study.protocol.screened_out.for_participant(self.p.get("panel"))
        self.actions.append(Send(self.check.screened_out_message(completion)))
        self.actions.append(Close(CloseCode.NORMAL))
