"""Charger records in the warehouse: every raw line of each real charger log is a record, a damaged
line or a header/blank line, and the charge recomputed in SQL from the records is the stored one."""

from __future__ import annotations

import shutil

import pytest
from conftest import fixture_path

from hopstudy.ingest.stage import ingest_paths
from hopstudy.store import Warehouse
from tests.test_ingest_charger import sources_table

REAL = fixture_path("charger", "real").resolve()
NAMES = [name for name, _ in sources_table()]

# The spec's rule over the stored records: the capacity at the end of the last charge phase minus
# where that phase began (0 when it opens the run); a LogView export (no mode) is one charge phase.
RECOMPUTED_CHARGE_SQL = """
WITH r AS (
    SELECT source_sha256, line_no, coalesce(mode, 1) AS mode, capacity_mah,
           lag(coalesce(mode, 1)) OVER w AS prev_mode, lag(capacity_mah) OVER w AS prev_mah
    FROM charger_records
    WHERE status = 'current' AND capacity_mah IS NOT NULL
    WINDOW w AS (PARTITION BY source_sha256, run ORDER BY line_no)
)
SELECT source_sha256,
       arg_max(capacity_mah, line_no) FILTER (WHERE mode = 1)
       - arg_max(coalesce(prev_mah, 0), line_no) FILTER (WHERE mode = 1 AND prev_mode IS DISTINCT FROM 1)
       AS charged_mah
FROM r GROUP BY source_sha256
"""


def raw_lines(data: bytes) -> list[bytes]:
    lines = data.split(b"\n")
    return lines[:-1] if lines[-1] == b"" else lines


def header_or_blank(name: str, lines: list[bytes]) -> set[int]:
    if name.endswith(".csv"):
        return {1} | {i + 1 for i, line in enumerate(lines) if not line.strip()}
    return {i + 1 for i, line in enumerate(lines) if not line.strip() or line.startswith(b"@")}


@pytest.fixture(scope="module")
def real_wh(tmp_path_factory):
    path = tmp_path_factory.mktemp("records") / "w.duckdb"
    with Warehouse.open(path) as wh:
        ingest_paths(wh, [REAL / name for name in NAMES], kind="charger")
    return path


@pytest.mark.parametrize("name", NAMES)
def test_every_raw_line_is_a_record_a_damaged_line_or_a_header(real_wh, name):
    lines = raw_lines((REAL / name).read_bytes())
    with Warehouse.open(real_wh, read_only=True) as wh:
        sha, total, n_damaged = wh.con.execute(
            "SELECT sha256, lines_total, lines_damaged FROM raw_files WHERE path = ? AND status = 'current'",
            [str(REAL / name)]).fetchone()
        records = [r[0] for r in wh.con.execute(
            "SELECT line_no FROM charger_records WHERE source_sha256 = ? AND status = 'current'", [sha]).fetchall()]
        damaged = [r[0] for r in wh.con.execute("SELECT line_no FROM damaged_lines WHERE sha256 = ?",
                                                [sha]).fetchall()]
        n_records, n_charges = wh.con.execute(
            "SELECT any_value(n_records), count(*) FROM charges WHERE source_sha256 = ?", [sha]).fetchone()
    skipped = header_or_blank(name, lines)
    assert total == len(lines) == len(skipped) + len(records) + len(damaged)
    assert len(damaged) == n_damaged and n_charges == 1
    assert set(records) | set(damaged) | skipped == set(range(1, total + 1))
    assert len(set(records)) == len(records)
    assert len(records) == n_records + sum(line.startswith((b"$1;128;", b"$1;130;")) for line in lines)


def test_mode_128_records_are_kept_without_a_capacity(real_wh):
    name = "dataexplorer__X6_LiFe_10&3A[Cycle_2].txt"
    with Warehouse.open(real_wh, read_only=True) as wh:
        rows = wh.con.execute(
            "SELECT line_no, run, channel, mode, time_s, current_a, input_v, battery_v, capacity_mah, int_temp_c,"
            " ext_temp_c, cell_mv, raw_fields FROM charger_records c JOIN raw_files f ON f.sha256 = c.source_sha256"
            " WHERE f.path = ? AND line_no IN (5, 7) ORDER BY line_no", [str(REAL / name)]).fetchall()
        n_128 = wh.con.execute("SELECT count(*) FILTER (WHERE mode = 128), count(*) FILTER (WHERE mode = 128"
                               " AND capacity_mah IS NULL AND cell_mv IS NULL) FROM charger_records").fetchone()
    # line 5: $1;1;2000;3;1;526;12647;21331;0;458;0;3503;3516;3521;3508;3506;3523;27
    assert rows[0] == (5, 1, 1, 1, 2.0, 5.26, 12.647, 21.331, 0.0, 45.8, 0.0,
                       [3503, 3516, 3521, 3508, 3506, 3523], None)
    # line 7: $1;128;3000;738;122;121;128;122;125;120;29
    assert rows[1] == (7, 1, 1, 128, 3.0, None, None, None, None, None, None, None,
                       [738, 122, 121, 128, 122, 125, 120])
    assert n_128[0] == n_128[1] == 9 + 13


def test_charge_recomputed_in_sql_from_the_records_is_the_stored_charge(real_wh):
    expected = dict(sources_table())
    with Warehouse.open(real_wh, read_only=True) as wh:
        got = wh.con.execute(
            f"SELECT c.path, c.charged_mah, r.charged_mah FROM charges c JOIN ({RECOMPUTED_CHARGE_SQL}) r"
            " USING (source_sha256) WHERE c.status = 'current'").fetchall()
    by_name = {p.rsplit("/", 1)[-1]: (stored, recomputed) for p, stored, recomputed in got}
    assert set(by_name) == set(expected)
    for name, mah in expected.items():
        assert by_name[name] == (mah, mah), name
    assert [m for m in expected.values() if m is not None] == [464, 1117, 95, 765]


def test_a_superseded_log_keeps_its_records_stale_and_a_revert_reuses_them(tmp_path):
    log = tmp_path / "log.txt"
    original = (REAL / "code-lever__LiPo[Storage_952_CH1].txt").read_bytes()
    shutil.copyfile(REAL / "code-lever__LiPo[Storage_952_CH1].txt", log)

    def counts(wh):
        return wh.con.execute("SELECT status, count(*) FROM charger_records GROUP BY 1 ORDER BY 1").fetchall()

    with Warehouse.open(tmp_path / "w.duckdb") as wh:
        ingest_paths(wh, [log], kind="charger")
        ingest_paths(wh, [log], kind="charger")
        assert counts(wh) == [("current", 447)]
        log.write_bytes(original + original.split(b"\n", 1)[0].replace(b"$1;1;0;", b"$1;1;0;;") + b"\n")
        ingest_paths(wh, [log], kind="charger")
        assert counts(wh) == [("current", 447), ("stale", 447)]
        assert wh.con.execute("SELECT count(*) FROM damaged_lines").fetchone()[0] == 1
        log.write_bytes(original)
        ingest_paths(wh, [log], kind="charger")
        assert counts(wh) == [("current", 447), ("stale", 447)]
        current = wh.con.execute("SELECT DISTINCT c.source_sha256 = f.sha256 FROM charger_records c, raw_files f"
                                 " WHERE c.status = 'current' AND f.status = 'current'").fetchall()
        assert current == [(True,)]
