"""Charger records in the warehouse: every raw line of each real charger log is a record, a damaged
line or a header/blank line; the charge recomputed in SQL from the stored phases, and the integrated
current recomputed in SQL from the stored records, are the stored ones."""

from __future__ import annotations

import shutil

import pytest
from conftest import fixture_path

from hopstudy.ingest_stage import ingest_paths
from hopstudy.store import Warehouse
from tests.test_ingest_charger import sources_table

REAL = fixture_path("charger", "real").resolve()
EXPECTED = {e.name: e for e in sources_table()}
NAMES = list(EXPECTED)

# The spec's rule over the stored phases: the count at the end of the last charge phase minus the count
# it was measured from; and the current over that phase's counted span, integrated from the stored records
# (trapezoids over the record intervals; mode-128/130 records have no current and are left out).
RECOMPUTED_CHARGE_SQL = """
WITH last AS (
    SELECT source_sha256, arg_max(end_mah - start_mah, phase) AS charged_mah, arg_max(start_line, phase) AS a,
           arg_max(last_line, phase) AS b, any_value(run) AS run
    FROM charge_phases WHERE status = 'current' AND kind = 'charge' GROUP BY source_sha256
), span AS (
    SELECT r.source_sha256, r.time_s, r.current_a,
           lead(r.time_s) OVER w AS next_t, lead(r.current_a) OVER w AS next_i
    FROM charger_records r JOIN last l ON l.source_sha256 = r.source_sha256 AND r.run = l.run
    WHERE r.status = 'current' AND r.current_a IS NOT NULL AND r.line_no BETWEEN l.a AND l.b
    WINDOW w AS (PARTITION BY r.source_sha256 ORDER BY r.line_no)
)
SELECT l.source_sha256, l.charged_mah,
       (SELECT sum((s.current_a + s.next_i) / 2 * (s.next_t - s.time_s)) / 3.6 FROM span s
        WHERE s.source_sha256 = l.source_sha256 AND s.next_t IS NOT NULL) AS integrated_mah
FROM last l
"""


def raw_lines(data: bytes) -> list[bytes]:
    lines = data.split(b"\n")
    return lines[:-1] if lines[-1] == b"" else lines


def header_or_blank(name: str, lines: list[bytes]) -> set[int]:
    if not lines[0].startswith(b"$"):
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


def test_charge_recomputed_in_sql_from_the_phases_and_records_is_the_stored_charge(real_wh):
    with Warehouse.open(real_wh, read_only=True) as wh:
        got = wh.con.execute(
            f"SELECT c.path, c.charged_mah, c.counter_mah, c.integrated_mah, c.flag_reason, r.charged_mah,"
            f" r.integrated_mah FROM charges c LEFT JOIN ({RECOMPUTED_CHARGE_SQL}) r USING (source_sha256)"
            " WHERE c.status = 'current'").fetchall()
    by_name = {row[0].rsplit("/", 1)[-1]: row[1:] for row in got}
    assert set(by_name) == set(EXPECTED)
    for name, exp in EXPECTED.items():
        charged, counter, integral, flag, recomputed, recomputed_integral = by_name[name]
        if exp.outcome.startswith("refused"):
            assert charged is None and counter is None and flag is None, name
            continue
        assert charged == counter == recomputed == exp.counter_mah, name
        assert integral == pytest.approx(recomputed_integral, abs=1e-9), name
        assert integral == pytest.approx(exp.integrated_mah, abs=0.05), name
        assert (flag is None) == exp.outcome.startswith("charged"), name


def test_phases_are_stored_with_the_restart_of_the_cycle_log(real_wh):
    name = "dataexplorer__X6_LiFe_10&3A[Cycle_2].txt"
    with Warehouse.open(real_wh, read_only=True) as wh:
        rows = wh.con.execute(
            "SELECT run, phase, mode, p.kind, first_line, last_line, start_line, n_records, first_count_mah, start_mah,"
            " end_mah, restarted FROM charge_phases p JOIN raw_files f ON f.sha256 = p.source_sha256"
            " WHERE f.path = ? ORDER BY phase", [str(REAL / name)]).fetchall()
    # records per phase: the lines of each span less its mode-128 lines (the charge: lines 3-375, 6 of them)
    assert rows == [(1, 1, 1, "charge", 3, 375, 3, 367, 0, 0, 95, False),
                    (1, 2, 4, "wait", 376, 436, 376, 61, 95, 95, 95, False),
                    (1, 3, 2, "discharge", 437, 809, 438, 366, 95, 0, -149, True)]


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
