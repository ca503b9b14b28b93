"""Plans obey the protocol's rules, are deterministic, and fail naming the rule they cannot meet."""

from __future__ import annotations

from html import escape

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hopstudy.plan import PlanInfeasible, check_plan, make_plan
from hopstudy.runsheet import STEPS, run_sheet_csv, run_sheet_html


def assert_obeys_rules(protocol, plan):
    s = plan.slots
    assert len(s) == plan.days * plan.per_day
    assert s["experiment_id"].is_unique
    counts = s.groupby("condition_id").size()
    assert counts.min() >= 10 and len(counts) == 24
    ce_extra = counts[[c.condition_id for c in protocol.conditions() if c.controller == "CE"]]
    ad = counts[[c.condition_id for c in protocol.conditions() if c.controller == "AD"]]
    assert (ad == plan.min_per_condition).all()
    assert ce_extra.sum() + ad.sum() == len(s)
    for day, g in s.groupby("day"):
        assert g["foot_radius_m"].nunique() == 1
        assert (g["controller"] == "CE").any()
        for gain, gg in g.groupby("extension_gain"):
            assert (gg["controller"] == "CE").any(), (day, gain)
        assert list(g["slot"]) == list(range(1, len(g) + 1))
    seq = s.sort_values(["day", "slot"])
    feet = list(seq["foot_radius_m"])
    assert feet == sorted(feet, reverse=True)
    for _, g in seq.groupby("foot_radius_m"):
        stiff = list(g["extension_stiffness_n_per_m"])
        assert stiff == sorted(stiff, reverse=True)
    assert check_plan(protocol, plan) == []


@pytest.mark.parametrize("days,per_day,order,seed", [
    (25, 12, "auto", 1), (40, 6, "random", 2), (20, 12, "block", 3), (30, 10, "auto", 4), (4, 60, "block", 9),
])
def test_plans_obey_every_rule(protocol, days, per_day, order, seed):
    assert_obeys_rules(protocol, make_plan(protocol, days, per_day, order, seed))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(days=st.integers(2, 60), per_day=st.integers(1, 40), seed=st.integers(0, 2**31),
       order=st.sampled_from(["random", "block", "auto"]))
def test_any_feasible_request_obeys_rules_and_any_other_names_a_rule(protocol, days, per_day, seed, order):
    try:
        plan = make_plan(protocol, days, per_day, order, seed)
    except PlanInfeasible as exc:
        assert exc.rule in str(exc) and "\n" not in str(exc)
        return
    assert_obeys_rules(protocol, plan)


def test_same_inputs_same_bytes(protocol):
    a = make_plan(protocol, 25, 12, "random", 42)
    b = make_plan(protocol, 25, 12, "random", 42)
    c = make_plan(protocol, 25, 12, "random", 43)
    assert run_sheet_csv(a) == run_sheet_csv(b)
    assert run_sheet_html(a, protocol) == run_sheet_html(b, protocol)
    assert a.plan_id == b.plan_id != c.plan_id
    assert run_sheet_csv(a) != run_sheet_csv(c)


def test_block_order_holds_each_condition_once_per_block(protocol):
    plan = make_plan(protocol, 20, 12, "block", 5)
    for (_, _, _), g in plan.slots.groupby(["day", "extension_gain", "block"]):
        assert g["condition_id"].is_unique
    assert set(plan.slots["day_order"]) == {"block"}
    auto_small = make_plan(protocol, 60, 5, "auto", 5)
    assert set(auto_small.slots["day_order"]) == {"random"}


@pytest.mark.parametrize("days,per_day,rule", [
    (5, 12, "at least 10 experiments per condition"),
    (1, 300, "large-foot days before small-foot days"),
    (48, 5, "a CE run at every extension gain used that day"),
])
def test_infeasible_requests_name_the_rule(protocol, days, per_day, rule):
    with pytest.raises(PlanInfeasible) as exc:
        make_plan(protocol, days, per_day, "auto", 0)
    assert exc.value.rule == rule


def test_run_sheet_lists_the_twelve_steps_and_a_row_per_slot(protocol):
    plan = make_plan(protocol, 25, 12, "auto", 1)
    html = run_sheet_html(plan, protocol)
    assert len(STEPS) == 12 and all(escape(step).replace("&#x27;", "&#39;") in html for step in STEPS)
    for eid in plan.slots["experiment_id"]:
        assert f"<b>{eid}</b>" in html
    lines = run_sheet_csv(plan).splitlines()
    assert len(lines) == 1 + 300
    header = lines[0].split(",")
    assert header[:11] == ["experiment_id", "date", "charged_mah", "charger_log", "pot_log", "starts", "jumps",
                           "duration_min", "rail_ok", "oiled", "notes"]
    assert "step12" in header and "code" in header
