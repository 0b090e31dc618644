"""Fixtures for the study-manager tests (helpers in studies_live.py)."""

import pytest
from studies_live import serve


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    with serve(tmp_path_factory.mktemp("studies-live")) as lv:
        yield lv
