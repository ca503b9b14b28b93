"""`hopstudy status` counts and the Parquet export/import round trip on a real ingested study."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import duckdb
import pytest

from hopstudy.errors import HopstudyError
from hopstudy.ingest_stage import ingest_paths
from hopstudy.jumps import segment_all
from hopstudy.plan import make_plan, store_plan
from hopstudy.review import decisions
from hopstudy.store import Warehouse
from hopstudy.store.transfer import export_warehouse, import_warehouse, row_fingerprint, table_fingerprints
from hopstudy.synth.study import write_study
from tests.conftest import run_cli


@pytest.fixture(scope="module")
def study_wh(tmp_path_factory):
    from hopstudy.protocol import load_protocol
    from tests.conftest import PROTOCOL_PATH

    protocol = load_protocol(PROTOCOL_PATH)
    root = tmp_path_factory.mktemp("study")
    plan = make_plan(protocol, 6, 40, "auto", 3)
    truth = write_study(root / "raw", plan, protocol, seed=4, pot_duration_s=20, pot_jumps=2, pot_every=60)
    path = root / "w.duckdb"
    with Warehouse.open(path) as wh:
        store_plan(wh, protocol, plan)
        ingest_paths(wh, [root / "raw" / "sheet.csv", root / "raw" / "passive.csv"], protocol=protocol)
        segment_all(wh, protocol)
        queue = decisions.review_queue(wh)
        decisions.reject(wh, queue["jump_id"].iloc[0], "tester", "hand in the way")
    return path, plan, truth


def test_status_counts_what_is_planned_run_damaged_and_pending(study_wh):
    path, plan, _ = study_wh
    res = run_cli("status", "--format", "json", "--warehouse", str(path))
    assert res.returncode == 0, res.stderr
    st = json.loads(res.stdout)
    with Warehouse.open(path, read_only=True) as wh:
        n_exp = wh.con.execute("SELECT count(*) FROM experiments WHERE status <> 'stale'").fetchone()[0]
        n_jumps = wh.con.execute("SELECT count(*) FROM jumps").fetchone()[0]
        damaged = wh.con.execute("SELECT sum(lines_damaged) FROM raw_files WHERE status = 'current'").fetchone()[0]
        n_pot = wh.con.execute("SELECT count(*) FROM pot_logs").fetchone()[0]
    assert st["plan"]["planned_experiments"] == len(plan.slots) == 240
    assert st["experiments"]["run"] == n_exp
    assert st["raw_files"]["pot_logs"] == n_pot > 0
    assert st["raw_files"]["lines_damaged"] == damaged and st["raw_files"]["charger_records"] > 0
    assert st["jumps"]["detected"] == n_jumps
    assert st["jumps"]["rejected"] == 1 and st["jumps"]["pending_review"] == n_jumps - 1
    assert st["analysis"] == "not run yet" and st["analysis_stale"] is None  # never analysed: not "stale"
    assert sum(d["planned"] for d in st["days"]) == 240 and sum(d["run"] for d in st["days"]) == n_exp - st[
        "experiments"]["unplanned"]
    assert sum(d["pending_jumps"] for d in st["days"]) == n_jumps - 1
    text = run_cli("status", "--warehouse", str(path)).stdout
    assert f"{n_jumps - 1} pending review" in text and "analysis: not run yet" in text
    assert "next: hopstudy review  (" in text


_SAMPLES_BY_LOG = ("SELECT source_sha256, count(*), sum(t_ms), sum(counts), sum(line_no), max(t_s) FROM pot_samples"
                   " GROUP BY 1 ORDER BY 1")


def test_export_import_round_trip_is_exact(study_wh, tmp_path):
    path, _, _ = study_wh
    with Warehouse.open(path, read_only=True) as wh:
        before = table_fingerprints(wh)
        export_warehouse(wh, tmp_path / "export")
        jumps_before = wh.con.execute("SELECT * FROM jumps ORDER BY jump_id").df()
        samples_before = wh.con.execute(_SAMPLES_BY_LOG).fetchall()
        n_pot = wh.con.execute("SELECT count(*) FROM pot_logs").fetchone()[0]
    manifest = json.loads((tmp_path / "export" / "hopstudy-export.json").read_text())
    assert manifest["tables"]["pot_sample_rows"]["rows"] > 0 and (tmp_path / "export" / "experiments_raw.parquet").exists()
    assert manifest["tables"]["pot_log_keys"]["rows"] == n_pot > 0
    charges = manifest["tables"]["charges"]
    assert charges["file"] == "charges.parquet"
    assert charges["sha256"] == hashlib.sha256((tmp_path / "export" / "charges.parquet").read_bytes()).hexdigest()
    view = duckdb.connect().execute(
        f"SELECT count(*), count(joules_per_jump) FROM read_parquet('{tmp_path / 'export' / 'views' / 'experiments.parquet'}')"
    ).fetchone()
    assert view[0] == manifest["views"]["experiments"]["rows"] and view[1] > 0 and "jumps" in manifest["views"]
    res = run_cli("import", str(tmp_path / "export"), "--warehouse", str(tmp_path / "copy.duckdb"))
    assert res.returncode == 0, res.stderr
    with Warehouse.open(tmp_path / "copy.duckdb", read_only=True) as wh:
        assert table_fingerprints(wh) == before
        jumps_after = wh.con.execute("SELECT * FROM jumps ORDER BY jump_id").df()
        assert wh.con.execute(_SAMPLES_BY_LOG).fetchall() == samples_before
        assert row_fingerprint(wh.con, "charges") == charges["row_fingerprint"]
    assert jumps_after.equals(jumps_before)
    copy_bytes = (tmp_path / "copy.duckdb").read_bytes()
    again = run_cli("import", str(tmp_path / "export"), "--warehouse", str(tmp_path / "copy.duckdb"))
    assert again.returncode == 1 and "already exists" in again.stderr
    assert (tmp_path / "copy.duckdb").read_bytes() == copy_bytes
    again = run_cli("export", str(tmp_path / "export"), "--warehouse", str(path))
    assert again.returncode == 1 and again.stderr.startswith("error: ") and "not empty" in again.stderr
    with pytest.raises(HopstudyError, match="not a hopstudy export"):
        import_warehouse(tmp_path / "empty.duckdb", tmp_path)
    assert not (tmp_path / "empty.duckdb").exists()


def test_row_fingerprint_is_order_free_and_sees_values_move_between_rows():
    con = duckdb.connect()
    con.execute("CREATE TABLE t (a INTEGER, b VARCHAR, t_at TIMESTAMPTZ)")
    con.execute("INSERT INTO t VALUES (1, 'x', '2021-03-01 10:00:00+00'), (2, 'y', NULL)")
    first = row_fingerprint(con, "t")
    con.execute("CREATE TABLE t2 AS SELECT * FROM t ORDER BY a DESC")
    assert row_fingerprint(con, "t2") == first  # storage order does not matter
    con.execute("SET TimeZone = 'America/New_York'")
    assert row_fingerprint(con, "t") == first  # nor the session's time zone
    con.execute("UPDATE t SET b = CASE b WHEN 'x' THEN 'y' ELSE 'x' END")  # same column values, other rows
    assert row_fingerprint(con, "t") != first
    con.execute("CREATE TABLE e (a INTEGER)")
    assert row_fingerprint(con, "e") == hashlib.sha256(b"").hexdigest()


def _rewrite_parquet(path: Path, select: str) -> None:
    """Replace a Parquet file with `select` run over it (`f` is the old file)."""
    tmp = path.with_suffix(".new")
    source = f"read_parquet('{path}')"
    duckdb.connect().execute(f"COPY ({select.format(f=source)}) TO '{tmp}' (FORMAT parquet)")
    tmp.replace(path)


def _manifest(export: Path) -> dict:
    return json.loads((export / "hopstudy-export.json").read_text())


def _write_manifest(export: Path, manifest) -> None:
    (export / "hopstudy-export.json").write_text(json.dumps(manifest))


def _edit_manifest(change):
    def edit(export: Path) -> None:
        m = _manifest(export)
        change(m)
        _write_manifest(export, m)
    return edit


def _rehash(export: Path, table: str, rows: bool = False) -> None:
    """Make the manifest agree with a changed file's bytes (and row count), as a careless tool would."""
    m = _manifest(export)
    f = export / f"{table}.parquet"
    m["tables"][table]["sha256"] = hashlib.sha256(f.read_bytes()).hexdigest()
    if rows:
        m["tables"][table]["rows"] = duckdb.connect().execute(f"SELECT count(*) FROM '{f}'").fetchone()[0]
    _write_manifest(export, m)


def _change_one_charge(export: Path) -> None:
    _rewrite_parquet(export / "charges.parquet", "SELECT * REPLACE (CASE WHEN path = (SELECT min(path) FROM {f})"
                     " THEN charged_mah + 1 ELSE charged_mah END AS charged_mah) FROM {f}")


def _swap_two_charges(export: Path) -> None:
    """Two rows trade their charged mAh: every column holds the same values, the rows do not."""
    _rewrite_parquet(export / "charges.parquet",
                     "WITH lo AS (SELECT path, charged_mah FROM {f} ORDER BY charged_mah LIMIT 1),"
                     " hi AS (SELECT path, charged_mah FROM {f} ORDER BY charged_mah DESC LIMIT 1)"
                     " SELECT * REPLACE (CASE WHEN path = (SELECT path FROM lo) THEN (SELECT charged_mah FROM hi)"
                     " WHEN path = (SELECT path FROM hi) THEN (SELECT charged_mah FROM lo) ELSE charged_mah END"
                     " AS charged_mah) FROM {f}")
    _rehash(export, "charges")


def _truncate(export: Path, table: str = "charges") -> None:
    f = export / f"{table}.parquet"
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])


def _garbage(export: Path) -> None:
    (export / "charges.parquet").write_bytes(bytes(range(256)) * 16)


def _drop_column(export: Path) -> None:
    _rewrite_parquet(export / "charges.parquet", "SELECT * EXCLUDE (end_voltage_v) FROM {f}")
    _rehash(export, "charges")


def _rename_column(export: Path) -> None:
    _rewrite_parquet(export / "charges.parquet", "SELECT * RENAME (charged_mah AS charge_mah) FROM {f}")
    _rehash(export, "charges")


def _retype_column(export: Path) -> None:
    _rewrite_parquet(export / "charges.parquet", "SELECT * REPLACE (charged_mah::VARCHAR AS charged_mah) FROM {f}")
    _rehash(export, "charges")


def _fifo(export: Path) -> None:
    (export / "charges.parquet").unlink()
    os.mkfifo(export / "charges.parquet")


def _no_schema_version(m):
    del m["schema_version"]


def _drop_table(name):
    def drop(m):
        del m["tables"][name]
    return drop


# Each broken export and a fragment of the one-line error that must name what is wrong.
MALFORMED_EXPORTS = [
    ("review_decisions dropped from the manifest's tables", _edit_manifest(_drop_table("review_decisions")),
     "hopstudy-export.json: the export lacks table review_decisions"),
    ("raw_files dropped from the manifest's tables", _edit_manifest(_drop_table("raw_files")),
     "hopstudy-export.json: the export lacks table raw_files"),
    ("one charged_mah changed, same row count", _change_one_charge,
     "charges.parquet: SHA-256 differs from the manifest's (table charges"),
    ("one charged_mah changed and the file's SHA-256 updated", lambda e: (_change_one_charge(e), _rehash(e, "charges")),
     "charges.parquet: row fingerprint differs from the manifest's (table charges"),
    ("two rows' charged_mah swapped and the SHA-256 updated", _swap_two_charges,
     "charges.parquet: row fingerprint differs"),
    ("a Parquet file deleted", lambda e: (e / "review_decisions.parquet").unlink(),
     "review_decisions.parquet: missing from the export (table review_decisions)"),
    ("an extra Parquet file", lambda e: shutil.copy(e / "plans.parquet", e / "plans_2020.parquet"),
     "plans_2020.parquet: in the export folder but not in its manifest"),
    ("an extra table in the manifest", _edit_manifest(lambda m: m["tables"].update(
        notebook={**m["tables"]["plans"], "file": "notebook.parquet"})), "table notebook not in schema"),
    ("a Parquet file cut in half", _truncate, "charges.parquet: SHA-256 differs"),
    ("a Parquet file cut in half, SHA-256 updated", lambda e: (_truncate(e), _rehash(e, "charges")),
     "charges.parquet: not a readable Parquet file"),
    ("garbage bytes for a Parquet file", _garbage, "charges.parquet: SHA-256 differs"),
    ("garbage bytes, SHA-256 updated", lambda e: (_garbage(e), _rehash(e, "charges")),
     "charges.parquet: not a readable Parquet file"),
    ("an empty Parquet file, SHA-256 updated", lambda e: ((e / "charges.parquet").write_bytes(b""),
                                                          _rehash(e, "charges")),
     "charges.parquet: not a readable Parquet file"),
    ("a column dropped, SHA-256 updated", _drop_column, "charges.parquet: columns do not match the schema"),
    ("a column renamed, SHA-256 updated", _rename_column,
     "charges.parquet: columns do not match the schema: column charge_mah DOUBLE where table charges has charged_mah"),
    ("a column's type changed, SHA-256 updated", _retype_column,
     "column charged_mah VARCHAR where table charges has charged_mah DOUBLE"),
    ("manifest row count off by one", _edit_manifest(lambda m: m["tables"]["charges"].update(
        rows=m["tables"]["charges"]["rows"] - 1)), "charges.parquet: holds 192 rows, the manifest says 191"),
    ("manifest not JSON", lambda e: (e / "hopstudy-export.json").write_text('{"format": "hopstudy-parquet-export",\n'),
     "hopstudy-export.json:2: not JSON"),
    ("manifest not UTF-8", lambda e: (e / "hopstudy-export.json").write_bytes(b"\xff\xfe{}"),
     "hopstudy-export.json: not UTF-8 text"),
    ("manifest nested 100,000 deep", lambda e: (e / "hopstudy-export.json").write_text("[" * 100_000),
     "hopstudy-export.json: JSON nested too deeply"),
    ("manifest a JSON list", lambda e: (e / "hopstudy-export.json").write_text("[]"),
     "hopstudy-export.json: not a hopstudy export manifest"),
    ("manifest missing", lambda e: (e / "hopstudy-export.json").unlink(), "hopstudy-export.json: missing"),
    ("manifest entry without its sha256", _edit_manifest(lambda m: m["tables"]["charges"].pop("sha256")),
     'table charges: field "sha256" missing'),
    ("manifest entry without its row fingerprint",
     _edit_manifest(lambda m: m["tables"]["raw_files"].pop("row_fingerprint")),
     'table raw_files: field "row_fingerprint" missing'),
    ("manifest row count as text", _edit_manifest(lambda m: m["tables"]["charges"].update(rows="192")),
     "table charges: field \"rows\" is '192'"),
    ("manifest SHA-256 not hex", _edit_manifest(lambda m: m["tables"]["charges"].update(sha256="z" * 64)),
     'table charges: "sha256" is not 64 lower-case hex digits'),
    ("manifest names a file outside the export", _edit_manifest(lambda m: m["tables"]["charges"].update(
        file="../w.duckdb")), "table charges: file must be charges.parquet, not '../w.duckdb'"),
    ("manifest without schema_version", _edit_manifest(_no_schema_version), 'field "schema_version" missing'),
    ("schema_version as text", _edit_manifest(lambda m: m.update(schema_version="6")),
     "\"schema_version\" must be a whole number, not '6'"),
    ("wrong schema version", _edit_manifest(lambda m: m.update(schema_version=m["schema_version"] + 1)),
     "export has schema version"),
    ("format version 1 (no checksums)", _edit_manifest(lambda m: m.update(format_version=1)),
     "exports of version 1 carry no checksums"),
    ("tables not an object", _edit_manifest(lambda m: m.update(tables=["charges"])), '"tables" must map each table'),
    ("a Parquet file that is a folder", lambda e: ((e / "charges.parquet").unlink(), (e / "charges.parquet").mkdir()),
     "charges.parquet: not a regular file"),
    ("a Parquet file that is a FIFO", _fifo, "charges.parquet: not a regular file"),
]


@pytest.fixture(scope="module")
def good_export(study_wh, tmp_path_factory):
    path, _, _ = study_wh
    out = tmp_path_factory.mktemp("good") / "export"
    with Warehouse.open(path, read_only=True) as wh:
        export_warehouse(wh, out)
    return out


@pytest.mark.parametrize("case", MALFORMED_EXPORTS, ids=[c[0] for c in MALFORMED_EXPORTS])
def test_import_refuses_a_malformed_export_and_leaves_no_warehouse(case, good_export, tmp_path):
    _, damage, expected = case
    export = tmp_path / "export"
    shutil.copytree(good_export, export)
    damage(export)
    target_dir = tmp_path / "new"
    target = target_dir / "copy.duckdb"
    with pytest.raises(HopstudyError) as caught:
        import_warehouse(target, export)
    msg = str(caught.value)
    assert expected in msg and "\n" not in msg, msg
    assert not target.exists() and not target_dir.exists()  # nothing left, not even the scratch folder


# Through the real CLI: exit status 1, one line on stderr, no traceback, no warehouse file.
CLI_CASES = ["review_decisions dropped from the manifest's tables", "one charged_mah changed and the file's SHA-256 updated",
             "a Parquet file cut in half, SHA-256 updated", "manifest not JSON", "a Parquet file that is a FIFO"]


def test_import_cli_refuses_malformed_exports_with_one_line(good_export, tmp_path):
    cases = {c[0]: c for c in MALFORMED_EXPORTS}
    existing = tmp_path / "existing.duckdb"
    existing.write_bytes(b"an existing warehouse is never touched")
    for i, name in enumerate(CLI_CASES):
        _, damage, expected = cases[name]
        export = tmp_path / f"export{i}"
        shutil.copytree(good_export, export)
        damage(export)
        before = sorted(p.name for p in tmp_path.iterdir())
        res = run_cli("import", str(export), "--warehouse", str(tmp_path / "copy.duckdb"), timeout=120)
        assert res.returncode == 1 and res.stdout == "", (name, res.stdout)
        assert res.stderr.startswith("error: ") and res.stderr.count("\n") == 1, (name, res.stderr)
        assert expected in res.stderr and "Traceback" not in res.stderr, (name, res.stderr)
        assert sorted(p.name for p in tmp_path.iterdir()) == before
    res = run_cli("import", str(good_export), "--warehouse", str(existing), timeout=120)
    assert res.returncode == 1 and "already exists" in res.stderr
    assert existing.read_bytes() == b"an existing warehouse is never touched"


def test_sql_reads_the_warehouses_views_on_its_closed_connection(study_wh):
    path, _, _ = study_wh
    with Warehouse.open(path, read_only=True) as wh:
        want = wh.con.execute("SELECT experiment_id, joules_per_jump, status FROM experiments ORDER BY 1").fetchall()
        n_jumps = wh.con.execute("SELECT count(*) FROM jumps").fetchone()[0]
    assert len(want) == 240 and all(j is not None for _, j, _ in want)
    res = run_cli("sql", "SELECT experiment_id, joules_per_jump, status FROM experiments ORDER BY 1",
                  "--format", "json", "--warehouse", str(path))
    assert res.returncode == 0 and res.stderr == f"warehouse: {path}\n", res.stderr  # stdout is the JSON alone
    assert [(r["experiment_id"], r["joules_per_jump"], r["status"]) for r in json.loads(res.stdout)] == want
    res = run_cli("sql", "SELECT count(*) AS n FROM jumps; SELECT count(*) AS n FROM jumps", "--format", "csv",
                  "--warehouse", str(path))
    assert res.stdout.splitlines() == ["n", str(n_jumps)]


def test_an_imported_warehouse_takes_new_files_and_decisions(study_wh, tmp_path):
    """The copy is a working warehouse: its next raw file, review decision and passive fit get ids past
    the imported ones instead of clashing with them."""
    path, _, _ = study_wh
    with Warehouse.open(path, read_only=True) as wh:
        export_warehouse(wh, tmp_path / "export")
        last = wh.con.execute("SELECT max(raw_file_id), (SELECT max(decision_id) FROM review_decisions),"
                              " (SELECT max(fit_id) FROM passive_fits) FROM raw_files").fetchone()
    copy = tmp_path / "copy.duckdb"
    import_warehouse(copy, tmp_path / "export")
    raw = tmp_path / "raw"
    shutil.copytree(path.parent / "raw", raw)
    passive = raw / "passive.csv"
    passive.write_text(passive.read_text() + "\n")
    with Warehouse.open(copy) as wh:
        queue = decisions.review_queue(wh)
        decisions.reject(wh, queue["jump_id"].iloc[1], "tester", "foot slipped")
        ingest_paths(wh, [passive])
        now = wh.con.execute("SELECT max(raw_file_id), (SELECT max(decision_id) FROM review_decisions),"
                             " (SELECT max(fit_id) FROM passive_fits) FROM raw_files").fetchone()
        ids = wh.con.execute("SELECT count(*), count(DISTINCT raw_file_id) FROM raw_files").fetchone()
    assert now[0] > last[0] and now[1] > last[1] and now[2] > last[2] and ids[0] == ids[1]
