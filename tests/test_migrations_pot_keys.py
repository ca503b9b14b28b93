"""Migration 0014 on a warehouse made before it: pot samples stored with their log's SHA-256 on every row
(schema 0013, as the ingest of that schema stored them) read the same through `pot_samples` after the
upgrade to a small integer key per log, and the upgraded warehouse goes on ingesting."""

from __future__ import annotations

import hashlib

import duckdb
import numpy as np
import pyarrow as pa

from hopstudy.ingest.stringpot import read_pot_log
from hopstudy.ingest_stage import ingest_paths
from hopstudy.store import jumps_sql
from hopstudy.store.db import Warehouse, latest_version, migrations
from hopstudy.synth.potlog import PotDamage, parametric_apex_com_m, write_pot_log

VIEW_ORDER = "ORDER BY source_sha256, segment, line_no"


def _old_warehouse(path, version: int = 13) -> None:
    """A warehouse file with migrations 0001..`version` applied, as `Warehouse.migrate` applies them."""
    con = duckdb.connect(str(path))
    con.execute("CREATE TABLE schema_migrations (version INTEGER PRIMARY KEY, name TEXT NOT NULL,"
                " applied_at TIMESTAMPTZ DEFAULT now())")
    for mig in migrations():
        if mig.version <= version:
            con.execute("BEGIN TRANSACTION")
            con.execute(mig.sql)
            con.execute("INSERT INTO schema_migrations (version, name) VALUES (?, ?)", [mig.version, mig.name])
            con.execute("COMMIT")
    con.close()


def _store_the_0013_way(con, data: bytes, path: str) -> str:
    """One pot log stored as the schema-0013 ingest stored it: its SHA-256 on every sample row."""
    sha = hashlib.sha256(data).hexdigest()
    pot = read_pot_log(data, path)
    h = pot.header
    con.execute(
        "INSERT INTO raw_files (path, sha256, kind, bytes, lines_total, lines_damaged, status, version, experiment_id)"
        " VALUES (?, ?, 'pot', ?, ?, ?, 'current', 1, ?)",
        [path, sha, len(data), pot.lines_total, pot.lines_damaged, h.experiment_id])
    con.execute(
        "INSERT INTO pot_logs (source_sha256, path, experiment_id, started, rate_hz, counts_per_m, zero_counts,"
        " com_offset_m, has_mode, n_samples, n_segments, n_dropped_packets, lines_total, lines_damaged,"
        " header_lines) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        [sha, path, h.experiment_id, h.started, h.rate_hz, h.counts_per_m, h.zero_counts, h.com_offset_m,
         h.has_mode, pot.n_samples, pot.n_segments, pot.n_dropped_packets, pot.lines_total, pot.lines_damaged,
         h.header_lines])
    mode = pa.array(pot.mode) if pot.mode is not None else pa.nulls(pot.n_samples, pa.int16())
    samples = pa.table({"segment": pot.segment, "seq": pot.seq, "t_ms": pot.t_ms, "counts": pot.counts,
                        "mode": mode, "line_no": pot.line_no})
    firsts = np.searchsorted(pot.segment, np.arange(pot.n_segments))
    segments = pa.table({"segment": np.arange(pot.n_segments, dtype=np.int32),
                         "offset_s": pot.segment_offset_s[:pot.n_segments], "first_line_no": pot.line_no[firsts],
                         "n_samples": np.diff(np.append(firsts, pot.n_samples)).astype(np.int64)})
    con.register("_samples", samples)
    con.register("_segments", segments)
    con.execute("INSERT INTO pot_sample_rows SELECT ?, segment, seq, t_ms, counts, mode, line_no FROM _samples", [sha])
    con.execute("INSERT INTO pot_segments SELECT ?, segment, offset_s, first_line_no, n_samples FROM _segments", [sha])
    con.unregister("_samples")
    con.unregister("_segments")
    return sha


def _logs(root):
    apex = parametric_apex_com_m(5, 2)
    write_pot_log(root / "E1.pot", "E1", apex_com_m=apex, seed=2, duration_s=50)
    write_pot_log(root / "E2.pot", "E2", apex_com_m=apex, seed=3, duration_s=50,
                  damage=PotDamage(reboot_at_s=21.0, drops_outside=2, merged_lines=2, non_numeric_lines=1))
    write_pot_log(root / "E3.pot", "E3", apex_com_m=apex, seed=4, duration_s=50,
                  damage=PotDamage(non_ascii_lines=1))
    return [root / f"E{k}.pot" for k in (1, 2, 3)]


def test_a_0013_warehouse_upgrades_to_pot_log_keys_with_pot_samples_unchanged(tmp_path):
    path = tmp_path / "old.duckdb"
    _old_warehouse(path)
    logs = _logs(tmp_path)
    con = duckdb.connect(str(path))
    # E2 first, so keys follow storage order rather than names or hashes
    shas = {p.stem: _store_the_0013_way(con, p.read_bytes(), str(p)) for p in (logs[1], logs[0])}
    before_cols = con.execute("DESCRIBE pot_samples").fetchall()
    before = con.sql(f"SELECT * FROM pot_samples {VIEW_ORDER}").to_arrow_table()
    n_rows = con.execute("SELECT count(*) FROM pot_sample_rows").fetchone()[0]
    assert con.execute("SELECT max(version) FROM schema_migrations").fetchone()[0] == 13
    assert before.num_rows == n_rows > 40000 and set(before.column("segment").to_pylist()) == {0, 1}
    con.close()

    with Warehouse.open(path) as wh:
        assert wh.schema_version() == latest_version()
        assert wh.con.execute("DESCRIBE pot_samples").fetchall() == before_cols
        after = wh.con.sql(f"SELECT * FROM pot_samples {VIEW_ORDER}").to_arrow_table()
        assert after.equals(before)
        assert "source_sha256" not in wh.columns("pot_sample_rows") and "pot_log_key" in wh.columns("pot_sample_rows")
        keys = wh.con.execute("SELECT source_sha256, pot_log_key FROM pot_log_keys ORDER BY 2").fetchall()
        assert keys == [(shas["E2"], 1), (shas["E1"], 2)]
        for sha in shas.values():
            trace = jumps_sql.pot_trace(wh, sha)
            view = wh.con.execute("SELECT t_s, com_m, line_no FROM pot_samples WHERE source_sha256 = ?"
                                  " ORDER BY segment, t_s", [sha]).fetchnumpy()
            assert trace["t_s"].tobytes() == np.asarray(view["t_s"]).tobytes()
            assert trace["com_m"].tobytes() == np.asarray(view["com_m"]).tobytes()
            assert trace["line_no"].tobytes() == np.asarray(view["line_no"]).tobytes()

        report = ingest_paths(wh, [logs[2]], kind="pot")
        assert report.ingested == (str(logs[2].resolve()),)
        new_sha = report.files[0].sha256
        assert wh.con.execute("SELECT pot_log_key FROM pot_log_keys WHERE source_sha256 = ?",
                              [new_sha]).fetchone() == (3,)
        n_new = wh.con.execute("SELECT count(*) FROM pot_samples WHERE source_sha256 = ?", [new_sha]).fetchone()[0]
        assert n_new == read_pot_log(logs[2].read_bytes()).n_samples > 0
        again = wh.con.cursor().sql(f"SELECT * FROM pot_samples WHERE source_sha256 <> $sha {VIEW_ORDER}",
                                    params={"sha": new_sha}).to_arrow_table()
        assert again.equals(before)


def test_a_0013_warehouse_without_pot_logs_upgrades_to_empty_keys(tmp_path):
    path = tmp_path / "empty.duckdb"
    _old_warehouse(path)
    with Warehouse.open(path) as wh:
        assert wh.schema_version() == latest_version()
        assert wh.con.execute("SELECT count(*) FROM pot_log_keys").fetchone()[0] == 0
        assert wh.con.execute("SELECT count(*) FROM pot_samples").fetchone()[0] == 0
