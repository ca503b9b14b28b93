"""The warehouse, migrations, the read-only `sql` command and the CLI's error contract."""

from __future__ import annotations

import json

import duckdb

from hopstudy.store import Warehouse
from hopstudy.store.db import migrations
from tests.conftest import PROTOCOL_PATH, run_cli


def test_migrations_apply_to_empty_file_and_reapply_as_no_op(warehouse_path):
    with Warehouse.open(warehouse_path) as wh:
        assert wh.schema_version() == max(m.version for m in migrations())
        applied = wh.con.execute("SELECT count(*) FROM schema_migrations").fetchone()[0]
        assert applied == len(migrations())
    with Warehouse.open(warehouse_path) as wh:
        assert wh.migrate() == []
        assert wh.con.execute("SELECT count(*) FROM schema_migrations").fetchone()[0] == applied


def test_transaction_rolls_back_whole(warehouse_path):
    with Warehouse.open(warehouse_path) as wh:
        try:
            with wh.transaction() as con:
                con.execute("CREATE TABLE scratch (x INTEGER)")
                con.execute("INSERT INTO scratch VALUES (1)")
                raise RuntimeError("boom")
        except RuntimeError:
            pass
        assert wh.con.execute(
            "SELECT count(*) FROM information_schema.tables WHERE table_name='scratch'").fetchone()[0] == 0


def test_plan_then_sql_through_the_real_cli(tmp_path):
    wh = tmp_path / "w.duckdb"
    res = run_cli("plan", str(PROTOCOL_PATH), "--days", "25", "--per-day", "12", "--order", "auto", "--seed", "3",
                  "--out", str(tmp_path / "sheets"), "--warehouse", str(wh))
    assert res.returncode == 0, res.stderr
    html = next(line for line in res.stdout.splitlines() if line.startswith("run sheet: ")).split(": ", 1)[1]
    assert (tmp_path / "sheets").exists() and html.endswith(".html")
    res = run_cli("sql", "SELECT count(*) AS n, count(DISTINCT condition_id) AS c FROM plan_slots",
                  "--format", "json", "--warehouse", str(wh))
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout) == [{"n": 300, "c": 24}]
    res = run_cli("sql", "SELECT condition_id FROM conditions", "--format", "csv", env={"HOPSTUDY_WAREHOUSE": str(wh)})
    assert res.returncode == 0 and len(res.stdout.splitlines()) == 25
    con = duckdb.connect(str(wh), read_only=True)
    assert con.execute("SELECT count(*) FROM conditions").fetchone()[0] == 24
    assert con.execute("SELECT count(DISTINCT condition_id) = count(*) FROM conditions").fetchone()[0]
    con.close()


def test_sql_refuses_writes_and_changes_nothing(tmp_path):
    wh = tmp_path / "w.duckdb"
    assert run_cli("plan", str(PROTOCOL_PATH), "--days", "25", "--per-day", "12", "--out", str(tmp_path),
                   "--warehouse", str(wh)).returncode == 0
    for stmt in ["DELETE FROM plan_slots", "DROP TABLE plans", "SELECT 1; UPDATE plans SET seed = 0",
                 "COPY plans TO 'x.csv'", "ATTACH 'other.db'"]:
        res = run_cli("sql", stmt, "--warehouse", str(wh))
        assert res.returncode == 1
        assert res.stderr.startswith("error: sql: refused") and res.stderr.count("\n") == 1
    res = run_cli("sql", "SELECT count(*) AS n FROM plan_slots", "--format", "csv", "--warehouse", str(wh))
    assert res.stdout.splitlines() == ["n", "300"]


def test_errors_are_one_line_and_debug_shows_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(PROTOCOL_PATH.read_text().replace("jumps = 25", "jumps = -1"))
    res = run_cli("protocol", "check", str(bad))
    assert res.returncode == 1
    assert res.stderr.strip().count("\n") == 0 and "experiment.jumps" in res.stderr
    res = run_cli("--debug", "protocol", "check", str(bad))
    assert res.returncode != 0 and "Traceback" in res.stderr
    res = run_cli("plan", str(PROTOCOL_PATH), "--days", "5", "--per-day", "12", "--warehouse", str(tmp_path / "w"))
    assert res.returncode == 1 and "rule 'at least 10 experiments per condition'" in res.stderr


def test_protocol_check_prints_converted_values():
    res = run_cli("protocol", "check", str(PROTOCOL_PATH))
    assert res.returncode == 0, res.stderr
    assert "24 conditions" in res.stdout and "1091.36" in res.stdout and "849.67" in res.stdout


def test_sql_output_for_scripts_keeps_lists_whole_and_names_as_given(tmp_path):
    wh = tmp_path / "w.duckdb"
    Warehouse.open(wh).close()
    q = "SELECT range(1500) AS r, [1.5, NULL] AS x, 1 AS a, 2 AS a, 'nan'::DOUBLE AS n, 'x,y' AS s"
    res = run_cli("sql", q, "--format", "csv", "--warehouse", str(wh))
    assert res.returncode == 0, res.stderr
    import csv as csvmod
    import io

    header, row = list(csvmod.reader(io.StringIO(res.stdout)))
    assert header == ["r", "x", "a", "a", "n", "s"]
    assert json.loads(row[0]) == list(range(1500)) and json.loads(row[1]) == [1.5, None]
    assert row[2:] == ["1", "2", "", "x,y"]
    res = run_cli("sql", q, "--format", "json", "--warehouse", str(wh))
    rec = json.loads(res.stdout)[0]
    assert rec["r"] == list(range(1500)) and rec["x"] == [1.5, None] and rec["n"] is None
