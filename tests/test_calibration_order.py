"""The measured CE means that calibrate a prediction do not depend on the order the warehouse returns the
experiments in (a changed view definition changed them in the last digits): the same experiments stored
in two orders give bit-identical means, equal to the exact (correctly rounded) means."""

from __future__ import annotations

import math
from fractions import Fraction

from test_analysis import build_study

from hopstudy.store import sim_sql


def _exact_mean(values) -> float:
    return float(sum(Fraction(v) for v in values) / len(values))


def test_measured_ce_means_are_the_same_in_any_row_order(tmp_path, protocol):
    wh, ex, _ = build_study(tmp_path / "a.duckdb", protocol, per_condition=40, seed=3)
    ce = ex[(ex["controller"] == "CE") & (ex["status"] == "ok")]
    onto = {c.condition_id: c.condition_id for c in protocol.conditions()}
    forward = sim_sql.measured_ce_means(wh, onto)
    rows = wh.con.execute("SELECT * FROM experiments").df()
    wh.con.execute("DELETE FROM experiments")
    wh.con.register("backwards", rows.iloc[::-1].reset_index(drop=True))
    wh.con.execute("INSERT INTO experiments SELECT * FROM backwards")
    wh.con.unregister("backwards")
    backward = sim_sql.measured_ce_means(wh, onto)
    wh.close()
    assert forward == backward  # bit for bit
    for k, got in forward.items():
        per_condition = [_exact_mean(g["joules_per_jump"]) for _, g in
                         ce[ce["extension_stiffness_n_per_m"] == k].groupby("condition_id")]
        assert got == math.fsum(per_condition) / len(per_condition)
        assert abs(got - _exact_mean(per_condition)) <= 2 * math.ulp(got)
