"""The analysis stage: the paper's tables 1-5 and the checks beside them (section 3), plus the models a
reviewer asks for (whole-design ANOVA, a mixed model per day, power), from the warehouse's accepted data.

Energy is one value per experiment with status 'ok' (joules per jump); height is one value per jump with
decision 'accepted' from such an experiment. Every test comes from `hopstudy.stats`; this module only
chooses the rows, follows the protocol's analysis plan and lays the results out as tables. Results are
versioned by a hash of the input rows (`analysis_runs`), so a changed input makes them stale.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

import numpy as np
import pandas as pd

import hopstudy
from hopstudy.errors import HopstudyError
from hopstudy.protocol import Protocol, stored_protocol
from hopstudy.stats import (
    achieved_power,
    adjust_pvalues,
    anova_oneway,
    compare_two,
    mixed_model_day,
    noninferiority,
    percent_savings,
    power_analysis,
    whole_design_anova,
)
from hopstudy.store import stats_sql
from hopstudy.store.db import Warehouse
from hopstudy.store.plan_sql import load_protocol_json, save_protocol
from hopstudy.versions import design_of, other_design, same_design

NAN = float("nan")
N_BOOT = 4000
CONFIDENCE = 0.95
SAVINGS_TARGETS = (0.05, 0.10, 0.15)
TARGET_POWER = 0.8

# Result table -> the protocol's name for the analysis it belongs to (Protocol.analysis.planned).
ANALYSIS_OF_TABLE = {
    "table1_anova": "table1_anova",
    "table2_pooled": "table2_pooled",
    "table3_pairwise": "table3_pairwise",
    "table4_savings": "table4_savings",
    "savings_by_ad": "table4_savings",
    "table5_foot_size": "table5_foot_size",
    "pooled_by_stiffness": "pooled_by_stiffness",
    "heights_vs_ce": "heights_vs_ce",
    "several_starts": "several_starts",
    "accepted_jump_counts": "accepted_jump_counts",
    "predictions_vs_results": "predictions_vs_results",
    "whole_design_anova": "whole_design",
    "mixed_model": "mixed_model",
    "power_analysis": "power",
}
TABLES = tuple(ANALYSIS_OF_TABLE)
# Analyses built on AD coefficients pooled together: exploratory when the plan says not to pool.
_POOLED_TABLES = ("table2_pooled", "table4_savings", "pooled_by_stiffness")
_NAN_POWER = "power not computable here: the noncentral t tail came back NaN (very large noncentrality)"


@dataclass(frozen=True)
class AnalysisReport:
    """What one `analyze` run did: its id, the hash of its inputs, the plan it followed, row counts
    per table (and how many rows carry a note), and the result tables themselves."""

    analysis_run_id: str
    created_at: datetime
    input_hash: str
    protocol_id: str
    data_protocol_id: str
    hopstudy_version: str
    alpha: float
    two_sample_procedure: str
    n_experiments_used: int
    n_experiments_excluded: int
    n_jumps_used: int
    table_rows: Mapping[str, int]
    note_rows: Mapping[str, int]
    exploratory_tables: tuple[str, ...]
    elapsed_s: float
    tables: Mapping[str, pd.DataFrame] = field(repr=False)
    versions: tuple[VersionShare, ...] = ()

    @property
    def pooled_versions(self) -> tuple[VersionShare, ...]:
        return tuple(v for v in self.versions if v.pooled)

    @property
    def other_versions(self) -> tuple[VersionShare, ...]:
        return tuple(v for v in self.versions if not v.pooled)


@dataclass(frozen=True)
class VersionShare:
    """The experiments of one stored protocol version (every status, and how many are usable) and whether
    the analysis pooled them: a version of the same design (same condition codes, same physical values per
    code) is pooled by code; another design is left out, with the reason."""

    protocol_id: str
    n_experiments: int
    n_usable: int
    pooled: bool
    reason: str = ""


@dataclass(frozen=True)
class _Plan:
    alpha: float
    procedure: str
    pool: bool
    p_adjust: tuple[str, ...]
    seed: int
    planned: frozenset[str]
    height_margin_mm: float


_Sample = tuple[np.ndarray, list[str]]
_EMPTY: _Sample = (np.empty(0), [])


# ---------------------------------------------------------------- public stage


def analyze(wh: Warehouse, protocol: Protocol | None = None, source_path: object = None) -> AnalysisReport:
    """Compute every result table from the warehouse's accepted data and store them as a new run
    (replacing the previous run's rows). Without a protocol, the stored protocol that most usable
    experiments belong to is analysed; a given one is stored (if it is not yet) so that the report
    follows the same version."""
    if wh.read_only:
        raise HopstudyError(f"{wh.path}: analyze needs a writable warehouse")
    started = time.perf_counter()
    if protocol is None:
        protocol = _stored_protocol(wh)
    else:
        save_protocol(wh, protocol, None if source_path is None else str(source_path))
    a = protocol.analysis
    plan = _Plan(a.alpha, a.two_sample_procedure, a.pool_ad_coefficients, tuple(a.p_adjust), a.bootstrap_seed,
                 frozenset(a.planned), a.height_margin_mm)
    digest = stats_sql.input_hash(wh)
    data = _load(wh, protocol)

    tables: dict[str, pd.DataFrame] = {}
    tables["table1_anova"] = _table1(data, plan)
    tables["table2_pooled"], tables["table4_savings"] = _tests_and_savings(data, plan, pooled=True)
    tables["table3_pairwise"], tables["savings_by_ad"] = _tests_and_savings(data, plan, pooled=False)
    tables["table5_foot_size"] = _table5(data, plan)
    tables["pooled_by_stiffness"] = _pooled_by_stiffness(data, plan)
    tables["heights_vs_ce"] = _heights(data, plan)
    tables["several_starts"] = _several_starts(data, plan)
    tables["accepted_jump_counts"] = _jump_counts(data)
    tables["predictions_vs_results"] = _predictions_vs_results(data, plan, tables)
    tables["whole_design_anova"] = _whole_design(data)
    tables["mixed_model"] = _mixed_model(data)
    tables["power_analysis"] = _power(data, plan, tables["table1_anova"])

    created = datetime.now(UTC)
    run_id = f"{created:%Y%m%dT%H%M%S%f}Z-{digest[:8]}"
    exploratory = []
    for name, frame in tables.items():
        unplanned = ANALYSIS_OF_TABLE[name] not in plan.planned
        if unplanned:
            exploratory.append(name)
        flags = pd.Series(unplanned, index=frame.index, dtype=bool)
        if not plan.pool and name in _POOLED_TABLES:
            flags[:] = True
        if not plan.pool and name == "table5_foot_size" and len(frame):
            flags |= frame["pooled"].fillna(False).astype(bool)
        frame["exploratory"] = flags
        frame["analysis_run_id"] = run_id

    table_rows = {name: len(frame) for name, frame in tables.items()}
    note_rows = {name: int(frame["note"].notna().sum()) for name, frame in tables.items()}
    elapsed = time.perf_counter() - started
    run = {
        "analysis_run_id": run_id, "created_at": created, "input_hash": digest,
        "protocol_id": protocol.protocol_id, "data_protocol_id": data.data_protocol_id,
        "hopstudy_version": hopstudy.__version__, "alpha": plan.alpha,
        "two_sample_procedure": plan.procedure, "pool_ad_coefficients": plan.pool, "p_adjust": plan.p_adjust,
        "planned": sorted(plan.planned), "bootstrap_seed": plan.seed, "n_boot": N_BOOT,
        "n_experiments_used": len(data.used), "n_experiments_excluded": len(data.experiments) - len(data.used),
        "n_jumps_used": len(data.accepted), "elapsed_s": elapsed,
        "tables": {"rows": table_rows, "notes": note_rows,
                   "protocol_versions": [v.__dict__ for v in data.versions]},
    }
    stats_sql.write_analysis(wh, run, tables)
    return AnalysisReport(
        analysis_run_id=run_id, created_at=created, input_hash=digest, protocol_id=protocol.protocol_id,
        data_protocol_id=data.data_protocol_id, hopstudy_version=hopstudy.__version__, alpha=plan.alpha,
        two_sample_procedure=plan.procedure,
        n_experiments_used=len(data.used), n_experiments_excluded=len(data.experiments) - len(data.used),
        n_jumps_used=len(data.accepted), table_rows=table_rows, note_rows=note_rows,
        exploratory_tables=tuple(exploratory), elapsed_s=time.perf_counter() - started, tables=tables,
        versions=data.versions)


def version_lines(report: AnalysisReport) -> list[str]:
    """One line naming the stored protocol versions pooled (when more than one), and one line per version
    of another design whose experiments are not in this analysis, with the reason."""
    lines = []
    pooled = report.pooled_versions
    if len(pooled) > 1:
        lines.append(f"pooled {len(pooled)} versions of the same design by condition code: "
                     + ", ".join(f"{v.protocol_id} ({v.n_experiments} experiments)" for v in pooled))
    lines.extend(f"not in this analysis: {v.n_experiments} experiments ({v.n_usable} usable) of protocol version"
                 f" {v.protocol_id}, {v.reason}" for v in report.other_versions)
    return lines


def _stored_protocol(wh: Warehouse) -> Protocol:
    ids = stats_sql.protocol_ids_in_use(wh)
    pid = ids[0] if ids else stats_sql.newest_protocol_id(wh)
    content = load_protocol_json(wh, pid) if pid else None
    if content is None:
        raise HopstudyError(f"{wh.path}: no protocol stored in the warehouse (run `hopstudy plan` first)")
    return stored_protocol(content, f"{wh.path}: stored protocol {pid}")


# ---------------------------------------------------------------- inputs


@dataclass
class _Data:
    data_protocol_id: str
    versions: tuple[VersionShare, ...]
    conditions: pd.DataFrame
    experiments: pd.DataFrame
    used: pd.DataFrame
    jumps: pd.DataFrame
    accepted: pd.DataFrame
    has_jumps: bool
    predictions: pd.DataFrame
    energy: dict[str, _Sample]
    apex: dict[str, _Sample]
    feet: list[float]
    gains: list[float]
    ad_gains: list[float]
    key: dict[tuple[float, float, float | None], str]
    stiffness_of: dict[float, float]
    coefficient_of: dict[float, float]

    def cid(self, foot: float, gain: float, ad: float | None) -> str:
        return self.key[(foot, gain, ad)]

    def cond(self, cid: str) -> pd.Series:
        return self.conditions.loc[cid]

    def stiffness(self, gain: float) -> float:
        return self.stiffness_of[gain]

    def coefficient(self, ad: float) -> float:
        return self.coefficient_of[ad]


def _groups(frame: pd.DataFrame, value: str, ident: str) -> dict[str, _Sample]:
    return {str(cid): (sub[value].to_numpy(dtype=float), sub[ident].astype(str).tolist())
            for cid, sub in frame.groupby("condition_id", sort=False)}


def _conditions(wh: Warehouse, protocol: Protocol) -> tuple[pd.DataFrame, pd.DataFrame, dict[str, str],
                                                             tuple[VersionShare, ...]]:
    """The conditions the tables name, the experiments of every stored version with the same design
    (same condition codes with the same physical values) mapped onto them by code, that map (stored
    condition_id -> the tables' condition_id), and each stored version's share. The conditions are this
    version's, or, when no experiment belongs to it (a revised analysis plan is a new version), those of
    the same-design version with the most usable experiments. Versions of another design are not pooled."""
    own = pd.DataFrame([c.__dict__ for c in protocol.conditions()])
    counts = stats_sql.experiments_per_version(wh)
    stored = {pid: own if pid == protocol.protocol_id else frame
              for pid, frame in stats_sql.conditions_by_version(wh).items()}
    records = {pid: frame.to_dict("records") for pid, frame in stored.items()}
    same, _ = same_design(own.to_dict("records"), records)
    conds = stored[same[0]] if same and protocol.protocol_id not in same else own
    same, onto = same_design(conds.to_dict("records"), records)
    exps = stats_sql.load_experiments(wh, list(onto))
    exps["condition_id"] = exps["condition_id"].map(onto)
    ours = design_of(conds.to_dict("records"))
    shares = tuple(VersionShare(pid, n, ok, pid in same,
                                "" if pid in same else other_design(design_of(records[pid]), ours))
                   for pid, n, ok in counts)
    return conds.set_index("condition_id", drop=False).rename_axis(None), exps, onto, shares


def _load(wh: Warehouse, protocol: Protocol) -> _Data:
    conds, exps, onto, shares = _conditions(wh, protocol)
    exps["joules_per_jump"] = pd.to_numeric(exps["joules_per_jump"], errors="coerce")
    ok = (exps["status"] == "ok") & np.isfinite(exps["joules_per_jump"].to_numpy(dtype=float, na_value=np.nan))
    used = exps[ok].reset_index(drop=True)
    has_jumps = wh.has_relation("jumps")
    jumps = stats_sql.load_jumps(wh, exps["experiment_id"].astype(str).unique().tolist())
    # An experiment's jumps count when one of its current runs is usable (a repeated run has one pot log).
    by_id = exps.assign(usable=exps["status"] == "ok").groupby("experiment_id", sort=True).agg(
        condition_id=("condition_id", "first"), usable=("usable", "any"))
    jumps = jumps.assign(condition_id=jumps["experiment_id"].map(by_id["condition_id"]),
                         experiment_status=jumps["experiment_id"].map(by_id["usable"]).map({True: "ok", False: "excluded"}))
    jumps["apex_m"] = pd.to_numeric(jumps["apex_m"], errors="coerce")
    accepted = jumps[(jumps["decision"] == "accepted") & (jumps["experiment_status"] == "ok")
                     & jumps["apex_m"].notna()].reset_index(drop=True)
    ad_rows = conds[conds["controller"] == "AD"]
    key = {(r.foot_radius_m, r.extension_gain, None if r.controller == "CE" else r.ad_gain): r.condition_id
           for r in conds.itertuples()}
    predictions = stats_sql.load_predictions(wh, list(onto))
    if not predictions.empty:
        predictions["condition_id"] = predictions["condition_id"].map(onto)
    return _Data(
        data_protocol_id=str(conds["protocol_id"].iloc[0]) if len(conds) else protocol.protocol_id,
        versions=shares,
        conditions=conds, experiments=exps, used=used, jumps=jumps, accepted=accepted, has_jumps=has_jumps,
        predictions=predictions,
        energy=_groups(used, "joules_per_jump", "experiment_id"), apex=_groups(accepted, "apex_m", "jump_id"),
        feet=sorted(conds["foot_radius_m"].unique().tolist()),
        gains=sorted(conds["extension_gain"].unique().tolist(), key=lambda g: protocol.conversions.stiffness(g)),
        ad_gains=sorted(ad_rows["ad_gain"].unique().tolist()), key=key,
        stiffness_of=dict(zip(conds["extension_gain"], conds["extension_stiffness_n_per_m"].astype(float))),
        coefficient_of=dict(zip(ad_rows["ad_gain"], ad_rows["ad_coefficient_kg_per_s"].astype(float))))


def _sample(groups: dict[str, _Sample], cids: Sequence[str]) -> _Sample:
    parts = [groups[c] for c in cids if c in groups]
    if not parts:
        return _EMPTY
    return np.concatenate([p[0] for p in parts]), [i for p in parts for i in p[1]]


# ---------------------------------------------------------------- row builders


def _none_if_nan(x: Any) -> Any:
    if isinstance(x, float) and math.isnan(x):
        return None
    return x


def _join_notes(*notes: str | None) -> str | None:
    parts = list(dict.fromkeys(n for n in notes if n))
    return "; ".join(parts) if parts else None


def _two_sample(plan: _Plan, a: _Sample, b: _Sample, labels: tuple[str, str] = ("ad", "ce"),
                stem: str = "", unit: str = "") -> dict[str, Any]:
    """The protocol's two-sample procedure on a vs b (differences a - b), Welch's result beside it."""
    r = compare_two(a[0], b[0], alpha=plan.alpha, procedure=plan.procedure)
    test, t, df, p = r.test, r.statistic, r.df, r.pvalue
    lo, hi = r.mean_diff_ci_low, r.mean_diff_ci_high
    la, lb = labels
    return {
        f"n_{la}": r.n_a, f"n_{lb}": r.n_b,
        f"mean_{stem}{la}{unit}": r.mean_a, f"mean_{stem}{lb}{unit}": r.mean_b,
        f"sd_{stem}{la}{unit}": r.sd_a, f"sd_{stem}{lb}{unit}": r.sd_b,
        f"se_{stem}{la}{unit}": r.se_a, f"se_{stem}{lb}{unit}": r.se_b,
        "f_statistic": r.f_test.statistic, "f_df_num": r.f_test.df_num, "f_df_den": r.f_test.df_den,
        "f_test_p": r.f_test.pvalue, "test": test, "t_statistic": t, "df": df, "p_value": p,
        "student_t_statistic": r.student_statistic, "student_df": r.student_df,
        "student_p_value": r.student_pvalue, "welch_t_statistic": r.welch_statistic, "welch_df": r.welch_df,
        "welch_p_value": r.welch_pvalue, f"mean_diff{unit}": r.mean_diff, f"mean_diff_ci_low{unit}": lo,
        f"mean_diff_ci_high{unit}": hi, "hedges_g": r.hedges_g, "hedges_g_ci_low": r.hedges_g_ci_low,
        "hedges_g_ci_high": r.hedges_g_ci_high, "cohens_d": r.cohens_d,
        "significant": None if math.isnan(p) else bool(p < plan.alpha),
        "note": _join_notes(r.note), "input_ids": [*a[1], *b[1]],
    }


def _savings(plan: _Plan, ce: _Sample, ad: _Sample) -> dict[str, Any]:
    """Percent savings of AD against CE with the Fieller CI (the table's CI) and delta and bootstrap beside."""
    fie = percent_savings(ce[0], ad[0], method="fieller", confidence=CONFIDENCE)
    dlt = percent_savings(ce[0], ad[0], method="delta", confidence=CONFIDENCE)
    boot = percent_savings(ce[0], ad[0], method="bootstrap", confidence=CONFIDENCE, seed=plan.seed,
                           n_boot=N_BOOT)
    return {
        "savings_pct": fie.savings_pct, "ci_low_pct": fie.ci_low_pct, "ci_high_pct": fie.ci_high_pct,
        "ci_method": "fieller", "confidence": CONFIDENCE, "fieller_g": fie.g, "delta_se_pct": dlt.se_pct,
        "delta_low_pct": dlt.ci_low_pct, "delta_high_pct": dlt.ci_high_pct,
        "bootstrap_low_pct": boot.ci_low_pct, "bootstrap_high_pct": boot.ci_high_pct,
        "bootstrap_seed": plan.seed, "n_boot": N_BOOT,
        "_note": _join_notes(fie.note, dlt.note, boot.note),
    }


def _with_savings(row: dict[str, Any], saving: dict[str, Any]) -> dict[str, Any]:
    note = saving.pop("_note")
    merged = {**row, **saving}
    merged["note"] = _join_notes(row["note"], note)
    return merged


def _adjust(frame: pd.DataFrame, mask: pd.Series | None = None) -> pd.DataFrame:
    """Holm and BH adjusted p-values over the rows of `mask` (all rows by default); NaN stays NaN."""
    if "p_holm" not in frame.columns:
        frame["p_holm"] = NAN
        frame["p_bh"] = NAN
    if frame.empty:
        return frame
    rows = frame.index if mask is None else frame.index[mask.to_numpy()]
    p = frame.loc[rows, "p_value"].to_numpy(dtype=float, na_value=np.nan)
    frame.loc[rows, "p_holm"] = adjust_pvalues(p, "holm")
    frame.loc[rows, "p_bh"] = adjust_pvalues(p, "bh")
    return frame


def _frame(rows: list[dict[str, Any]], columns: Sequence[str] = ()) -> pd.DataFrame:
    frame = pd.DataFrame(rows)
    for c in columns:
        if c not in frame.columns:
            frame[c] = None
    if "note" not in frame.columns:
        frame["note"] = None
    return frame


def _design(data: _Data, foot: float | None, gain: float, ad: float | None = None) -> dict[str, Any]:
    row: dict[str, Any] = {}
    if foot is not None:
        row["foot_radius_m"] = foot
    row["extension_stiffness_n_per_m"] = data.stiffness(gain)
    row["extension_gain"] = gain
    if ad is not None:
        row["ad_coefficient_kg_per_s"] = data.coefficient(ad)
        row["ad_gain"] = ad
    return row


# ---------------------------------------------------------------- the paper's tables


def _table1(data: _Data, plan: _Plan) -> pd.DataFrame:
    """Per foot x stiffness: one-way ANOVA of energy across the AD coefficients (CE excluded)."""
    rows = []
    for foot in data.feet:
        for gain in data.gains:
            present = [(ad, data.energy[c]) for ad in data.ad_gains
                       if (c := data.cid(foot, gain, ad)) in data.energy]
            missing = [data.coefficient(ad) for ad in data.ad_gains if data.cid(foot, gain, ad) not in data.energy]
            res = anova_oneway([s[0] for _, s in present])
            note = _join_notes(
                f"AD coefficient(s) {[round(m, 2) for m in missing]} kg/s have no usable experiments; "
                f"ANOVA over the other {len(present)}" if missing else "", res.note)
            rows.append({
                **_design(data, foot, gain), "k_groups": res.k_groups, "n_total": res.n_total,
                "ad_coefficients_kg_per_s": [data.coefficient(ad) for ad, _ in present],
                "group_n": list(res.group_n), "group_means": list(res.group_means),
                "group_sds": list(res.group_sds),
                "group_ses": [s / math.sqrt(n) if n else NAN for s, n in zip(res.group_sds, res.group_n)],
                "f_statistic": res.statistic, "df_between": res.df_between, "df_within": res.df_within,
                "ss_between": res.ss_between, "ss_within": res.ss_within, "ms_between": res.ms_between,
                "ms_within": res.ms_within, "p_value": res.pvalue, "eta_squared": res.eta_squared,
                "omega_squared": res.omega_squared, "omega_squared_ci_low": res.omega_squared_ci_low,
                "omega_squared_ci_high": res.omega_squared_ci_high,
                "significant": None if math.isnan(res.pvalue) else bool(res.pvalue < plan.alpha),
                "note": note, "input_ids": [i for _, s in present for i in s[1]],
            })
    return _adjust(_frame(rows))


def _tests_and_savings(data: _Data, plan: _Plan, pooled: bool) -> tuple[pd.DataFrame, pd.DataFrame]:
    """AD vs CE per foot x stiffness with the savings beside: pooled over the AD coefficients (Table 2 and
    Table 4) or per AD coefficient (Table 3, adjusted over all its tests, and the savings per coefficient)."""
    tests, savings = [], []
    for foot in data.feet:
        for gain in data.gains:
            ce = _sample(data.energy, [data.cid(foot, gain, None)])
            for members in ([data.ad_gains] if pooled else [[g] for g in data.ad_gains]):
                ad = _sample(data.energy, [data.cid(foot, gain, g) for g in members])
                row = {**_design(data, foot, gain, None if pooled else members[0]), **_two_sample(plan, ad, ce)}
                tests.append(row)
                savings.append(_with_savings(dict(row), _savings(plan, ce, ad)))
    table = _adjust(_frame(tests))
    with_savings = _frame(savings)
    with_savings["p_holm"], with_savings["p_bh"] = table["p_holm"].to_numpy(), table["p_bh"].to_numpy()
    return table, with_savings


def _table5(data: _Data, plan: _Plan) -> pd.DataFrame:
    """Foot-size effect: large vs small foot per stiffness x AD coefficient, per stiffness with AD pooled,
    and for CE (prediction 1 of section 3.3)."""
    rows = []
    large, small = (data.feet[-1], data.feet[0]) if data.feet else (NAN, NAN)
    one_foot = len(data.feet) < 2
    extra = len(data.feet) > 2
    for gain in data.gains:
        cases: list[tuple[float | None, str, bool, list[float | None]]] = [
            (g, "AD", False, [g]) for g in data.ad_gains]
        cases.append((None, "AD", True, list(data.ad_gains)))
        cases.append((None, "CE", False, [None]))
        for ad, controller, pooled, members in cases:
            big = _sample(data.energy, [] if one_foot else [data.cid(large, gain, m) for m in members])
            little = _sample(data.energy, [] if one_foot else [data.cid(small, gain, m) for m in members])
            row = {**_design(data, None, gain, ad), "controller": controller, "pooled": pooled,
                   "foot_large_m": large, "foot_small_m": small,
                   **_two_sample(plan, big, little, labels=("large", "small")),
                   "family": "foot_size_ce" if controller == "CE" else "foot_size_ad"}
            if ad is None:
                row["ad_coefficient_kg_per_s"], row["ad_gain"] = None, None
            if one_foot:
                row["note"] = _join_notes("the protocol has a single foot size; no foot-size comparison",
                                          row["note"])
            elif extra:
                row["note"] = _join_notes(f"{len(data.feet)} foot sizes: largest vs smallest compared",
                                          row["note"])
            rows.append(row)
    frame = _frame(rows)
    if frame.empty:
        return frame
    _adjust(frame, frame["family"] == "foot_size_ad")
    return _adjust(frame, frame["family"] == "foot_size_ce")


def _pooled_by_stiffness(data: _Data, plan: _Plan) -> pd.DataFrame:
    """Per stiffness, pooled across AD coefficients and foot sizes: AD vs CE (section 3.1)."""
    rows = []
    for gain in data.gains:
        ad = _sample(data.energy, [data.cid(f, gain, g) for f in data.feet for g in data.ad_gains])
        ce = _sample(data.energy, [data.cid(f, gain, None) for f in data.feet])
        row = {**_design(data, None, gain), **_two_sample(plan, ad, ce)}
        fie = percent_savings(ce[0], ad[0], method="fieller", confidence=CONFIDENCE)
        row.update(savings_pct=fie.savings_pct, ci_low_pct=fie.ci_low_pct, ci_high_pct=fie.ci_high_pct,
                   note=_join_notes(row["note"], fie.note))
        rows.append(row)
    return _adjust(_frame(rows))


def _heights(data: _Data, plan: _Plan) -> pd.DataFrame:
    """Per condition, apex heights of accepted jumps: AD vs its CE, difference in millimetres, and whether
    AD keeps the jump height: the non-inferiority test against the plan's margin (same variance choice as
    the difference test beside it) with the TOST equivalence p on +-margin."""
    rows = []
    exp_of = (data.accepted.set_index("jump_id")["experiment_id"].astype(str).to_dict()
              if len(data.accepted) else {})
    for foot in data.feet:
        for gain in data.gains:
            ce = _sample(data.apex, [data.cid(foot, gain, None)])
            for g in data.ad_gains:
                ad = _sample(data.apex, [data.cid(foot, gain, g)])
                row = {**_design(data, foot, gain, g),
                       **_two_sample(plan, ad, ce, stem="apex_", unit="_m")}
                row["n_experiments_ad"] = len({exp_of[j] for j in ad[1]})
                row["n_experiments_ce"] = len({exp_of[j] for j in ce[1]})
                for src, dst in (("mean_diff_m", "diff_mm"), ("mean_diff_ci_low_m", "diff_ci_low_mm"),
                                 ("mean_diff_ci_high_m", "diff_ci_high_mm")):
                    row[dst] = 1000.0 * row.pop(src)
                ni = noninferiority(ad[0], ce[0], plan.height_margin_mm / 1000.0, plan.alpha, plan.procedure)
                row.update(margin_mm=plan.height_margin_mm, noninferiority_p_value=ni.pvalue,
                           noninferior=ni.noninferior, equivalence_p_value=ni.equivalence_pvalue)
                if not math.isnan(ni.pvalue):  # else it failed as the difference test did, whose note says why
                    row["note"] = _join_notes(row["note"], ni.note)
                if not data.has_jumps:
                    row["note"] = _join_notes("no jumps in the warehouse yet (run `hopstudy jumps`)", row["note"])
                elif not ad[1] or not ce[1]:
                    row["note"] = _join_notes("no accepted jumps for this comparison (review pending?)",
                                              row["note"])
                rows.append(row)
    return _adjust(_frame(rows))


def _several_starts(data: _Data, plan: _Plan) -> pd.DataFrame:
    """Energy of experiments that needed several starts vs one start: per condition, overall, and
    overall on deviations from each condition's mean (so the conditions do not confound it)."""
    used = data.used
    several = used["starts"].fillna(1).to_numpy() > 1
    rows = []
    for cid, c in data.conditions.iterrows():
        sub = used["condition_id"].to_numpy() == cid
        a = (used.loc[sub & several, "joules_per_jump"].to_numpy(float),
             used.loc[sub & several, "experiment_id"].astype(str).tolist())
        b = (used.loc[sub & ~several, "joules_per_jump"].to_numpy(float),
             used.loc[sub & ~several, "experiment_id"].astype(str).tolist())
        rows.append({"scope": "condition", "condition_id": cid, "code": c["code"],
                     "foot_radius_m": c["foot_radius_m"],
                     "extension_stiffness_n_per_m": c["extension_stiffness_n_per_m"],
                     "controller": c["controller"],
                     "ad_coefficient_kg_per_s": _none_if_nan(c["ad_coefficient_kg_per_s"]),
                     **_two_sample(plan, a, b, labels=("several", "one"))})
    ids = used["experiment_id"].astype(str)
    values = used["joules_per_jump"].to_numpy(float)
    centred = values - used.groupby("condition_id")["joules_per_jump"].transform("mean").to_numpy(float)
    for scope, v in (("overall", values), ("overall_within_condition", centred)):
        row = {"scope": scope, **_two_sample(plan, (v[several], ids[several].tolist()),
                                             (v[~several], ids[~several].tolist()), labels=("several", "one"))}
        if scope == "overall":
            row["note"] = _join_notes("conditions pooled as they are: condition differences confound this "
                                      "comparison (see overall_within_condition)", row["note"])
        rows.append(row)
    frame = _frame(rows, ["condition_id", "code", "foot_radius_m", "extension_stiffness_n_per_m", "controller",
                          "ad_coefficient_kg_per_s"])
    return _adjust(frame, frame["scope"] == "condition")


def _jump_counts(data: _Data) -> pd.DataFrame:
    """Per condition: detected, accepted, rejected and pending jumps (paper: 185-272 accepted)."""
    live = data.experiments
    j = data.jumps
    tally = pd.crosstab(j["condition_id"], j["decision"]) if len(j) else pd.DataFrame()
    used = j[(j["decision"] == "accepted") & (j["experiment_status"] == "ok")].groupby("condition_id").size()
    exps_of = {cid: g for cid, g in live.groupby("condition_id")}
    rows = []
    for cid, c in data.conditions.iterrows():
        exps = exps_of.get(cid, live.iloc[:0])
        counts = tally.loc[cid] if cid in tally.index else pd.Series(dtype=int)
        n = {d: int(counts.get(d, 0)) for d in ("accepted", "rejected", "pending")}
        detected = int(counts.sum())
        note = None
        if not data.has_jumps:
            note = "no jumps in the warehouse yet (run `hopstudy jumps`)"
        elif exps.empty:
            note = "no experiments of this condition yet"
        elif detected == 0:
            note = "no jumps detected for this condition's experiments"
        elif n["pending"]:
            note = f"{n['pending']} jump(s) still pending review"
        rows.append({
            "condition_id": cid, "code": c["code"], "foot_radius_m": c["foot_radius_m"],
            "extension_stiffness_n_per_m": c["extension_stiffness_n_per_m"], "extension_gain": c["extension_gain"],
            "controller": c["controller"], "ad_coefficient_kg_per_s": _none_if_nan(c["ad_coefficient_kg_per_s"]),
            "ad_gain": _none_if_nan(c["ad_gain"]), "n_experiments": int(exps["experiment_id"].nunique()),
            "n_experiments_ok": int((exps["status"] == "ok").sum()), "detected": detected, **n,
            "accepted_used": int(used.get(cid, 0)),
            "accepted_share": n["accepted"] / detected if detected else None,
            "note": note, "input_ids": sorted(exps["experiment_id"].astype(str).unique().tolist()),
        })
    return _frame(rows)


# ---------------------------------------------------------------- predictions vs results (section 3.3)


def _fmt_p(p: float) -> str:
    return "p n/a" if p is None or (isinstance(p, float) and math.isnan(p)) else f"p = {p:.3g}"


def _check(prediction: str, statement: str, holds: bool | None, evidence: str, p: float | None = None,
           note: str | None = None, ids: Sequence[str] = ()) -> dict[str, Any]:
    verdict = "untestable" if holds is None else ("holds" if holds else "does not hold")
    return {"kind": "check", "prediction": prediction, "statement": statement, "verdict": verdict,
            "holds": holds, "evidence": evidence, "p_value": p, "note": note, "input_ids": list(ids)}


def _ordering_check(frame: pd.DataFrame, data: _Data, prediction: str, statement: str,
                    value: str, label: str) -> dict[str, Any]:
    """Small foot + stiff spring saves most and large foot + soft spring least, on `value` of `frame`."""
    if len(data.feet) < 2 or len(data.gains) < 2:
        return _check(prediction, statement, None, "", note="needs two foot sizes and two stiffnesses")
    stiff, soft = data.stiffness(data.gains[-1]), data.stiffness(data.gains[0])
    vals = {(r.foot_radius_m, r.extension_stiffness_n_per_m): getattr(r, value) for r in frame.itertuples()}
    evidence = "; ".join(f"{f:g} m / {k:g} N/m: {v:.1f} %" for (f, k), v in vals.items() if v is not None
                         and not math.isnan(v))
    finite = {k: v for k, v in vals.items() if v is not None and not math.isnan(v)}
    if len(finite) < len(vals) or not finite:
        return _check(prediction, statement, None, evidence, note=f"{label} savings missing for some cells")
    best, worst = (data.feet[0], stiff), (data.feet[-1], soft)
    holds = finite[best] == max(finite.values()) and finite[worst] == min(finite.values())
    ids = sorted({i for ids in frame.get("input_ids", pd.Series([], dtype=object)) for i in ids})
    return _check(prediction, statement, bool(holds), f"{label} savings: {evidence}", ids=ids)


def _predictions_vs_results(data: _Data, plan: _Plan, tables: dict[str, pd.DataFrame]) -> pd.DataFrame:
    rows = []
    t5 = tables["table5_foot_size"]
    ce_rows = t5[t5["controller"] == "CE"] if len(t5) else t5
    statement = "CE cost is nearly independent of foot size (no significant large- vs small-foot difference)"
    tested = ce_rows[ce_rows["p_value"].notna()] if len(ce_rows) else ce_rows
    evidence = "; ".join(
        f"{r.extension_stiffness_n_per_m:g} N/m: large {r.mean_large:.3g} J vs small {r.mean_small:.3g} J, "
        f"{_fmt_p(r.p_value)} ({r.test})" for r in tested.itertuples())
    if tested.empty:
        rows.append(_check("ce_independent_of_foot_size", statement, None, evidence,
                           note="no CE foot-size comparison could be tested"))
    else:
        holds = bool((tested["p_value"] >= plan.alpha).all())
        rows.append(_check("ce_independent_of_foot_size", statement, holds,
                           f"{evidence} (threshold p < {plan.alpha:g})", p=float(tested["p_value"].min()),
                           ids=sorted({i for ids in tested["input_ids"] for i in ids})))

    rows.append(_ordering_check(
        tables["table4_savings"], data, "savings_ordering",
        "Savings are largest with the small foot and stiff spring and smallest with the large foot and soft "
        "spring (Table 4)", "savings_pct", "measured"))

    by_ad = tables["savings_by_ad"]
    statement = "For the same stiffness and AD coefficient, the smaller foot saves more"
    pairs, wins, parts = 0, 0, []
    if len(data.feet) >= 2 and len(by_ad):
        for gain in data.gains:
            for g in data.ad_gains:
                cell = by_ad[(by_ad["extension_gain"] == gain) & (by_ad["ad_gain"] == g)]
                s_small = cell.loc[cell["foot_radius_m"] == data.feet[0], "savings_pct"]
                s_large = cell.loc[cell["foot_radius_m"] == data.feet[-1], "savings_pct"]
                if s_small.empty or s_large.empty or s_small.isna().any() or s_large.isna().any():
                    continue
                pairs += 1
                wins += int(s_small.iloc[0] > s_large.iloc[0])
                parts.append(f"{data.stiffness(gain):g} N/m, {data.coefficient(g):g} kg/s: "
                             f"{s_small.iloc[0]:.1f} % vs {s_large.iloc[0]:.1f} %")
    if pairs:
        rows.append(_check("smaller_foot_saves_more", statement, wins == pairs,
                           f"smaller foot saves more in {wins} of {pairs} stiffness x AD pairs: "
                           + "; ".join(parts)))
    else:
        rows.append(_check("smaller_foot_saves_more", statement, None, "",
                           note="no pair with savings on both feet"))

    rows.extend(_prediction_rows(data, tables))
    return _frame(rows, ["prediction", "statement", "verdict", "holds", "evidence", "p_value", "condition_id"])


def _prediction_rows(data: _Data, tables: dict[str, pd.DataFrame]) -> list[dict[str, Any]]:
    """The simulator's ordering check and, per condition, raw and calibrated predictions beside the
    measured mean (only when the warehouse has predictions for these conditions)."""
    statement = "The simulator's savings ordering across foot x stiffness matches the measured one"
    pred = data.predictions
    if pred.empty:
        return [_check("simulated_savings_ordering", statement, None, "",
                       note="no simulator predictions for these conditions (run `hopstudy predict`)")]
    pred = pred.drop_duplicates("condition_id", keep="last").set_index("condition_id")
    use_cal = pred["calibrated_joules"].notna().all()
    basis = "calibrated_joules" if use_cal else "joules"
    rows, cells = [], []
    for foot in data.feet:
        for gain in data.gains:
            ce_id = data.cid(foot, gain, None)
            ce_meas = data.energy.get(ce_id, _EMPTY)[0]
            ce_mean = float(np.mean(ce_meas)) if ce_meas.size else NAN
            ce_pred = float(pred.loc[ce_id, basis]) if ce_id in pred.index else NAN
            ad_preds = []
            for ad in [None, *data.ad_gains]:
                cid = data.cid(foot, gain, ad)
                c = data.cond(cid)
                vals, ids = data.energy.get(cid, _EMPTY)
                n = int(vals.size)
                mean = float(np.mean(vals)) if n else NAN
                sd = float(np.std(vals, ddof=1)) if n > 1 else NAN
                have = cid in pred.index
                raw = float(pred.loc[cid, "joules"]) if have else NAN
                cal = (float(pred.loc[cid, "calibrated_joules"])
                       if have and pd.notna(pred.loc[cid, "calibrated_joules"]) else NAN)
                off = (float(pred.loc[cid, "calibration_offset_j"])
                       if have and pd.notna(pred.loc[cid, "calibration_offset_j"]) else NAN)
                this_pred = float(pred.loc[cid, basis]) if have else NAN
                if ad is not None:
                    ad_preds.append(this_pred)
                notes = [] if have else ["no simulator prediction for this condition"]
                if n == 0:
                    notes.append("no usable experiments for this condition")
                rows.append({
                    "kind": "condition", "prediction": None,
                    "statement": f"simulator prediction beside the measured mean; predicted savings from {basis}",
                    "condition_id": cid, "code": c["code"],
                    "foot_radius_m": foot, "extension_stiffness_n_per_m": data.stiffness(gain),
                    "controller": c["controller"],
                    "ad_coefficient_kg_per_s": _none_if_nan(c["ad_coefficient_kg_per_s"]),
                    "n": n, "measured_mean_j": mean, "measured_sd_j": sd,
                    "measured_se_j": sd / math.sqrt(n) if n > 1 else NAN, "predicted_j": raw, "calibrated_j": cal,
                    "calibration_offset_j": off, "diff_predicted_j": raw - mean, "diff_calibrated_j": cal - mean,
                    "measured_savings_pct": 100.0 * (ce_mean - mean) / ce_mean if ad is not None else NAN,
                    "predicted_savings_pct": 100.0 * (ce_pred - this_pred) / ce_pred if ad is not None else NAN,
                    "prediction_run_id": pred.loc[cid, "run_id"] if have else None,
                    "prediction_mode": pred.loc[cid, "mode"] if have else None,
                    "note": _join_notes(*notes), "input_ids": ids,
                })
            pred_ad = float(np.mean(ad_preds)) if ad_preds and not np.isnan(ad_preds).any() else NAN
            cells.append({"foot_radius_m": foot, "extension_stiffness_n_per_m": data.stiffness(gain),
                          "predicted_savings_pct": 100.0 * (ce_pred - pred_ad) / ce_pred})
    check = _ordering_check(pd.DataFrame(cells), data, "simulated_savings_ordering", statement,
                            "predicted_savings_pct", f"simulated ({basis})")
    measured = _ordering_check(tables["table4_savings"], data, "savings_ordering", "", "savings_pct", "measured")
    if check["holds"] is not None and measured["holds"] is not None:
        sim = {(c["foot_radius_m"], c["extension_stiffness_n_per_m"]): c["predicted_savings_pct"] for c in cells}
        meas = {(r.foot_radius_m, r.extension_stiffness_n_per_m): r.savings_pct
                for r in tables["table4_savings"].itertuples()}
        same = sorted(sim, key=sim.get) == sorted(sim, key=meas.get)
        check["holds"] = same
        check["verdict"] = "holds" if same else "does not hold"
        check["evidence"] = f"{check['evidence']} | {measured['evidence']} (full rank order compared)"
    return [check, *rows]


# ---------------------------------------------------------------- beyond the paper


def _design_frame(data: _Data) -> pd.DataFrame:
    return data.used.merge(
        data.conditions[["condition_id", "foot_radius_m", "extension_stiffness_n_per_m", "controller"]],
        on="condition_id", how="left")


def _whole_design(data: _Data) -> pd.DataFrame:
    """Type II ANOVA of energy ~ foot x stiffness x controller (OLS, categorical factors)."""
    frame = _design_frame(data)
    if frame.empty:
        return _frame([{"term": None, "anova_type": 2, "response": "joules_per_jump", "n_obs": 0,
                        "note": "no usable experiments", "input_ids": []}])
    table = whole_design_anova(frame, response="joules_per_jump", typ=2)
    table = table.rename(columns={"F": "f_statistic"})
    table["note"] = table["note"].replace("", None)
    table["anova_type"] = 2
    table["response"] = "joules_per_jump"
    ids = frame["experiment_id"].astype(str).tolist()
    table["input_ids"] = [ids] * len(table)
    return table


def _mixed_model(data: _Data) -> pd.DataFrame:
    """Random intercept per experiment day (battery, oil, bed vary by day); boundary case checked."""
    frame = _design_frame(data)
    ids = frame["experiment_id"].astype(str).tolist()
    if frame.empty:
        return _frame([{"term": None, "n_obs": 0, "note": "no usable experiments", "input_ids": []}])
    frame["date"] = frame["date"].astype(str).where(frame["date"].notna(), None)
    res = mixed_model_day(frame, response="joules_per_jump", day="date")
    model = {"day_variance": res.day_variance, "residual_variance": res.residual_variance,
             "day_share": res.day_share, "n_obs": res.n_obs, "n_days": res.n_days, "converged": res.converged,
             "boundary": res.boundary, "lrt_statistic": res.lrt_statistic, "lrt_p_value": res.lrt_pvalue,
             "max_abs_diff_vs_ols": res.max_abs_diff_vs_ols, "formula": res.formula,
             "fit_warnings": "; ".join(res.warnings) or None, "note": res.note or None, "input_ids": ids}
    if res.fixed_effects.empty:
        return _frame([{"term": None, **model, "note": res.note or "mixed model could not be fitted"}])
    return _frame([{**rec, **model} for rec in res.fixed_effects.to_dict("records")])


def _zero_sd_note(sd_ce: float, n_ce: int, sd_ad: float, n_ad: int) -> str:
    """A caveat for a group whose experiments all gave the same joules per jump: its SD of 0 is an estimate
    (a few experiments with the same whole-mAh charge), so the power computed as if it did not vary is
    overstated, and the experiments needed understated. Both SDs zero: power is undefined already."""
    zero = [f"{n} {name}" for name, sd, n in (("CE", sd_ce, n_ce), ("AD", sd_ad, n_ad)) if sd == 0]
    if len(zero) != 1:
        return ""
    return (f"the {zero[0]} experiments all gave the same joules per jump (SD 0): the power is computed as if"
            " that group did not vary, so it is overstated and the experiments needed understated")


def _power(data: _Data, plan: _Plan, table1: pd.DataFrame) -> pd.DataFrame:
    """Experiments per condition to detect 5/10/15 % savings at 80 % power (Welch t, measured SDs), and the
    power the study had with its actual numbers."""
    rows = []
    k = max(len(data.ad_gains), 1)
    for foot in data.feet:
        for gain in data.gains:
            ce = _sample(data.energy, [data.cid(foot, gain, None)])
            ad_cids = [data.cid(foot, gain, g) for g in data.ad_gains]
            ad = _sample(data.energy, ad_cids)
            n_ce, mean_ce = int(ce[0].size), float(np.mean(ce[0])) if ce[0].size else NAN
            sd_ce = float(np.std(ce[0], ddof=1)) if n_ce > 1 else NAN
            sd_pooled = float(np.std(ad[0], ddof=1)) if ad[0].size > 1 else NAN
            t1 = table1[(table1["foot_radius_m"] == foot) & (table1["extension_gain"] == gain)]
            ms_w = float(t1["ms_within"].iloc[0]) if len(t1) and pd.notna(t1["ms_within"].iloc[0]) else NAN
            n_each = [int(data.energy[c][0].size) for c in ad_cids if c in data.energy]
            observed = 100.0 * (mean_ce - float(np.mean(ad[0]))) / mean_ce if ad[0].size and n_ce else NAN
            for comparison, sd_ad, ratio, n_ad in (
                    ("ad_pooled", sd_pooled, float(k), int(ad[0].size)),
                    ("per_ad_coefficient", math.sqrt(ms_w) if not math.isnan(ms_w) else NAN, 1.0,
                     min(n_each) if n_each else 0)):
                needed = power_analysis(sd_ce, sd_ad, mean_ce, SAVINGS_TARGETS, power=TARGET_POWER,
                                        alpha=plan.alpha, ratio=ratio)
                for rec in needed.to_dict("records"):
                    got = achieved_power(n_ce, n_ad, sd_ce, sd_ad, mean_ce, rec["savings_frac"], plan.alpha)
                    n_ce_needed = None if pd.isna(rec["n_ce"]) else int(rec["n_ce"])
                    rows.append({
                        **_design(data, foot, gain), "comparison": comparison, "savings_pct": rec["savings_pct"],
                        "target_power": TARGET_POWER, "alpha": plan.alpha, "mean_ce": mean_ce, "sd_ce": sd_ce,
                        "sd_ad": sd_ad, "effect_size_d": rec["effect_size_d"],
                        "n_per_condition_needed": n_ce_needed, "n_ce_needed": n_ce_needed,
                        "n_ad_needed": None if pd.isna(rec["n_ad"]) else int(rec["n_ad"]),
                        "power_at_needed": rec["achieved_power"], "n_ce": n_ce, "n_ad": n_ad,
                        "achieved_power": got.power, "observed_savings_pct": observed, "method": rec["method"],
                        "note": _join_notes(
                            rec["note"], got.note,
                            _NAN_POWER if math.isnan(got.power) and not got.note else "",
                            _NAN_POWER if pd.isna(rec["achieved_power"]) and not rec["note"] else "",
                            _zero_sd_note(sd_ce, n_ce, sd_ad, n_ad)),
                        "input_ids": [*ad[1], *ce[1]],
                    })
    frame = _frame(rows)
    for c in ("n_per_condition_needed", "n_ce_needed", "n_ad_needed"):
        if c in frame.columns:
            frame[c] = frame[c].astype("Int64")
    return frame
