"""p-values as the report prints them never land on the other side of alpha by rounding: a p of 0.0496
printed as 0.050 beside "below 0.05" reads as a contradiction. Tables and verdicts share one rule."""

from __future__ import annotations

import pandas as pd
import pytest

from hopstudy.report.tables import P, T, build_table, p_text
from hopstudy.report.verdicts import _p, _p_span


@pytest.mark.parametrize(("p", "alpha", "short", "text"), [
    (0.0496, 0.05, False, "0.0496"),       # three decimals would say 0.050
    (0.0504, 0.05, False, "0.050"),        # on its own side already: not below 0.05
    (0.05, 0.05, False, "0.050"),
    (0.04999996, 0.05, False, "0.04999996"),
    (0.0096, 0.01, False, "0.0096"),
    (0.0213, 0.05, False, "0.021"),
    (0.2849, 0.05, True, "0.28"),
    (0.2849, 0.05, False, "0.285"),
    (0.00049, 0.05, False, "< 0.001"),
    (0.0496, None, False, "0.050"),        # no alpha: the plain rounding
])
def test_p_text_keeps_its_side_of_alpha(p, alpha, short, text):
    assert p_text(p, alpha, short=short) == text


def test_a_table_and_a_verdict_print_a_p_near_alpha_on_its_side():
    frame = pd.DataFrame({"code": ["R38-G400-AD100", "R51-G400-AD100"], "p_value": [0.0496, 0.0504]})
    table = build_table("t", "T", frame, [("code", "condition", T), ("p_value", "p", P)], alpha=0.05)
    assert [row[1] for row in table.rows] == ["0.0496", "0.050"]
    assert table.significant == [True, False]
    assert _p(0.0496, 0.05) == "p = 0.0496"
    assert _p_span([0.3, 0.0496], 0.05) == "p from 0.0496 to 0.30"
