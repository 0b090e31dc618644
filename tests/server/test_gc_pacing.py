"""The collector runs in the clock's gaps (server/gc_pacing.py), checked in a fresh interpreter."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


# The collector is process-wide and a live test server's clock collects in its own gaps, so the
# pacing is checked in a fresh interpreter.
PACING_CHECKS = r"""
import gc, time, weakref
from server.gc_pacing import CollectorPacing

class Node:
    def __init__(self):
        self.other = self

def garbage(n):
    return [weakref.ref(Node()) for _ in range(n)]  # unreachable cycles, alive until collected

gc.collect()
p = CollectorPacing(full_every=3600)
p.start()
assert not gc.isenabled()
refs = garbage(5 * p.threshold0)
assert all(r() is not None for r in refs), "the automatic collector ran"
p.collect_before(time.monotonic() + 1.0)  # a 1 s gap: the due pass fits
assert sum(p.passes) == 1 and all(r() is None for r in refs), p.passes

refs = garbage(2 * p.threshold0)
p.collect_before(time.monotonic() - 1.0)  # no time left before the deadline: wait
assert sum(p.passes) == 1 and all(r() is not None for r in refs), p.passes
refs += garbage(25 * p.threshold0)  # far past the threshold: runs anyway
p.collect_before(time.monotonic() - 1.0)
assert sum(p.passes) == 2 and all(r() is None for r in refs), p.passes
for _ in range(3 * p.threshold1):
    garbage(p.threshold0 + 10)
    p.collect_before(time.monotonic() + 1.0)
assert p.passes[1] > 0 and p.passes[2] == 0, p.passes  # full passes bounded by full_every
p.stop()
assert gc.isenabled()

q = CollectorPacing(full_every=0.0)
q.start()
for _ in range(3 * q.threshold1):
    garbage(q.threshold0 + 10)
    q.collect_before(time.monotonic() + 1.0)
assert q.passes[2] > 0, q.passes
q.stop()
print("ok", p.stats(), q.stats())
"""


def test_collector_pacing_in_a_fresh_interpreter():
    res = subprocess.run([sys.executable, "-c", PACING_CHECKS], cwd=ROOT, capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 0 and res.stdout.startswith("ok"), res.stdout + res.stderr
