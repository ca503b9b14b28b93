"""A warehouse written by an earlier hopstudy, read first by a read-only command after an upgrade
(`status`, `review --list-charges`, `sql`): it is brought up to this schema first (its views would lack
the columns this code reads), or refused in one line when it cannot be written now; a DuckDB file that is
no warehouse is never turned into one. Real DuckDB files, the real CLI."""

from __future__ import annotations

import subprocess
import sys

import duckdb
from conftest import run_cli
from test_migrations_pot_keys import _old_warehouse

from hopstudy.store.db import latest_version


def _version(path) -> int:
    con = duckdb.connect(str(path), read_only=True)
    try:
        return int(con.execute("SELECT max(version) FROM schema_migrations").fetchone()[0])
    finally:
        con.close()


def test_read_only_commands_read_a_warehouse_of_the_previous_schema(tmp_path):
    db = tmp_path / "hopstudy.duckdb"
    _old_warehouse(db, latest_version() - 1)
    for args in (["status"], ["review", "--list-charges"], ["sql", "SELECT count(*) AS n FROM charge_review"]):
        done = run_cli(*args, "--warehouse", str(db), cwd=tmp_path)
        assert done.returncode == 0, (args, done.stderr)
        assert _version(db) == latest_version()


_READ_ONLY_HOLDER = """
import sys, time, duckdb
con = duckdb.connect(sys.argv[1], read_only=True)
print("held", flush=True)
time.sleep(120)
"""


def test_an_upgrade_that_cannot_be_made_now_is_one_line(tmp_path):
    """Another process (a notebook) reads the file: it can be read, not upgraded, until that one closes."""
    db = tmp_path / "hopstudy.duckdb"
    _old_warehouse(db, latest_version() - 1)
    holder = subprocess.Popen([sys.executable, "-c", _READ_ONLY_HOLDER, str(db)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        done = run_cli("status", "--warehouse", str(db), cwd=tmp_path)
    finally:
        holder.kill()
        holder.wait()
    assert done.returncode == 1
    lines = [line for line in done.stderr.splitlines() if line.startswith("error:")]
    expected = (f"error: {db}: the warehouse was written by an earlier hopstudy and must be upgraded to this one's"
                " schema before it can be read, which failed:"
                f" {db}: warehouse is busy (another hopstudy process is using it); try again shortly")
    assert lines == [expected], done.stderr
    assert _version(db) == latest_version() - 1
    done = run_cli("status", "--warehouse", str(db), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert _version(db) == latest_version()


def test_a_duckdb_file_that_is_no_warehouse_is_left_as_it_is(tmp_path):
    db = tmp_path / "notes.duckdb"
    con = duckdb.connect(str(db))
    con.execute("CREATE TABLE notes AS SELECT 1 AS n")
    con.close()
    done = run_cli("sql", "SELECT n FROM notes", "--warehouse", str(db), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    con = duckdb.connect(str(db), read_only=True)
    try:
        names = {r[0] for r in con.execute("SELECT table_name FROM information_schema.tables").fetchall()}
    finally:
        con.close()
    assert names == {"notes"}
