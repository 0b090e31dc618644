"""What a participant session may use of the running platform: a narrow view, not the Runtime.

Built by :meth:`server.runtime.Runtime.session_context` for each connection.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from records.store import Store
from studies.study import LoadedStudy

from ..clock import LatenessStats, PerSessionClock, SharedClock
from ..health import StoreHealth
from ..settings import Settings
from ..writer import TickWriter
from .registry import LiveSessions


class LiveView(Protocol):
    """Where running sessions are shown (the 3D monitor): O(1) calls on the tick path."""

    def publish(self, session_key, label: str, x, theta: float | None, k: int) -> None: ...

    def end(self, session_key) -> None: ...


@dataclass(frozen=True)
class SessionContext:
    settings: Settings
    store: Store  # read in a worker thread (the participant's trials); its writes go through the writer
    writer: TickWriter
    health: StoreHealth
    clock: SharedClock | PerSessionClock
    lateness: LatenessStats
    live: LiveSessions
    study: Callable[[int], LoadedStudy]  # the loaded study of an id (cached)
    monitor: LiveView | None = None
