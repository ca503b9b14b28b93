"""`hopstudy review` through the real CLI on a real study: repeated --accept, whole experiments,
--reset with the history kept, the listings, unknown ids with suggestions, and the sheet's jump
count deciding `jump_count`."""

from __future__ import annotations

import json
import shutil

import pytest
from conftest import run_cli
from review_cli_support import build_review_study
from test_review_page_support import query


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    return build_review_study(tmp_path_factory.mktemp("review_cli"))


@pytest.fixture
def study(built, tmp_path):
    path = tmp_path / "wh.duckdb"
    shutil.copyfile(built.path, path)
    return built, path


def review(path, *args):
    return run_cli("review", "--warehouse", str(path), *args)


def decisions(path) -> dict[str, str]:
    return dict(query(path, "SELECT jump_id, decision FROM jumps"))


def listed(path, *args) -> list[dict]:
    r = review(path, *args, "--format", "json")
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_repeated_accept_accepts_every_jump_named(study):
    s, path = study
    full = s.experiments[0]
    r = review(path, "--accept", f"{full}/1", "--accept", f"{full}/3", "--accept", f"{full}/4", "--by", "ana")
    assert r.returncode == 0, r.stderr
    assert "3 jumps accepted by ana" in r.stdout
    got = decisions(path)
    assert [got[f"{full}/{i}"] for i in range(1, 6)] == ["accepted", "pending", "accepted", "accepted", "pending"]


def test_whole_experiment_accept_and_reject_in_one_transaction(study):
    s, path = study
    full, counted, uncounted = s.experiments
    r = review(path, "--accept", uncounted, "--reject", counted, "--reason", "rail not vertical", "--by", "ana")
    assert r.returncode == 0, r.stderr
    assert f"{uncounted}: 4 jumps accepted" in r.stdout and f"{counted}: 4 jumps rejected" in r.stdout
    rows = query(path, "SELECT experiment_id, decision, decided_by, count(*), count(DISTINCT decided_at) FROM jumps"
                       " GROUP BY ALL ORDER BY 1")
    assert rows == [(full, "pending", None, 5, 0), (counted, "rejected", "ana", 4, 1),
                    (uncounted, "accepted", "ana", 4, 1)]
    # A rejection without a reason writes nothing, not even the accept named beside it.
    r = review(path, "--accept", f"{full}/1", "--reject", f"{full}/2", "--by", "ana")
    assert r.returncode == 1 and "needs a reason" in r.stderr
    assert decisions(path)[f"{full}/1"] == "pending"


def test_unknown_ids_are_refused_with_suggestions_and_nothing_written(study):
    s, path = study
    full = s.experiments[0]
    typo = full.replace("-E0", "-E")  # D01-E01 -> D01-E1
    r = review(path, "--accept", f"{full}/1", "--accept", typo, "--accept", f"{full}/9", "--accept", "X99", "--by", "ana")
    assert r.returncode == 1
    line = r.stderr.strip()
    assert len(line.splitlines()) == 1
    assert f"{typo} (did you mean {full}?)" in line
    assert f"{full}/9 ({full} has jumps 1-5)" in line
    assert "X99" in line
    assert set(decisions(path).values()) == {"pending"}
    r = review(path, "--accept", f"{full}/2", "--reject", f"{full}/2", "--reason", "x")
    assert r.returncode == 1 and f"{full}/2: named with both --accept and --reject" in r.stderr


def test_reset_goes_back_to_pending_and_keeps_the_history(study):
    s, path = study
    full = s.experiments[0]
    jump = s.dropped_jump_id
    assert review(path, "--reject", jump, "--reason", "drop in flight", "--by", "ana").returncode == 0
    assert review(path, "--accept", full, "--by", "ben").returncode == 0
    assert {decisions(path)[f"{full}/{i}"] for i in range(1, 6)} == {"accepted"}
    r = review(path, "--reset", jump, "--reason", "look again at the drop", "--by", "cy")
    assert r.returncode == 0, r.stderr
    assert f"{jump}: 1 jump back to pending" in r.stdout
    assert decisions(path)[jump] == "pending"
    history = listed(path, "--history", jump)
    assert [(h["decision"], h["decided_by"], h["reason"]) for h in history] == [
        ("rejected", "ana", "drop in flight"), ("accepted", "ben", None), ("reset", "cy", "look again at the drop")]
    # Resetting the whole experiment: the other four go back, the already pending one is counted.
    r = review(path, "--reset", full, "--by", "cy")
    assert r.returncode == 0 and "4 jumps back to pending" in r.stdout and "1 already pending" in r.stdout
    assert query(path, "SELECT count(*) FROM review_decisions WHERE jump_id LIKE ?", [f"{full}/%"]) == [(1 + 5 + 1 + 4,)]
    # A decision after a reset is in force again.
    assert review(path, "--accept", jump, "--by", "cy").returncode == 0
    assert decisions(path)[jump] == "accepted"


def test_listings_pending_flagged_decided_and_one_experiment(study):
    s, path = study
    full, counted, uncounted = s.experiments
    assert review(path, "--accept", uncounted, "--accept", f"{full}/1", "--by", "ana").returncode == 0
    flagged = listed(path, "--flagged")
    assert [r["jump_id"] for r in flagged] == [s.dropped_jump_id] + [f"{uncounted}/{i}" for i in range(1, 5)]
    assert [r["jump_id"] for r in listed(path, "--flagged", "--pending")] == [s.dropped_jump_id]
    pending = listed(path, "--pending")
    assert len(pending) == 13 - 5 and all(r["decision"] == "pending" for r in pending)
    assert {r["jump_id"] for r in listed(path, "--decided")} == {f"{full}/1"} | {f"{uncounted}/{i}" for i in range(1, 5)}
    assert [r["jump_id"] for r in listed(path, "--experiment", counted)] == [f"{counted}/{i}" for i in range(1, 5)]
    assert [r["jump_id"] for r in listed(path, "--experiment", full, "--pending")] == [f"{full}/{i}" for i in range(2, 6)]
    r = review(path, "--experiment", counted.replace("-E", "-E0"))
    assert r.returncode == 1 and f"(did you mean {counted}?)" in r.stderr
    r = review(path, "--pending", "--format", "yaml")
    assert r.returncode == 1 and "--format yaml: not supported" in r.stderr
    table = review(path, "--flagged")
    assert table.returncode == 0 and "5 jumps, 1 pending" in table.stdout


def test_jump_count_follows_the_sheet_when_it_gives_the_count(study):
    s, path = study
    full, counted, uncounted = s.experiments
    rows = dict(query(path, "SELECT experiment_id, jumps FROM experiments_raw WHERE status = 'current'"
                            " AND experiment_id IN (?, ?, ?)", [full, counted, uncounted]))
    assert rows == {full: 5, counted: 4, uncounted: 5}
    flags = dict(query(path, "SELECT jump_id, auto_flags FROM jumps"))
    assert [flags[f"{counted}/{i}"] for i in range(1, 5)] == [""] * 4  # 4 jumps, the sheet says 4
    assert [flags[f"{uncounted}/{i}"] for i in range(1, 5)] == ["jump_count"] * 4  # 4 jumps, the sheet says 5
    assert flags[s.dropped_jump_id] == "dropped_packets"
    assert query(path, "SELECT DISTINCT expected_jumps FROM jump_detections WHERE experiment_id = ?", [counted]) == [(4,)]
