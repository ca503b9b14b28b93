"""The ingest stage on real DuckDB files: exact truth, versions, plan checks, atomicity, locking."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import ROOT, fixture_path, run_cli

from hopstudy.errors import HopstudyError, WarehouseBusy
from hopstudy.ingest_stage import ingest_paths
from hopstudy.plan import make_plan, store_plan
from hopstudy.store.db import Warehouse
from hopstudy.store.plan_sql import plan_vs_actual, save_plan, save_protocol
from hopstudy.synth.potlog import PotDamage, parametric_apex_com_m, write_pot_log
from hopstudy.synth.study import StudyEffects, write_study

TABLES = ("raw_files", "damaged_lines", "pot_logs", "pot_samples", "pot_gaps", "charges", "passive_fits",
          "passive_calibrations", "experiments_raw")


def counts(wh: Warehouse) -> dict[str, int]:
    return {t: wh.con.execute(f"SELECT count(*) FROM {t}").fetchone()[0] for t in TABLES}


def small_plan(wh: Warehouse, protocol, days: int = 2, per_day: int = 3) -> pd.DataFrame:
    """A hand-made plan of a few slots (the plan stage's rules are not under test here)."""
    save_protocol(wh, protocol)
    conds = protocol.conditions()
    rows = []
    for d in range(1, days + 1):
        for s in range(1, per_day + 1):
            c = conds[(d * per_day + s) % len(conds)]
            rows.append({"plan_id": "P-small", "experiment_id": f"D{d:02d}-E{s:02d}", "day": d, "slot": s,
                         "condition_id": c.condition_id, "code": c.code, "foot_radius_m": c.foot_radius_m,
                         "extension_gain": c.extension_gain, "controller": c.controller, "ad_gain": c.ad_gain,
                         "seed": 0, "day_order": "random", "block": None})
    slots = pd.DataFrame(rows)
    save_plan(wh, {"plan_id": "P-small", "protocol_id": protocol.protocol_id, "days": days, "per_day": per_day,
                   "order_choice": "random", "seed": 0, "min_per_condition": 1, "plan_sha256": "x"}, slots)
    return slots


def write_sheet(path: Path, rows: list[dict]) -> Path:
    cols = ["experiment_id", "date", "charged_mah", "charger_log", "pot_log", "starts", "jumps", "duration_min",
            "notes", "code"]
    lines = [",".join(cols)] + [",".join(str(r.get(c, "")) for c in cols) for r in rows]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def row(exp: str, mah: float = 110, **kw) -> dict:
    return {"experiment_id": exp, "date": "2021-03-01", "charged_mah": mah, "starts": 1, "jumps": 25,
            "duration_min": 12, **kw}


def passive_csv(path: Path, a: float = 20.0, b: float = 5.52) -> Path:
    lines = ["date,duration_min,charged_mah"] + [f"2021-02-26,{d},{a + b * d:.1f}" for d in (20, 24, 30, 40, 50, 60)]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture
def wh(tmp_path):
    w = Warehouse.open(tmp_path / "w.duckdb")
    yield w
    w.close()


def test_generated_study_ingests_to_exact_truth_and_every_damaged_line_is_counted(tmp_path, protocol):
    plan = make_plan(protocol, 20, 12, "auto", 4)
    truth = write_study(tmp_path / "raw", plan, protocol, seed=9, effects=StudyEffects(nonpositive_experiments=3),
                        pot_duration_s=25.0, pot_jumps=2, pot_every=30, damage_every=3)
    assert len(truth.pot_truths) == 8 and sum(truth.damaged_lines.values()) > 0
    with Warehouse.open(tmp_path / "w.duckdb") as wh:
        store_plan(wh, protocol, plan)
        report = ingest_paths(wh, [truth.sheet_path, truth.passive_path])
        assert report.missing_planned == () and report.unplanned_runs == () and report.warnings == ()
        got = wh.query_df("SELECT * FROM experiments").merge(truth.experiments, on="experiment_id",
                                                              suffixes=("", "_truth"))
        assert len(got) == len(truth.experiments) == 240
        assert (got["charged_mah"] == got["charged_mah_truth"]).all()
        for col in ("passive_mah", "corrected_mah", "joules_per_jump"):
            np.testing.assert_allclose(got[col].astype(float), got[f"{col}_truth"].astype(float), rtol=1e-12)
        assert (got["status"] == got["status_truth"]).all()
        assert (got["status"] == "excluded_nonpositive_charge").sum() == 3
        assert got.loc[got["status"] != "ok", "joules_per_jump"].isna().all()
        assert (got["condition_id"] == got["condition_id_truth"]).all()
        assert set(truth.experiments["charger_format"]) >= {"sheet", "logview"}
        assert len({f for f in truth.experiments["charger_format"] if f.startswith("icharger")}) >= 4
        pots = wh.query_df("SELECT r.path, r.lines_damaged, p.n_samples, p.n_dropped_packets, p.experiment_id,"
                           " p.n_segments FROM raw_files r JOIN pot_logs p ON p.source_sha256 = r.sha256")
        assert dict(zip(pots["path"], pots["lines_damaged"])) == truth.damaged_lines
        for _, p in pots.iterrows():
            t = truth.pot_truths[p["experiment_id"]]
            assert p["n_samples"] == t.n_good_lines and p["n_segments"] == t.n_segments
            assert p["n_dropped_packets"] == sum(d.missing for d in t.drops)
        assert wh.con.execute("SELECT count(*) FROM pot_samples").fetchone()[0] == pots["n_samples"].sum()
        assert wh.con.execute("SELECT count(*) FROM damaged_lines").fetchone()[0] == sum(truth.damaged_lines.values())
        fit = wh.query_df("SELECT * FROM passive_fits").iloc[0]
        assert fit["a_mah"] == pytest.approx(truth.passive_a_mah, rel=1e-12) and fit["n"] == 6
        assert fit["predicted_mah"] == pytest.approx(86.2, abs=1.5) and fit["pi_low"] < fit["predicted_mah"]
        before = counts(wh)
        again = ingest_paths(wh, [truth.out_dir])
        assert {f.outcome for f in again.files} == {"unchanged"} and counts(wh) == before


def test_changed_bytes_are_a_new_version_and_old_rows_stay_as_history(wh, tmp_path, protocol):
    small_plan(wh, protocol)
    sheet = write_sheet(tmp_path / "sheet.csv", [row("D01-E01"), row("D01-E02")])
    passive = passive_csv(tmp_path / "passive.csv")
    ingest_paths(wh, [sheet, passive])
    write_sheet(sheet, [row("D01-E01", 111), row("D01-E02"), row("D01-E03")])
    rep = ingest_paths(wh, [sheet])
    assert rep.new_versions == (str(sheet.resolve()),)
    versions = wh.query_df("SELECT version, status FROM raw_files WHERE kind = 'sheet' ORDER BY version")
    assert versions.to_dict("list") == {"version": [1, 2], "status": ["superseded", "current"]}
    exps = wh.query_df("SELECT experiment_id, status, charged_mah, joules_per_jump FROM experiments"
                       " ORDER BY experiment_id")
    assert list(exps["experiment_id"]) == ["D01-E01", "D01-E02", "D01-E03"]
    assert list(exps["status"]) == ["ok"] * 3 and exps["charged_mah"].iloc[0] == 111
    history = wh.query_df("SELECT experiment_id, version, status, charged_mah, superseded_at FROM experiment_versions"
                          " ORDER BY experiment_id, version")
    assert history[["experiment_id", "version", "status"]].values.tolist() == [
        ["D01-E01", 1, "superseded"], ["D01-E01", 2, "current"], ["D01-E02", 1, "current"], ["D01-E03", 1, "current"]]
    assert history["charged_mah"].iloc[0] != 111 and history["superseded_at"].iloc[0] is not pd.NaT
    assert any(c.startswith("D01-E01: charge mAh") and "-> 111" in c for c in rep.changes)
    assert any(c.startswith("1 experiment run(s) added: D01-E03") for c in rep.changes)
    pot = tmp_path / "p.pot"
    write_pot_log(pot, "D01-E01", apex_com_m=parametric_apex_com_m(1, 1), seed=1, duration_s=9.0)
    ingest_paths(wh, [pot])
    n1 = wh.con.execute("SELECT count(*) FROM pot_samples").fetchone()[0]
    write_pot_log(pot, "D01-E01", apex_com_m=parametric_apex_com_m(1, 2), seed=2, duration_s=9.0,
                  damage=PotDamage(non_ascii_lines=1))
    ingest_paths(wh, [pot])
    logs = wh.query_df("SELECT status, n_samples FROM pot_logs ORDER BY ingested_at")
    assert list(logs["status"]) == ["stale", "current"]
    assert wh.con.execute("SELECT count(*) FROM pot_samples").fetchone()[0] == n1 + logs["n_samples"].iloc[1]


def test_unknown_experiment_or_contradicting_condition_is_an_error_unless_unplanned(wh, tmp_path, protocol):
    slots = small_plan(wh, protocol)
    other = next(c.code for c in protocol.conditions() if c.code != slots["code"].iloc[0])
    for rows, needle in [([row("D01-E01"), row("D09-E09")], r"sheet.csv:3: experiment D09-E09 is not in the plan"),
                         ([row("D01-E01", code=other)], r"sheet.csv:2: D01-E01: code .* contradicts the plan")]:
        sheet = write_sheet(tmp_path / "sheet.csv", rows)
        with pytest.raises(HopstudyError, match=needle):
            ingest_paths(wh, [sheet])
        assert sum(counts(wh).values()) == 0
    sheet = write_sheet(tmp_path / "sheet.csv", [row("D01-E01", code=slots["code"].iloc[0]),
                                                 row("D09-E09", notes="unplanned: spare battery test", code=other),
                                                 row("D01-E02", notes="unplanned: wrong foot", code=other)])
    rep = ingest_paths(wh, [sheet])
    assert rep.unplanned_runs == ("D09-E09", "D01-E02")
    pva = plan_vs_actual(wh).set_index(["experiment_id", "status"])
    assert ("D01-E02", "missing") in pva.index and ("D09-E09", "unplanned") in pva.index
    got = wh.query_df("SELECT experiment_id, unplanned, condition_id, status FROM experiments ORDER BY line_no")
    assert list(got["unplanned"]) == [False, True, True] and got["condition_id"].iloc[1].endswith(other)
    assert set(got["status"]) == {"missing_passive"}


def test_plan_vs_actual_shows_missing_repeated_and_reordered(wh, tmp_path, protocol):
    small_plan(wh, protocol)
    write_sheet(tmp_path / "sheet.csv", [row("D01-E02"), row("D01-E01"), row("D01-E01"), row("D02-E01"),
                                         row("D02-E02")])
    ingest_paths(wh, [tmp_path / "sheet.csv"])
    status = plan_vs_actual(wh).set_index("experiment_id")["status"].to_dict()
    assert status == {"D01-E01": "repeated", "D01-E02": "reordered", "D01-E03": "missing", "D02-E01": "ran",
                      "D02-E02": "ran", "D02-E03": "missing"}
    runs = wh.query_df("SELECT run FROM experiments WHERE experiment_id = 'D01-E01' ORDER BY line_no")
    assert list(runs["run"]) == [1, 2]


@pytest.mark.parametrize("change,needle", [
    (lambda r: r.update(starts=0), r"sheet.csv:3: starts must be at least 1, got 0"),
    (lambda r: r.update(date="March 1"), r"sheet.csv:3: date 'March 1' is not an ISO date"),
    (lambda r: r.update(jumps="many"), r"sheet.csv:3: jumps 'many' is not a whole number"),
    (lambda r: r.update(charger_log="nowhere.txt"), r"sheet.csv:3: charger_log 'nowhere.txt': no such file \(/.*/nowhere.txt\)$"),
    (lambda r: r.update(pot_log="pot/D01-E02.log"), r"sheet.csv:3: pot_log 'pot/D01-E02.log': no such file \(/.*/pot/D01-E02.log\)$"),
])
def test_bad_input_is_one_line_error_naming_file_line_reason_and_writes_nothing(wh, tmp_path, protocol, change,
                                                                                needle):
    small_plan(wh, protocol)
    bad = row("D01-E02")
    change(bad)
    sheet = write_sheet(tmp_path / "sheet.csv", [row("D01-E01"), bad])
    with pytest.raises(HopstudyError, match=needle) as err:
        ingest_paths(wh, [sheet])
    assert "\n" not in str(err.value) and sum(counts(wh).values()) == 0


def test_discharge_only_log_is_refused_for_an_experiments_charge_naming_the_file(wh, tmp_path, protocol):
    small_plan(wh, protocol)
    name = "code-lever__LiPo[Storage_965_CH2].txt"
    shutil.copy(fixture_path("charger", "real", name), tmp_path / name)
    sheet = write_sheet(tmp_path / "sheet.csv", [row("D01-E01", mah="", charger_log=name)])
    with pytest.raises(HopstudyError, match=r"Storage_965_CH2\].txt: charger log has no charge phase"):
        ingest_paths(wh, [sheet])
    assert sum(counts(wh).values()) == 0
    ingest_paths(wh, [tmp_path / name])
    assert wh.con.execute("SELECT charge_status, charged_mah FROM charges").fetchone() == ("no_charge_phase", None)


def test_passive_fit_below_the_r_squared_floor_is_refused(wh, tmp_path, protocol):
    small_plan(wh, protocol)
    path = tmp_path / "passive.csv"
    path.write_text("date,duration_min,charged_mah\n2021-02-26,20,130\n2021-02-26,30,60\n2021-02-26,60,140\n")
    with pytest.raises(HopstudyError, match=r"passive.csv: passive-draw fit R\^2 = 0\.\d+ is below"):
        ingest_paths(wh, [path])
    assert sum(counts(wh).values()) == 0


def _big_logs(tmp_path: Path, n: int) -> list[Path]:
    out = []
    for i in range(n):
        p = tmp_path / f"big{i}.pot"
        write_pot_log(p, f"D01-E0{i + 1}", apex_com_m=parametric_apex_com_m(25, i), seed=i, duration_s=720.0)
        out.append(p)
    return out


CHILD = textwrap.dedent("""
    import sys
    from hopstudy.ingest_stage import ingest_paths
    from hopstudy.store.db import Warehouse
    wh = Warehouse.open(sys.argv[1])
    print("ready", flush=True)
    for path in sys.argv[2:]:
        ingest_paths(wh, [path])
        print("file", flush=True)
    print("done", flush=True)
""")


def test_sigkill_mid_ingest_leaves_no_partial_rows_and_the_next_ingest_succeeds(tmp_path):
    n_logs = 5
    logs = _big_logs(tmp_path, n_logs)
    db = tmp_path / "w.duckdb"
    Warehouse.open(db).close()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(db), *map(str, logs)], stdout=subprocess.PIPE,
                             env=env, text=True)
    assert child.stdout.readline().strip() == "ready"
    assert child.stdout.readline().strip() == "file"
    time.sleep(0.08)
    os.kill(child.pid, signal.SIGKILL)
    child.wait()
    with Warehouse.open(db) as wh:
        files = wh.con.execute("SELECT count(*) FROM raw_files").fetchone()[0]
        per_log = wh.query_df("SELECT source_sha256, count(*) AS n FROM pot_samples GROUP BY 1")
        logs_rows = wh.query_df("SELECT source_sha256, n_samples FROM pot_logs")
        assert 1 <= files < n_logs and len(logs_rows) == files == len(per_log)
        assert dict(zip(per_log["source_sha256"], per_log["n"])) == dict(zip(logs_rows["source_sha256"],
                                                                             logs_rows["n_samples"]))
        rep = ingest_paths(wh, logs)
        assert len(rep.ingested) == n_logs - files
        assert wh.con.execute("SELECT count(*) FROM pot_logs").fetchone()[0] == n_logs
        assert wh.con.execute("SELECT count(*) FROM pot_samples").fetchone()[0] == n_logs * 720000


def test_second_process_waits_briefly_then_says_busy(tmp_path):
    db = tmp_path / "w.duckdb"
    Warehouse.open(db).close()
    holder = subprocess.Popen(
        [sys.executable, "-c", ("import sys, time; from hopstudy.store.db import Warehouse;"
         " w = Warehouse.open(sys.argv[1]); print('held', flush=True); time.sleep(30)"), str(db)],
        stdout=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        assert holder.stdout.readline().strip() == "held"
        t0 = time.monotonic()
        with pytest.raises(WarehouseBusy, match="busy"):
            Warehouse.open(db, wait_s=0.6)
        assert time.monotonic() - t0 >= 0.6
        (tmp_path / "p.csv").write_text("date,duration_min,charged_mah\n2021-01-01,20,130\n")
        res = run_cli("ingest", str(tmp_path / "p.csv"), "--warehouse", str(db), cwd=tmp_path)
        assert res.returncode == 1 and "busy" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    finally:
        holder.kill()
        holder.wait()


def test_cli_ingests_and_reports_errors_in_one_line(tmp_path, protocol):
    db = tmp_path / "w.duckdb"
    with Warehouse.open(db) as wh:
        small_plan(wh, protocol)
    sheet = write_sheet(tmp_path / "sheet.csv", [row("D01-E01"), row("D01-E02", starts="x")])
    res = run_cli("ingest", str(sheet), "--warehouse", str(db), cwd=tmp_path)
    assert res.returncode == 1 and res.stderr.strip() == f"error: {sheet.resolve()}:3: starts 'x' is not a whole number"
    assert f"refused     {sheet}" in res.stdout.splitlines() and "summary: 0 refused" not in res.stdout
    write_sheet(sheet, [row("D01-E01")])
    passive_csv(tmp_path / "passive.csv")
    res = run_cli("ingest", str(tmp_path), "--warehouse", str(db), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "ingested    sheet" in res.stdout and "planned but not run: 5" in res.stdout


def test_real_charge_log_far_from_storage_voltage_is_flagged_and_excluded_until_accepted(wh, tmp_path, protocol):
    small_plan(wh, protocol)
    name = "dataexplorer__406Duo_4S_1500_A[Charge_0_CH1].txt"
    shutil.copy(fixture_path("charger", "real", name), tmp_path / name)
    sheet = write_sheet(tmp_path / "sheet.csv", [row("D01-E01", mah="", charger_log=name), row("D01-E02", mah=40)])
    rep = ingest_paths(wh, [sheet, passive_csv(tmp_path / "passive.csv")])
    assert rep.warnings == ()
    assert [(f.path, f.reason, f.counter_mah, f.decision) for f in rep.flagged_charges] == [
        (str((tmp_path / name).resolve()), "charge ended at 16.763 V, far from the 15.4 V storage voltage", 1117,
         "pending")]
    got = wh.query_df("SELECT charged_mah, status, note, charger_sha256 FROM experiments ORDER BY line_no")
    assert got["charged_mah"].tolist() == [1117, 40]
    assert got["status"].tolist() == ["excluded_flagged_charge", "excluded_nonpositive_charge"]
    assert got["note"].iloc[0].startswith("charge flagged: charge ended at 16.763 V")
    assert got["note"].iloc[1].startswith("corrected charge -46.2") and pd.isna(got["charger_sha256"].iloc[1])


def _folder_of_logs(folder: Path, n: int) -> list[Path]:
    folder.mkdir()
    logs = [folder / f"D01-E{i + 1:02d}.pot" for i in range(n)]
    for i, log in enumerate(logs):
        write_pot_log(log, log.stem, apex_com_m=parametric_apex_com_m(5, 1), seed=i, duration_s=45.0)
    return logs


def test_a_bad_log_among_a_group_of_logs_is_refused_alone_and_the_others_are_stored_whole(tmp_path):
    """Logs stored a group per transaction: one the ingest refuses (its experiment already has another
    pot log) rolls its group back, and the group's files are then stored one by one as before."""
    logs = _folder_of_logs(tmp_path / "raw", 11)
    clash = tmp_path / "elsewhere" / "D01-E03.pot"
    clash.parent.mkdir()
    write_pot_log(clash, "D01-E03", apex_com_m=parametric_apex_com_m(5, 1), seed=99, duration_s=45.0)
    with Warehouse.open(tmp_path / "w.duckdb") as wh:
        ingest_paths(wh, [clash])
        rep = ingest_paths(wh, [tmp_path / "raw"], keep_going=True)
        assert [r.path for r in rep.refused] == [str(logs[2].resolve())]
        assert "already has pot log" in rep.refused[0].reasons[0]
        stored = {str(p.resolve()) for i, p in enumerate(logs) if i != 2}
        assert set(rep.ingested) == stored
        per_log = dict(wh.con.execute("SELECT path, count(*) FROM pot_logs p JOIN pot_samples s"
                                      " ON s.source_sha256 = p.source_sha256 GROUP BY 1").fetchall())
        n_samples = dict(wh.con.execute("SELECT path, n_samples FROM pot_logs").fetchall())
        assert per_log == n_samples and set(per_log) == stored | {str(clash.resolve())}
        keys = [r[0] for r in wh.con.execute("SELECT pot_log_key FROM pot_log_keys ORDER BY 1").fetchall()]
        assert keys == list(range(1, 12))


def test_without_keep_going_the_logs_before_a_bad_one_in_its_group_stay_stored(tmp_path):
    logs = _folder_of_logs(tmp_path / "raw", 5)
    logs[3].write_bytes(logs[3].read_bytes().replace(b"# rate_hz: 1000", b"# rate_hz: fast"))
    with Warehouse.open(tmp_path / "w.duckdb") as wh:
        with pytest.raises(HopstudyError, match=r"D01-E04\.pot:\d+: header rate_hz"):
            ingest_paths(wh, [tmp_path / "raw"])
        assert sorted(r[0] for r in wh.con.execute("SELECT path FROM raw_files").fetchall()) == [
            str(p.resolve()) for p in logs[:3]]
        assert wh.con.execute("SELECT count(*) FROM pot_samples").fetchone()[0] == sum(
            wh.con.execute("SELECT n_samples FROM pot_logs").fetchnumpy()["n_samples"])


def test_a_group_looks_up_the_logs_stored_before_it_in_the_same_group(tmp_path):
    """Rows of a group's new files are written at the group's end; a file that must look up what the
    warehouse holds (the same bytes under a second path, a second pot log of one experiment) sees the
    files before it in its group as stored."""
    logs = _folder_of_logs(tmp_path / "raw", 4)
    copy = tmp_path / "raw" / "z" / "D01-E01.pot"
    copy.parent.mkdir()
    copy.write_bytes(logs[0].read_bytes())
    with Warehouse.open(tmp_path / "w.duckdb") as wh:
        rep = ingest_paths(wh, [tmp_path / "raw"])
        assert rep.ingested == tuple(str(p.resolve()) for p in logs + [copy])
        rows = wh.con.execute("SELECT path, version, status FROM raw_files ORDER BY raw_file_id").fetchall()
        assert rows == [(str(p.resolve()), 1, "current") for p in logs + [copy]]
        assert wh.con.execute("SELECT count(*), count(DISTINCT source_sha256) FROM pot_logs").fetchone() == (4, 4)
        assert wh.con.execute("SELECT count(*) FROM pot_samples").fetchone()[0] == sum(
            wh.con.execute("SELECT n_samples FROM pot_logs").fetchnumpy()["n_samples"])
    other = tmp_path / "raw" / "y" / "D01-E02.pot"
    other.parent.mkdir()
    write_pot_log(other, "D01-E02", apex_com_m=parametric_apex_com_m(5, 1), seed=99, duration_s=45.0)
    with Warehouse.open(tmp_path / "w2.duckdb") as wh:
        rep = ingest_paths(wh, [tmp_path / "raw"], keep_going=True)
        assert [r.path for r in rep.refused] == [str(other.resolve())]
        assert rep.refused[0].reasons[0] == (
            f"{other.resolve()}: experiment D01-E02 already has pot log {logs[1].resolve()}; to replace it, put the"
            f" new bytes at {logs[1].resolve()} and ingest that (a new version); another study's log belongs in"
            " that study's own warehouse")
        assert set(rep.ingested) == {str(p.resolve()) for p in logs + [copy]}
