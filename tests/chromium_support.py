"""Finding and starting Debian's Chromium for the browser tests (never a downloaded browser).

`.ci/run` installs `chromium` with apt. Where it is missing, the browser tests skip with the
reason, except under CI (the `CI` variable set), where a missing browser is a failure.
`HOPSTUDY_CHROMIUM` may name another Chromium binary.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

CHROMIUM_ARGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)
_CANDIDATES = ("/usr/bin/chromium", "/usr/bin/chromium-browser")


def chromium_path() -> Path | None:
    """The Chromium binary to drive: $HOPSTUDY_CHROMIUM, Debian's /usr/bin/chromium, or on PATH."""
    named = os.environ.get("HOPSTUDY_CHROMIUM")
    if named:
        return Path(named) if Path(named).is_file() else None
    for candidate in _CANDIDATES:
        if Path(candidate).is_file() and os.access(candidate, os.X_OK):
            return Path(candidate)
    found = shutil.which("chromium") or shutil.which("chromium-browser")
    return Path(found) if found else None


def _missing(reason: str) -> None:
    if os.environ.get("CI"):
        pytest.fail(f"{reason} (CI is set, so the browser tests must run)")
    pytest.skip(reason)


def require_chromium() -> Path:
    """The Chromium path and an importable playwright, or skip (fail under CI) saying which is missing."""
    path = chromium_path()
    if path is None:
        named = os.environ.get("HOPSTUDY_CHROMIUM")
        where = f"HOPSTUDY_CHROMIUM={named}" if named else "/usr/bin/chromium or on PATH"
        _missing(f"Chromium not found ({where}; apt-get install -y chromium)")
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        _missing("the Python playwright package is not installed (pip install playwright)")
    return path


def launch_chromium(playwright, path: Path):
    """A headless Chromium browser from the system binary, with no network chatter of its own."""
    return playwright.chromium.launch(executable_path=str(path), args=list(CHROMIUM_ARGS), headless=True)
