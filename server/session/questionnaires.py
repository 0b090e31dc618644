"""The questionnaire steps of the participant protocol, sans I/O (docs/protocol.md, *Pages*).

Mixed into :class:`server.session.protocol.ParticipantProtocol`: a questionnaire due
(:func:`studies.steps.next_step`) is sent, its answers checked against it
(:func:`studies.steps.answer_rows`) and stored (:class:`SaveAnswers`); once they are committed
the next step follows (``committed``).
"""

from __future__ import annotations

from studies import steps

from . import messages
from .actions import SaveAnswers, Send
from .states import SessionState


class QuestionnaireSteps:
    """Mixed in: the protocol's ``state``, ``_to``, ``actions``, ``tell``, ``_event``, ``pid``,
    ``p``, ``asking`` (the questionnaire on show) and ``answered``."""

    def ask(self, ask: steps.Ask) -> None:
        """Send the questionnaire ``ask`` and wait for its answers."""
        self._to(SessionState.AWAITING_ANSWERS)
        self.asking = ask
        self.planned = self.trial_row = None
        self.actions.append(Send(messages.questionnaire({**ask.questionnaire.describe(), "block": ask.block,
                                                         "condition": ask.condition})))

    def answers(self, data: dict) -> None:
        """The participant's answers to the questionnaire on show: stored, then the next step."""
        ask = self.asking
        if self.state is not SessionState.AWAITING_ANSWERS or ask is None \
                or (data["questionnaire"], data["block"]) != ask.key:
            self.tell("unexpected_answers", "\"answers\" are only accepted for the questionnaire on show "
                      f"({ask.key if ask else 'none'}); the session is {self.state.value}")
            return
        try:
            rows = steps.answer_rows(ask, data["answers"], self.pid, self.p["study_id"])
        except ValueError as exc:
            self.tell("bad_answers", str(exc)[:300])
            return
        self._to(SessionState.FINISHING)
        self.answered.add(ask.key)
        self.asking = None
        self._event("answers", {"questionnaire": ask.questionnaire.id, "block": ask.block})
        self.actions.append(SaveAnswers(rows))
