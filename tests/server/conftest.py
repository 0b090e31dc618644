"""A real uvicorn server on a free loopback port, in a background thread."""

from __future__ import annotations

import socket
import threading
import time
from dataclasses import dataclass

import httpx
import pytest
import uvicorn

from server.app import create_app
from server.cli import uvicorn_config
from server.runtime import Runtime
from server.settings import Settings

ADMIN = "test-admin-token-0123456789"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Live:
    url: str
    ws: str
    rt: Runtime
    admin: str

    def api(self) -> httpx.Client:
        return httpx.Client(base_url=self.url, headers={"Authorization": f"Bearer {self.admin}"}, timeout=30)

    def study(self, name: str, **protocol) -> dict:
        with self.api() as c:
            r = c.post("/api/studies", json={"name": name, "protocol": protocol, "seed": 7})
            r.raise_for_status()
            return r.json()

    def enroll(self, study_id: int, role: str = "novice") -> dict:
        with self.api() as c:
            r = c.post(f"/api/studies/{study_id}/participants", json={"role": role})
            r.raise_for_status()
            return r.json()


def start_server(settings: Settings):
    rt = Runtime(settings)
    server = uvicorn.Server(uvicorn_config(create_app(settings, rt), settings))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    url = f"http://{settings.host}:{settings.port}"
    for _ in range(200):
        try:
            if httpx.get(url + "/api/health", timeout=1).status_code == 200:
                break
        except httpx.HTTPError:
            time.sleep(0.05)
    else:
        raise RuntimeError("the test server did not start")
    return rt, server, thread


@pytest.fixture(scope="session")
def live(tmp_path_factory) -> Live:
    settings = Settings.build(environ={}, data_dir=tmp_path_factory.mktemp("data"), port=free_port(),
                              admin_token=ADMIN, trials_per_block=2, trial_steps=60, countdown=0.0,
                              expert_demos=4)
    rt, server, thread = start_server(settings)
    yield Live(f"http://127.0.0.1:{settings.port}", f"ws://127.0.0.1:{settings.port}", rt, ADMIN)
    server.should_exit = True
    thread.join(timeout=10)
