"""Constants and helpers of the monitor tests (a uniquely named module, importable from tests)."""

from __future__ import annotations

from server.devtools.chromium import CHROMIUM  # noqa: F401 (re-exported for the tests)
from server.devtools.chromium import CHROMIUM_ARGS as SHARED_ARGS
from tests.support import ARTIFACTS, ROOT  # noqa: F401 (re-exported for the tests)
from tests.support import require_chromium as _require

CHROMIUM_ARGS = [*SHARED_ARGS, "--enable-unsafe-swiftshader"]
SEED = 20240611


def require_chromium() -> None:
    """Skip without Chromium on a developer machine; fail in CI (env CI set)."""
    _require("the monitor's browser test")
