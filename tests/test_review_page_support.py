"""A real warehouse for the review page tests, and the review server running in a thread.

The warehouse is built the way the lab builds it: a synthetic pot log in the serial format
(25 jumps, dropped packets inside one jump's window), ingested and segmented by the real stages.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import duckdb

from hopstudy.ingest_stage import ingest_paths
from hopstudy.jumps import segment_all
from hopstudy.review.server import ReviewServer, make_server
from hopstudy.store.db import Warehouse
from hopstudy.synth.potlog import PotDamage, PotTruth, parametric_apex_com_m, write_pot_log

EXPERIMENT_ID = "D01-E01"
FLAGGED_JUMP_INDEX = 3
REVIEWER = "rk-reviewer"


@dataclass(frozen=True)
class ReviewWarehouse:
    path: Path
    truth: PotTruth
    jump_ids: tuple[str, ...]
    flagged_jump_id: str


def build_review_warehouse(root: Path) -> ReviewWarehouse:
    """Generate, ingest and segment one experiment's pot log into `root/wh.duckdb`."""
    root.mkdir(parents=True, exist_ok=True)
    log = root / f"{EXPERIMENT_ID}.pot"
    truth = write_pot_log(
        log, EXPERIMENT_ID, apex_com_m=parametric_apex_com_m(25, 7), seed=7,
        damage=PotDamage(drops_in_jumps=(FLAGGED_JUMP_INDEX,)),
    )
    path = root / "wh.duckdb"
    with Warehouse.open(path) as wh:
        ingest_paths(wh, [log])
        segment_all(wh)
    rows = query(path, "SELECT jump_id FROM jumps ORDER BY jump_index")
    return ReviewWarehouse(
        path, truth, tuple(r[0] for r in rows), f"{EXPERIMENT_ID}/{FLAGGED_JUMP_INDEX}",
    )


def copy_review_warehouse(template: ReviewWarehouse, dest: Path) -> ReviewWarehouse:
    """A private copy of a built warehouse, so each test starts from all-pending jumps."""
    dest.mkdir(parents=True, exist_ok=True)
    path = dest / template.path.name
    shutil.copyfile(template.path, path)
    return ReviewWarehouse(path, template.truth, template.jump_ids, template.flagged_jump_id)


def query(path: Path, sql: str, params: list | None = None) -> list[tuple]:
    """Read the warehouse file directly with DuckDB (a fresh connection, closed at once)."""
    con = duckdb.connect(str(path))
    try:
        return con.execute(sql, params or []).fetchall()
    finally:
        con.close()


def decision_of(path: Path, jump_id: str) -> tuple:
    """(decision, decided_by, decided_at) of one jump from the `jumps` view."""
    return query(path, "SELECT decision, decided_by, decided_at FROM jumps WHERE jump_id = ?", [jump_id])[0]


def decisions_by_state(path: Path) -> dict[str, int]:
    return dict(query(path, "SELECT decision, count(*) FROM jumps GROUP BY decision"))


@contextmanager
def running_server(path: Path, reviewer: str = REVIEWER) -> Iterator[ReviewServer]:
    """The review server on a free 127.0.0.1 port, serving from a thread until the block ends."""
    server = make_server(path, port=0, reviewer=reviewer)
    thread = threading.Thread(target=server.serve_forever, args=(0.05,), name="review-server", daemon=True)
    thread.start()
    try:
        yield server
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=5)


_HOLD_LOCK = (
    "import duckdb, sys, time\n"
    "con = duckdb.connect(sys.argv[1])\n"
    "print('held', flush=True)\n"
    "time.sleep(30)\n"
)


@contextmanager
def warehouse_held_by_another_process(path: Path) -> Iterator[None]:
    """Another process holds the warehouse file's lock for the length of the block."""
    holder = subprocess.Popen([sys.executable, "-c", _HOLD_LOCK, str(path)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        yield
    finally:
        holder.kill()
        holder.wait()
