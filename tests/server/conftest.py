"""A real uvicorn server on a free loopback port, in a background thread."""

from __future__ import annotations

from dataclasses import dataclass

import httpx
import pytest

from server.runtime import Runtime
from server.settings import Settings
from server.devtools.loopback import free_port, running_app
from tests.support import BACKENDS, database_url

ADMIN = "test-admin-token-0123456789"


@dataclass
class Live:
    url: str
    ws: str
    rt: Runtime
    admin: str

    def api(self) -> httpx.Client:
        return httpx.Client(base_url=self.url, headers={"Authorization": f"Bearer {self.admin}"}, timeout=30)

    def study(self, name: str, **protocol) -> dict:
        protocol.setdefault("practice_trials", 0)  # the tests bring their own short protocols
        with self.api() as c:
            r = c.post("/api/studies", json={"name": name, "overrides": protocol, "seed": 7})
            r.raise_for_status()
            return r.json()

    def enroll(self, study_id: int, role: str = "novice") -> dict:
        with self.api() as c:
            r = c.post(f"/api/studies/{study_id}/participants", json={"role": role})
            r.raise_for_status()
            return r.json()


@pytest.fixture(scope="session", params=BACKENDS)
def live(request, tmp_path_factory) -> Live:
    settings = Settings.build(environ={}, data_dir=tmp_path_factory.mktemp("data"), port=free_port(),
                              database_url=database_url(request),
                              admin_token=ADMIN, trials_per_condition=2, expert_trials=2, trial_steps=60, countdown=0.0,
                              expert_demos=4, auth_failures_burst=100_000)  # the auth tests try many wrong tokens
    with running_app(settings) as rt:
        yield Live(f"http://127.0.0.1:{settings.port}", f"ws://127.0.0.1:{settings.port}", rt, ADMIN)
