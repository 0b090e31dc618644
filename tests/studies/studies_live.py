"""Real uvicorn servers on loopback for the study-manager tests (own data folder each).

A uniquely named module (not conftest) so tests can import it next to other conftest.py files."""

from __future__ import annotations

import socket
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import httpx
import uvicorn

from server.app import create_app
from server.cli import uvicorn_config
from server.runtime import Runtime
from server.settings import Settings

ADMIN = "studies-admin-token-0123456789"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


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
    rt = Runtime(s)
    server = uvicorn.Server(uvicorn_config(create_app(s, rt), s))
    th = threading.Thread(target=server.run, daemon=True)
    th.start()
    url = f"http://127.0.0.1:{s.port}"
    for _ in range(400):
        try:
            if httpx.get(url + "/api/health", timeout=1).status_code == 200:
                break
        except httpx.HTTPError:
            time.sleep(0.05)
    else:
        raise RuntimeError("the test server did not start")
    try:
        yield Live(url, rt)
    finally:
        server.should_exit = True
        th.join(timeout=10)

