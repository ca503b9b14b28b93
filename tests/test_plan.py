"""Plans obey the protocol's rules, are deterministic, and fail naming the rule they cannot meet."""

from __future__ import annotations

from html import escape

import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hopstudy.plan import Plan, PlanInfeasible, check_plan, make_plan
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


def test_replan_keeps_what_ran_and_covers_what_is_short(protocol):
    from hopstudy.plan import replan

    base = make_plan(protocol, 25, 12, "auto", 11)
    ran = base.slots[base.slots["day"] < 9]
    skipped = ran.iloc[[3, 17]]
    done = ran.drop(skipped.index).groupby("condition_id").size().to_dict()
    new = replan(protocol, base, done, from_day=9, days=18, per_day=12, order="random", seed=12)
    kept = new.slots[new.slots["day"] < 9]
    cols = ["experiment_id", "day", "slot", "condition_id"]
    assert kept[cols].reset_index(drop=True).equals(ran[cols].reset_index(drop=True))
    later = new.slots[new.slots["day"] >= 9]
    assert later["day"].min() == 9 and later["day"].max() == 26 and len(later) == 18 * 12
    total = pd.Series(done).add(later.groupby("condition_id").size(), fill_value=0)
    assert total.min() >= 10 and len(total) == 24
    for cid in skipped["condition_id"]:
        assert total[cid] >= 10
    # make-up runs for skipped slots may come after later conditions: only the order may differ
    assert set(check_plan(protocol, new)) <= {"foot/stiffness order broken"}
    later_plan = Plan(new.plan_id, new.protocol_id, 18, 12, "random", 12, 10, later)
    assert [p for p in check_plan(protocol, later_plan) if "has" not in p] == []
    assert new.plan_id != base.plan_id
    again = replan(protocol, base, done, from_day=9, days=18, per_day=12, order="random", seed=12)
    assert run_sheet_csv(again) == run_sheet_csv(new)


def test_replan_through_the_cli_uses_the_stored_plan(tmp_path):
    from tests.conftest import PROTOCOL_PATH, run_cli

    wh = str(tmp_path / "w.duckdb")
    res = run_cli("plan", str(PROTOCOL_PATH), "--days", "25", "--per-day", "12", "--seed", "1",
                  "--out", str(tmp_path), "--warehouse", wh)
    plan_id = res.stdout.split()[1].rstrip(":")
    res = run_cli("plan", str(PROTOCOL_PATH), "--replan", plan_id, "--from-day", "5", "--days", "22",
                  "--per-day", "12", "--seed", "2", "--out", str(tmp_path), "--warehouse", wh)
    assert res.returncode == 0, res.stderr
    res = run_cli("sql", "SELECT count(DISTINCT plan_id) AS plans, count(*) AS slots FROM plan_slots",
                  "--format", "csv", "--warehouse", wh)
    assert res.stdout.splitlines()[1] == f"2,{300 + 4 * 12 + 22 * 12}"
    res = run_cli("plan", str(PROTOCOL_PATH), "--replan", "Pnope", "--from-day", "5", "--days", "22",
                  "--per-day", "12", "--warehouse", wh)
    assert res.returncode == 1 and "no stored plan" in res.stderr


def test_negative_seed_is_a_named_error(protocol):
    from hopstudy.errors import HopstudyError

    with pytest.raises(HopstudyError, match="--seed must be a whole number >= 0"):
        make_plan(protocol, 25, 12, "auto", -1)


def test_replan_refuses_another_protocol_version(tmp_path):
    from tests.conftest import PROTOCOL_PATH, run_cli

    wh = str(tmp_path / "w.duckdb")
    res = run_cli("plan", str(PROTOCOL_PATH), "--days", "25", "--per-day", "12", "--out", str(tmp_path),
                  "--warehouse", wh)
    plan_id = res.stdout.split()[1].rstrip(":")
    other = tmp_path / "other.toml"
    other.write_text(PROTOCOL_PATH.read_text().replace("min_points = 3", "min_points = 4"))
    res = run_cli("plan", str(other), "--replan", plan_id, "--from-day", "5", "--days", "22", "--per-day", "12",
                  "--out", str(tmp_path), "--warehouse", wh)
    assert res.returncode == 1 and "was made under" in res.stderr and res.stderr.count("\n") == 1
    res = run_cli("plan", str(PROTOCOL_PATH), "--replan", plan_id, "--from-day", "5", "--days", "22",
                  "--per-day", "12", "--out", str(tmp_path), "--warehouse", wh)
    assert res.returncode == 0 and "over 26 days" in res.stdout
