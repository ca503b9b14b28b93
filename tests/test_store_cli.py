"""The warehouse, migrations, the read-only `sql` command and the CLI's error contract."""

from __future__ import annotations

import hashlib
import json
import shutil
import time
from pathlib import Path

import duckdb
import pytest

from hopstudy.errors import HopstudyError
from hopstudy.store import Warehouse
from hopstudy.store.db import migrations
from hopstudy.store.query import read_only_query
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


def _tree(*roots: Path) -> dict[str, tuple[int, str] | str]:
    """Every folder and file under the roots (files with size and SHA-256): the file system to compare."""
    listing: dict[str, tuple[int, str] | str] = {}
    for root in roots:
        for path in [root, *sorted(root.rglob("*"))]:
            if path.is_dir():
                listing[str(path)] = "dir"
            else:
                data = path.read_bytes()
                listing[str(path)] = (len(data), hashlib.sha256(data).hexdigest())
    return listing


# The forms the issue names, word for word; each goes through the real CLI.
ISSUE_ATTACKS = [
    "EXPLAIN ANALYZE COPY (SELECT 'x' AS x) TO 'other.duckdb' (FORMAT csv)",
    "IMPORT DATABASE 'dir'",
    "EXPLAIN ANALYZE INSTALL httpfs",
    "SELECT content FROM read_text('/etc/shadow')",
    "SELECT * FROM read_csv('/etc/passwd')",
    "SELECT * FROM glob('/root/*')",
]
# Statements that are not queries: refused by the allow-list before anything runs.
NOT_QUERIES = [
    "COPY plans TO 'x.csv'", "COPY plans FROM 'x.csv'", "COPY (SELECT 1) TO 'other.duckdb' (FORMAT csv)",
    "EXPLAIN (ANALYZE) COPY (SELECT 1) TO 'x.csv'", "EXPLAIN /* plan */ ANALYSE COPY plans TO 'x.csv'",
    "explain analyze copy plans to 'x.csv'", "EXPLAIN COPY plans TO 'x.csv'",
    "EXPLAIN ANALYZE LOAD httpfs", "EXPLAIN ANALYZE DELETE FROM plans",
    "EXPLAIN ANALYZE CREATE TABLE t AS SELECT 1", "EXPLAIN ANALYZE PRAGMA version",
    "EXPORT DATABASE 'out'", "IMPORT DATABASE 'dir'", "INSTALL httpfs", "LOAD httpfs", "LOAD 'x.duckdb_extension'",
    "UPDATE EXTENSIONS", "FORCE INSTALL httpfs",
    "ATTACH 'new.duckdb' AS n", "ATTACH 'other.duckdb' AS o (READ_ONLY)", "DETACH w", "USE memory",
    "SET enable_external_access = true", "SET lock_configuration = false", "RESET memory_limit",
    "SET memory_limit = '100GB'", "SET allowed_directories = ['/']", "SET VARIABLE v = 1", "SET threads = 1",
    "PRAGMA version", "PRAGMA enable_profiling", "PRAGMA profiling_output = 'prof.json'",
    "CALL pragma_version()", "CALL enable_logging()", "CHECKPOINT", "FORCE CHECKPOINT", "VACUUM", "ANALYZE",
    "BEGIN TRANSACTION", "ROLLBACK", "PREPARE p AS SELECT 1", "EXECUTE p", "DEALLOCATE p",
    "CREATE TABLE t (x INTEGER)", "CREATE TEMP TABLE t AS SELECT 1", "CREATE MACRO m() AS 1",
    "CREATE SECRET (TYPE s3)", "CREATE VIEW v AS SELECT 1", "INSERT INTO plans SELECT * FROM plans",
    "UPDATE plans SET seed = 0", "DELETE FROM plan_slots", "DROP TABLE plans", "TRUNCATE plans",
    "ALTER TABLE plans ADD COLUMN x INTEGER", "COMMENT ON TABLE plans IS 'x'",
    "MERGE INTO plans USING plans p ON plans.plan_id = p.plan_id WHEN MATCHED THEN DELETE",
    "WITH t AS (SELECT 1) DELETE FROM plans", "PIVOT plans ON seed",
    "SELECT 1; UPDATE plans SET seed = 0", "SELECT 1; COPY plans TO 'x.csv'", "SELECT 1;; ATTACH 'new.duckdb'",
]
# Queries that would reach outside the warehouse: refused by DuckDB on the locked connection.
OUTSIDE_READS = [
    "SELECT content FROM read_text('secret.txt')", "SELECT * FROM 'secret.txt'", "FROM read_csv('secret.txt')",
    "SELECT * FROM read_csv('/etc/passwd', sep = ':')", "SELECT * FROM read_blob('/etc/hostname')",
    "SELECT * FROM glob('*')", "SELECT * FROM glob('/etc/*')", "SELECT * FROM read_parquet('x.parquet')",
    "SELECT * FROM read_json('dir/*.json')", "SELECT * FROM sniff_csv('/etc/passwd')",
    "SELECT * FROM parquet_metadata('x.parquet')", "SELECT * FROM read_text('https://example.com/')",
    "SELECT * FROM 'other.duckdb'", "SELECT * FROM duckdb_secrets()", "SELECT * FROM read_text('../secret.txt')",
    "SELECT * FROM enable_logging(storage = 'file', storage_path = 'log')",
    "SELECT * FROM read_text('/proc/self/environ')",
]


@pytest.fixture(scope="module")
def planned_wh(tmp_path_factory):
    """A planned study's warehouse (300 plan slots) beside a second warehouse and an IMPORT DATABASE folder
    whose schema.sql would write a file: the targets the attacks aim at."""
    root = tmp_path_factory.mktemp("sqlsafe")
    wh = root / "w.duckdb"
    res = run_cli("plan", str(PROTOCOL_PATH), "--days", "25", "--per-day", "12", "--out", str(root / "sheets"),
                  "--warehouse", str(wh))
    assert res.returncode == 0, res.stderr
    shutil.copy(wh, root / "other.duckdb")
    (root / "dir").mkdir()
    (root / "dir" / "schema.sql").write_text(f"COPY (SELECT 'pwned' AS x) TO '{root / 'pwned.csv'}';\n")
    (root / "dir" / "load.sql").write_text("")
    (root / "secret.txt").write_text("the-secret-word\n")
    (root / "home").mkdir()
    return root, wh


def after_warehouse_line(res, wh: Path) -> str:
    """stderr after its first line, which names the warehouse a command that succeeded used."""
    first, _, rest = res.stderr.partition("\n")
    assert first == f"warehouse: {wh}", res.stderr
    return rest


def test_sql_refuses_the_issues_writes_and_reads_through_the_cli(planned_wh):
    root, wh = planned_wh
    before = _tree(root)
    passwd = hashlib.sha256(Path("/etc/passwd").read_bytes()).hexdigest()
    for stmt in ISSUE_ATTACKS:
        res = run_cli("sql", stmt, "--warehouse", str(wh), "--format", "csv", cwd=root, env={"HOME": str(root / "home")})
        assert res.returncode == 1, (stmt, res.stdout)
        assert res.stdout == "" and res.stderr.startswith("error: sql: refused"), (stmt, res.stderr)
        assert res.stderr.count("\n") == 1 and "Traceback" not in res.stderr
    assert _tree(root) == before
    assert hashlib.sha256(Path("/etc/passwd").read_bytes()).hexdigest() == passwd
    assert not (root / "pwned.csv").exists() and not (root / "home" / ".duckdb").exists()


def test_sql_refuses_every_write_and_outside_read_and_changes_nothing(planned_wh, monkeypatch):
    root, wh = planned_wh
    monkeypatch.chdir(root)  # relative targets ('x.csv', 'out', 'new.duckdb') land in the listed tree
    monkeypatch.setenv("HOME", str(root / "home"))
    before = _tree(root)
    for stmt in NOT_QUERIES + OUTSIDE_READS:
        with pytest.raises(HopstudyError) as caught:
            read_only_query(wh, stmt, row_limit=100, timeout_s=30, memory_limit="1GB")
        msg = str(caught.value)
        assert "\n" not in msg and msg.startswith("sql: "), (stmt, msg)
        if stmt in NOT_QUERIES:
            assert msg.startswith("sql: refused `"), (stmt, msg)
        assert "the-secret-word" not in msg and "root:" not in msg
    assert _tree(root) == before
    for name in ("x.csv", "out", "new.duckdb", "prof.json", "pwned.csv", "log", "home/.duckdb"):
        assert not (root / name).exists(), name
    res = run_cli("sql", "SELECT count(*) AS n FROM plan_slots", "--format", "csv", "--warehouse", str(wh))
    assert res.returncode == 0 and res.stdout.splitlines() == ["n", "300"]


def test_sql_connection_is_closed_and_locked(planned_wh):
    _, wh = planned_wh
    res = read_only_query(
        wh, "SELECT current_setting('enable_external_access') AS ext, current_setting('lock_configuration') AS locked,"
            " current_setting('autoinstall_known_extensions') AS inst, current_setting('autoload_known_extensions')"
            " AS auto, current_setting('temp_directory') AS tmp, current_setting('memory_limit') AS mem",
        row_limit=10, timeout_s=30, memory_limit="512MB")
    assert res.rows == [(False, True, False, False, "", "488.2 MiB")]  # 512e6 bytes in DuckDB's binary units


def test_sql_keeps_views_catalogs_and_explain_for_analysts(planned_wh):
    _, wh = planned_wh
    con = duckdb.connect(str(wh), read_only=True)
    try:
        views = [r[0] for r in con.execute(
            "SELECT table_name FROM information_schema.tables WHERE table_type = 'VIEW' ORDER BY 1").fetchall()]
        n_tables = con.execute("SELECT count(*) FROM duckdb_tables()").fetchone()[0]
        slots = con.execute("SELECT count(*) FROM plan_slots").fetchone()[0]
    finally:
        con.close()
    assert "experiments" in views and "jumps" in views
    res = run_cli("sql", "SELECT table_name FROM information_schema.tables WHERE table_type = 'VIEW' ORDER BY 1",
                  "--format", "json", "--warehouse", str(wh))
    assert res.returncode == 0, res.stderr
    assert [r["table_name"] for r in json.loads(res.stdout)] == views and after_warehouse_line(res, wh) == ""

    def q(sql):
        return read_only_query(wh, sql, row_limit=1000, timeout_s=30, memory_limit="1GB")

    assert q("SELECT count(*) FROM duckdb_tables()").rows == [(n_tables,)]
    for view in views:  # every view of the warehouse runs on the closed connection
        assert q(f"SELECT count(*) FROM {view}").rows[0][0] >= 0
    assert q("FROM experiments LIMIT 0").columns[:1] == ("experiment_id",)
    assert ("plan_id", "VARCHAR") == q("DESCRIBE plans").rows[0][:2]
    assert q("SHOW TABLES").rows and q("SUMMARIZE plan_slots").rows
    assert q("WITH s AS (SELECT * FROM plan_slots) SELECT count(*) FROM s").rows == [(slots,)]
    assert q("PIVOT plan_slots ON day IN (1, 2) USING count(*) GROUP BY plan_id").rows[0][1:] == (12, 12)
    assert q("EXPLAIN SELECT count(*) FROM plan_slots").rows[0][0] == "physical_plan"
    assert q("EXPLAIN (FORMAT json) SELECT 1").rows[0][0] == "physical_plan"
    assert q("EXPLAIN ANALYZE SELECT count(*) FROM experiments").rows[0][0] == "analyzed_plan"
    assert q("EXPLAIN (SELECT 1) UNION ALL SELECT 2").rows[0][0] == "physical_plan"
    assert q("SELECT * FROM pragma_table_info('plans')").rows[0][1] == "plan_id"


def test_sql_row_limit_cuts_with_one_line_on_stderr(planned_wh):
    _, wh = planned_wh
    res = run_cli("sql", "SELECT * FROM range(100000000)", "--format", "csv", "--warehouse", str(wh), timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.splitlines() == ["range"] + [str(i) for i in range(10_000)]
    assert after_warehouse_line(res, wh) == "sql: rows cut at 10000 (--limit); the query has more\n"
    res = run_cli("sql", "SELECT * FROM range(100000000)", "--format", "json", "--limit", "3", "--warehouse", str(wh))
    assert json.loads(res.stdout) == [{"range": 0}, {"range": 1}, {"range": 2}]
    assert after_warehouse_line(res, wh) == "sql: rows cut at 3 (--limit); the query has more\n"
    res = run_cli("sql", "SELECT * FROM range(3)", "--limit", "3", "--warehouse", str(wh))
    assert res.returncode == 0 and after_warehouse_line(res, wh) == "" and res.stdout.splitlines()[-1] == "(3 rows)"
    res = run_cli("sql", "--help")
    assert "10000" in res.stdout and "30.0" in res.stdout and "1GB" in res.stdout


def test_sql_time_limit_interrupts_a_runaway_query(planned_wh):
    _, wh = planned_wh
    runaway = "WITH RECURSIVE t(n) AS (SELECT 1 UNION ALL SELECT n + 1 FROM t) SELECT count(*) FROM t"
    t0 = time.monotonic()
    with pytest.raises(HopstudyError, match=r"^sql: stopped after 1.5 s \(the time limit"):
        read_only_query(wh, runaway, row_limit=10, timeout_s=1.5, memory_limit="1GB")
    assert 1.5 <= time.monotonic() - t0 < 6
    t0 = time.monotonic()
    res = run_cli("sql", f"SELECT 1; {runaway}", "--timeout", "2", "--warehouse", str(wh), timeout=60)
    elapsed = time.monotonic() - t0
    assert res.returncode == 1 and res.stdout == ""
    assert res.stderr == "error: sql: stopped after 2 s (the time limit; --timeout to change it)\n"
    assert 2 <= elapsed < 20


def test_sql_memory_limit_stops_hungry_queries_with_one_line(planned_wh):
    _, wh = planned_wh
    for hungry in ["SELECT count(DISTINCT range) FROM range(200000000)",  # DuckDB's hash table
                   "SELECT range(100000000) AS r",  # one 800 MB list handed to Python
                   "SELECT range(1000000) FROM range(10000)"]:  # 10,000 lists of a million, under the row limit
        res = run_cli("sql", hungry, "--memory-limit", "256MB", "--warehouse", str(wh), timeout=120)
        assert res.returncode == 1 and res.stdout == "", hungry
        assert res.stderr.startswith("error: sql: the query needs more than the 256 MB memory limit"), res.stderr
        assert res.stderr.count("\n") == 1
    res = run_cli("sql", "SELECT 1", "--memory-limit", "lots", "--warehouse", str(wh))
    assert res.returncode == 1 and res.stderr == (
        "error: sql: --memory-limit must be a size such as 512MB or 2GB, not 'lots'\n")


def test_sql_refuses_limits_it_cannot_keep(planned_wh):
    _, wh = planned_wh
    for kwargs, expected in [({"row_limit": 0}, "--limit must be at least 1, not 0"),
                             ({"timeout_s": 0.0}, "--timeout must be more than 0 and at most 86400 seconds, not 0"),
                             ({"timeout_s": float("inf")}, "not inf"), ({"timeout_s": float("nan")}, "not nan"),
                             ({"memory_limit": "10MB"}, "--memory-limit 10MB is too small (at least 64MB)"),
                             ({"memory_limit": "1e3GB"}, "--memory-limit must be a size such as 512MB or 2GB")]:
        args = {"row_limit": 10, "timeout_s": 30.0, "memory_limit": "1GB", **kwargs}
        with pytest.raises(HopstudyError, match="^sql: ") as caught:
            read_only_query(wh, "SELECT 1", **args)
        assert expected in str(caught.value)
    assert read_only_query(wh, "SELECT 1", row_limit=1, timeout_s=86_400, memory_limit="0.5GB").rows == [(1,)]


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
