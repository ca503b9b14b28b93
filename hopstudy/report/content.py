"""Everything the report shows, gathered from the warehouse into one template context.

Each section is built from what exists; a missing stage becomes a plain sentence ("no predictions
stored: run `hopstudy predict PROTOCOL`") and a caveat at the top of the report.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from datetime import datetime
from typing import Any

import numpy as np
import pandas as pd

from hopstudy import __version__
from hopstudy.energy import PassiveFit, fit_passive
from hopstudy.protocol import Protocol, stored_protocol
from hopstudy.report import figures
from hopstudy.report.paper import QUOTES
from hopstudy.report.tables import (
    AD,
    DASH,
    F1,
    F2,
    F3,
    FOOT,
    MM,
    YN,
    I,
    K,
    P,
    T,
    Table,
    build_table,
    finite,
    fmt_ci,
    sort_design,
)
from hopstudy.report.verdicts import Design, SimulatorInputs, Verdict, all_verdicts, plural
from hopstudy.store import plan_sql, report_sql
from hopstudy.versions import same_design

SECTIONS = (
    ("study", "Study and protocol"),
    ("plan", "Plan versus what ran"),
    ("quality", "Data quality"),
    ("energy", "Energy per jump"),
    ("savings", "Savings and power"),
    ("foot", "Foot size and stiffness"),
    ("heights", "Jump heights"),
    ("models", "Whole-design and mixed models"),
    ("predictions", "Predictions beside measurements"),
    ("calibration", "Passive-draw calibration"),
    ("provenance", "Provenance"),
)

ANALYSIS_TABLES = ("table1_anova", "table2_pooled", "table3_pairwise", "table4_savings", "table5_foot_size",
                   "heights_vs_ce", "pooled_by_stiffness", "savings_by_ad", "several_starts", "accepted_jump_counts",
                   "predictions_vs_results", "whole_design_anova", "mixed_model", "power_analysis", "analysis_runs")

FIGURE_NAMES = {"fig4": "fig4-energy", "fig5": "fig5-apex", "fig2": "fig2-sweep", "fig8": "fig8-trajectory",
                "fig1": "fig1-ground-power", "passive": "fig-passive-draw", "predictions": "fig-predictions"}

NOT_ANALYSED = "Not computed: run `hopstudy analyze`."

PROCEDURE_TEXT = {
    "f_test_then_t": "the paper's F-test-then-t procedure, with Welch's result beside it",
    "welch": "Welch's t-test, the protocol's two-sample procedure (the paper's F-test-then-t is not used)",
    "student": "Student's t-test, the protocol's two-sample procedure, with Welch's result beside it",
}


def _procedure(runs: pd.DataFrame | None, protocol: Protocol | None) -> str:
    """The two-sample procedure the stored tables were computed with: the newest analysis run's, else the
    protocol's."""
    if runs is not None and not runs.empty and "two_sample_procedure" in runs.columns:
        newest = runs.sort_values(["created_at", "analysis_run_id"]).iloc[-1]["two_sample_procedure"]
        if newest in PROCEDURE_TEXT:
            return str(newest)
    return protocol.analysis.two_sample_procedure if protocol is not None else "f_test_then_t"


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "study"


def _analysis_state(wh) -> tuple[bool | None, str]:
    """(stale?, sentence); None when the analysis stage is not available or never ran."""
    from hopstudy.store import stats_sql

    stale = bool(stats_sql.analysis_is_stale(wh))

    if stats_sql.last_analysis_run(wh) is None:
        return None, "The statistics have not been computed: run `hopstudy analyze`."
    if stale:
        return True, ("The analysis is stale: data changed after the last `hopstudy analyze`. "
                      "Tables below are from that last run; run `hopstudy analyze` and rebuild the report.")
    return False, ""


def _version_caveats(wh) -> list[str]:
    """What the last analysis said of the stored protocol versions: those it pooled (when more than one)
    and those of another design it left out."""
    from hopstudy.store import stats_sql

    last = stats_sql.last_analysis_run(wh)
    shares = json.loads(last.get("tables_json") or "{}").get("protocol_versions", []) if last else []
    pooled = [v for v in shares if v["pooled"]]
    out = []
    if len(pooled) > 1:
        out.append(f"The analysis pools the experiments of {len(pooled)} protocol versions of the same design by"
                   " condition code: " + ", ".join(f"{v['protocol_id']} ({v['n_experiments']} experiments)"
                                                   for v in pooled) + ".")
    out.extend(f"Not in this analysis: {v['n_experiments']} experiments of protocol version {v['protocol_id']}"
               f" ({v['reason']})." for v in shares if not v["pooled"])
    return out


def _ad_or_zero(df: pd.DataFrame) -> pd.Series:
    return pd.to_numeric(df["ad_coefficient_kg_per_s"], errors="coerce").fillna(0.0)


def _stored_protocol(proto: dict | None) -> Protocol | None:
    """The stored protocol version, validated (its fields and conversions, not a raw dict)."""
    if proto is None:
        return None
    return stored_protocol(json.loads(proto["content_json"]), f"stored protocol {proto.get('protocol_id', '')}".rstrip())


def _protocol_section(proto: dict | None, protocol: Protocol | None, conds: pd.DataFrame | None,
                      plan: dict | None) -> dict:
    if proto is None or protocol is None:
        return {"present": False}
    table = build_table(
        "conditions", "Conditions", conds,
        [("code", "code", T), ("foot_radius_m", "foot radius", FOOT), ("extension_gain", "extension gain", T),
         ("extension_stiffness_n_per_m", "k extension (N/m)", F2), ("controller", "controller", T),
         ("ad_gain", "AD gain", T), ("ad_coefficient_kg_per_s", "d_AD (kg/s)", F2)],
        caption="Every condition of the design with the stiffness and damping converted by the protocol's fits.")
    battery, exp = protocol.battery, protocol.experiment
    return {
        "present": True,
        "protocol_id": proto["protocol_id"],
        "sha256": proto["sha256"],
        "title": proto.get("title") or protocol.study.title,
        "reference": protocol.study.reference,
        "source_path": proto.get("source_path") or "",
        "conversion_voltage_v": battery.conversion_voltage_v,
        "storage_voltage_v": battery.storage_voltage_v,
        "cells": battery.cells,
        "chemistry": battery.chemistry,
        "jumps": exp.jumps,
        "duration_min": exp.duration_min,
        "start_mark_m": exp.start_mark_m,
        "factors_text": _factors_text(protocol, len(conds)),
        "ground_text": _ground_text(protocol),
        "margin_text": _margin_text(protocol),
        "margin_mm": protocol.analysis.height_margin_mm,
        "voltage_quote": str(QUOTES["voltage"]),
        "alpha": protocol.analysis.alpha,
        "planned": list(protocol.analysis.planned),
        "min_per_condition": protocol.schedule.min_experiments_per_condition,
        "bed": protocol.bed,
        "robot": protocol.robot,
        "conditions_table": table,
        "plan": plan,
    }


def _factors_text(protocol: Protocol, n_conditions: int) -> str:
    """The design in one sentence, counted from the protocol."""
    f, conv = protocol.factors, protocol.conversions
    feet = ", ".join(f"{float(r) * 1000:g} mm" for r in f.foot_radius_m)
    gains = ", ".join(f"{g:g} ({conv.stiffness(g):.0f} N/m)" for g in f.extension_gains)
    ads = ", ".join(f"{g:g} ({conv.damping(g):.0f} kg/s)" for g in f.ad_gains)
    controllers = len(f.ad_gains) + int(f.include_ce)
    k, d = conv.stiffness, conv.damping
    return (f"{plural(len(f.foot_radius_m), 'foot radius', 'foot radii')} ({feet}) x "
            f"{plural(len(f.extension_gains), 'extension gain')} ({gains}; "
            f"{k.slope_n_per_m:g} x gain + {k.intercept_n_per_m:g} N/m) x "
            f"{plural(controllers, 'controller setting')} ({'CE and ' if f.include_ce else ''}"
            f"{'AD gain' if len(f.ad_gains) == 1 else 'AD gains'} {ads}; "
            f"{d.slope_kg_per_s:g} x gain + {d.intercept_kg_per_s:g} kg/s{'; CE has no AD term' if f.include_ce else ''}) = "
            f"{plural(n_conditions, 'condition')}.")


def _ground_text(protocol: Protocol) -> str:
    """The simulator's ground model for this bed: its scalings of the default ground, or the default."""
    bed = protocol.bed
    if bed.kg_scale is None and bed.bg_scale is None:
        return "simulated with the simulator's default ground (k_g and d_g unscaled)"
    kg, bg = bed.ground_scales
    return f"simulated with the ground's stiffness k_g x{kg:g} and damping d_g x{bg:g}"


def _margin_text(protocol: Protocol) -> str:
    return f"apex-height non-inferiority margin {protocol.analysis.height_margin_mm:g} mm (height_margin_mm)"


def _plan_section(wh, plan: dict | None) -> dict:
    if plan is None:
        return {"present": False, "text": "No plan is stored: run `hopstudy plan PROTOCOL ...`."}
    pva = plan_sql.plan_vs_actual(wh, plan["plan_id"])
    if pva.empty or not (pva["runs"] > 0).any():
        return {"present": True, "plan": plan, "counts": [], "text": "Nothing has been ingested against the plan yet.",
                "deviations": build_table("deviations", "Deviations", None, [], missing="No runs recorded yet.")}
    counts = pva["status"].value_counts()
    order = ["ran", "reordered", "repeated", "missing", "unplanned"]
    count_rows = [(s, int(counts.get(s, 0))) for s in order if s in counts.index or s in ("ran", "missing")]
    dev = pva[pva["status"] != "ran"].copy()
    dev = dev.sort_values(["status", "day", "slot"], na_position="last")
    dev["code"] = [str(c).split(":", 1)[-1] if isinstance(c, str) else "" for c in dev["condition_id"]]
    dev["first_date"] = [d.date().isoformat() if hasattr(d, "date") and pd.notna(d) else "" for d in dev["first_date"]]
    table = build_table(
        "deviations", "Deviations from the plan", dev,
        [("experiment_id", "experiment", T), ("status", "status", T), ("day", "planned day", I),
         ("slot", "slot", I), ("code", "condition", T), ("runs", "runs", I), ("first_date", "first run", T)],
        caption="Every planned slot that did not run exactly as planned, and every unplanned run.",
        missing="None: every planned experiment ran once, in its planned order.", limit=60)
    return {"present": True, "plan": plan, "counts": count_rows, "text": "", "deviations": table,
            "n_planned": int((pva["plan_id"].notna()).sum())}


def _quality_section(wh, known: set[str], raw: pd.DataFrame | None, tables: dict[str, pd.DataFrame | None],
                     alpha: float) -> dict:
    by_kind = None
    damaged = None
    if raw is not None and not raw.empty:
        cur = raw[raw["status"] == "current"]
        by_kind = cur.groupby("kind").agg(files=("path", "count"), lines_total=("lines_total", "sum"),
                                          lines_damaged=("lines_damaged", "sum")).reset_index()
        by_kind["damaged_pct"] = 100 * by_kind["lines_damaged"] / by_kind["lines_total"].where(by_kind["lines_total"] > 0)
        damaged = _relative_paths(cur[cur["lines_damaged"] > 0].sort_values("lines_damaged", ascending=False))[0]
    kinds = build_table(
        "raw_kinds", "Raw files by kind", by_kind,
        [("kind", "kind", T), ("files", "files", I), ("lines_total", "lines", I),
         ("lines_damaged", "damaged lines", I), ("damaged_pct", "damaged (%)", F3)],
        caption="Current versions of the ingested raw files. Every line is either in the warehouse or counted "
                "as damaged with its line number.", missing="No raw files ingested yet.")
    damaged_table = build_table(
        "damaged_files", "Damaged lines per file", damaged,
        [("path", "file", T), ("kind", "kind", T), ("lines_total", "lines", I), ("lines_damaged", "damaged", I)],
        caption="Files with damaged lines, most damaged first (paths relative to the raw folder they share).",
        missing="No damaged lines in any current file.", limit=10)
    reasons = build_table(
        "damage_reasons", "Why lines were counted as damaged", report_sql.damage_reasons(wh, known),
        [("kind", "kind", T), ("reason", "reason", T), ("lines", "lines", I), ("files", "files", I)],
        missing="No damaged lines recorded.")
    flagged = report_sql.flagged_charges(wh, known)
    charges = build_table(
        "flagged_charges", "Flagged charges", _relative_paths(flagged)[0] if flagged is not None else None,
        [("path", "charger log", T), ("flag_reason", "why flagged", T), ("counter_mah", "counter (mAh)", F1),
         ("integrated_mah", "integrated current (mAh)", F1), ("decision", "decision", T),
         ("decided_by", "decided by", T)],
        caption="Charges whose counter and integrated current disagree, that are zero or near zero, or that ended "
                "far from the storage voltage; they stay out of the energy statistics until accepted "
                "(hopstudy review --accept-charge). Logs no current sheet or calibration names come last, "
                "not pending review.", missing="No flagged charges.", limit=20)
    statuses = report_sql.experiment_status_counts(wh, known)
    exp_status = build_table("experiment_status", "Experiments by energy status", statuses,
                             [("status", "status", T), ("experiments", "experiments", I)],
                             caption="'ok' experiments enter the energy statistics; the others say why not.",
                             missing="No experiments recorded yet.")
    decisions = report_sql.jump_decisions(wh, known)
    jump_summary = None
    decision_table = build_table("jump_decisions", "Jumps by review decision and automatic flags", decisions,
                                 [("decision", "decision", T), ("auto_flags", "automatic flags", T),
                                  ("decided_by", "decided by", T), ("jumps", "jumps", I)],
                                 missing="No jumps segmented yet: run `hopstudy jumps`.", limit=30)
    if decisions is not None and not decisions.empty:
        d = decisions.groupby("decision")["jumps"].sum()
        flagged = int(decisions.loc[~decisions["auto_flags"].str.strip().isin(["", "[]", "{}"]), "jumps"].sum())
        jump_summary = {"total": int(d.sum()), "accepted": int(d.get("accepted", 0)),
                        "rejected": int(d.get("rejected", 0)), "pending": int(d.get("pending", 0)),
                        "flagged": flagged}
    ss = tables.get("several_starts")
    if ss is not None and not ss.empty and "scope" in ss.columns:
        ss = ss.assign(_o=ss["scope"].map({"overall_within_condition": 0, "overall": 1}).fillna(2))
        ss = ss.sort_values(["_o", "foot_radius_m", "extension_stiffness_n_per_m", "ad_coefficient_kg_per_s"],
                            na_position="first").drop(columns="_o")
    starts = build_table("several_starts", "Several starts versus one start", ss,
                         [("scope", "scope", T), ("code", "condition", T), ("n_several", "n several", I),
                          ("n_one", "n one", I), ("mean_several", "mean several (J)", F2),
                          ("mean_one", "mean one (J)", F2), ("test", "test", T), ("p_value", "p", P),
                          ("welch_p_value", "Welch p", P), ("p_holm", "p Holm", P)], alpha=alpha, limit=12,
                         caption="Whether experiments that needed more than one start cost a different energy "
                                 "per jump.", paper=QUOTES["starts"], missing=NOT_ANALYSED)
    counts = build_table("accepted_jump_counts", "Accepted jumps per condition",
                         _study_order(tables.get("accepted_jump_counts")),
                         [("code", "condition", T), ("n_experiments", "experiments", I),
                          ("n_experiments_ok", "with energy", I), ("detected", "jumps detected", I),
                          ("accepted", "accepted", I), ("rejected", "rejected", I), ("pending", "pending", I),
                          ("accepted_used", "used for heights", I)],
                         caption="Jumps entering the height statistics.", paper=QUOTES["jump_counts"],
                         missing=NOT_ANALYSED)
    return {"kinds": kinds, "damaged": damaged_table, "reasons": reasons, "experiment_status": exp_status,
            "charges": charges,
            "decisions": decision_table, "jumps": jump_summary, "several_starts": starts, "accepted_counts": counts}


def _energy_tables(tables: dict[str, pd.DataFrame | None], alpha: float, design: Design | None,
                   verdicts: dict[str, Verdict], procedure: str) -> dict[str, Any]:
    n_ad = None if design is None else len(design.ad_coefficients_kg_per_s)
    across = ("One-way ANOVA across the AD coefficients" if n_ad is None else
              f"One-way ANOVA across the {n_ad} AD coefficients" if n_ad > 1 else
              f"Not testable: the design has {plural(n_ad, 'AD coefficient')}")
    t1 = build_table(
        "table1", f"Table 1. Does the AD coefficient matter? {across}",
        sort_design(tables.get("table1_anova")),
        [("foot_radius_m", "foot radius", FOOT), ("extension_stiffness_n_per_m", "extension stiffness", K),
         ("k_groups", "groups", I), ("n_total", "n", I), ("f_statistic", "F", F3), ("df_between", "df1", I),
         ("df_within", "df2", I), ("p_value", "p", P), ("eta_squared", "eta\u00b2", F3)],
        caption="Energy per jump across the AD coefficients, CE excluded.", paper=QUOTES["table1"],
        alpha=alpha, missing=NOT_ANALYSED)
    t2 = build_table(
        "table2", "Table 2. Pooled AD versus CE", _with_effects(sort_design(tables.get("table2_pooled"))),
        [("foot_radius_m", "foot radius", FOOT), ("extension_stiffness_n_per_m", "extension stiffness", K),
         ("n_ad", "n AD", I), ("n_ce", "n CE", I), ("mean_ad", "mean AD (J)", F2), ("mean_ce", "mean CE (J)", F2),
         ("f_test_p", "F-test p", P), ("test", "test", T), ("t_statistic", "t", F2), ("df", "df", F1),
         ("p_value", "p", P), ("welch_p_value", "Welch p", P), ("diff_ci", "AD - CE (J) [95% CI]", T),
         ("g_ci", "Hedges g [95% CI]", T)],
        caption="All AD experiments pooled against the CE experiments of the same foot and stiffness: "
                f"{PROCEDURE_TEXT[procedure]}.", paper=QUOTES["table2"],
        alpha=alpha, missing=NOT_ANALYSED)
    t3df = _with_effects(sort_design(tables.get("table3_pairwise")))
    n_tests = 0 if t3df is None or t3df.empty else int(t3df["p_value"].notna().sum())
    t3 = build_table(
        "table3", "Table 3. Each AD coefficient versus its CE", t3df,
        [("foot_radius_m", "foot", FOOT), ("extension_stiffness_n_per_m", "stiffness", K),
         ("ad_coefficient_kg_per_s", "AD coefficient", AD), ("n_ad", "n AD", I), ("n_ce", "n CE", I),
         ("mean_ad", "mean AD (J)", F2), ("mean_ce", "mean CE (J)", F2), ("f_test_p", "F-test p", P),
         ("test", "test", T), ("p_value", "p", P), ("p_holm", "p Holm", P), ("p_bh", "p BH", P),
         ("g_ci", "Hedges g [95% CI]", T)],
        caption=f"{plural(n_tests, 'test')}: unadjusted p as in the paper, then Holm (family-wise) and "
                "Benjamini-Hochberg (false discovery rate) adjusted over the table.", alpha=alpha,
        missing=NOT_ANALYSED)
    coefficient = verdicts.get("coefficient")
    return {"table1": t1, "table2": t2, "table3": t3,
            "table1_untestable": coefficient.sentence if coefficient and not coefficient.testable else ""}


def _savings_tables(tables: dict[str, pd.DataFrame | None], alpha: float) -> dict[str, Table]:
    t4df = sort_design(tables.get("table4_savings"))
    if t4df is not None and not t4df.empty:
        t4df = t4df.copy()
        t4df["ci"] = [fmt_ci(lo, hi) for lo, hi in zip(t4df.get("ci_low_pct"), t4df.get("ci_high_pct"))]
        for extra in ("bootstrap_low_pct", "delta_low_pct"):
            hi = extra.replace("_low_", "_high_")
            if extra in t4df.columns and hi in t4df.columns:
                t4df[extra.replace("_low_pct", "_ci")] = [fmt_ci(lo, h) for lo, h in zip(t4df[extra], t4df[hi])]
    t4 = build_table(
        "table4", "Table 4. Percent savings of active damping", t4df,
        [("foot_radius_m", "foot radius", FOOT), ("extension_stiffness_n_per_m", "extension stiffness", K),
         ("mean_ce", "mean CE (J)", F2), ("mean_ad", "mean AD pooled (J)", F2), ("savings_pct", "savings (%)", F1),
         ("ci", "95% CI (%)", T), ("ci_method", "CI method", T), ("bootstrap_ci", "bootstrap 95% CI", T),
         ("delta_ci", "delta-method 95% CI", T)],
        caption="(CE - AD) / CE with the AD experiments pooled, with a 95% confidence interval.",
        paper=QUOTES["table4"], missing=NOT_ANALYSED)
    sba = _with_ci(sort_design(tables.get("savings_by_ad")))
    by_ad = build_table("savings_by_ad", "Savings per AD coefficient", sba,
                        [("foot_radius_m", "foot", FOOT), ("extension_stiffness_n_per_m", "stiffness", K),
                         ("ad_coefficient_kg_per_s", "AD coefficient", AD), ("n_ad", "n AD", I), ("n_ce", "n CE", I),
                         ("mean_ce", "mean CE (J)", F2), ("mean_ad", "mean AD (J)", F2),
                         ("savings_pct", "savings (%)", F1), ("ci", "95% CI (%)", T)], missing=NOT_ANALYSED,
                        caption="The same savings, AD coefficient by AD coefficient.")
    pw = tables.get("power_analysis")
    if pw is not None and not pw.empty:
        if "comparison" in pw.columns and (pw["comparison"] == "ad_pooled").any():
            pw = pw[pw["comparison"] == "ad_pooled"]
        pw = pw.sort_values(["foot_radius_m", "extension_stiffness_n_per_m", "savings_pct"])
    power = build_table("power", "Power and sample size", pw,
                        [("foot_radius_m", "foot", FOOT),
                         ("extension_stiffness_n_per_m", "stiffness", K), ("savings_pct", "savings to detect (%)", F1),
                         ("sd_ce", "SD CE (J)", F2), ("sd_ad", "SD AD (J)", F2), ("effect_size_d", "d", F2),
                         ("n_per_condition_needed", "n per condition for 80%", I), ("n_ce", "n CE run", I),
                         ("n_ad", "n AD run", I), ("achieved_power", "power this study had", F2),
                         ("observed_savings_pct", "observed (%)", F1)], missing=NOT_ANALYSED,
                        caption="From the measured variances, for AD pooled against CE: how many experiments per "
                                "condition would detect a given saving with 80% power (two-sided Welch test at the "
                                "protocol's alpha), and the power this study had, so the next study is planned "
                                "rather than guessed. Per-AD-coefficient power is in the warehouse's power_analysis.")
    return {"table4": t4, "savings_by_ad": by_ad, "power": power}


def _foot_tables(tables: dict[str, pd.DataFrame | None], alpha: float, design: Design | None,
                 verdicts: dict[str, Verdict]) -> dict[str, Any]:
    if design is not None and len(design.feet_m) == 1:
        return {"untestable": verdicts["foot"].sentence}
    t5df = tables.get("table5_foot_size")
    if t5df is not None and not t5df.empty:
        t5df = t5df.copy()
        order = t5df["controller"].map({"CE": 0, "AD": 1}).fillna(1) if "controller" in t5df.columns else 0
        t5df["_ce"] = order
        t5df["_pooled"] = t5df["ad_coefficient_kg_per_s"].isna() & (t5df.get("controller", "AD") != "CE")
        t5df = t5df.sort_values(["_pooled", "_ce", "extension_stiffness_n_per_m", "ad_coefficient_kg_per_s"],
                                na_position="last").reset_index(drop=True)
        t5df["ad_label"] = [("CE" if c == "CE" else AD(a)) for c, a in
                            zip(t5df.get("controller", pd.Series(["AD"] * len(t5df))), t5df["ad_coefficient_kg_per_s"])]
    t5 = build_table(
        "table5", "Table 5. Large foot versus small foot", _with_effects(t5df),
        [("extension_stiffness_n_per_m", "extension stiffness", K), ("ad_label", "AD coefficient", T),
         ("n_large", "n large", I), ("n_small", "n small", I), ("mean_large", "mean large (J)", F2),
         ("mean_small", "mean small (J)", F2), ("f_test_p", "F-test p", P), ("test", "test", T),
         ("p_value", "p", P), ("p_holm", "p Holm", P), ("p_bh", "p BH", P),
         ("diff_ci", "large - small (J) [95% CI]", T)],
        caption="Largest against smallest foot per stiffness and AD coefficient, per stiffness with AD pooled, "
                "and for CE (a CE cost independent of foot size is what the simulator predicts).",
        paper=QUOTES["table5"], alpha=alpha, missing=NOT_ANALYSED)
    pooled = build_table("pooled_by_stiffness", "Pooled across AD coefficients and feet, per stiffness",
                         _with_ci(sort_design(tables.get("pooled_by_stiffness"))),
                         [("extension_stiffness_n_per_m", "extension stiffness", K), ("n_ad", "n AD", I),
                          ("n_ce", "n CE", I), ("mean_ad", "mean AD (J)", F2), ("mean_ce", "mean CE (J)", F2),
                          ("savings_pct", "savings (%)", F1), ("ci", "95% CI (%)", T), ("test", "test", T),
                          ("t_statistic", "t", F2), ("df", "df", F1), ("p_value", "p", P),
                          ("welch_p_value", "Welch p", P)],
                         alpha=alpha, missing=NOT_ANALYSED,
                         caption="AD against CE at each extension stiffness.", paper=QUOTES["pooled"])
    return {"table5": t5, "pooled": pooled, "untestable": ""}


def _heights_table(tables: dict[str, pd.DataFrame | None], alpha: float) -> Table:
    return build_table(
        "heights", "Apex height, AD versus CE", _heights_ci(sort_design(tables.get("heights_vs_ce"))),
        [("foot_radius_m", "foot", FOOT), ("extension_stiffness_n_per_m", "stiffness", K),
         ("ad_coefficient_kg_per_s", "AD coefficient", AD), ("n_ad", "jumps AD", I), ("n_ce", "jumps CE", I),
         ("mean_apex_ad_m", "apex AD (mm)", MM), ("mean_apex_ce_m", "apex CE (mm)", MM),
         ("diff_ci", "AD - CE (mm) [95% CI]", T), ("test", "test", T), ("p_value", "p", P), ("p_holm", "p Holm", P),
         ("p_bh", "p BH", P), ("margin_mm", "margin (mm)", F1),
         ("noninferiority_p_value", "non-inferiority p", P), ("noninferior", "non-inferior", YN),
         ("equivalence_p_value", "TOST p", P)],
        caption="Accepted jumps only. The claim under test is 'no loss of height': non-inferiority of AD against "
                "CE within the protocol's margin.", paper=QUOTES["heights"], alpha=alpha, missing=NOT_ANALYSED)


def _heights_ci(df: pd.DataFrame | None) -> pd.DataFrame | None:
    if df is None or df.empty or "diff_ci_low_mm" not in df.columns:
        return df
    return df.assign(diff_ci=[DASH if not finite(d) else f"{d:+.1f} {fmt_ci(lo, hi)}"
                              for d, lo, hi in zip(df["diff_mm"], df["diff_ci_low_mm"], df["diff_ci_high_mm"])])


def _model_tables(tables: dict[str, pd.DataFrame | None], alpha: float) -> dict[str, Table]:
    whole = tables.get("whole_design_anova")
    mixed = tables.get("mixed_model")
    return {
        "whole": build_table("whole_design", "Energy ~ foot x stiffness x controller (OLS ANOVA)", whole,
                             [("term", "term", T), ("sum_sq", "sum of squares", F2), ("df", "df", F1),
                              ("f_statistic", "F", F2), ("p_value", "p", P),
                              ("partial_eta_squared", "partial eta\u00b2", F3), ("anova_type", "type", T),
                              ("n_obs", "n", I)], alpha=alpha, p_column=_p_column(whole), missing=NOT_ANALYSED,
                             caption="The whole design in one model: which factors and interactions carry the energy."),
        "mixed": build_table("mixed_model", "Mixed model with a random intercept per day", _with_ci(mixed, "ci_low", "ci_high", 2),
                             [("term", "term", T), ("estimate", "estimate (J)", F2), ("std_error", "SE", F2),
                              ("z", "z", F2), ("p_value", "p", P), ("ci", "95% CI", T),
                              ("ols_estimate", "OLS estimate", F2)],
                             alpha=alpha, p_column=_p_column(mixed), missing=NOT_ANALYSED,
                             note=_mixed_note(mixed),
                             caption="Battery, oil and bed vary by day; a day-to-day variance near zero is the known "
                                     "boundary case of MixedLM and is said so in the notes."),
    }


def _with_effects(df: pd.DataFrame | None, diff: str = "mean_diff", digits: int = 2) -> pd.DataFrame | None:
    """Add printable 'difference [95% CI]' and 'Hedges g [95% CI]' columns where the table has them."""
    if df is None or df.empty:
        return df
    out = df.copy()
    if f"{diff}_ci_low" in out.columns:
        out["diff_ci"] = [DASH if not finite(d) else f"{d:.{digits}f} {fmt_ci(lo, hi, digits)}"
                          for d, lo, hi in zip(out[diff], out[f"{diff}_ci_low"], out[f"{diff}_ci_high"])]
    if "hedges_g_ci_low" in out.columns:
        out["g_ci"] = [DASH if not finite(g) else f"{g:.2f} {fmt_ci(lo, hi, 2)}"
                       for g, lo, hi in zip(out["hedges_g"], out["hedges_g_ci_low"], out["hedges_g_ci_high"])]
    return out


def _with_ci(df: pd.DataFrame | None, low: str = "ci_low_pct", high: str = "ci_high_pct",
             digits: int = 1) -> pd.DataFrame | None:
    if df is None or df.empty or low not in df.columns:
        return df
    return df.assign(ci=[fmt_ci(lo, hi, digits) for lo, hi in zip(df[low], df[high])])


def _study_order(df: pd.DataFrame | None) -> pd.DataFrame | None:
    if df is None or df.empty:
        return df
    return df.assign(_ad=df["ad_coefficient_kg_per_s"].fillna(0)).sort_values(
        ["foot_radius_m", "extension_stiffness_n_per_m", "_ad"], ascending=[False, False, True]).drop(columns="_ad")


def _mixed_note(df: pd.DataFrame | None) -> str:
    if df is None or df.empty:
        return ""
    r = df.iloc[0]
    parts = []
    if "day_variance" in df.columns and finite(r["day_variance"]):
        parts.append(f"day variance {r['day_variance']:.3f} J\u00b2 vs residual {r['residual_variance']:.3f} J\u00b2"
                     f" (day share {100 * r['day_share']:.0f} %)")
    if "n_days" in df.columns:
        parts.append(f"{int(r['n_days'])} days, {int(r['n_obs'])} experiments")
    if "boundary" in df.columns and bool(r["boundary"]):
        parts.append("the day variance is estimated as zero (the edge of its range): the mixed model reduces to OLS")
    if "lrt_p_value" in df.columns and finite(r["lrt_p_value"]):
        parts.append(f"likelihood-ratio test of the day effect p = {P(r['lrt_p_value'])}")
    if "converged" in df.columns and not bool(r["converged"]):
        parts.append("the fit did not converge")
    if "formula" in df.columns and r["formula"]:
        parts.append(f"formula {r['formula']}")
    return "; ".join(parts) + "." if parts else ""


def _p_column(df: pd.DataFrame | None) -> str:
    if df is None:
        return "p_value"
    for c in ("p_value", "pvalue", "PR(>F)", "p"):
        if c in df.columns:
            return c
    return "p_value"


def _predictions_section(wh, known: set[str], energy: pd.DataFrame | None, apex: pd.DataFrame | None,
                         tables: dict[str, pd.DataFrame | None], alpha: float, onto: dict[str, str]) -> dict:
    pred = report_sql.latest_predictions(wh, known, "protocol:", list(onto) or None)
    if pred is not None and onto:  # another design's predictions are not this report's
        pred = pred[pred["condition_id"].isin(onto)].assign(condition_id=lambda f: f["condition_id"].map(onto))
    sweep = report_sql.latest_predictions(wh, known, "figure2")
    if sweep is None:
        sweep = _any_sweep(wh, known)
    info: dict[str, Any] = {"present": pred is not None and not pred.empty, "sweep_present": sweep is not None,
                            "calibration_note": ""}
    rows = None
    if info["present"] and energy is not None and not energy.empty:
        pred = pred.copy()
        if pred["calibrated_joules"].isna().all():
            info["calibration_note"] = ("Not calibrated: these predictions were made before any CE experiment was"
                                        " measured; run `hopstudy predict PROTOCOL` again to calibrate them.")
        else:
            info["calibration_note"] = "Calibration offsets as stored with the predictions."
        merged = energy.merge(pred[["condition_id", "joules", "calibration_offset_j", "calibrated_joules", "apex_m",
                                    "status"]], on="condition_id", how="left")
        if apex is not None and not apex.empty:
            merged = merged.merge(apex[["condition_id", "mean_apex_m", "n"]].rename(columns={"n": "n_jumps"}),
                                  on="condition_id", how="left")
        rows = merged
    elif info["present"]:
        conds = report_sql.conditions(wh)[["condition_id", "code", "controller", "study_order"]]
        rows = pred.drop(columns=["controller"]).merge(conds, on="condition_id", how="left").sort_values("study_order")
    table = build_table(
        "predictions", "Simulated and measured joules per jump, per condition", rows,
        [("code", "condition", T), ("n", "experiments", I), ("mean_joules_per_jump", "measured mean (J)", F2),
         ("se_joules_per_jump", "SE (J)", F2), ("joules", "simulated (J)", F2),
         ("calibration_offset_j", "offset (J)", F2), ("calibrated_joules", "simulated + offset (J)", F2),
         ("mean_apex_m", "measured apex (mm)", MM), ("apex_m", "simulated apex (mm)", MM), ("status", "sim status", T)],
        caption="The simulator's raw prediction, and the prediction shifted by a constant per extension stiffness "
                "so that the simulated CE jump matches the measured CE mean (paper section 2.3.1).",
        missing="No predictions stored: run `hopstudy predict PROTOCOL`.")
    savings_rows = _predicted_savings(rows, tables.get("table4_savings")) if rows is not None and "mean_joules_per_jump" in rows else None
    savings = build_table(
        "predicted_savings", "Predicted and measured savings", savings_rows,
        [("foot_radius_m", "foot", FOOT), ("extension_stiffness_n_per_m", "stiffness", K),
         ("sim_savings_pct", "simulated (%)", F1), ("sim_calibrated_savings_pct", "simulated + offset (%)", F1),
         ("measured_savings_pct", "measured (%)", F1), ("measured_ci", "measured 95% CI (%)", T)],
        caption="Savings of pooled AD over CE: from the raw simulation, from the calibrated simulation, and as "
                "measured (Table 4).", missing="Needs predictions and measurements.")
    pvr = tables.get("predictions_vs_results")
    if pvr is not None and not pvr.empty and "kind" in pvr.columns:
        pvr = pvr[pvr["kind"] == "check"].copy()
        if "note" in pvr.columns:
            why = [f"untestable here: {n}" if v == "untestable" and isinstance(n, str) and n else e
                   for v, n, e in zip(pvr["verdict"], pvr["note"], pvr["evidence"].fillna(""))]
            pvr["evidence"] = why
            pvr["note"] = None
    checks = build_table("predictions_vs_results", "The simulator's predictions, checked", pvr,
                         [("prediction", "prediction", T), ("statement", "statement", T), ("verdict", "verdict", T),
                          ("evidence", "evidence", T), ("p_value", "p", P)],
                         missing=NOT_ANALYSED,
                         caption="Paper section 3.3: the predicted ordering of savings, stated as holds or does not hold.")
    fig_rows = None
    if rows is not None and "mean_joules_per_jump" in rows:
        fig_rows = pd.DataFrame({"label": rows["code"], "measured_mean_j": rows["mean_joules_per_jump"],
                                 "measured_se_j": rows["se_joules_per_jump"], "predicted_j": rows["joules"],
                                 "calibrated_j": rows["calibrated_joules"]})
    info.update({"rows": rows, "savings_rows": savings_rows, "table": table, "savings": savings, "checks": checks, "sweep": sweep, "fig_rows": fig_rows,
                 "mode": None if pred is None or pred.empty else str(pred["mode"].iloc[0]),
                 "run_id": None if pred is None or pred.empty else str(pred["run_id"].iloc[0]),
                 "sweep_run_id": None if sweep is None else str(sweep["run_id"].iloc[0]),
                 "sweep_points": 0 if sweep is None else len(sweep),
                 "sweep_failed": 0 if sweep is None else int((sweep["status"] != "ok").sum())})
    return info


def _any_sweep(wh, known: set[str]) -> pd.DataFrame | None:
    """The newest stored sweep that is not a protocol prediction run."""
    df = report_sql.latest_predictions(wh, known, "")
    if df is None or df.empty or str(df["sweep_name"].iloc[0]).startswith("protocol:"):
        return None
    return df


def _predicted_savings(rows: pd.DataFrame, table4: pd.DataFrame | None) -> pd.DataFrame | None:
    out = []
    for (foot, k), g in rows.groupby(["foot_radius_m", "extension_stiffness_n_per_m"]):
        ce, ad = g[g["controller"] == "CE"], g[g["controller"] == "AD"]
        if ce.empty or ad.empty:
            continue
        sim_ce, sim_ad = float(ce["joules"].mean()), float(ad["joules"].mean())
        cal_ce, cal_ad = float(ce["calibrated_joules"].mean()), float(ad["calibrated_joules"].mean())
        row = {"foot_radius_m": foot, "extension_stiffness_n_per_m": k,
               "sim_savings_pct": 100 * (sim_ce - sim_ad) / sim_ce if finite(sim_ce) and sim_ce else np.nan,
               "sim_calibrated_savings_pct": 100 * (cal_ce - cal_ad) / cal_ce if finite(cal_ce) and cal_ce else np.nan,
               "measured_savings_pct": np.nan, "measured_ci": DASH}
        if table4 is not None and not table4.empty:
            m = table4[np.isclose(table4["foot_radius_m"], foot) & np.isclose(table4["extension_stiffness_n_per_m"], k)]
            if not m.empty:
                row["measured_savings_pct"] = m["savings_pct"].iloc[0]
                row["measured_ci"] = fmt_ci(m["ci_low_pct"].iloc[0], m["ci_high_pct"].iloc[0])
        out.append(row)
    return sort_design(pd.DataFrame(out)) if out else None


def _trajectories(wh, known: set[str], protocol: Protocol | None, run_id: str | None) -> dict:
    """The example CE and AD jumps of Figures 1 and 8 (the smallest foot, the softest extension spring and
    the middle AD coefficient), as `hopstudy predict` stored them with its run `run_id`."""
    stored = report_sql.example_jumps(wh, known, run_id)
    if stored is None:
        return {}
    jumps, samples, grid = stored
    by = {r["controller"]: r for r in jumps.to_dict("records")}
    if set(by) != {"CE", "AD"}:
        return {}
    ce, ad = (samples[samples["controller"] == c].drop(columns=["run_id", "controller", "sample_index"])
              .reset_index(drop=True) for c in ("CE", "AD"))
    x_f = grid.drop_duplicates("depth_index").sort_values("depth_index")["x_f_m"].to_numpy()
    v_f = grid.drop_duplicates("velocity_index").sort_values("velocity_index")["v_f_m_per_s"].to_numpy()
    power = grid.sort_values(["depth_index", "velocity_index"])["power_w"].to_numpy().reshape(len(x_f), len(v_f))
    leg = protocol.robot.leg_neutral_m if protocol is not None else 0.27
    return {"ce": ce, "ad": ad, "ground": (x_f, v_f, power), "foot": float(by["CE"]["foot_radius_m"]),
            "k": float(by["CE"]["extension_stiffness_n_per_m"]), "d": float(by["AD"]["ad_coefficient_kg_per_s"]),
            "mode": str(by["CE"]["mode"]), "ce_j": by["CE"]["joules"], "ad_j": by["AD"]["joules"],
            "ce_depth": by["CE"]["max_depth_m"], "ad_depth": by["AD"]["max_depth_m"],
            "ce_ground": by["CE"]["ground_j"], "ad_ground": by["AD"]["ground_j"], "leg": float(leg)}


def _passive_fit(fit: dict | None, points: pd.DataFrame | None, duration_min: float) -> PassiveFit | None:
    """The passive-draw fit in force as a PassiveFit (its line and prediction band), from the calibration
    points behind it; None without a fit."""
    if not fit or points is None or len(points) < 2:
        return None
    return fit_passive(points["duration_min"], points["charged_mah"], at_duration_min=duration_min, min_points=2,
                       min_r_squared=0.0, source="the stored passive-draw calibration")


def _relative_paths(raw: pd.DataFrame | None) -> tuple[pd.DataFrame | None, str]:
    """Paths relative to the folder they share (and that folder), so long absolute paths do not wrap."""
    if raw is None or raw.empty:
        return raw, ""
    try:
        root = os.path.commonpath([os.path.dirname(p) for p in raw["path"]])
    except ValueError:
        return raw, ""
    if not root or root == os.sep:
        return raw, ""
    return raw.assign(path=[os.path.relpath(p, root) for p in raw["path"]]), root


_DAY_OF_FILE = re.compile(r"^(D\d+)-")


def group_digest(sha256s) -> str:
    """The SHA-256 of a group of raw files: of their SHA-256 hex strings, in the order given (path order),
    each followed by a newline, so a group can be checked against `raw_files` without the file list."""
    return hashlib.sha256("".join(f"{h}\n" for h in sha256s).encode("ascii")).hexdigest()


def raw_file_groups(raw: pd.DataFrame) -> pd.DataFrame:
    """The raw files (as `report_sql.raw_files` lists them: by kind, then path) grouped by day, the `D<n>-`
    that starts the lab's file names; a file without one is a group of its own if it is the only one of its
    kind, else with the others of its kind. Each group: its files by kind, bytes and `group_digest` (for a
    file alone in its group, the file's own SHA-256, to check against the file itself)."""
    names = [os.path.basename(p) for p in raw["path"]]
    days = [m.group(1) if (m := _DAY_OF_FILE.match(n)) else "" for n in names]
    undated = pd.Series(raw["kind"].to_numpy())[[not d for d in days]].value_counts()
    labels = [d or (n if undated[k] == 1 else f"{k} files") for d, n, k in zip(days, names, raw["kind"])]
    order = [(0, int(d[1:]), "") if d else (1, 0, lab) for d, lab in zip(days, labels)]
    frame = raw.assign(group=labels, order=order).reset_index(drop=True)
    rows = []
    for _, part in sorted(frame.groupby("group", sort=False), key=lambda g: g[1]["order"].iloc[0]):
        kinds = part["kind"].value_counts(sort=False)
        files = ", ".join(f"{n} {k}" for k, n in kinds.items())
        superseded = int((part["status"] != "current").sum())
        if superseded:
            files += f" ({superseded} superseded)"
        rows.append({"group": part["group"].iloc[0], "files": files,
                     "bytes": int(part["bytes"].sum()),
                     "digest": part["sha256"].iloc[0] if len(part) == 1 else group_digest(part["sha256"])})
    return pd.DataFrame(rows)


def _provenance(wh, raw: pd.DataFrame | None, plan: dict | None, proto: dict | None, now: datetime,
                analysis_runs: pd.DataFrame | None) -> dict:
    raw, root = _relative_paths(raw)
    groups = build_table(
        "raw_file_groups", "Raw files by day", None if raw is None or raw.empty else raw_file_groups(raw),
        [("group", "day / file", T), ("files", "files", T), ("bytes", "bytes", I),
         ("digest", "group digest (SHA-256)", T)],
        caption="Each group's digest is the SHA-256 of its files' SHA-256s (hex, each followed by a newline, "
                "in the order of the file list: by kind, then path); a file alone in its group shows its own "
                "SHA-256. The files and their SHA-256s are listed one by one in the warehouse table "
                "raw_files (hopstudy sql \"SELECT kind, path, status, sha256 FROM raw_files ORDER BY kind, "
                "path, ingested_at\") and in the HTML report's Provenance section"
                + (f"; files under {root}." if root else "."),
        missing="No raw files ingested yet.")
    table = build_table(
        "raw_files", "Raw files", raw,
        [("path", "file", T), ("kind", "kind", T), ("bytes", "bytes", I), ("status", "status", T),
         ("sha256", "SHA-256", T)],
        caption="Every raw file version ingested, with the SHA-256 of its bytes: each number in this report "
                "traces back to these files" + (f" (paths relative to {root})." if root else "."),
        missing="No raw files ingested yet.")
    last = None
    if analysis_runs is not None and not analysis_runs.empty:
        col = next((c for c in ("finished_at", "created_at", "computed_at", "started_at") if c in analysis_runs), None)
        last = str(analysis_runs.sort_values(col).iloc[-1][col]) if col else None
    return {"raw": table, "groups": groups, "n_files": 0 if raw is None else len(raw),
            "plan_seed": None if plan is None else plan["seed"],
            "plan_id": None if plan is None else plan["plan_id"],
            "plan_sha256": None if plan is None else plan["plan_sha256"],
            "protocol_id": None if proto is None else proto["protocol_id"],
            "protocol_sha256": None if proto is None else proto["sha256"],
            "version": __version__, "generated_at": now.strftime("%Y-%m-%d %H:%M:%S %Z").strip(),
            "warehouse": str(wh.path), "schema_version": wh.schema_version(), "analysis_at": last}


def _design(conds: pd.DataFrame | None, protocol: Protocol | None) -> Design | None:
    """The design of the stored protocol version (its conditions), with the bed's medium."""
    if conds is None or conds.empty:
        return None
    return Design.from_conditions(conds, protocol.bed.medium if protocol is not None else "")


def _simulator_inputs(predictions: dict) -> SimulatorInputs:
    rows = predictions.get("rows")
    calibrated = bool(rows is not None and "calibrated_joules" in rows and rows["calibrated_joules"].notna().any())
    return SimulatorInputs(rows, predictions.get("savings_rows"), predictions.get("mode"), calibrated)


def _verdicts(design: Design | None, tables: dict[str, pd.DataFrame | None], protocol: Protocol | None,
              alpha: float, predictions: dict) -> list[Verdict]:
    if design is None:
        return []
    margin = protocol.analysis.height_margin_mm if protocol is not None else None
    return all_verdicts(design, tables, margin, alpha, _simulator_inputs(predictions))


def collect(wh, now: datetime) -> dict:
    """The template context of the whole report."""
    from hopstudy.store import stats_sql

    known = wh.relations()
    proto, why = report_sql.analysed_protocol(wh, known) if "protocols" in known else (None, "")
    newest = report_sql.latest_protocol(wh) if proto is not None else None
    plan = report_sql.latest_plan(wh, proto and proto["protocol_id"]) if "plans" in known else None
    stale, stale_text = _analysis_state(wh)
    tables = {name: report_sql.read_relation(wh, name, known) for name in ANALYSIS_TABLES}
    raw = report_sql.raw_files(wh, known)
    caveats = []
    if stale_text:
        caveats.append(stale_text)
    if proto is None:
        caveats.append("No protocol stored: run `hopstudy plan PROTOCOL ...` first.")
    elif newest is not None and newest["protocol_id"] != proto["protocol_id"]:
        caveats.append(f"Protocol version {newest['protocol_id']} is stored after {proto['protocol_id']}; the design, "
                       f"analysis plan, tables and verdicts here are those of {proto['protocol_id']}, {why}.")
    stored_protocol = _stored_protocol(proto)
    conds = None if proto is None else report_sql.conditions(wh, proto["protocol_id"])
    protocol = _protocol_section(proto, stored_protocol, conds, plan)
    alpha = float(protocol.get("alpha", 0.05)) if protocol["present"] else 0.05
    onto = (same_design(conds.to_dict("records"), {pid: frame.to_dict("records") for pid, frame
                                                    in stats_sql.conditions_by_version(wh).items()})[1]
            if conds is not None and not conds.empty else {})
    caveats.extend(_version_caveats(wh))
    energy = report_sql.energy_by_condition(wh, known, onto)
    apex = report_sql.apex_by_condition(wh, known, onto)
    predictions = _predictions_section(wh, known, energy, apex, tables, alpha, onto)
    design = _design(conds, stored_protocol)
    verdicts = _verdicts(design, tables, stored_protocol, alpha, predictions)
    by_key = {v.key: v for v in verdicts}
    if not predictions["present"]:
        caveats.append("No simulator predictions stored: run `hopstudy predict PROTOCOL`.")
    traj = _trajectories(wh, known, stored_protocol, predictions["run_id"])
    fit, points = report_sql.passive_fit(wh, known)
    duration = float(protocol.get("duration_min") or 12.0) if protocol["present"] else 12.0
    names = FIGURE_NAMES
    figs = {
        "fig4": figures.condition_means_figure(
            energy if energy is not None else pd.DataFrame(), "joules_per_jump", "joules per jump (mean \u00b1 SE)",
            names["fig4"]),
        "fig5": figures.condition_means_figure(
            apex if apex is not None else pd.DataFrame(), "apex_m", "apex height of the centre of mass (mm, mean \u00b1 SE)",
            names["fig5"], scale=1000.0),
        "fig2": figures.sweep_figure(predictions["sweep"], names["fig2"]),
        "fig8": figures.trajectory_figure(traj.get("ce"), traj.get("ad"), traj.get("leg", 0.27), _traj_caption(traj),
                                          names["fig8"]),
        "fig1": figures.ground_power_figure(traj.get("ce"), traj.get("ad"), traj.get("ground"), _traj_caption(traj),
                                            names["fig1"]),
        "passive": figures.passive_fit_figure(points, _passive_fit(fit, points, duration), duration, names["passive"]),
        "predictions": figures.predictions_figure(predictions["fig_rows"], names["predictions"]),
    }
    title = protocol.get("title") if protocol["present"] else "hopstudy report"
    name = proto["name"] if proto else "study"
    return {
        "title": title or "hopstudy report",
        "study_slug": _slug(name),
        "study_name": name,
        "sections": [{"id": k, "title": t} for k, t in SECTIONS],
        "section_title": dict(SECTIONS),
        "caveats": caveats,
        "stale": stale,
        "verdicts": verdicts,
        "verdict": by_key,
        "protocol": protocol,
        "plan": _plan_section(wh, plan),
        "quality": _quality_section(wh, known, raw, tables, alpha),
        "energy": _energy_tables(tables, alpha, design, by_key, _procedure(tables.get("analysis_runs"),
                                                                          stored_protocol)),
        "savings": _savings_tables(tables, alpha),
        "foot": _foot_tables(tables, alpha, design, by_key),
        "heights": _heights_table(tables, alpha),
        "models": _model_tables(tables, alpha),
        "predictions": predictions,
        "traj": {k: v for k, v in traj.items() if k not in ("ce", "ad", "ground")},
        "passive": {"fit": fit, "n_points": 0 if points is None else len(points), "duration_min": duration},
        "figures": figs,
        "provenance": _provenance(wh, raw, plan, proto, now, tables.get("analysis_runs")),
        "alpha": alpha,
    }


def _traj_caption(traj: dict) -> str:
    if not traj:
        return ""
    return (f"foot {traj['foot'] * 1000:.0f} mm, k = {traj['k']:.0f} N/m, AD d = {traj['d']:.0f} kg/s "
            f"({traj['mode']} mode)")


__all__ = ["FIGURE_NAMES", "SECTIONS", "collect"]
