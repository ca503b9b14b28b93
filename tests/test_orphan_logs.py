"""Charger logs no current sheet row or calibration point names, on a real warehouse through the real CLI:
a log the corrected sheet (or calibration) no longer names, or one ingested before its sheet, is shown
as not used by any sheet or calibration, is not counted with the study's charges and is not pending
review; once a sheet names it again it is back with the others, and decisions made on it are kept."""

from __future__ import annotations

import json
import shutil

import pytest
from conftest import run_cli

from hopstudy.store.db import Warehouse
from hopstudy.synth.charger import write_icharger
from tests.test_charge_review import ABORTED, DUO406, FAR, charger_lab
from tests.test_ingest_stage import passive_csv, row, small_plan, write_sheet

ZERO = ("zero charge: 0 mAh in 5 s (an aborted charge?); charge ended at 6.677 V, far from the 15.4 V storage"
        " voltage")
NOT_USED = "not used by any sheet or calibration (not pending review):"


@pytest.fixture
def lab(tmp_path, protocol):
    """A small stored plan, a passive calibration and three runs: the first charged from the 406DUO log
    (flagged: ends at 16.763 V, far from the 15.4 V storage voltage), the second from a synthetic log that
    ends at the storage voltage, the third from the aborted 4010DUO log (flagged: zero charge). A second
    good log, `fixed.txt`, is what a corrected sheet names for the third run."""
    db = charger_lab(tmp_path, protocol)
    write_icharger(tmp_path / "fixed.txt", 128, seed=6)
    passive_csv(tmp_path / "passive.csv")
    return tmp_path, db


def sheet(root, third: str | None = ABORTED):
    rows = [row("D01-E01", mah="", charger_log=DUO406), row("D01-E02", mah="", charger_log="good.txt")]
    if third is not None:
        rows.append(row("D01-E03", mah="", charger_log=third))
    return write_sheet(root / "sheet.csv", rows)


def cli(db, root, *args):
    res = run_cli(*args, "--warehouse", str(db), cwd=root)
    assert res.returncode == 0, res.stdout + res.stderr
    return res.stdout


def status_json(db, root) -> dict:
    return json.loads(cli(db, root, "status", "--format", "json"))["charges"]


def listed_charges(db, root) -> dict[str, dict]:
    return {r["path"]: r for r in json.loads(cli(db, root, "review", "--list-charges", "--format", "json"))}


def test_a_flagged_log_the_corrected_sheet_no_longer_names_is_shown_not_used_and_not_pending(lab):
    root, db = lab
    duo, aborted = str((root / DUO406).resolve()), str((root / ABORTED).resolve())
    cli(db, root, "ingest", str(sheet(root)), str(root / "passive.csv"))
    assert status_json(db, root)["pending"] == 2

    cli(db, root, "ingest", str(sheet(root, third="fixed.txt")))  # the lab corrects the third run's log
    st = status_json(db, root)
    assert (st["current"], st["flagged"], st["pending"], st["accepted"], st["rejected"]) == (3, 1, 1, 0, 0)
    assert [f["path"] for f in st["flagged_charges"]] == [duo]
    assert st["not_used"] == 1
    assert [(f["path"], f["flag_reason"], f["decision"]) for f in st["not_used_charges"]] == [
        (aborted, ZERO, "pending")]
    text = cli(db, root, "status")
    assert "charges: 3 current, 1 flagged (1 pending review, 0 accepted, 0 rejected;" in text
    assert "(1 sheets, 4 charger (1 not named by any sheet or calibration), 1 passive," in text
    assert ("1 charger log not named by any sheet or calibration (not counted above, not pending review):\n"
            f"  not used: {aborted}: flagged: {ZERO} (no decision yet)\n") in text
    assert f"  pending: {aborted}" not in text
    assert "hopstudy review --list-charges  (1 flagged charge(s) pending review)" in text

    listing = cli(db, root, "review", "--list-charges").splitlines()
    sha = listed_charges(db, root)[aborted]["charger_sha256"]
    assert listing[0].startswith("pending  ") and f" {duo}: {FAR} " in listing[0]
    assert listing[1:] == [NOT_USED,
                           f"  undecided {sha[:12]} {aborted}: {ZERO} (counter 0 mAh, integrated 0.0 mAh)",
                           "1 flagged charges, 1 pending; 1 not used by any sheet or calibration"]
    got = listed_charges(db, root)
    assert (got[aborted]["in_use"], got[duo]["in_use"], got[duo]["decision"]) == (False, True, "pending")

    cli(db, root, "ingest", str(sheet(root)))  # named again: back to pending
    st = status_json(db, root)
    assert (st["current"], st["flagged"], st["pending"], st["not_used"]) == (3, 2, 2, 1)
    assert [f["path"] for f in st["not_used_charges"]] == [str((root / "fixed.txt").resolve())]
    assert {f["path"]: f["decision"] for f in st["flagged_charges"]} == {duo: "pending", aborted: "pending"}
    listing = cli(db, root, "review", "--list-charges")
    assert NOT_USED not in listing and listing.splitlines()[-1] == "2 flagged charges, 2 pending"
    assert "hopstudy review --list-charges  (2 flagged charge(s) pending review)" in cli(db, root, "status")


def test_a_deleted_row_leaves_its_log_unused_and_the_decision_made_on_it_is_kept(lab):
    root, db = lab
    aborted = str((root / ABORTED).resolve())
    cli(db, root, "ingest", str(sheet(root)), str(root / "passive.csv"))
    cli(db, root, "review", "--reject-charge", aborted, "--by", "ana", "--reason", "charger stopped after 5 s")
    assert status_json(db, root)["rejected"] == 1

    cli(db, root, "ingest", str(sheet(root, third=None)))  # the row is deleted from the sheet
    st = status_json(db, root)
    assert (st["current"], st["flagged"], st["pending"], st["rejected"], st["not_used"]) == (2, 1, 1, 0, 1)
    assert [(f["path"], f["decision"]) for f in st["not_used_charges"]] == [(aborted, "rejected")]
    text = cli(db, root, "status")
    assert f"  not used: {aborted}: flagged: {ZERO} (rejected, the decision is kept)" in text
    sha = listed_charges(db, root)[aborted]["charger_sha256"]
    assert cli(db, root, "review", "--list-charges").splitlines()[-3:] == [
        NOT_USED, f"  rejected {sha[:12]} {aborted}: {ZERO} (counter 0 mAh, integrated 0.0 mAh)",
        "1 flagged charges, 1 pending; 1 not used by any sheet or calibration"]
    with Warehouse.open(db, read_only=True) as wh:
        assert wh.con.execute("SELECT decision, decided_by FROM charge_decisions").fetchall() == [("rejected", "ana")]

    cli(db, root, "ingest", str(sheet(root)))  # the row is back: its charge is rejected as before
    st = status_json(db, root)
    assert (st["pending"], st["rejected"], st["not_used"]) == (1, 1, 0)
    with Warehouse.open(db, read_only=True) as wh:
        assert wh.con.execute("SELECT status FROM experiments WHERE experiment_id = 'D01-E03'").fetchall() == [
            ("excluded_rejected_charge",)]


def test_a_log_ingested_before_its_sheet_is_shown_not_used_until_the_sheet_names_it(lab):
    root, db = lab
    aborted = str((root / ABORTED).resolve())
    out = cli(db, root, "ingest", str(root / ABORTED))
    assert (f"flagged: {aborted}: charge flagged ({ZERO}); counter 0 mAh, integrated 0.0 mAh; no decision yet;"
            " not used by any sheet or calibration yet") in out
    assert "excluded until accepted" not in out
    st = status_json(db, root)
    assert (st["current"], st["flagged"], st["pending"], st["not_used"]) == (0, 0, 0, 1)
    assert [f["path"] for f in st["not_used_charges"]] == [aborted]
    text = cli(db, root, "status")
    assert f"  not used: {aborted}: flagged: {ZERO} (no decision yet)" in text
    assert "review --list-charges" not in text
    listing = cli(db, root, "review", "--list-charges").splitlines()
    assert listing[0] == NOT_USED and listing[1].startswith("  undecided ") and aborted in listing[1]
    assert listing[-1] == "0 flagged charges, 0 pending; 1 not used by any sheet or calibration"

    out = cli(db, root, "ingest", str(sheet(root)), str(root / "passive.csv"))
    assert f"flagged: {aborted}: charge flagged ({ZERO}); counter 0 mAh, integrated 0.0 mAh; pending" in out
    assert "2 flagged charge(s) excluded until accepted" in out
    st = status_json(db, root)
    assert (st["current"], st["flagged"], st["pending"], st["not_used"]) == (3, 2, 2, 0)
    assert "not named by any sheet or calibration" not in cli(db, root, "status")
    assert listed_charges(db, root)[aborted]["in_use"] is True


DURATIONS_MIN = (20, 24, 30, 40, 50, 60, 36)


def calibration_lab(root, protocol):
    """A small stored plan and seven charger logs of passive-draw calibrations; the last (36 min) ended
    at 16.7 V, far from the storage voltage, so its charge is flagged. Returns the warehouse's path and a
    function writing passive.csv with the seven durations charged from p0..p5 and the log it is given."""
    db = root / "w.duckdb"
    with Warehouse.open(db) as wh:
        small_plan(wh, protocol)
    for i, d in enumerate(DURATIONS_MIN):
        write_icharger(root / f"p{i}.txt", round(20 + 5.52 * d) + (9 if i == 6 else 0), seed=i,
                       target_v=16.7 if i == 6 else 15.4)

    def calibration(last: str) -> str:
        logs = [f"p{i}.txt" for i in range(6)] + [last]
        lines = ["date,duration_min,charger_log"] + [f"2021-02-26,{d},{g}" for d, g in zip(DURATIONS_MIN, logs)]
        (root / "passive.csv").write_text("\n".join(lines) + "\n")
        return "passive.csv"

    return db, calibration


def test_a_flagged_log_a_corrected_calibration_no_longer_names_is_not_pending(tmp_path, protocol):
    """A passive-draw calibration point charged from a log that ended far from the storage voltage: the
    charge is pending review while the calibration names it, not used once the corrected calibration
    names another log, pending again once it is named again."""
    db, calibration = calibration_lab(tmp_path, protocol)
    write_icharger(tmp_path / "p6b.txt", round(20 + 5.52 * 36), seed=16)
    flagged = str(tmp_path.resolve() / "p6.txt")
    cli(db, tmp_path, "ingest", calibration("p6.txt"))
    st = status_json(db, tmp_path)
    assert (st["current"], st["pending"], st["not_used"]) == (7, 1, 0)

    cli(db, tmp_path, "ingest", calibration("p6b.txt"))
    st = status_json(db, tmp_path)
    assert (st["current"], st["flagged"], st["pending"], st["not_used"]) == (7, 0, 0, 1)
    assert [(f["path"], f["decision"]) for f in st["not_used_charges"]] == [(flagged, "pending")]
    assert "review --list-charges" not in cli(db, tmp_path, "status")
    assert listed_charges(db, tmp_path)[flagged]["in_use"] is False

    cli(db, tmp_path, "ingest", calibration("p6.txt"))
    st = status_json(db, tmp_path)
    assert (st["current"], st["pending"], st["not_used"]) == (7, 1, 1)
    assert [f["path"] for f in st["flagged_charges"]] == [flagged]


def test_the_report_lists_a_log_no_sheet_names_last_and_not_as_pending(lab):
    from datetime import UTC, datetime

    from hopstudy.report.content import collect

    root, db = lab
    cli(db, root, "ingest", str(sheet(root)), str(root / "passive.csv"))
    cli(db, root, "review", "--accept-charge", str(root / DUO406), "--by", "ana", "--reason", "4S LiHV pack")
    cli(db, root, "ingest", str(sheet(root, third="fixed.txt")))
    with Warehouse.open(db, read_only=True) as wh:
        table = collect(wh, datetime.now(UTC))["quality"]["charges"]
    assert [(r[0], r[4]) for r in table.rows] == [(DUO406, "accepted"),
                                                  (ABORTED, "not used by any sheet or calibration")]
    cli(db, root, "ingest", str(write_sheet(root / "sheet.csv", [row("D01-E02", mah="", charger_log="good.txt")])))
    with Warehouse.open(db, read_only=True) as wh:
        table = collect(wh, datetime.now(UTC))["quality"]["charges"]
    assert [(r[0], r[4]) for r in table.rows] == [  # undecided first, then by path
        (ABORTED, "not used by any sheet or calibration"),
        (DUO406, "accepted; not used by any sheet or calibration")]


def test_a_copy_of_a_calibrations_log_ingested_alone_is_not_used_and_the_refit_counts_each_point_once(
        tmp_path, protocol):
    """The same bytes as a calibration's flagged log, ingested on their own under another path: the copy
    is not used by any sheet or calibration (the original stays pending), and accepting the charge (the
    decision follows the bytes) re-fits the calibration from its seven points, each once."""
    db, calibration = calibration_lab(tmp_path, protocol)
    cli(db, tmp_path, "ingest", calibration("p6.txt"))
    shutil.copy(tmp_path / "p6.txt", tmp_path / "p6-copy.txt")
    cli(db, tmp_path, "ingest", "p6-copy.txt")
    st = status_json(db, tmp_path)
    assert [f["path"] for f in st["flagged_charges"]] == [str(tmp_path.resolve() / "p6.txt")]
    assert (st["pending"], [f["path"] for f in st["not_used_charges"]]) == (1, [str(tmp_path.resolve() / "p6-copy.txt")])

    cli(db, tmp_path, "review", "--accept-charge", "p6.txt", "--by", "lab", "--reason", "pack checked")
    with Warehouse.open(db, read_only=True) as wh:
        n, fits = wh.con.execute("SELECT n, (SELECT count(*) FROM passive_fits) FROM passive_fit_current").fetchone()
    assert (n, fits) == (7, 2)
