"""The flag-rate measurement (benchmarks/flag_rates.py) on a few generated experiments: every
injected fault is flagged, nothing else is, and the rates table counts what it says."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pandas as pd
import pytest

from hopstudy.jumps import FLAG_ORDER

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def flag_rates():
    spec = importlib.util.spec_from_file_location("flag_rates", ROOT / "benchmarks" / "flag_rates.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["flag_rates"] = module  # its dataclasses look their module up there
    try:
        spec.loader.exec_module(module)
        yield module
    finally:
        sys.modules.pop("flag_rates", None)


@pytest.fixture(scope="module")
def measured(flag_rates, tmp_path_factory):
    return flag_rates.run(6, seed=7, workdir=tmp_path_factory.mktemp("flags"))


def test_injected_faults_are_flagged_and_nothing_else(flag_rates, measured):
    per_jump, table = measured
    scenarios = [flag_rates.scenario(i, 7) for i in range(6)]
    assert len(per_jump) == sum(s.n_jumps for s in scenarios) and per_jump.found.all()
    assert not per_jump.spurious.any()
    by_flag = table.set_index("flag")
    # The truth comes from the generator: one positive per injected fault.
    assert by_flag.at["no_catch", "positives"] == sum(len(s.damage.missed_catches) for s in scenarios) > 0
    assert by_flag.at["release_off_mark", "positives"] == sum(len(s.damage.releases_off_mark_m) for s in scenarios) > 0
    assert by_flag.at["no_apex", "positives"] == sum(
        sum(1 for x in (s.catch_after_apex_s or ()) if x < 0) for s in scenarios) > 0
    assert by_flag.at["damaged_lines", "positives"] == sum(len(s.damage.damaged_in_jumps) for s in scenarios) > 0
    assert by_flag.at["dropped_packets", "positives"] >= sum(len(s.damage.drops_in_jumps) for s in scenarios) > 0
    assert by_flag.at["jump_count", "positives"] == sum(s.n_jumps for s in scenarios if s.n_jumps != s.sheet_jumps) > 0
    assert list(by_flag.fp) == [0] * len(FLAG_ORDER) and list(by_flag.fn) == [0] * len(FLAG_ORDER)


def test_rates_count_true_and_false_positives_and_negatives(flag_rates):
    base = {f"truth_{f}": False for f in FLAG_ORDER} | {f"flag_{f}": False for f in FLAG_ORDER}
    rows = [dict(base) for _ in range(5)]
    for r in rows:
        r.update(found=True, spurious=False, apex_reached=True)
    rows[0].update(truth_no_catch=True, flag_no_catch=True)   # true positive
    rows[1].update(truth_no_catch=True)                        # false negative
    rows[2].update(flag_no_catch=True)                         # false positive
    rows[3].update(truth_no_catch=True, found=False)           # not found: a false negative
    rows[4].update(flag_no_catch=True, apex_reached=False)     # caught before the apex: left out
    got = flag_rates.rates(pd.DataFrame(rows)).set_index("flag").loc["no_catch"]
    assert (got.tp, got.fn, got.fp, got.tn, got.fn_not_found) == (1, 2, 1, 0, 1)
    assert got.fn_rate == pytest.approx(2 / 3) and got.fp_rate == 1.0
