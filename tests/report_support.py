"""One small demo run shared by the report and demo tests (the slow part, done once per session)."""

from __future__ import annotations

import atexit
import shutil
import tempfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from conftest import run_cli

SEED = 11


@dataclass(frozen=True)
class DemoRun:
    workdir: Path
    stdout: str
    stderr: str
    returncode: int

    @property
    def html(self) -> Path:
        return self.workdir / "reports" / f"demo-{SEED}-report.html"

    @property
    def pdf(self) -> Path:
        return self.workdir / "reports" / f"demo-{SEED}-report.pdf"

    @property
    def warehouse(self) -> Path:
        return self.workdir / "warehouse" / f"demo-{SEED}.duckdb"


@lru_cache(maxsize=1)
def small_demo() -> DemoRun:
    """`hopstudy demo --small` run by the real CLI in an empty folder."""
    work = Path(tempfile.mkdtemp(prefix="hopstudy-demo-"))
    atexit.register(shutil.rmtree, work, True)
    proc = run_cli("demo", "--small", "--seed", str(SEED), cwd=work, timeout=600)
    return DemoRun(work, proc.stdout, proc.stderr, proc.returncode)
