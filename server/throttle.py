"""Rate limits: a token bucket, and one bucket of failed logins per client address."""

from __future__ import annotations

import math
import time
from collections import OrderedDict


class TokenBucket:
    def __init__(self, rate: float, burst: int) -> None:
        self.rate, self.burst = rate, float(burst)
        self.tokens, self.at = float(burst), time.monotonic()

    def allow(self, now: float) -> bool:
        self.tokens = min(self.burst, self.tokens + (now - self.at) * self.rate)
        self.at = now
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False


class AuthThrottle:
    """Failed experimenter-token checks per client address: ``burst`` at once, then ``rate`` a
    second. While an address has none left, *no* token from it is checked (a right one
    neither: otherwise guessing would go on, only slower) and it is told when to retry.

    Bounded memory: at most ``max_addresses`` buckets, the least recently failing dropped.
    """

    def __init__(self, burst: int, rate: float, max_addresses: int = 4096) -> None:
        self.burst, self.rate, self.max_addresses = burst, rate, max_addresses
        self._buckets: OrderedDict[str, TokenBucket] = OrderedDict()

    def retry_after(self, address: str, now: float | None = None) -> float:
        """0 if a token from ``address`` may be checked now, else the seconds to wait."""
        b = self._buckets.get(address)
        if b is None:
            return 0.0
        now = time.monotonic() if now is None else now
        tokens = min(b.burst, b.tokens + (now - b.at) * b.rate)
        return 0.0 if tokens >= 1.0 else (1.0 - tokens) / b.rate

    def failed(self, address: str, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        b = self._buckets.pop(address, None) or TokenBucket(self.rate, self.burst)
        b.allow(now)
        self._buckets[address] = b  # most recent last
        while len(self._buckets) > self.max_addresses:
            self._buckets.popitem(last=False)


def retry_header(seconds: float) -> str:
    return str(max(1, math.ceil(seconds)))


class VisitThrottle:
    """Visits of the public study link per client address: ``burst`` at once, then ``rate`` a
    second (past it: 429 with Retry-After). Bounded memory like :class:`AuthThrottle`."""

    def __init__(self, burst: int, rate: float, max_addresses: int = 4096) -> None:
        self.burst, self.rate, self.max_addresses = burst, rate, max_addresses
        self._buckets: OrderedDict[str, TokenBucket] = OrderedDict()

    def allow(self, address: str, now: float | None = None) -> float:
        """0 if this visit may go on (it is counted), else the seconds to wait."""
        now = time.monotonic() if now is None else now
        b = self._buckets.pop(address, None) or TokenBucket(self.rate, self.burst)
        self._buckets[address] = b
        while len(self._buckets) > self.max_addresses:
            self._buckets.popitem(last=False)
        if b.allow(now):
            return 0.0
        return (1.0 - b.tokens) / b.rate
