from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "tests" / "fixtures"
PROTOCOL_PATH = ROOT / "protocols" / "roberts-koditschek-2021.toml"


def fixture_path(*parts: str) -> Path:
    """A test input shipped under tests/fixtures/: real charger logs (with their sources) and the NIST
    StRD one-way ANOVA datasets."""
    return FIXTURES.joinpath(*parts).resolve()


@pytest.fixture
def protocol():
    from hopstudy.protocol import load_protocol

    return load_protocol(PROTOCOL_PATH)


@pytest.fixture
def warehouse_path(tmp_path: Path) -> Path:
    return tmp_path / "wh" / "test.duckdb"


def stderr_after_warehouse(res) -> list[str]:
    """A command's stderr lines after the line naming the warehouse it used (when it got that far)."""
    lines = res.stderr.strip().splitlines()
    return lines[1:] if lines and lines[0].startswith("warehouse: ") else lines


def run_cli(*args: str, cwd: Path | None = None, env: dict | None = None, timeout: float = 300):
    """Run the real `hopstudy` command in a subprocess."""
    full_env = {**os.environ, **(env or {})}
    return subprocess.run(
        [sys.executable, "-m", "hopstudy", *args], check=False, cwd=cwd, env=full_env, capture_output=True,
        text=True,
        timeout=timeout,
    )
