"""The logs `hopstudy ingest` starts reading before DuckDB is loaded and the warehouse is open
(`ReadAhead.early`): taken over by the ingest when they are the logs it reads first, stored exactly as
an ingest that read them itself stores them; any other read-ahead is dropped and the ingest reads
its own."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from test_ingest_stage import counts

from hopstudy.ingest.ahead import ReadAhead
from hopstudy.ingest_stage import ingest_paths
from hopstudy.store.db import Warehouse
from hopstudy.synth.potlog import PotDamage, parametric_apex_com_m, write_pot_log

SAMPLES = "SELECT count(*), sum(counts), sum(t_ms), min(line_no), max(line_no) FROM pot_samples"


@pytest.fixture
def logs(tmp_path) -> list[Path]:
    """Two pot logs named in the reverse of the order an ingest takes them: a damaged one (a reboot,
    drops, a merged and a non-numeric line) and a clean one."""
    raw = tmp_path / "raw"
    raw.mkdir()
    clean = raw / "D01-E01.pot"
    damaged = raw / "D01-E02.pot"
    write_pot_log(clean, "D01-E01", apex_com_m=parametric_apex_com_m(3, 1), seed=1, duration_s=30.0)
    write_pot_log(damaged, "D01-E02", apex_com_m=parametric_apex_com_m(3, 2), seed=2, duration_s=30.0,
                  damage=PotDamage(reboot_at_s=16.0, drops_outside=2, merged_lines=1, non_numeric_lines=1))
    return [damaged, clean]


def _ingest(db: Path, paths, early: ReadAhead | None, **kw):
    try:
        with Warehouse.open(db) as wh:
            report = ingest_paths(wh, paths, keep_going=True, early=early, **kw)
            stored = counts(wh), wh.con.execute(SAMPLES).fetchone()
    finally:
        if early is not None:
            early.close()
    files = [(f.path, f.kind, f.sha256, f.outcome, f.version, f.lines_total, f.lines_damaged, f.experiment_id)
             for f in report.files]
    return files, [r.reasons for r in report.refused], stored


def test_the_early_read_ahead_takes_the_logs_in_the_ingests_order(logs):
    early = ReadAhead.early([*map(str, logs), str(logs[0].parent / "missing.pot")], None, None)
    try:
        assert early.queue == [(logs[1], "pot"), (logs[0], "pot")]
        assert early.resume([(logs[1], "pot"), (logs[0], "pot")], None, {}) is early
    finally:
        early.close()


@pytest.mark.parametrize("how", ["files", "again", "folder", "a bad file too", "another experiment id"])
def test_logs_read_early_are_stored_as_the_ingest_would_store_them(tmp_path, logs, how):
    paths = [logs[0].parent] if how == "folder" else list(logs)
    if how == "a bad file too":
        bad = logs[0].parent / "notes.txt"
        bad.write_text("not a raw file\n")
        paths.append(bad)
    kw = {"experiment_id": "D01-E01", "kind": "pot"} if how == "another experiment id" else {}
    (tmp_path / "empty.duckdb").unlink(missing_ok=True)
    Warehouse.open(tmp_path / "empty.duckdb").close()
    results = {}
    for early_first in (False, True):
        db = tmp_path / f"{early_first}.duckdb"
        shutil.copy(tmp_path / "empty.duckdb", db)
        if how == "again":
            _ingest(db, paths, None)
        started = ReadAhead.early(paths, kw.get("kind"), "D01-E02" if kw else None) if early_first else None
        results[early_first] = _ingest(db, paths, started, **kw)
    assert results[True] == results[False]
    taken_over = started.submitted == 2 and not started.futures  # the ingest took both logs read early
    assert taken_over == (how in ("files", "again", "a bad file too"))
    files, refused, (tables, samples) = results[True]
    if how == "another experiment id":
        assert [f[3] for f in files] == ["ingested"] and len(refused) == 1
        return
    assert [f[3] for f in files] == (["unchanged"] * 2 if how == "again" else ["ingested"] * 2)
    assert [f[7] for f in files] == ["D01-E01", "D01-E02"] and files[1][6] >= 2
    assert len(refused) == (1 if how == "a bad file too" else 0)
    assert tables["pot_logs"] == 2 and tables["raw_files"] == 2 and samples[0] > 59000
