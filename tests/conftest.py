"""Fixtures every folder may use: the store on both databases.

``store_url`` / ``store`` are parametrised: each test that takes them runs on SQLite (a file in
its tmp folder) and on PostgreSQL (a fresh database in a throwaway cluster, one per pytest
session, :mod:`tests.pgcluster`). Without Debian's ``postgresql`` binaries the PostgreSQL
variants skip on a developer machine and fail in CI (env ``CI`` set), as the browser tests do.
"""

from __future__ import annotations

import os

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
