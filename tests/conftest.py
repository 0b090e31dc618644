"""Fixtures every folder may use: the store on both databases.

``store_url`` / ``store`` are parametrised: each test that takes them runs on SQLite (a file in
its tmp folder) and on PostgreSQL (a fresh database in a throwaway cluster, one per pytest
session, :mod:`server.devtools.pgcluster`). Without Debian's ``postgresql`` binaries the PostgreSQL
variants skip on a developer machine and fail in CI (env ``CI`` set), as the browser tests do.

Under pytest-xdist (pyproject's ``addopts``: ``-n auto --dist loadfile``; ``-n0`` for one process)
the files that take longest start first, and the controller compiles numba's kernels into its
on-disk cache while the workers start, so that they load them instead of each compiling them.
"""

from __future__ import annotations

import os
import threading
from pathlib import Path

import pytest

from records.backends import open_store
from tests.support import BACKENDS


@pytest.fixture(scope="session")
def pg_cluster():
    from server.devtools.pgcluster import Cluster, bin_dir

    if bin_dir() is None:
        msg = "PostgreSQL server binaries not found under /usr/lib/postgresql/*/bin; `apt-get install postgresql`"
        if os.environ.get("CI"):
            pytest.fail(msg + " -- CI is set, so this is a failure, not a skip")
        pytest.skip(msg)
    cluster = Cluster.temporary(durable=False).start()
    yield cluster
    cluster.stop()


@pytest.fixture
def pg_url(pg_cluster):
    """A fresh, empty PostgreSQL database (dropped after the test)."""
    url = pg_cluster.database()
    yield url
    pg_cluster.drop(url)


@pytest.fixture(params=BACKENDS)
def store_url(request, tmp_path):
    """The URL of an empty store: ``sqlite:///…`` or ``postgresql://…``."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'db.sqlite3'}"
    return request.getfixturevalue("pg_url")


@pytest.fixture
def store(store_url):
    s = open_store(store_url)
    yield s
    s.close()


RELIABILITY = Path(__file__).parent / "reliability"


def pytest_xdist_auto_num_workers(config) -> int | None:
    """``-n auto`` (pyproject's addopts): the quick loop (``-m "not slow"``) is computation, one
    process a core; the whole suite runs in this process (its end-to-end tests fly real 30 Hz
    trials and Chromium pages, and parallel processes made them miss their timing); named files
    at most one process each, a single file in this process (``-n N`` or
    ``PYTEST_XDIST_AUTO_NUM_WORKERS`` sets it)."""
    if "PYTEST_XDIST_AUTO_NUM_WORKERS" in os.environ:
        return None  # xdist's own implementation reads it
    cores = len(os.sched_getaffinity(0))
    # The whole suite in one process: on 2 cores its own parallel processes (3) loaded the machine
    # so that 1-5 of its 804 real-time end-to-end tests missed their timing in each of 3 runs.
    n = cores if "not slow" in (config.option.markexpr or "") else 0
    files = {arg.split("::")[0] for arg in config.args}
    if files and all(Path(f).is_file() for f in files):
        n = min(n, len(files)) if len(files) > 1 else 0
    return n


def pytest_configure(config):
    if getattr(config, "workerinput", None) is None and getattr(config.option, "numprocesses", None):
        threading.Thread(target=_compile_kernels, name="numba-warm-up", daemon=True).start()


def _compile_kernels() -> None:
    """The kernels every worker's first arbitrated trial (and every server start) needs, compiled
    once into numba's cache (core/__pycache__) instead of once per worker."""
    from core.censored import compile_censored
    from core.loss import compile_task_loss
    from core.saturated_loss import compile_saturated_loss

    compile_saturated_loss()
    compile_task_loss()
    compile_censored()


def _weight(item) -> int:
    """0 for the long end-to-end files (real servers, Chromium, faults), 1 for the rest."""
    return 0 if item.get_closest_marker("slow") or item.get_closest_marker("reliability") else 1


#: Fixtures that serve the real app under uvicorn (tests/server, tests/studies) or drive Chromium
#: (tests/web): a test using one is end-to-end, so ``slow``.
END_TO_END = {"live", "live_server", "browser", "probe"}


def pytest_itemcollected(item):
    """Every test under tests/reliability is ``reliability`` and ``slow``; every test on a real
    server or in Chromium (:data:`END_TO_END`) is ``slow``; ``browser`` ones are ``slow`` too."""
    if RELIABILITY in Path(item.path).parents:
        item.add_marker(pytest.mark.reliability)
        item.add_marker(pytest.mark.slow)
    if END_TO_END & set(getattr(item, "fixturenames", ())) or item.get_closest_marker("browser"):
        item.add_marker(pytest.mark.slow)


@pytest.hookimpl(trylast=True)
def pytest_collection_modifyitems(config, items):
    """Files holding a slow test run first: with ``--dist loadfile`` a long file started last
    would be the run's tail. (After pytest's own ordering by fixture; each file's order kept.)"""
    weight: dict[Path, int] = {}
    for item in items:
        weight[item.path] = min(weight.get(item.path, 1), _weight(item))
    items.sort(key=lambda item: weight[item.path])  # stable
