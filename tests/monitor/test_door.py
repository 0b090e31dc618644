"""The monitor's door on a real viser server: no page and no socket without the experimenter's
link, no socket for a foreign page (Origin) or a foreign host name (DNS rebinding)."""

from __future__ import annotations

import time

import httpx
import viser
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect


def open_socket(monitor, **headers) -> int:
    """Open the viser socket with ``headers``: the first message's size, or the refusal's status."""
    url = f"ws://127.0.0.1:{monitor.port}"
    try:
        with connect(url, subprotocols=[f"viser-v{viser.__version__}"], additional_headers=headers,
                     open_timeout=10, max_size=None) as ws:
            return -len(ws.recv(timeout=10))
    except InvalidStatus as exc:
        return exc.response.status_code


def cookie(monitor, value: str | None = None) -> str:
    return f"{monitor.door.cookie_name}={value or monitor.door.session_token()}"


def test_the_page_opens_only_through_a_link(monitor):
    assert httpx.get(monitor.url, timeout=10).status_code == 401
    with httpx.Client(timeout=10) as c:
        r = c.get(monitor.login_url())
        assert r.status_code == 303 and r.headers["location"] == "/"
        set_cookie = r.headers["set-cookie"]
        assert "HttpOnly" in set_cookie and "SameSite=Strict" in set_cookie
        page = c.get(monitor.url)
        assert page.status_code == 200 and "viser" in page.text.lower()
        assert page.headers["content-security-policy"] == "frame-ancestors 'none'"
    expired = monitor.door.link_token(now=time.time() - 2 * monitor.door.link_ttl)
    assert httpx.get(f"{monitor.url}login?t={expired}", timeout=10).status_code == 401
    forged = monitor.login_url()[:-4] + "AAAA"
    assert httpx.get(forged, timeout=10).status_code == 401


def test_the_socket_refuses_no_token_a_foreign_origin_and_a_foreign_host(monitor):
    own = f"http://127.0.0.1:{monitor.port}"
    assert open_socket(monitor) == 403  # no token at all
    assert open_socket(monitor, Origin=own) == 403  # the right page, but not signed in
    assert open_socket(monitor, Cookie=cookie(monitor, "1.2.3")) == 403  # a made-up cookie
    old = monitor.door.session_token(now=time.time() - 2 * monitor.door.session_ttl)
    assert open_socket(monitor, Cookie=cookie(monitor, old)) == 403  # an expired one
    assert open_socket(monitor, Cookie=cookie(monitor), Origin="http://evil.example") == 403
    assert open_socket(monitor, Cookie=cookie(monitor), Origin=f"http://127.0.0.1:{monitor.port + 1}") == 403
    assert open_socket(monitor, Cookie=cookie(monitor), Origin=own) < 0  # streams the scene
    assert open_socket(monitor, Cookie=cookie(monitor)) < 0  # a client that is not a page, with the token


def test_a_rebound_host_name_is_refused(monitor):
    """A page of evil.example whose name now points at 127.0.0.1 sends Host: evil.example."""
    r = httpx.get(monitor.login_url(), headers={"Host": f"evil.example:{monitor.port}"}, timeout=10)
    assert r.status_code == 403
