"""The live participant sessions, one per participant token: the one owner of that registry.

The endpoint claims a token before the connection is even accepted (no double claim: a second
tab is refused), and the session releases it when it closes, or as soon as the protocol is
done (so that a reconnect after ``done`` is answered by a new session saying so).
"""

from __future__ import annotations

from collections.abc import Iterator


class LiveSessions:
    def __init__(self) -> None:
        self._by_token: dict[str, object] = {}

    def claim(self, token: str, session) -> bool:
        """Register ``session`` under ``token``; False (nothing changed) if the token is taken."""
        if token in self._by_token:
            return False
        self._by_token[token] = session
        return True

    def release(self, token: str, session) -> None:
        """Unregister ``session`` (only if it is the one holding ``token``)."""
        if self._by_token.get(token) is session:
            del self._by_token[token]

    def __contains__(self, token: str) -> bool:
        return token in self._by_token

    def __getitem__(self, token: str):
        return self._by_token[token]

    def __len__(self) -> int:
        return len(self._by_token)

    def __iter__(self) -> Iterator:
        """The sessions (a snapshot: sessions may come and go while it is used)."""
        return iter(list(self._by_token.values()))
