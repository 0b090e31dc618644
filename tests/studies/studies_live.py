"""Real uvicorn servers on loopback for the study-manager tests (own data folder each).

A uniquely named module (not conftest) so tests can import it next to other conftest.py files."""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import httpx

from server.runtime import Runtime
from server.settings import Settings
from server.devtools.loopback import free_port, running_app

ADMIN = "studies-admin-token-0123456789"


@dataclass
class Live:
    url: str
    rt: Runtime

    def api(self) -> httpx.Client:
        return httpx.Client(base_url=self.url, headers={"Authorization": f"Bearer {ADMIN}"}, timeout=60)


@contextmanager
def serve(data_dir: Path, **settings):
    s = Settings.build(environ={}, data_dir=data_dir, port=free_port(), admin_token=ADMIN,
                       expert_demos=4, **settings)
    with running_app(s) as rt:
        yield Live(f"http://127.0.0.1:{s.port}", rt)

