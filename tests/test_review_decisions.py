"""Review decisions: pending by default, kept across re-ingest of identical bytes, back to pending
when the judged samples change, with the history kept."""

from __future__ import annotations

import shutil

import pytest
from conftest import PROTOCOL_PATH, run_cli
from test_jumps_support import load_into_warehouse

from hopstudy.errors import HopstudyError
from hopstudy.jumps import segment_all
from hopstudy.protocol import load_protocol
from hopstudy.review import (
    accept,
    accept_unflagged,
    decision_history,
    jump_trace,
    reject,
    review_progress,
    review_queue,
)
from hopstudy.store.db import Warehouse
from hopstudy.synth.potlog import PotDamage, parametric_apex_com_m, write_pot_log

N_JUMPS = 5


@pytest.fixture(scope="module")
def source_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("pot") / "D01-E01.log"
    truth = write_pot_log(path, "D01-E01", apex_com_m=parametric_apex_com_m(N_JUMPS, 3), seed=3,
                          duration_s=60, damage=PotDamage(drops_in_jumps=(4,)))
    return truth


@pytest.fixture(scope="module")
def five_jump_protocol(tmp_path_factory):
    """The paper's protocol with 5 jumps per experiment (short generated logs)."""
    path = tmp_path_factory.mktemp("protocol") / "five.toml"
    path.write_text(PROTOCOL_PATH.read_text(encoding="utf-8").replace("jumps = 25", f"jumps = {N_JUMPS}", 1))
    return path


@pytest.fixture
def wh(tmp_path, source_log, five_jump_protocol):
    log = tmp_path / "raw" / "D01-E01.log"
    log.parent.mkdir()
    shutil.copy(source_log.path, log)
    w = Warehouse.open(tmp_path / "wh.duckdb")
    load_into_warehouse(w, log)
    protocol = load_protocol(five_jump_protocol)
    segment_all(w, protocol)
    yield w, log, protocol
    w.close()


def _decisions(w):
    return dict(w.con.execute("SELECT jump_id, decision FROM jumps ORDER BY jump_index").fetchall())


def test_every_jump_starts_pending_and_decisions_are_recorded(wh):
    w, _, _ = wh
    assert set(_decisions(w).values()) == {"pending"}
    d = reject(w, "D01-E01/2", by="ana", reason="hand touched the robot")
    assert (d.decision, d.decided_by, d.method) == ("rejected", "ana", "manual")
    accept(w, "D01-E01/4", by="ana", reason="drop is after the apex")  # overturns an automatic flag
    row = w.con.execute("SELECT decision, decided_by, reason, decided_at FROM jumps WHERE jump_id = 'D01-E01/2'"
                        ).fetchone()
    assert row[:3] == ("rejected", "ana", "hand touched the robot") and row[3] is not None
    queue = review_queue(w)
    assert list(queue.decision[:3]) == ["pending"] * 3 and set(queue.decision[3:]) == {"accepted", "rejected"}
    assert review_progress(w) == {"pending": 3, "accepted": 1, "rejected": 1, "total": 5}


def test_accept_unflagged_leaves_flagged_and_decided_jumps_alone(wh):
    w, _, _ = wh
    reject(w, "D01-E01/1", by="ana", reason="bad catch")
    done = accept_unflagged(w, by="ben")
    assert done.jump_ids == ("D01-E01/2", "D01-E01/3", "D01-E01/5")
    got = w.query_df("SELECT jump_id, decision, decided_by, decision_method, auto_flags FROM jumps ORDER BY 1")
    assert list(got.decision) == ["rejected", "accepted", "accepted", "pending", "accepted"]
    assert set(got.decision_method[got.decided_by == "ben"]) == {"accept_unflagged"}
    assert got.auto_flags[3] == "dropped_packets"
    assert accept_unflagged(w, by="ben").n_accepted == 0


def test_bad_requests_fail_with_one_clear_error(wh):
    w, _, _ = wh
    with pytest.raises(HopstudyError, match="no such jump"):
        accept(w, "D01-E01/99", by="ana")
    with pytest.raises(HopstudyError, match="reason"):
        reject(w, "D01-E01/1", by="ana", reason="  ")
    with pytest.raises(HopstudyError, match="name"):
        accept(w, "D01-E01/1", by="")
    assert w.con.execute("SELECT count(*) FROM review_decisions").fetchone()[0] == 0


def test_identical_bytes_keep_decisions_and_changed_samples_return_to_pending(wh, tmp_path):
    w, log, protocol = wh
    accept(w, "D01-E01/1", by="ana")
    reject(w, "D01-E01/2", by="ana", reason="wobble")
    accept(w, "D01-E01/3", by="ana")
    before = w.query_df("SELECT jump_id, signal_sha256 FROM jumps ORDER BY jump_index")
    assert load_into_warehouse(w, log) == "unchanged"
    report = segment_all(w, protocol)
    assert report.n_stale_marked == 0
    assert _decisions(w) == {"D01-E01/1": "accepted", "D01-E01/2": "rejected", "D01-E01/3": "accepted",
                             "D01-E01/4": "pending", "D01-E01/5": "pending"}
    # New bytes under the same name: one sample inside jump 2's window changes by one count.
    j2 = w.con.execute("SELECT t_apex_s FROM jumps WHERE jump_id = 'D01-E01/2'").fetchone()[0]
    lines = log.read_bytes().split(b"\n")
    target = next(i for i, line in enumerate(lines[8:], start=8)
                  if line and int(line.split(b",")[1]) == round(j2 * 1000) - 30)
    seq, t_ms, counts, mode = lines[target].split(b",")
    lines[target] = b",".join([seq, t_ms, str(int(counts) + 1).encode(), mode])
    log.write_bytes(b"\n".join(lines))
    assert load_into_warehouse(w, log) == "new_version"
    assert w.con.execute("SELECT count(*) FROM jump_detections WHERE stale").fetchone()[0] == N_JUMPS
    assert w.con.execute("SELECT count(*) FROM jumps").fetchone()[0] == 0
    report = segment_all(w, protocol)
    assert report.n_stale_marked == 0 and report.n_jumps == N_JUMPS
    after = w.query_df("SELECT jump_id, signal_sha256 FROM jumps ORDER BY jump_index")
    changed = [j for j, a, b in zip(after.jump_id, before.signal_sha256, after.signal_sha256) if a != b]
    assert changed == ["D01-E01/2"]
    assert _decisions(w) == {"D01-E01/1": "accepted", "D01-E01/2": "pending", "D01-E01/3": "accepted",
                             "D01-E01/4": "pending", "D01-E01/5": "pending"}
    hist = decision_history(w, "D01-E01/2")
    assert list(hist.decision) == ["rejected"] and not hist.on_current_signal.any()
    assert w.con.execute("SELECT count(*) FROM jump_detections WHERE stale").fetchone()[0] == N_JUMPS
    assert w.con.execute("SELECT count(*) FROM jumps").fetchone()[0] == N_JUMPS


def test_latest_decision_on_the_current_signal_is_the_one_in_force(wh):
    w, _, _ = wh
    reject(w, "D01-E01/3", by="ana", reason="looked odd")
    accept(w, "D01-E01/3", by="ben", reason="fine on a second look")
    assert _decisions(w)["D01-E01/3"] == "accepted"
    assert list(decision_history(w, "D01-E01/3").decided_by) == ["ana", "ben"]


def test_jump_trace_holds_the_window_events_and_apex_zoom(wh, source_log):
    w, _, _ = wh
    trace = jump_trace(w, "D01-E01/2")
    truth = source_log.jumps[1]
    t = trace["samples"]["t_s"]
    assert t[0] < truth.t_release_s and t[-1] > truth.t_catch_s
    names = [e["name"] for e in trace["events"]]
    assert names == ["release", "touchdown", "bottom", "liftoff", "apex", "catch"]
    assert trace["apex"]["apex_m"] == pytest.approx(truth.apex_com_m, abs=1e-3)
    assert len(trace["apex"]["samples"]["t_s"]) > 50 and len(trace["apex"]["fit"]["t_s"]) > 10
    assert trace["decision"] == "pending" and trace["auto_flags"] == []
    assert jump_trace(w, "D01-E01/4")["auto_flags"] == ["dropped_packets"]


def test_review_and_jumps_commands(wh, five_jump_protocol):
    w, log, _protocol = wh
    path = str(w.path)
    w.close()
    r = run_cli("jumps", "--warehouse", path)
    assert r.returncode == 0 and "5 jumps, 5 flagged" in r.stdout
    assert f"{log}: 5 jumps found, 25 expected (the sheet's count for the experiment, else the protocol's)" in r.stdout
    r = run_cli("jumps", "--protocol", str(five_jump_protocol), "--warehouse", path)
    assert r.returncode == 0, r.stderr
    assert "5 jumps, 1 flagged" in r.stdout
    r = run_cli("review", "--accept", "D01-E01/1", "--by", "ana", "--warehouse", path)
    assert r.returncode == 0 and "accepted by ana" in r.stdout
    r = run_cli("review", "--reject", "D01-E01/2", "--warehouse", path)
    assert r.returncode == 1 and r.stderr.startswith("error: D01-E01/2: a rejection needs a reason")
    r = run_cli("review", "--accept-unflagged", "--by", "ben", "--warehouse", path)
    assert "3 unflagged pending jumps accepted by ben" in r.stdout
    r = run_cli("review", "--list", "--format", "csv", "--warehouse", path)
    lines = r.stdout.strip().splitlines()
    assert lines[0].startswith("position,jump_id,decision")
    assert lines[1].startswith("1,D01-E01/4,pending,dropped_packets")
