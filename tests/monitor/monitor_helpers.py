"""Constants and helpers of the monitor tests (a uniquely named module, importable from tests)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--enable-unsafe-swiftshader", "--disable-gpu",
                 "--disable-background-networking", "--no-first-run"]
ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = ROOT / "artifacts"
SEED = 20240611


def require_chromium() -> None:
    """Skip without Chromium on a developer machine; fail in CI (env CI set)."""
    if CHROMIUM.exists():
        return
    msg = (f"Chromium not found at {CHROMIUM}; install it with `apt-get install chromium` "
           "(never `playwright install`) to run the monitor's browser test")
    if os.environ.get("CI"):
        pytest.fail(msg + " -- CI is set, so this is a failure, not a skip")
    pytest.skip(msg)
