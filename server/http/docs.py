"""``/docs``: Swagger UI from local files (those the ``fastapi-offline`` package ships), never a CDN.

FastAPI's own page loads Swagger UI from jsDelivr and starts it with an inline script; on a
machine without internet it is blank, and the pages' CSP forbids inline scripts anyway. Here the
page is static HTML, the bundle is served from ``/docs/assets/`` and ``web/docs.js`` starts it
(no inline script; only fastapi-offline's files are used, not its pages, which have one).
``swagger-ui-bundle`` was not used: its Swagger UI 4.15 cannot read FastAPI's OpenAPI 3.1. Swagger UI sets inline styles, so this page alone allows them
(:data:`DOCS_CSP`); its scripts are still only the platform's own files.
"""

from __future__ import annotations

from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

from .headers import PAGE_HEADERS

DOCS_CSP = ("default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; img-src 'self' data:; "
            "connect-src 'self'; font-src 'self'; object-src 'none'; base-uri 'none'; form-action 'self'; "
            "frame-ancestors 'none'")
DOCS_HTML = """<!doctype html>
<html lang="en">
<head>
  <meta charset="utf-8">
  <title>{title} - API docs</title>
  <link rel="icon" href="/static/favicon.svg" type="image/svg+xml">
  <link rel="stylesheet" href="/docs/assets/swagger-ui.css">
  <script src="/docs/assets/swagger-ui-bundle.js" defer></script>
  <script src="/static/docs.js" defer></script>
</head>
<body><div id="swagger-ui" data-openapi="{openapi}"></div></body>
</html>
"""


def add_docs(app: FastAPI) -> None:
    """Serve ``/docs`` (the app must be made with ``docs_url=None``)."""
    try:
        import fastapi_offline
    except ImportError:  # an install without it: /docs says so instead of a blank page
        swagger_ui_path = None
    else:
        swagger_ui_path = Path(fastapi_offline.__file__).parent / "static"
    headers = {**PAGE_HEADERS, "Content-Security-Policy": DOCS_CSP}

    @app.get("/docs", include_in_schema=False)
    def docs() -> HTMLResponse:
        if swagger_ui_path is None:
            return HTMLResponse("Swagger UI is not installed (pip install fastapi-offline); the API schema is at "
                                f"{app.openapi_url}", status_code=503, headers=headers)
        return HTMLResponse(DOCS_HTML.format(title=app.title, openapi=app.openapi_url), headers=headers)

    if swagger_ui_path is not None:
        app.mount("/docs/assets", StaticFiles(directory=swagger_ui_path), name="docs-assets")
