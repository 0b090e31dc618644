"""The live session's state machine (server/session/states.py): every move outside the table raises."""

import pytest

from records.status import IllegalTransition
from server.session.states import SESSION_TRANSITIONS, SessionState, check_session_transition


def test_only_the_tables_moves_are_allowed():
    for old in SessionState:
        for new in SessionState:
            if new in SESSION_TRANSITIONS[old]:
                check_session_transition(old, new)
            else:
                with pytest.raises(IllegalTransition, match=f"from {old.value} to {new.value}"):
                    check_session_transition(old, new)
    assert SESSION_TRANSITIONS[SessionState.CLOSED] == frozenset()
    assert all(SessionState.CLOSED in ok for s, ok in SESSION_TRANSITIONS.items() if s is not SessionState.CLOSED)
