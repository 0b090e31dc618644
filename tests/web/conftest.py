"""Fixtures for the participant-page tests: the real server app under real uvicorn on a
loopback port (SQLite in a tmp dir), Debian's Chromium through Playwright, a fake gamepad.

Chromium missing: the tests skip with a message on a developer machine, and fail in CI
(env ``CI`` set), so CI can never pass by skipping them.
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import httpx
import pytest

from server.devtools.chromium import CHROMIUM, CHROMIUM_ARGS  # noqa: F401 (re-exported for the tests)
from server.devtools.loopback import free_port  # noqa: F401
from tests.support import ARTIFACTS, BACKENDS, ROOT, database_url, require_chromium  # noqa: F401

FAKE_PAD_JS = Path(__file__).with_name("fakepad.js")
#: Resolves after ``n`` animation frames of the page (or 2 s: a hidden page draws none).
FRAMES_JS = ("(n) => new Promise((done) => { setTimeout(done, 2000);"
             " const f = () => (n-- > 0 ? requestAnimationFrame(f) : done()); f(); })")
ADMIN_TOKEN = "web-tests-admin-token-0123456789"


def _require_chromium() -> None:
    require_chromium("the participant-page tests")


class LiveServer:
    """The real app served by uvicorn in a background thread."""

    def __init__(self, data_dir: Path, database_url: str | None = None, **settings) -> None:
        import uvicorn

        from server.app import create_app
        from server.cli import uvicorn_config
        from server.settings import Settings

        self.data_dir, self.database_url = data_dir, database_url
        self.admin_token = ADMIN_TOKEN
        self.port = free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        # Few expert demos keep the first start (expert fit) short; studies made by the
        # tests bring their own short protocols.
        settings = Settings.build(environ={}, data_dir=data_dir, host="127.0.0.1", port=self.port,
                                  admin_token=ADMIN_TOKEN, expert_demos=3, trials_per_condition=1, expert_trials=1,
                                  trial_steps=30, countdown=0.0, database_url=database_url, **settings)
        self.app = create_app(settings)
        self.server = uvicorn.Server(uvicorn_config(self.app, settings))
        self.thread = threading.Thread(target=self.server.run, name="uvicorn-web-tests", daemon=True)
        self.api = httpx.Client(base_url=self.base, timeout=10.0,
                                headers={"Authorization": f"Bearer {ADMIN_TOKEN}"})

    def start(self) -> "LiveServer":
        self.thread.start()
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if self.server.started:
                return self
            if not self.thread.is_alive():
                raise RuntimeError("uvicorn exited during start-up; see the log above")
            time.sleep(0.05)
        raise RuntimeError("uvicorn did not start within 60 s")

    def stop(self) -> None:
        self.api.close()
        self.server.should_exit = True
        self.thread.join(timeout=15)

    # -- experimenter REST helpers -------------------------------------------------------------
    def new_study(self, name: str, **protocol) -> dict:
        protocol.setdefault("practice_trials", 0)  # the tests bring their own short protocols
        r = self.api.post("/api/studies", json={"name": name, "overrides": protocol})
        assert r.status_code in (200, 201), r.text
        return r.json()

    def enroll(self, study_id: int, role: str = "novice") -> dict:
        r = self.api.post(f"/api/studies/{study_id}/participants", json={"role": role})
        assert r.status_code in (200, 201), r.text
        return r.json()

    def trials(self, study_id: int, participant_id: int | None = None) -> list[dict]:
        r = self.api.get(f"/api/studies/{study_id}/trials")
        assert r.status_code == 200, r.text
        rows = r.json()
        rows = rows.get("trials", rows) if isinstance(rows, dict) else rows
        if participant_id is not None:
            rows = [t for t in rows if t["participant_id"] == participant_id]
        return rows

    def ticks(self, trial_id: int) -> list[dict]:
        r = self.api.get(f"/api/trials/{trial_id}/ticks")
        assert r.status_code == 200, r.text
        return [json.loads(line) for line in r.text.splitlines() if line.strip()]  # NDJSON

    def wait_trial_status(self, study_id: int, participant_id: int, index: int, statuses: set[str],
                          timeout: float = 10.0) -> dict:
        deadline = time.monotonic() + timeout
        found = None
        while time.monotonic() < deadline:
            rows = [t for t in self.trials(study_id, participant_id) if t["index"] == index]
            found = rows
            hits = [t for t in rows if t["status"] in statuses]
            if hits:
                return max(hits, key=lambda t: t["attempt"])
            time.sleep(0.1)
        raise AssertionError(f"trial {index} did not reach {statuses} within {timeout} s; last seen {found}")


@pytest.fixture(scope="session")
def live_servers(tmp_path_factory):
    """The session's servers, one per backend, each started on first use and kept to the end
    (a session-scoped parametrised fixture would stop one to start the other at every switch
    of backend between test files)."""
    servers: dict[str, LiveServer] = {}

    def get(backend: str, url) -> LiveServer:
        if backend not in servers:
            servers[backend] = LiveServer(tmp_path_factory.mktemp("hsc-web-data"), url()).start()
        return servers[backend]

    yield get
    for srv in servers.values():
        srv.stop()


@pytest.fixture(params=BACKENDS)
def live_server(request, live_servers):
    """The real server on SQLite and on PostgreSQL (shared by the session's tests)."""
    _require_chromium()
    return live_servers(request.param, lambda: database_url(request))


@pytest.fixture(scope="module")
def browser():
    """Chromium for one test file: Playwright's sync API holds an event loop in this thread while
    it runs, so it must be gone before another file's test calls ``asyncio.run``."""
    _require_chromium()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS)
        yield b
        b.close()


class PageProbe:
    """A page with the fake pad installed and every console error / page error collected."""

    def __init__(self, page):
        self.page = page
        self.problems: list[str] = []
        page.on("console", self._console)
        page.on("pageerror", lambda err: self.problems.append(f"pageerror: {err}"))
        page.on("requestfailed", lambda req: self.problems.append(f"request failed: {req.url} {req.failure}"))

    def _console(self, msg) -> None:
        if msg.type in ("error", "warning"):
            self.problems.append(f"console.{msg.type}: {msg.text}")

    # -- helpers -------------------------------------------------------------------------------
    def screen(self) -> str:
        return self.page.get_attribute("#panel", "data-screen")

    def wait_screen(self, name: str, timeout: float = 15.0) -> None:
        self.page.wait_for_selector(f"body[data-screen={name}]", timeout=timeout * 1000, state="attached")

    def pad(self, axes=None, **buttons) -> None:
        if axes is not None:
            self.page.evaluate("(a) => { window.__pad.axes = a; }", list(axes))

    def press_pad_button(self, index: int = 0) -> None:
        """A press and release, each held for at least three animation frames and 120 / 60 ms
        (the page polls the pad once a frame; on a loaded machine a frame can outlast 120 ms)."""
        self.page.evaluate("(i) => { window.__pad.buttons[i] = true; }", index)
        self.page.wait_for_timeout(120)
        self.page.evaluate(FRAMES_JS, 3)
        self.page.evaluate("(i) => { window.__pad.buttons[i] = false; }", index)
        self.page.wait_for_timeout(60)
        self.page.evaluate(FRAMES_JS, 3)

    def messages(self, kind: str | None = None) -> list[dict]:
        return self.page.evaluate(
            "(k) => window.hsc.flow.log.filter((m) => !k || m.type === k)", kind)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    report = yield
    setattr(item, f"rep_{report.when}", report)  # lets the probe fixture see a failure
    return report


@pytest.fixture
def probe(browser, request):
    context = browser.new_context(viewport={"width": 1280, "height": 720})
    page = context.new_page()
    page.add_init_script(path=str(FAKE_PAD_JS))
    p = PageProbe(page)
    yield p
    rep = getattr(request.node, "rep_call", None)
    if rep is not None and rep.failed:  # keep what the page showed, for debugging CI runs
        ARTIFACTS.mkdir(exist_ok=True)
        try:
            page.screenshot(path=str(ARTIFACTS / f"failed-{request.node.name}.png"))
        except Exception:
            pass
    context.close()
    # Acceptance 4: no page errors or console errors in any run.
    assert not p.problems, "the page logged problems:\n" + "\n".join(p.problems)


@pytest.fixture(scope="session")
def artifacts() -> Path:
    ARTIFACTS.mkdir(exist_ok=True)
    return ARTIFACTS
