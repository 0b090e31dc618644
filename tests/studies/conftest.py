"""Fixtures for the study-manager tests (helpers in studies_live.py)."""

import pytest
from studies_live import serve

from tests.support import BACKENDS, database_url


@pytest.fixture(scope="module", params=BACKENDS)
def live(request, tmp_path_factory):
    with serve(tmp_path_factory.mktemp("studies-live"), database_url=database_url(request)) as lv:
        yield lv
