"""Flagged charges on a real warehouse: excluded from the energy tables until a person accepts them (who,
when, why, tied to the log's SHA-256), shown by `ingest` and `status`; discharge exports refused."""

from __future__ import annotations

import json
import shutil

import pytest
from conftest import fixture_path, run_cli

from hopstudy.errors import HopstudyError
from hopstudy.ingest_stage import ingest_paths
from hopstudy.review import charges
from hopstudy.store.db import Warehouse
from hopstudy.synth.charger import write_icharger
from tests.test_ingest_stage import passive_csv, row, small_plan, write_sheet

REAL = fixture_path("charger", "real")
DUO406 = "dataexplorer__406Duo_4S_1500_A[Charge_0_CH1].txt"
ABORTED = "dataexplorer__LiFe_2S_3A[Charge_0_CH1].txt"
FAR = "charge ended at 16.763 V, far from the 15.4 V storage voltage"


def charger_lab(root, protocol):
    """A warehouse in `root` with a small stored plan, and beside it the 406DUO and aborted 4010DUO logs
    and a synthetic log that ends at the storage voltage (`good.txt`); returns the warehouse's path."""
    db = root / "w.duckdb"
    with Warehouse.open(db) as wh:
        small_plan(wh, protocol)
    for name in (DUO406, ABORTED):
        shutil.copy(REAL / name, root / name)
    write_icharger(root / "good.txt", 130, seed=5)
    return db


@pytest.fixture
def study(tmp_path, protocol):
    """A small plan, a passive calibration and a sheet whose first run is charged from the 406DUO log
    (ends at 16.763 V, far from the 15.4 V storage voltage), the second from a synthetic log that ends
    at the storage voltage, the third from the aborted 4010DUO log."""
    db = charger_lab(tmp_path, protocol)
    sheet = write_sheet(tmp_path / "sheet.csv", [row("D01-E01", mah="", charger_log=DUO406),
                                                 row("D01-E02", mah="", charger_log="good.txt"),
                                                 row("D01-E03", mah="", charger_log=ABORTED)])
    passive_csv(tmp_path / "passive.csv")
    return tmp_path, db, sheet


def experiments(db):
    with Warehouse.open(db, read_only=True) as wh:
        return wh.query_df("SELECT experiment_id, charged_mah, joules_per_jump, status, note, charge_flag,"
                           " charge_decision FROM experiments ORDER BY line_no")


def test_flagged_charges_are_excluded_with_both_numbers_until_accepted(study):
    root, db, sheet = study
    res = run_cli("ingest", str(sheet), str(root / "passive.csv"), "--warehouse", str(db), cwd=root)
    assert res.returncode == 0, res.stderr
    duo, aborted = (root / DUO406).resolve(), (root / ABORTED).resolve()
    flagged = [line for line in res.stdout.splitlines() if line.startswith("flagged:")]
    assert flagged == [
        f"flagged: {duo}: charge flagged ({FAR}); counter 1117 mAh, integrated 1113.2 mAh; pending",
        (f"flagged: {aborted}: charge flagged (zero charge: 0 mAh in 5 s (an aborted charge?); charge ended at"
         " 6.677 V, far from the 15.4 V storage voltage); counter 0 mAh, integrated 0.0 mAh; pending")]
    assert "2 flagged charge(s) excluded until accepted" in res.stdout
    got = experiments(db)
    assert got["status"].tolist() == ["excluded_flagged_charge", "ok", "excluded_flagged_charge"]
    assert got["charge_decision"].tolist() == ["pending", "unflagged", "pending"]
    assert got["joules_per_jump"].isna().tolist() == [True, False, True]
    assert got["note"].iloc[0] == (f"charge flagged: {FAR} (counter 1117 mAh, integrated 1113.2 mAh):"
                                   " excluded until accepted (hopstudy review --accept-charge)")
    assert got["charged_mah"].tolist() == [1117, 130, 0]

    res = run_cli("review", "--accept-charge", str(root / DUO406), "--reason", "pack is 4S LiHV: 16.76 V is its"
                  " storage voltage", "--by", "ana", "--warehouse", str(db), cwd=root)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith(f"{duo}: charge accepted by ana at ")
    got = experiments(db)
    assert got["status"].tolist() == ["ok", "ok", "excluded_flagged_charge"]
    assert got["joules_per_jump"].iloc[0] == pytest.approx((1117 - (20 + 5.52 * 12)) * 3.6 * 15.4 / 25, rel=1e-3)
    assert got["note"].iloc[0].startswith(f"flagged charge accepted by ana ({FAR}):")

    with Warehouse.open(db, read_only=True) as wh:
        sha = wh.con.execute("SELECT charger_sha256 FROM charge_review WHERE path = ?", [str(aborted)]).fetchone()[0]
    res = run_cli("review", "--reject-charge", sha[:12], "--reason", "charger stopped after 5 s", "--by", "ana",
                  "--warehouse", str(db), cwd=root)
    assert res.returncode == 0, res.stderr
    got = experiments(db)
    assert got["status"].tolist() == ["ok", "ok", "excluded_rejected_charge"]
    assert got["note"].iloc[2].startswith("charge rejected by ana (charger stopped after 5 s): zero charge")
    with Warehouse.open(db, read_only=True) as wh:
        history = wh.con.execute("SELECT decision, decided_by, reason FROM charge_decisions ORDER BY decision_id"
                                 ).fetchall()
    assert history == [("accepted", "ana", "pack is 4S LiHV: 16.76 V is its storage voltage"),
                       ("rejected", "ana", "charger stopped after 5 s")]


def test_status_counts_flagged_charges_with_a_line_each(study):
    root, db, sheet = study
    with Warehouse.open(db) as wh:
        ingest_paths(wh, [sheet, root / "passive.csv"])
        charges.accept_charge(wh, str(root / DUO406), "ana", "checked")
    res = run_cli("status", "--format", "json", "--warehouse", str(db))
    st = json.loads(res.stdout)["charges"]
    assert (st["current"], st["flagged"], st["pending"], st["accepted"], st["rejected"]) == (3, 2, 1, 1, 0)
    assert [(f["decision"], f["counter_mah"]) for f in st["flagged_charges"]] == [("pending", 0), ("accepted", 1117)]
    text = run_cli("status", "--warehouse", str(db)).stdout
    assert "charges: 3 current, 2 flagged (1 pending review, 1 accepted, 0 rejected;" in text
    assert f"  accepted: {(root / DUO406).resolve()}: {FAR} (counter 1117 mAh, integrated 1113.2 mAh)" in text
    assert "experiments: 3 run, 2 usable, 1 excluded" in text


def test_a_decision_holds_for_its_bytes_and_changed_bytes_are_pending_again(study):
    root, db, sheet = study
    with Warehouse.open(db) as wh:
        ingest_paths(wh, [sheet, root / "passive.csv"])
        charges.accept_charge(wh, str(root / DUO406), "ana", "checked")
        ingest_paths(wh, [sheet])
    assert experiments(db)["charge_decision"].iloc[0] == "accepted"
    with (root / DUO406).open("ab") as fh:
        fh.write(b"$1;1;damaged\r\n")  # new bytes, the same charge
    with Warehouse.open(db) as wh:
        rep = ingest_paths(wh, [root / DUO406], kind="charger")
    assert [(f.reason, f.decision) for f in rep.flagged_charges] == [(FAR, "pending")]
    got = experiments(db)
    assert got["status"].iloc[0] == "excluded_flagged_charge"


def test_decisions_need_a_name_a_reason_and_a_flagged_charge(study):
    root, db, sheet = study
    with Warehouse.open(db) as wh:
        ingest_paths(wh, [sheet, root / "passive.csv"])
        with pytest.raises(HopstudyError, match="needs a reason"):
            charges.accept_charge(wh, str(root / DUO406), "ana", " ")
        with pytest.raises(HopstudyError, match="reviewer's name"):
            charges.reject_charge(wh, str(root / DUO406), "", "x")
        with pytest.raises(HopstudyError, match="good.txt: this charge is not flagged"):
            charges.accept_charge(wh, str(root / "good.txt"), "ana", "x")
        with pytest.raises(HopstudyError, match="no current charger log has this path or SHA-256"):
            charges.accept_charge(wh, "0123456789abcdef", "ana", "x")
    res = run_cli("review", "--accept-charge", str(root / DUO406), "--warehouse", str(db), cwd=root)
    assert res.returncode == 1 and "needs a reason" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    listed = run_cli("review", "--list-charges", "--warehouse", str(db), cwd=root)
    assert listed.returncode == 0 and "2 flagged charges, 2 pending" in listed.stdout


@pytest.mark.parametrize("name", ["dataexplorer__Htronic_AkkumasterC4_ErsterTest4_Entaden.csv",
                                  "code-lever__LiPo[Storage_965_CH2].txt", "dataexplorer__LOG00001kurz.csv"])
def test_a_sheet_charged_from_a_discharge_or_non_charger_log_is_refused_and_writes_nothing(wh, tmp_path, protocol,
                                                                                         name):
    small_plan(wh, protocol)
    shutil.copy(REAL / name, tmp_path / name)
    sheet = write_sheet(tmp_path / "sheet.csv", [row("D01-E01", mah="", charger_log=name)])
    with pytest.raises(HopstudyError) as err:
        ingest_paths(wh, [sheet])
    assert str(err.value).startswith(f"{(tmp_path / name).resolve()}: ")
    assert ("discharge" in str(err.value)) == (name != "dataexplorer__LOG00001kurz.csv")
    assert wh.con.execute("SELECT count(*) FROM raw_files").fetchone()[0] == 0


@pytest.fixture
def wh(tmp_path):
    w = Warehouse.open(tmp_path / "w.duckdb")
    yield w
    w.close()


def test_the_report_data_quality_section_lists_the_flagged_charges(study):
    from datetime import UTC, datetime

    from hopstudy.report.content import collect

    root, db, sheet = study
    with Warehouse.open(db) as wh:
        ingest_paths(wh, [sheet, root / "passive.csv"])
        charges.reject_charge(wh, str(root / ABORTED), "ana", "aborted")
        table = collect(wh, datetime.now(UTC))["quality"]["charges"]
    assert table.headers == ["charger log", "why flagged", "counter (mAh)", "integrated current (mAh)", "decision",
                             "decided by"]
    assert [r[0] for r in table.rows] == [DUO406, ABORTED]
    assert table.rows[0][1:] == [FAR, "1,117.0", "1,113.2", "pending", ""]
    assert table.rows[1][4:] == ["rejected", "ana"]


def _passive_fit(db):
    with Warehouse.open(db, read_only=True) as wh:
        fit = wh.con.execute("SELECT n, a_mah, b_mah_per_min FROM passive_fit_current").fetchone()
        points = wh.con.execute("SELECT line_no, duration_min, charged_mah, excluded_reason FROM passive_calibrations"
                                " WHERE status = 'current' ORDER BY line_no").fetchall()
        fits = wh.con.execute("SELECT count(*) FROM passive_fits").fetchone()[0]
    return fit, points, fits


def _ols(points):
    import numpy as np

    used = [(d, m) for _, d, m, why in points if why is None]
    b, a = np.polyfit([d for d, _ in used], [m for _, m in used], 1)
    return len(used), a, b


def test_a_passive_point_whose_charge_is_flagged_is_out_of_the_fit_until_accepted(tmp_path, protocol):
    """A calibration point charged from a flagged log (ended far from the storage voltage) is left out of
    the fit with a warning naming the line and the log; accepting the charge re-fits with it, rejecting
    re-fits without it; every fit stays in the history."""
    db = tmp_path / "w.duckdb"
    with Warehouse.open(db) as wh:
        small_plan(wh, protocol)
    lines = ["date,duration_min,charger_log"]
    for i, d in enumerate((20, 24, 30, 40, 50, 60, 36)):
        write_icharger(tmp_path / f"p{i}.txt", round(20 + 5.52 * d) + (9 if i == 6 else 0), seed=i,
                       target_v=16.7 if i == 6 else 15.4)
        lines.append(f"2021-02-26,{d},p{i}.txt")
    (tmp_path / "passive.csv").write_text("\n".join(lines) + "\n")
    res = run_cli("ingest", "passive.csv", "--warehouse", str(db), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    flagged = tmp_path.resolve() / "p6.txt"
    said = res.stdout + res.stderr
    assert f"{tmp_path.resolve() / 'passive.csv'}:8: {flagged}: charge flagged, pending review: charge ended at" in said
    assert f"left out of the passive-draw fit until accepted (hopstudy review --accept-charge {flagged})" in said
    fit, points, fits = _passive_fit(db)
    assert [p[0] for p in points if p[3]] == [8] and points[-1][3].startswith("charge flagged, pending review:")
    n, a, b = _ols(points)
    assert (fit[0], fits) == (6, 1) and fit[1] == pytest.approx(a, rel=1e-9) and fit[2] == pytest.approx(b, rel=1e-9)

    res = run_cli("review", "--accept-charge", str(flagged), "--by", "lab", "--reason", "pack checked: 16.7 V is the"
                  " pilot's storage setting", "--warehouse", str(db), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert f"{tmp_path.resolve() / 'passive.csv'}: passive-draw fit re-made with this decision" in res.stdout
    fit, points, fits = _passive_fit(db)
    assert not any(p[3] for p in points)
    n, a, b = _ols(points)
    assert (fit[0], n, fits) == (7, 7, 2) and fit[1] == pytest.approx(a, rel=1e-9)

    res = run_cli("review", "--reject-charge", str(flagged), "--by", "lab", "--reason", "probe drift",
                  "--warehouse", str(db), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    fit, points, fits = _passive_fit(db)
    assert points[-1][3].startswith("charge rejected:") and (fit[0], fits) == (6, 3)
