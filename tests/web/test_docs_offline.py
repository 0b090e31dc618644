"""Issue 16, acceptance 6: /docs renders its operations in Chromium with every request to another
origin blocked (as on a machine without internet), under its own CSP (no inline script)."""

from __future__ import annotations

import pytest

from tests.support import ARTIFACTS

pytestmark = [pytest.mark.slow, pytest.mark.browser]


def test_docs_render_offline(live_server, browser):
    srv = live_server
    ctx = browser.new_context(viewport={"width": 1280, "height": 900})
    page = ctx.new_page()
    outside, problems = [], []
    own = srv.base

    def route(r):
        if r.request.url.startswith(own):
            r.continue_()
        else:
            outside.append(r.request.url)
            r.abort()

    page.route("**/*", route)
    page.on("console", lambda m: problems.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: problems.append(str(e)))
    try:
        resp = page.goto(f"{srv.base}/docs")
        assert "script-src 'self'" in resp.headers["content-security-policy"]
        page.wait_for_selector(".opblock-summary-path", timeout=15_000)
        paths = page.locator(".opblock-summary-path").all_inner_texts()
        assert "/api/studies" in paths and "/api/studies/{study_id}/link" in paths
        assert len(paths) > 20
        ARTIFACTS.mkdir(exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "docs_offline.png"))
    finally:
        ctx.close()
    assert outside == [] and problems == []
