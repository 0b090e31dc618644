"""Rate limits: the token bucket (one rule, :func:`take`), and where its buckets are kept.

- :class:`TokenBucket`: one bucket in memory (a participant connection's flood limit).
- :class:`AuthThrottle`: wrong experimenter tokens per client address; :class:`VisitThrottle`:
  requests to the public study link per client address. Their buckets are
  :class:`LocalBuckets` (this process's memory: SQLite, one server) or :class:`SharedBuckets`
  (rows of the shared store, ``records.buckets``: every worker of a PostgreSQL store counts in
  the same bucket, so N workers let an address through no more often than one would).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import OrderedDict

from records import buckets as stored

log = logging.getLogger("hsc")
State = tuple[float, float]  # (tokens left, when they were counted)


def take(state: State | None, now: float, rate: float, burst: float) -> tuple[State, float]:
    """One request against a token bucket in ``state`` (None: a full bucket of ``burst``),
    refilled at ``rate`` a second since it was last counted: the new state, and 0 if the
    request may go on (a token taken) or else the seconds until a token is back."""
    tokens = float(burst) if state is None else min(float(burst), state[0] + max(0.0, now - state[1]) * rate)
    if tokens >= 1.0:
        return (tokens - 1.0, now), 0.0
    return (tokens, now), (1.0 - tokens) / rate


class TokenBucket:
    def __init__(self, rate: float, burst: int) -> None:
        self.rate, self.burst = rate, float(burst)
        self.tokens, self.at = float(burst), time.monotonic()

    def allow(self, now: float) -> bool:
        (self.tokens, self.at), wait = take((self.tokens, self.at), now, self.rate, self.burst)
        return wait == 0.0


class LocalBuckets:
    """Buckets per key in this process's memory (monotonic clock): at most ``max_keys``, the
    least recently counted dropped first."""

    def __init__(self, max_keys: int = 4096) -> None:
        self.max_keys = max_keys
        self._states: OrderedDict[str, State] = OrderedDict()
        self._lock = threading.Lock()  # REST requests count from FastAPI's threadpool

    def take(self, key: str, rate: float, burst: float, now: float | None = None) -> float:
        now = time.monotonic() if now is None else now
        with self._lock:
            state, wait = take(self._states.pop(key, None), now, rate, burst)
            self._states[key] = state  # most recent last
            while len(self._states) > self.max_keys:
                self._states.popitem(last=False)
        return wait


class SharedBuckets:
    """Buckets per key in the shared store's ``rate_buckets`` (wall clock: the workers may be
    on several machines), under ``kind``. While the store fails, this process counts alone
    (:class:`LocalBuckets`) rather than letting everything through or refusing everything."""

    PRUNE_EVERY = 60.0  # s between deletions of buckets that are full again

    def __init__(self, store, kind: str, fallback: LocalBuckets | None = None) -> None:
        self.store, self.kind = store, kind
        self.fallback = fallback or LocalBuckets()
        self._failing = False
        self._pruned = time.time()

    def take(self, key: str, rate: float, burst: float) -> float:
        now = time.time()
        try:
            wait = stored.take(self.store, self.kind, key, lambda s: take(s, now, rate, burst))
            if now - self._pruned > self.PRUNE_EVERY:
                self._pruned = now
                stored.prune(self.store, self.kind, now - burst / rate - self.PRUNE_EVERY)
        except Exception as exc:  # the store failed: count here until it is back
            if not self._failing:
                log.warning("the shared %s rate limit counts in this worker alone while the store fails: %s",
                            self.kind, exc)
            self._failing = True
            return self.fallback.take(key, rate, burst)
        if self._failing:
            log.warning("the shared %s rate limit counts across workers again", self.kind)
            self._failing = False
        return wait


class _Limiter:
    """``burst`` requests at once per client address, then ``rate`` a second."""

    def __init__(self, burst: int, rate: float, max_addresses: int = 4096,
                 buckets: LocalBuckets | SharedBuckets | None = None) -> None:
        self.burst, self.rate = burst, rate
        self.buckets = buckets if buckets is not None else LocalBuckets(max_addresses)

    @property
    def in_store(self) -> bool:
        """Counted in the shared store (a transaction: keep it off the event loop)."""
        return isinstance(self.buckets, SharedBuckets)

    def _hit(self, address: str) -> float:
        return self.buckets.take(address, self.rate, self.burst)


class AuthThrottle(_Limiter):
    """Wrong experimenter tokens per client address. Past the budget a wrong token is answered
    429 instead of 401; the right token is never refused (``server.api.common.require_admin``
    checks it first), so wrong tokens from behind the same proxy cannot lock the experimenter out."""

    def failed(self, address: str) -> float:
        """Count a wrong token from ``address``: 0 if within the budget, else the seconds to wait."""
        return self._hit(address)


class VisitThrottle(_Limiter):
    """Requests to the public study link per client address (past the budget: 429)."""

    def allow(self, address: str) -> float:
        """Count a visit: 0 if it may go on, else the seconds to wait."""
        return self._hit(address)


def retry_header(seconds: float) -> str:
    return str(max(1, math.ceil(seconds)))
