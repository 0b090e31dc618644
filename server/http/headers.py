"""Response headers the platform's pages and downloads carry."""

from __future__ import annotations

import unicodedata
from urllib.parse import quote

#: The dashboard and the participant page load only their own modules, styles and images
#: (figures arrive as blob: URLs), talk only to their own origin (fetch, WebSocket), and may
#: not be framed by any page (clickjacking).
PAGE_CSP = ("default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; "
            "connect-src 'self'; font-src 'self'; object-src 'none'; base-uri 'none'; form-action 'self'; "
            "frame-ancestors 'none'")
PAGE_HEADERS = {"Content-Security-Policy": PAGE_CSP, "X-Frame-Options": "DENY",
                "X-Content-Type-Options": "nosniff", "Referrer-Policy": "no-referrer",
                "Cache-Control": "no-store"}
#: What the 3D monitor's page can carry: viser's client is one page of inline scripts, so only
#: the framing part of a policy fits.
FRAME_ONLY_HEADERS = {"Content-Security-Policy": "frame-ancestors 'none'", "X-Frame-Options": "DENY",
                      "X-Content-Type-Options": "nosniff", "Referrer-Policy": "no-referrer",
                      "Cache-Control": "no-store"}

_SAFE = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789-_.+()[]")


def content_disposition(filename: str) -> str:
    """``attachment`` with an ASCII fallback name and the exact UTF-8 name (RFC 6266, RFC 5987).

    The fallback keeps letters, digits and ``-_.+()[]`` (accents stripped, anything else
    ``_``): no quote, backslash, control character or separator can end up in the header.
    """
    filename = "".join(c for c in filename if unicodedata.category(c) != "Cc")  # no CR, LF, NUL...
    ascii_name = unicodedata.normalize("NFKD", filename).encode("ascii", "ignore").decode()
    fallback = "".join(c if c in _SAFE else "_" for c in ascii_name).strip("._") or "download"
    exact = quote(filename, safe="")
    if exact == fallback:
        return f'attachment; filename="{fallback}"'
    return f"attachment; filename=\"{fallback}\"; filename*=UTF-8''{exact}"
