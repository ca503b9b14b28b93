"""One current truth: a warehouse fed a sequence of corrections equals a fresh warehouse fed only the
final files (with the same review decisions), and a correction changes only what depends on it.

The property test drives sequences of lab corrections on a small generated study in the real raw
formats: a sheet cell edited, a row removed and put back, a pot log re-exported with one sample
changed, a charger log replaced, the passive calibration corrected, the same files again, files in
another order or a log ingested on its own. After each step the jumps are re-segmented and the
unflagged ones accepted, as a lab would. At the end, the public views, the current raw files and the
analysis input fingerprint must equal those of a fresh warehouse.
"""

from __future__ import annotations

import csv
import io
import shutil
from pathlib import Path

import pandas as pd
import pytest
from conftest import PROTOCOL_PATH, run_cli
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hopstudy.ingest_stage import ingest_paths
from hopstudy.jumps import segment_all
from hopstudy.protocol import load_protocol
from hopstudy.review import decisions
from hopstudy.store.db import Warehouse
from hopstudy.store.plan_sql import save_plan, save_protocol
from hopstudy.store.stats_sql import input_hash
from hopstudy.synth.charger import write_icharger, write_logview_csv
from hopstudy.synth.study import write_study

PROTOCOL = load_protocol(PROTOCOL_PATH)
N_EXPERIMENTS = 4
# Columns that record when or in which order something happened, not what the data are.
_HAPPENED = {"ingested_at", "decided_at", "detected_at", "superseded_at", "passive_fit_id", "fit_id",
             "raw_file_id", "version", "decision_id"}


def _slots() -> pd.DataFrame:
    conds = PROTOCOL.conditions()
    picks = [0, 1, 6, 12]
    rows = []
    for n, c in enumerate(conds[i] for i in picks):
        day, slot = n // 2 + 1, n % 2 + 1
        rows.append({"plan_id": "P-truth", "experiment_id": f"D{day:02d}-E{slot:02d}", "day": day, "slot": slot,
                     "condition_id": c.condition_id, "code": c.code, "foot_radius_m": c.foot_radius_m,
                     "extension_gain": c.extension_gain, "controller": c.controller, "ad_gain": c.ad_gain,
                     "seed": 0, "day_order": "random", "block": None})
    return pd.DataFrame(rows)


def _new_warehouse(path: Path) -> Warehouse:
    wh = Warehouse.open(path)
    save_protocol(wh, PROTOCOL)
    save_plan(wh, {"plan_id": "P-truth", "protocol_id": PROTOCOL.protocol_id, "days": 2, "per_day": 2,
                   "order_choice": "random", "seed": 0, "min_per_condition": 1, "plan_sha256": "x"}, _slots())
    return wh


@pytest.fixture(scope="module")
def base_study(tmp_path_factory) -> dict:
    """The generated study's files (relative path -> bytes) at a fixed folder, and a warehouse that has
    ingested, segmented and reviewed them once (each example starts from a copy of both)."""
    gen = tmp_path_factory.mktemp("truth-gen")
    write_study(gen, _slots(), PROTOCOL, seed=5, pot_duration_s=9.0, pot_jumps=1, pot_every=1, damage_every=2,
                charger_share=0.6, logview_share=0.4)
    files = {str(p.relative_to(gen)): p.read_bytes() for p in sorted(gen.rglob("*")) if p.is_file()}
    home = tmp_path_factory.mktemp("truth-lab")
    lab = Lab(home / "raw", files)
    wh = _new_warehouse(home / "base.duckdb")
    ingest_paths(wh, [lab.root], protocol=PROTOCOL)
    _decide(wh)
    first = wh.query_df("SELECT jump_id FROM jumps ORDER BY jump_id LIMIT 1")["jump_id"].iloc[0]
    decisions.reject(wh, first, "lab", "caught before the apex")
    wh.close()
    return {"files": files, "home": home, "warehouse": home / "base.duckdb"}


class Lab:
    """The study folder as the lab edits it."""

    def __init__(self, root: Path, files: dict[str, bytes]):
        self.root = root
        if root.exists():
            shutil.rmtree(root)
        for rel, data in files.items():
            (root / rel).parent.mkdir(parents=True, exist_ok=True)
            (root / rel).write_bytes(data)
        self.base_rows = self._rows()
        self.removed: set[str] = set()

    @property
    def sheet(self) -> Path:
        return self.root / "sheet.csv"

    @property
    def passive(self) -> Path:
        return self.root / "passive.csv"

    def _rows(self) -> list[dict]:
        return list(csv.DictReader(io.StringIO(self.sheet.read_text(encoding="utf-8"))))

    def _write_rows(self, rows: list[dict]) -> None:
        buf = io.StringIO()
        w = csv.DictWriter(buf, list(self.base_rows[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
        self.sheet.write_text(buf.getvalue(), encoding="utf-8")

    def present(self) -> list[dict]:
        return self._rows()

    def edit_row(self, i: int, **cells) -> dict:
        rows = self._rows()
        row = rows[i % len(rows)]
        row.update({k: str(v) for k, v in cells.items()})
        self._write_rows(rows)
        return row

    def remove(self, i: int) -> None:
        rows = self._rows()
        if len(rows) > 2:
            self.removed.add(rows.pop(i % len(rows))["experiment_id"])
            self._write_rows(rows)

    def restore(self) -> None:
        if not self.removed:
            return
        exp = min(self.removed)
        self.removed.discard(exp)
        rows = self._rows() + [r for r in self.base_rows if r["experiment_id"] == exp]
        order = [r["experiment_id"] for r in self.base_rows]
        self._write_rows(sorted(rows, key=lambda r: order.index(r["experiment_id"])))


def _apply(lab: Lab, op: tuple) -> list[Path]:
    """Make one correction; return what to ingest after it (in order)."""
    kind = op[0]
    rows = lab.present()
    row = rows[op[1] % len(rows)] if len(op) > 1 else None
    if kind == "charge":
        delta = op[2]
        if row["charged_mah"]:
            lab.edit_row(op[1], charged_mah=max(1, int(float(row["charged_mah"])) + delta))
            return [lab.sheet]
        log = lab.root / row["charger_log"]
        mah = 200 + 7 * op[1] + delta
        if log.suffix == ".csv":
            write_logview_csv(log, mah, seed=op[1] + 100 * (delta + 5))
        else:
            write_icharger(log, mah, seed=op[1] + 100 * (delta + 5))
        return [log, lab.sheet] if op[3] else [lab.sheet]
    if kind == "duration":
        lab.edit_row(op[1], duration_min="12.5" if row["duration_min"] == "12" else "12")
        return [lab.sheet]
    if kind == "notes":
        lab.edit_row(op[1], notes=f"re-read at the bench {op[2]}")
        return [lab.sheet]
    if kind == "remove":
        lab.remove(op[1])
        return [lab.sheet]
    if kind == "restore":
        lab.restore()
        return [lab.sheet]
    if kind == "pot":
        if not row["pot_log"]:
            return [lab.sheet]
        log = lab.root / row["pot_log"]
        lines = log.read_bytes().split(b"\n")
        data = [n for n, line in enumerate(lines) if line[:1].isdigit() and line.count(b",") == 3]
        n = data[(op[2] * 7919) % len(data)]
        seq, t_ms, counts, mode = lines[n].split(b",")
        lines[n] = b",".join([seq, t_ms, str(int(counts) + 1 + op[2] % 3).encode(), mode])
        log.write_bytes(b"\n".join(lines))
        return [log, lab.sheet] if op[3] else [lab.sheet]
    if kind == "passive":
        text = lab.passive.read_text(encoding="utf-8").splitlines()
        cells = text[1].split(",")
        cells[2] = f"{float(cells[2]) + op[1]:g}"
        text[1] = ",".join(cells)
        lab.passive.write_text("\n".join(text) + "\n", encoding="utf-8")
        return [lab.passive] if op[2] else [lab.sheet, lab.passive]
    if kind == "again":
        return [lab.root]
    raise AssertionError(kind)


def _decide(wh: Warehouse) -> None:
    segment_all(wh, PROTOCOL)
    decisions.accept_unflagged(wh, "lab")


def _table(wh: Warehouse, sql: str, key: list[str]) -> pd.DataFrame:
    frame = wh.query_df(sql)
    frame = frame[[c for c in frame.columns if c not in _HAPPENED]]
    return frame.sort_values(key).reset_index(drop=True)


def _truth(wh: Warehouse) -> dict[str, pd.DataFrame | str]:
    """What a user can see, less the columns that only say when or in which order."""
    return {
        "experiments": _table(wh, "SELECT * FROM experiments", ["experiment_id", "run"]),
        "jumps": _table(wh, "SELECT * FROM jumps", ["jump_id"]),
        "raw_files": _table(wh, "SELECT * FROM raw_files WHERE status = 'current'", ["path"]),
        "charges": _table(wh, "SELECT * FROM charges WHERE status = 'current'", ["path"]),
        "passive": _table(wh, "SELECT * FROM passive_fit_current", ["path"]),
        "pot_logs": _table(wh, "SELECT * FROM pot_logs WHERE status = 'current'", ["path"]),
        "input_hash": input_hash(wh),
    }


def _from_scratch(lab: Lab, path: Path, history: Warehouse) -> Warehouse:
    fresh = _new_warehouse(path)
    ingest_paths(fresh, [lab.root], protocol=PROTOCOL)
    segment_all(fresh, PROTOCOL)
    made = history.query_df("SELECT jump_id, signal_sha256, decision, reason, decided_by, decided_at, method"
                            " FROM review_decisions ORDER BY decision_id")
    for r in made.itertuples(index=False):
        fresh.con.execute("INSERT INTO review_decisions (jump_id, signal_sha256, decision, reason, decided_by,"
                          " decided_at, method) VALUES (?, ?, ?, ?, ?, ?, ?)", list(r))
    return fresh


def _assert_same(a: dict, b: dict) -> None:
    assert a["input_hash"] == b["input_hash"]
    for name, frame in a.items():
        if name != "input_hash":
            pd.testing.assert_frame_equal(frame, b[name], check_dtype=False, obj=name)


def _run_sequence(base: dict, tmp: Path, ops: list[tuple], check_each: bool = False) -> tuple[Warehouse, Warehouse]:
    """Apply the corrections one by one (comparing with a fresh warehouse after each when asked);
    returns the incremental warehouse and a fresh one made from the final files."""
    lab = Lab(base["home"] / "raw", base["files"])
    shutil.copyfile(base["warehouse"], tmp / "incremental.duckdb")
    wh = Warehouse.open(tmp / "incremental.duckdb")
    for n, op in enumerate(ops):
        for target in _apply(lab, op):
            ingest_paths(wh, [target], protocol=PROTOCOL)
        _decide(wh)
        if check_each and n < len(ops) - 1:
            fresh = _from_scratch(lab, tmp / f"fresh-{n}.duckdb", wh)
            try:
                _assert_same(_truth(wh), _truth(fresh))
            except AssertionError as exc:
                raise AssertionError(f"after step {n} {op}: {exc}") from exc
            finally:
                fresh.close()
    return wh, _from_scratch(lab, tmp / "fresh.duckdb", wh)


_row = st.integers(0, N_EXPERIMENTS - 1)
OPS = st.one_of(
    st.tuples(st.just("charge"), _row, st.integers(-4, 4).filter(bool), st.booleans()),
    st.tuples(st.just("duration"), _row),
    st.tuples(st.just("notes"), _row, st.integers(0, 3)),
    st.tuples(st.just("remove"), _row),
    st.tuples(st.just("restore")),
    st.tuples(st.just("pot"), _row, st.integers(0, 10_000), st.booleans()),
    st.tuples(st.just("passive"), st.integers(-3, 3).filter(bool), st.booleans()),
    st.tuples(st.just("again")),
)


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                 HealthCheck.too_slow])
@given(ops=st.lists(OPS, min_size=1, max_size=3))
def test_incremental_equals_from_scratch(base_study, tmp_path_factory, ops):
    tmp = tmp_path_factory.mktemp("seq")
    wh, fresh = _run_sequence(base_study, tmp, ops)
    try:
        _assert_same(_truth(wh), _truth(fresh))
        n, distinct = wh.con.execute("SELECT count(*), count(DISTINCT experiment_id) FROM experiments").fetchone()
        assert n == distinct
    finally:
        wh.close()
        fresh.close()
        shutil.rmtree(tmp, ignore_errors=True)  # one example's warehouses: the failing ops are in the report


LONG = [("charge", 0, 2, False), ("pot", 1, 17, True), ("remove", 2), ("passive", 1, True), ("again",),
        ("charge", 3, -1, True), ("duration", 1), ("restore",), ("pot", 3, 3, False), ("notes", 0, 1),
        ("charge", 0, -2, False), ("pot", 1, 17, False), ("passive", -1, False), ("remove", 3), ("again",),
        ("restore",), ("charge", 2, 3, True), ("duration", 1), ("pot", 0, 999, True), ("charge", 1, 1, True),
        ("remove", 0), ("remove", 0), ("restore",), ("pot", 2, 44, True), ("again",), ("charge", 2, -3, False)]


@pytest.mark.slow
def test_a_long_sequence_of_corrections_equals_from_scratch(base_study, tmp_path):
    wh, fresh = _run_sequence(base_study, tmp_path, LONG, check_each=True)
    try:
        _assert_same(_truth(wh), _truth(fresh))
    finally:
        wh.close()
        fresh.close()


# -- the regression that started it: one sheet cell corrected, through the real CLI ----------------

def _pilot_protocol(path: Path) -> Path:
    """A pilot study: both feet, one extension gain, CE and one AD gain, 3 experiments each, 4 jumps."""
    text = PROTOCOL_PATH.read_text(encoding="utf-8")
    for old, new in (("extension_gains = [400, 300]", "extension_gains = [400]"),
                     ("ad_gains = [50, 100, 150, 200, 250]", "ad_gains = [150]"),
                     ("min_experiments_per_condition = 10", "min_experiments_per_condition = 3"),
                     ("jumps = 25", "jumps = 4")):
        assert old in text
        text = text.replace(old, new)
    path.write_text(text.replace('name = "roberts-koditschek-2021"', 'name = "pilot"'), encoding="utf-8")
    return path


def _cli(*args: str, cwd: Path) -> str:
    done = run_cli(*args, cwd=cwd)
    assert done.returncode == 0, done.stderr
    return done.stdout


def _results(db: Path) -> dict[str, pd.DataFrame]:
    with Warehouse.open(db, read_only=True) as wh:
        out = {name: wh.query_df(f"SELECT * FROM {name}") for name in
               ("experiments", "jumps", "accepted_jump_counts", "heights_vs_ce", "table2_pooled", "table4_savings")}
        out["counts"] = wh.query_df("SELECT count(*) AS n, count(DISTINCT experiment_id) AS d FROM experiments")
    return out


def test_one_corrected_cell_changes_only_that_experiment_and_what_depends_on_it(tmp_path):
    protocol_path = _pilot_protocol(tmp_path / "pilot.toml")
    pilot = load_protocol(protocol_path)
    db = tmp_path / "pilot.duckdb"
    _cli("plan", str(protocol_path), "--days", "2", "--per-day", "6", "--seed", "4", "--warehouse", str(db),
         "--out", str(tmp_path / "sheets"), cwd=tmp_path)
    with Warehouse.open(db, read_only=True) as wh:
        slots = wh.query_df("SELECT s.*, c.code, c.foot_radius_m, c.extension_gain, c.controller, c.ad_gain"
                            " FROM plan_slots s JOIN conditions c USING (condition_id) ORDER BY day, slot")
    raw = tmp_path / "raw"
    write_study(raw, slots, pilot, seed=9, pot_duration_s=40.0, damage_every=0, charger_share=0.0)
    _cli("ingest", str(raw), "--warehouse", str(db), cwd=tmp_path)
    _cli("jumps", "--warehouse", str(db), cwd=tmp_path)
    _cli("review", "--accept-unflagged", "--by", "ana", "--warehouse", str(db), cwd=tmp_path)
    _cli("analyze", "--warehouse", str(db), cwd=tmp_path)
    before = _results(db)
    assert (before["experiments"]["status"] == "ok").all() and len(before["jumps"]) == 12 * 4

    sheet = raw / "sheet.csv"
    rows = list(csv.DictReader(io.StringIO(sheet.read_text(encoding="utf-8"))))
    target = rows[4]
    old_mah = int(target["charged_mah"])
    target["charged_mah"] = str(old_mah - 1)
    buf = io.StringIO()
    w = csv.DictWriter(buf, list(rows[0]), lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    sheet.write_text(buf.getvalue(), encoding="utf-8")
    said = _cli("ingest", str(sheet), "--warehouse", str(db), cwd=tmp_path)
    exp = target["experiment_id"]
    assert f"changed: {exp}: charge mAh {old_mah} -> {old_mah - 1}" in said
    assert said.count("changed:") == 1
    _cli("jumps", "--warehouse", str(db), cwd=tmp_path)
    _cli("analyze", "--warehouse", str(db), cwd=tmp_path)
    after = _results(db)

    assert before["counts"].equals(after["counts"]) and after["counts"]["n"].iloc[0] == 12
    for name in ("jumps", "accepted_jump_counts", "heights_vs_ce"):
        cols = [c for c in before[name].columns if c not in _HAPPENED | {"analysis_run_id"}]
        pd.testing.assert_frame_equal(before[name][cols], after[name][cols], obj=name)
    # only the corrected experiment's energy moved (every row now comes from the new sheet version)
    keep = [c for c in before["experiments"].columns if c not in {"source_sha256", "inputs_sha256"}]
    b = before["experiments"].set_index("experiment_id")[keep[1:]]
    a = after["experiments"].set_index("experiment_id")[keep[1:]]
    moved = sorted(e for e in b.index if not b.loc[e].equals(a.loc[e]))
    assert moved == [exp]
    assert a.at[exp, "charged_mah"] == old_mah - 1 and a.at[exp, "joules_per_jump"] < b.at[exp, "joules_per_jump"]
    # the energy tables change only in the cell that holds that experiment
    cond = slots.set_index("experiment_id").loc[exp]
    for name in ("table2_pooled", "table4_savings"):
        key = ["foot_radius_m", "extension_stiffness_n_per_m"]
        fb, fa = before[name].set_index(key), after[name].set_index(key)
        stiffness = pilot.conversions.stiffness(cond["extension_gain"])
        cell = (cond["foot_radius_m"], stiffness)
        assert not fb.loc[[cell], "mean_ce" if cond["controller"] == "CE" else "mean_ad"].equals(
            fa.loc[[cell], "mean_ce" if cond["controller"] == "CE" else "mean_ad"]), name
        others = [k for k in fb.index if k != cell]
        cols = [c for c in fb.columns if c not in {"analysis_run_id", "p_holm", "p_bh"}]
        pd.testing.assert_frame_equal(fb.loc[others, cols], fa.loc[others, cols], obj=name)
    status = _cli("status", "--warehouse", str(db), cwd=tmp_path)
    assert "history: 1 superseded version(s) of 1 corrected experiment(s)" in status


def test_a_changed_linked_log_is_a_new_version_when_the_sheet_is_ingested_again(base_study, tmp_path):
    lab = Lab(base_study["home"] / "raw", base_study["files"])
    shutil.copyfile(base_study["warehouse"], tmp_path / "w.duckdb")
    with Warehouse.open(tmp_path / "w.duckdb") as wh:
        row = next(r for r in lab.present() if r["pot_log"])
        pot = lab.root / row["pot_log"]
        data = bytearray(pot.read_bytes())
        at = data.rindex(b"\n", 0, len(data) // 2) + 1
        line_end = data.index(b"\n", at)
        seq, t_ms, counts, mode = bytes(data[at:line_end]).split(b",")
        data[at:line_end] = b",".join([seq, t_ms, str(int(counts) + 2).encode(), mode])
        pot.write_bytes(bytes(data))
        rep = ingest_paths(wh, [lab.sheet], protocol=PROTOCOL)
        outcomes = {Path(f.path).name: f.outcome for f in rep.files if f.outcome != "unchanged"}
        assert outcomes == {"sheet.csv": "relinked", pot.name: "new_version"}
        said = (f"{row['experiment_id']}: pot log replaced (run `hopstudy jumps`: only jumps whose samples changed"
                " go back to pending)")
        assert rep.changes == (said,)
        cur = wh.query_df("SELECT pot_sha256 FROM experiments WHERE experiment_id = ?", [row["experiment_id"]])
        assert cur["pot_sha256"].tolist() == [next(f.sha256 for f in rep.files if f.kind == "pot")]
        versions = wh.query_df("SELECT version, status, pot_sha256 FROM experiment_versions WHERE experiment_id = ?"
                               " ORDER BY version", [row["experiment_id"]])
        assert versions["status"].tolist() == ["superseded", "current"]
        report = segment_all(wh, PROTOCOL)
        assert report.n_logs == N_EXPERIMENTS and report.n_kept == N_EXPERIMENTS - 1
        again = ingest_paths(wh, [lab.sheet], protocol=PROTOCOL)
        assert {f.outcome for f in again.files} == {"unchanged"} and again.changes == ()


def test_a_passive_calibration_follows_its_charger_logs(tmp_path):
    wh = _new_warehouse(tmp_path / "w.duckdb")
    lines = ["date,duration_min,charged_mah,charger_log"]
    for n, minutes in enumerate((20, 24, 30, 40, 50, 60)):
        write_icharger(tmp_path / f"p{minutes}.txt", int(20 + 5.5 * minutes), seed=n)
        lines.append(f"2021-02-26,{minutes},,p{minutes}.txt")
    passive = tmp_path / "passive.csv"
    passive.write_text("\n".join(lines) + "\n", encoding="utf-8")
    ingest_paths(wh, [passive], protocol=PROTOCOL)
    first = wh.query_df("SELECT a_mah, b_mah_per_min FROM passive_fit_current")
    write_icharger(tmp_path / "p60.txt", int(20 + 5.5 * 60) + 9, seed=99)
    rep = ingest_paths(wh, [passive], protocol=PROTOCOL)
    changed = {Path(f.path).name: f.outcome for f in rep.files if f.outcome != "unchanged"}
    assert changed == {"passive.csv": "relinked", "p60.txt": "new_version"}
    second = wh.query_df("SELECT a_mah, b_mah_per_min FROM passive_fit_current")
    assert second["b_mah_per_min"].iloc[0] > first["b_mah_per_min"].iloc[0]
    write_icharger(tmp_path / "p50.txt", int(20 + 5.5 * 50) - 9, seed=98)
    rep = ingest_paths(wh, [tmp_path / "p50.txt"], protocol=PROTOCOL)
    changed = {Path(f.path).name: f.outcome for f in rep.files if f.outcome != "unchanged"}
    assert changed == {"p50.txt": "new_version", "passive.csv": "relinked"}
    fresh = _new_warehouse(tmp_path / "fresh.duckdb")
    ingest_paths(fresh, [passive], protocol=PROTOCOL)
    cols = "a_mah, b_mah_per_min, r_squared, n, predicted_mah"
    pd.testing.assert_frame_equal(wh.query_df(f"SELECT {cols} FROM passive_fit_current"),
                                  fresh.query_df(f"SELECT {cols} FROM passive_fit_current"))
    assert wh.con.execute("SELECT count(*) FROM passive_calibrations WHERE status = 'current'").fetchone()[0] == 6
    wh.close()
    fresh.close()
