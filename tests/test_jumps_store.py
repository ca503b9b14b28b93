"""The jumps stage's reads from a real warehouse: samples straight from the stored rows must be the
`pot_samples` view's, bit for bit, and a whole stage run must store what a second run stores."""

from __future__ import annotations

import numpy as np
import pytest

from hopstudy.ingest_stage import ingest_paths
from hopstudy.jumps import segment_all
from hopstudy.store import jumps_sql
from hopstudy.store.db import Warehouse
from hopstudy.synth.potlog import PotDamage, parametric_apex_com_m, write_pot_log


@pytest.fixture(scope="module")
def warehouse(tmp_path_factory):
    root = tmp_path_factory.mktemp("jumps_store")
    apex = parametric_apex_com_m(6, 4)
    clean = write_pot_log(root / "E1.log", "E1", apex_com_m=apex, seed=4, duration_s=60)
    between = (clean.jumps[2].t_catch_s + clean.jumps[3].t_release_s) / 2 - 1.0
    write_pot_log(root / "E2.log", "E2", apex_com_m=apex, seed=5, duration_s=60,
                  damage=PotDamage(reboot_at_s=between, reboot_gap_s=0.7, drops_in_jumps=(1,), drops_outside=2,
                                   non_numeric_lines=2))
    wh = Warehouse.open(root / "wh.duckdb")
    ingest_paths(wh, [root / "E1.log", root / "E2.log"], kind="pot")
    yield wh
    wh.close()


def _view(wh, sha: str) -> dict[str, np.ndarray]:
    found = wh.con.execute("SELECT t_s, com_m, segment, t_ms, counts, line_no, com_m - height_m AS offset_m"
                           " FROM pot_samples WHERE source_sha256 = ? ORDER BY segment, t_s", [sha]).fetchnumpy()
    return {k: np.asarray(v) for k, v in found.items()}


def test_samples_read_from_the_stored_rows_are_the_views_bit_for_bit(warehouse):
    shas = list(jumps_sql.current_pot_logs(warehouse).source_sha256)
    read = {sha: (trace, offset) for sha, trace, offset in jumps_sql.pot_traces(warehouse, shas)}
    assert len(read) == 2
    segments = set()
    for sha in shas:
        view, (trace, offset) = _view(warehouse, sha), read[sha]
        for name in ("t_s", "com_m", "segment", "t_ms", "counts", "line_no"):
            assert trace[name].tobytes() == view[name].tobytes(), name
        assert offset == view["offset_m"][0]
        single = jumps_sql.pot_trace(warehouse, sha)
        assert all(single[k].tobytes() == trace[k].tobytes() for k in trace)
        segments |= set(trace["segment"].tolist())
        t_from, t_to = float(trace["t_s"][1000]), float(trace["t_s"][3000])
        window = jumps_sql.pot_trace(warehouse, sha, t_from, t_to)
        assert window["t_s"][0] == t_from and window["t_s"][-1] == t_to and window["t_s"].size == 2001
    assert segments == {0, 1}


def test_gaps_of_every_log_in_one_read_with_empty_arrays_for_a_log_without(warehouse):
    logs = jumps_sql.current_pot_logs(warehouse)
    by_id = dict(zip(logs.experiment_id, logs.source_sha256))
    gaps = jumps_sql.pot_gaps(warehouse, [by_id["E1"], by_id["E2"], "0" * 64])
    assert gaps[by_id["E1"]]["t_before_s"].size == 0 and gaps["0" * 64]["t_after_s"].size == 0
    damaged = gaps[by_id["E2"]]
    assert damaged["t_before_s"].size >= 3
    assert np.all(np.diff(damaged["t_before_s"]) > 0) and np.all(damaged["t_after_s"] > damaged["t_before_s"])


def test_a_second_run_of_the_stage_stores_the_same_detections(warehouse):
    first = segment_all(warehouse, everything=True)
    columns = [c for c in warehouse.columns("jump_detections") if c != "detected_at"]
    select = f"SELECT {', '.join(columns)} FROM jump_detections ORDER BY source_sha256, jump_index"
    stored = warehouse.con.execute(select).fetchall()
    again = segment_all(warehouse, everything=True)
    assert warehouse.con.execute(select).fetchall() == stored
    assert (first.n_logs, first.n_jumps, again.n_jumps) == (2, 12, 12)
    assert first.experiments.jumps.tolist() == [6, 6]
    flags = dict(warehouse.con.execute("SELECT experiment_id, string_agg(DISTINCT auto_flags, ';' ORDER BY auto_flags)"
                                       " FROM jump_detections GROUP BY 1").fetchall())
    assert flags["E1"] == "jump_count"  # 6 jumps where the paper's 25 are expected
    assert "dropped_packets,jump_count" in flags["E2"].split(";")
    kept = segment_all(warehouse)
    assert kept.n_kept == 2 and kept.n_jumps == 12 and kept.n_flagged == first.n_flagged
