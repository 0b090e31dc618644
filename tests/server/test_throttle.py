"""server.throttle: the token bucket rule against its closed form, and the two limiters' buckets.

A bucket of ``burst`` refilled at ``rate`` a second lets through, of requests arriving faster
than ``rate``, exactly those whose arrival finds a whole token: ``burst`` at once, then one each
``1/rate`` s. Over [0, T] that is ``burst + floor(rate * T)`` (for arrivals dense enough), and
the wait a refusal names is the time until the next token is whole.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from server.throttle import AuthThrottle, LocalBuckets, SharedBuckets, TokenBucket, take


def allowed_times(arrivals, rate: float, burst: float) -> list[float]:
    state, out = None, []
    for t in arrivals:
        state, wait = take(state, t, rate, burst)
        if wait == 0.0:
            out.append(t)
    return out


@pytest.mark.parametrize("rate, burst", [(1.0, 10), (2.0, 40), (0.2, 5), (7.5, 2)])
def test_dense_arrivals_pass_at_the_closed_form_rate(rate, burst):
    rng = np.random.default_rng(4)
    T = 20.0
    arrivals = np.concatenate([[0.0] * burst, np.sort(rng.uniform(0.0, T, 4000))])  # 200 a second
    passed = allowed_times(arrivals, rate, burst)
    # The burst at t = 0, then the i-th token is whole at i / rate (with burst >= 2 a token taken
    # late loses nothing: the bucket is below its cap) and the next arrival, ~5 ms on, takes it.
    later = np.array(passed[burst:])
    due = np.arange(1, len(later) + 1) / rate
    assert len(later) in (math.floor(rate * T), math.floor(rate * T) - 1)
    assert np.all(later >= due - 1e-9) and np.all(later - due < 0.06), (later - due).max()


def test_a_bucket_of_one_spaces_requests_by_the_period():
    rng = np.random.default_rng(5)
    arrivals = np.sort(rng.uniform(0.0, 10.0, 300))
    expected, last = [], -np.inf  # brute force: the first arrival a whole period after the last one let through
    for t in arrivals:
        if t - last >= 1 / 7.5 - 1e-12:
            expected.append(t)
            last = t
    assert allowed_times(arrivals, 7.5, 1) == expected


def test_a_refusal_names_the_wait_until_the_next_token():
    state = None
    for _ in range(3):
        state, wait = take(state, 100.0, 0.5, 3)
        assert wait == 0.0
    state, wait = take(state, 100.4, 0.5, 3)  # 0.2 of a token refilled: 0.8 to go at 0.5/s
    assert wait == pytest.approx(1.6)
    assert take(state, 100.4 + wait - 1e-6, 0.5, 3)[1] > 0
    assert take(state, 100.4 + wait + 1e-9, 0.5, 3)[1] == 0.0
    # A clock that steps back (another machine's) refills nothing, and takes nothing twice.
    (tokens, _), wait = take((0.5, 200.0), 150.0, 1.0, 3)
    assert tokens == 0.5 and wait == pytest.approx(0.5)


def test_the_connection_bucket_is_the_same_rule():
    b = TokenBucket(rate=2.0, burst=3)
    t0 = b.at
    assert [b.allow(t0) for _ in range(4)] == [True, True, True, False]
    assert not b.allow(t0 + 0.49) and b.allow(t0 + 0.51)


def test_local_buckets_are_per_key_and_bounded():
    local = LocalBuckets(max_keys=3)
    assert [local.take("a", 1.0, 2, now=0.0) for _ in range(3)] == [0.0, 0.0, 1.0]
    assert local.take("b", 1.0, 2, now=0.0) == 0.0  # another address has its own budget
    for k in "cde":
        local.take(k, 1.0, 2, now=0.0)
    assert len(local._states) == 3 and "a" not in local._states  # the least recently counted went first


def test_shared_buckets_count_in_the_store_and_fall_back_when_it_fails(store):
    one, two = AuthThrottle(2, 0.01, buckets=SharedBuckets(store, "auth")), \
        AuthThrottle(2, 0.01, buckets=SharedBuckets(store, "auth"))  # two workers' limiters, one store
    assert one.failed("10.0.0.1") == 0.0 and two.failed("10.0.0.1") == 0.0
    assert one.failed("10.0.0.1") > 0 and two.failed("10.0.0.1") > 0  # the third and fourth: over, on both
    assert two.failed("10.0.0.2") == 0.0
    rows = store.conn().execute("SELECT key, tokens FROM rate_buckets WHERE kind = 'auth' ORDER BY key").fetchall()
    assert [r[0] for r in rows] == ["10.0.0.1", "10.0.0.2"] and rows[0][1] < 1.0 <= rows[1][1]
    one.buckets.store = _Failing()  # the store is gone: this limiter counts alone, and still limits
    assert [one.failed("10.0.0.3") for _ in range(3)][-1] > 0 and one.buckets._failing


class _Failing:
    def tx(self, immediate: bool = True):
        raise ConnectionError("the database is not reachable")
