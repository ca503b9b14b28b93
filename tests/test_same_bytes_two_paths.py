"""The same bytes under a second path (a backup copy of a charger log, a calibration or a sheet, ingested
with its folder), then the original corrected: the warehouse holds what a fresh warehouse fed the files
as they are now holds, and nothing derived from the superseded version stays current.

Real DuckDB files, the real formats (the charger logs are OpenFormat logs with valid checksums).
"""

from __future__ import annotations

import shutil
from fractions import Fraction
from pathlib import Path

import pandas as pd
import pytest
from conftest import PROTOCOL_PATH

from hopstudy.ingest_stage import ingest_paths
from hopstudy.protocol import load_protocol
from hopstudy.store.db import Warehouse
from hopstudy.store.plan_sql import save_plan, save_protocol
from hopstudy.synth.charger import write_icharger

PROTOCOL = load_protocol(PROTOCOL_PATH)
HEADER = "experiment_id,date,charged_mah,charger_log,pot_log,starts,jumps,duration_min,rail_ok,oiled,notes"
POINTS = ((20, 130), (24, 152), (30, 185), (40, 240), (50, 295), (60, 352))


def _warehouse(path: Path) -> Warehouse:
    wh = Warehouse.open(path)
    save_protocol(wh, PROTOCOL)
    conds = PROTOCOL.conditions()
    slots = pd.DataFrame([{"plan_id": "P-copy", "experiment_id": f"D01-E0{n + 1}", "day": 1, "slot": n + 1,
                           "condition_id": c.condition_id, "code": c.code, "foot_radius_m": c.foot_radius_m,
                           "extension_gain": c.extension_gain, "controller": c.controller, "ad_gain": c.ad_gain,
                           "seed": 0, "day_order": "random", "block": None}
                          for n, c in enumerate(conds[:2])])
    save_plan(wh, {"plan_id": "P-copy", "protocol_id": PROTOCOL.protocol_id, "days": 1, "per_day": 2,
                   "order_choice": "random", "seed": 0, "min_per_condition": 1, "plan_sha256": "x"}, slots)
    return wh


def _passive_text(points=POINTS, note: str = "clamp") -> str:
    return "date,duration_min,charged_mah,notes\n" + "".join(f"2021-02-26,{m},{mah},{note}\n" for m, mah in points)


def _passive_at(points, minutes: float) -> float:
    """The least-squares line through the points at `minutes`, in exact arithmetic."""
    xs = [Fraction(m) for m, _ in points]
    ys = [Fraction(y) for _, y in points]
    xm, ym = sum(xs) / len(xs), sum(ys) / len(ys)
    b = sum((x - xm) * (y - ym) for x, y in zip(xs, ys)) / sum((x - xm) ** 2 for x in xs)
    return float(ym - b * xm + b * Fraction(minutes))


def _set_e02_charge(sheet: Path, mah: int) -> None:
    """Correct D01-E02's charged mAh (102 as written by `_lab`) in this sheet."""
    sheet.write_text(sheet.read_text(encoding="utf-8").replace("D01-E02,2021-03-01,102,", f"D01-E02,2021-03-01,{mah},"),
                     encoding="utf-8")


def _lab(root: Path) -> Path:
    (root / "charger").mkdir(parents=True)
    write_icharger(root / "charger" / "E01.txt", 104, seed=1)
    (root / "sheet.csv").write_text(
        f"{HEADER}\nD01-E01,2021-03-01,,charger/E01.txt,,1,25,12,yes,yes,\n"
        "D01-E02,2021-03-01,102,,,1,25,12,yes,yes,\n", encoding="utf-8")
    (root / "passive.csv").write_text(_passive_text(), encoding="utf-8")
    return root


def _truth(wh: Warehouse) -> dict[str, pd.DataFrame]:
    return {
        "experiments": wh.query_df(
            "SELECT experiment_id, run, charged_mah, passive_mah, joules_per_jump, status, charger_sha256,"
            " sheet_path, line_no FROM experiments ORDER BY experiment_id, run"),
        "charges": wh.query_df("SELECT path, charger_sha256, charged_mah, decision FROM charge_review"
                               " ORDER BY path, charger_sha256"),
        "fits": wh.query_df("SELECT path, source_sha256, predicted_mah FROM passive_fits WHERE status = 'current'"
                            " ORDER BY path"),
        "fit_in_force": wh.query_df("SELECT path, source_sha256, a_mah, b_mah_per_min FROM passive_fit_current"),
    }


def _same_as_fresh(wh: Warehouse, files: list[Path], tmp_path: Path) -> None:
    fresh = _warehouse(tmp_path / "fresh.duckdb")
    ingest_paths(fresh, files, protocol=PROTOCOL)
    got, want = _truth(wh), _truth(fresh)
    fresh.close()
    for name in want:
        pd.testing.assert_frame_equal(got[name], want[name], check_dtype=False, obj=name)


def _copied(tmp_path: Path, original: str, copy_name: str) -> tuple[Path, Warehouse, Path]:
    """The lab's files ingested, then a byte-for-byte copy of one of them ingested under another name."""
    root = _lab(tmp_path / "raw")
    wh = _warehouse(tmp_path / "w.duckdb")
    ingest_paths(wh, [root / "sheet.csv", root / "passive.csv"], protocol=PROTOCOL)
    copy = root / copy_name
    shutil.copyfile(root / original, copy)
    ingest_paths(wh, [copy], protocol=PROTOCOL)
    return root, wh, copy


def test_a_charger_log_corrected_after_a_copy_of_it_was_ingested_counts_once(tmp_path):
    root, wh, backup = _copied(tmp_path, "charger/E01.txt", "charger/E01-backup.txt")
    write_icharger(root / "charger" / "E01.txt", 110, seed=2)
    rep = ingest_paths(wh, [root / "sheet.csv"], protocol=PROTOCOL)
    assert {Path(f.path).name: f.outcome for f in rep.files if f.outcome != "unchanged"} == {
        "E01.txt": "new_version", "sheet.csv": "relinked"}
    rows = wh.query_df("SELECT charged_mah, joules_per_jump, status FROM experiments WHERE experiment_id = 'D01-E01'")
    assert rows["charged_mah"].tolist() == [110.0] and rows["status"].tolist() == ["ok"]
    assert rows["joules_per_jump"].iloc[0] == pytest.approx((110 - _passive_at(POINTS, 12)) * 3.6 * 15.4 / 25,
                                                           rel=1e-12)
    charges = wh.query_df("SELECT path, charged_mah FROM charge_review ORDER BY path")
    assert charges.values.tolist() == [[str(backup), 104.0], [str(root / "charger" / "E01.txt"), 110.0]]
    _same_as_fresh(wh, [root / "sheet.csv", root / "passive.csv", backup], tmp_path)
    wh.close()


def _correction_that_sorts_below(original: bytes) -> tuple[list[tuple[int, int]], str]:
    """A corrected calibration (the 20-minute point) whose SHA-256 sorts below the original's, so that
    a superseded fit left current would win the path's tie in `passive_fit_current`."""
    import hashlib

    old = hashlib.sha256(original).hexdigest()
    for fixed in range(131, 150):
        points = ((20, fixed),) + POINTS[1:]
        if hashlib.sha256(_passive_text(points).encode()).hexdigest() < old:
            return list(points), _passive_text(points)
    raise AssertionError("no correction sorts below the original")


def test_a_calibration_corrected_after_a_copy_of_it_was_ingested_is_the_fit_in_force(tmp_path):
    root, wh, copy = _copied(tmp_path, "passive.csv", "passive-copy.csv")
    points, text = _correction_that_sorts_below((root / "passive.csv").read_bytes())
    (root / "passive.csv").write_text(text, encoding="utf-8")
    ingest_paths(wh, [root / "passive.csv"], protocol=PROTOCOL)
    fits = wh.query_df("SELECT path FROM passive_fits WHERE status = 'current' ORDER BY path")
    assert fits["path"].tolist() == [str(copy), str(root / "passive.csv")]
    passive = wh.query_df("SELECT DISTINCT passive_mah FROM experiments")["passive_mah"].tolist()
    assert passive == [pytest.approx(_passive_at(points, 12), rel=1e-12)]
    _same_as_fresh(wh, [root / "sheet.csv", root / "passive.csv", copy], tmp_path)
    wh.close()


def test_a_sheet_corrected_after_a_copy_of_it_was_ingested_cites_the_sheet_each_row_comes_from(tmp_path):
    root, wh, copy = _copied(tmp_path, "sheet.csv", "sheet-copy.csv")
    sheet = root / "sheet.csv"
    _set_e02_charge(sheet, 108)
    rep = ingest_paths(wh, [sheet], protocol=PROTOCOL)
    assert rep.repeated_runs == ("D01-E02",)
    rows = wh.query_df("SELECT charged_mah, sheet_path, line_no FROM experiments WHERE experiment_id = 'D01-E02'"
                       " ORDER BY run")
    assert rows.values.tolist() == [[102.0, str(copy), 3], [108.0, str(sheet), 3]]
    e01 = wh.query_df("SELECT sheet_path FROM experiments WHERE experiment_id = 'D01-E01'")
    assert e01["sheet_path"].tolist() == [str(copy)]
    _same_as_fresh(wh, [sheet, root / "passive.csv", copy], tmp_path)
    wh.close()


def test_a_corrected_calibration_that_is_not_the_fit_in_force_says_so(tmp_path):
    root = _lab(tmp_path / "raw")
    wh = _warehouse(tmp_path / "w.duckdb")
    copy = root / "passive2.csv"
    shutil.copyfile(root / "passive.csv", copy)
    first = ingest_paths(wh, [root / "sheet.csv", root / "passive.csv", copy], protocol=PROTOCOL)
    said = (f"{root / 'passive.csv'}: its passive-draw fit is not the one in force: {copy} (calibrated up to"
            " 2021-02-26) is; the current calibration file with the latest date is used, then the last path in order")
    assert [w for w in first.warnings if "passive" in w] == [said]
    (root / "passive.csv").write_text(_passive_text(((20, 140),) + POINTS[1:]), encoding="utf-8")
    rep = ingest_paths(wh, [root / "passive.csv"], protocol=PROTOCOL)
    assert [Path(f.path).name for f in rep.files if f.outcome == "new_version"] == ["passive.csv"]
    assert any(w.startswith(f"{root / 'passive.csv'}: its passive-draw fit is not the one in force: {copy}")
               for w in rep.warnings)
    passive = wh.query_df("SELECT DISTINCT passive_mah FROM experiments")["passive_mah"].tolist()
    assert passive == [pytest.approx(_passive_at(POINTS, 12), rel=1e-12)] and rep.changes == ()
    again = ingest_paths(wh, [copy], protocol=PROTOCOL)
    assert not [w for w in again.warnings if "passive" in w]
    wh.close()


def test_a_copied_study_corrected_in_its_new_folder_says_a_run_was_added_not_that_the_old_one_changed(tmp_path):
    root = _lab(tmp_path / "raw")
    wh = _warehouse(tmp_path / "w.duckdb")
    ingest_paths(wh, [root / "sheet.csv", root / "passive.csv"], protocol=PROTOCOL)
    moved = tmp_path / "a-copy"
    shutil.copytree(root, moved)
    first = ingest_paths(wh, [moved / "sheet.csv"], protocol=PROTOCOL)
    assert first.changes == () and first.repeated_runs == ()
    sheet = moved / "sheet.csv"
    _set_e02_charge(sheet, 110)
    rep = ingest_paths(wh, [sheet], protocol=PROTOCOL)
    assert rep.changes == ("1 experiment run(s) added: D01-E02 (run 1)",)
    assert rep.repeated_runs == ("D01-E02",) and "repeated runs (each counted): D01-E02 x2" in rep.warnings
    rows = wh.query_df("SELECT run, charged_mah, sheet_path FROM experiments WHERE experiment_id = 'D01-E02'"
                       " ORDER BY run")
    assert rows.values.tolist() == [[1, 110.0, str(sheet)], [2, 102.0, str(root / "sheet.csv")]]
    wh.close()


def test_a_log_changed_on_disk_is_taken_in_when_its_row_is_held_by_a_copy_of_the_sheet(tmp_path):
    root, wh, copy = _copied(tmp_path, "sheet.csv", "sheet-copy.csv")
    sheet = root / "sheet.csv"
    _set_e02_charge(sheet, 108)
    ingest_paths(wh, [sheet], protocol=PROTOCOL)
    write_icharger(root / "charger" / "E01.txt", 110, seed=2)
    rep = ingest_paths(wh, [sheet], protocol=PROTOCOL)
    assert {Path(f.path).name: f.outcome for f in rep.files if f.outcome != "unchanged"} == {"E01.txt": "new_version"}
    assert rep.changes == ("D01-E01: charge mAh 104 -> 110; J/jump 41.2766 -> 54.5822; charger log replaced",)
    rows = wh.query_df("SELECT charged_mah, joules_per_jump, sheet_path FROM experiments WHERE experiment_id = 'D01-E01'")
    assert rows.values.tolist() == [[110.0, pytest.approx((110 - _passive_at(POINTS, 12)) * 3.6 * 15.4 / 25,
                                                          rel=1e-12), str(copy)]]
    again = ingest_paths(wh, [sheet, copy], protocol=PROTOCOL)
    assert {f.outcome for f in again.files} == {"unchanged"} and again.changes == ()
    _same_as_fresh(wh, [sheet, root / "passive.csv", copy], tmp_path)
    wh.close()


def _calibrated_by_logs(root: Path) -> Path:
    """A calibration read from charger logs, the 60-minute one ending far from the storage voltage
    (flagged, out of the fit until accepted)."""
    root.mkdir(parents=True)
    lines = ["date,duration_min,charged_mah,charger_log"]
    for n, (minutes, mah) in enumerate(POINTS):
        write_icharger(root / f"p{minutes}.txt", mah, seed=n, target_v=16.8 if minutes == 60 else 15.4)
        lines.append(f"2021-02-26,{minutes},,p{minutes}.txt")
    (root / "passive.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    return root / "passive.csv"


def test_accepting_a_charge_refits_a_copied_calibration_once_per_path_from_its_own_points(tmp_path):
    from hopstudy.review.charges import accept_charge

    fits = "SELECT path, n, a_mah, b_mah_per_min, se_b, pi_low, pi_high FROM passive_fits WHERE status = 'current'"
    alone = _warehouse(tmp_path / "alone.duckdb")
    passive = _calibrated_by_logs(tmp_path / "raw")
    ingest_paths(alone, [passive], protocol=PROTOCOL)
    accept_charge(alone, str(tmp_path / "raw" / "p60.txt"), "ana", "pack is fine")
    want = alone.query_df(fits)
    alone.close()
    assert want["n"].tolist() == [6]
    copy = tmp_path / "raw" / "passive-copy.csv"
    shutil.copyfile(passive, copy)
    wh = _warehouse(tmp_path / "w.duckdb")
    ingest_paths(wh, [passive, copy], protocol=PROTOCOL)
    decided = accept_charge(wh, str(tmp_path / "raw" / "p60.txt"), "ana", "pack is fine")
    assert decided.passive_refitted == (str(copy), str(passive))
    got = wh.query_df(fits + " ORDER BY path")
    assert got["path"].tolist() == [str(copy), str(passive)]
    for i in range(2):
        pd.testing.assert_frame_equal(got.drop(columns="path").iloc[[i]].reset_index(drop=True),
                                      want.drop(columns="path"))
    assert wh.con.execute("SELECT count(*) FROM passive_calibrations WHERE status = 'current'").fetchone()[0] == 6
    wh.close()
