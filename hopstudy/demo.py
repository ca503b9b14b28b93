"""The whole pipeline on a synthetic study, from nothing to a finished report, in one call.

`run_demo` plans the paper's study (or any protocol given), writes a synthetic study from the plan in the real raw formats
(sheet, charger logs, passive-draw calibration, string-pot logs with damage) under
`raw/demo/<seed>/`, ingests it, segments the jumps and reviews them automatically (unflagged jumps
accepted, flagged ones rejected with their flags as the reason, both recorded as decided by
"hopstudy demo"), runs the simulator (the protocol's conditions and a Figure 2 sweep), analyses and
writes the report.

Re-running starts fresh: the demo's own folder `raw/demo/<seed>/`, its warehouse (default
`warehouse/demo-<seed>.duckdb`) and its report are rebuilt (another protocol's demo goes to
`raw/demo/<study name>/<seed>/`, `warehouse/demo-<study name>-<seed>.duckdb`). A warehouse the
demo did not create is never overwritten.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from hopstudy import userfiles
from hopstudy.errors import HopstudyError

if TYPE_CHECKING:  # numpy and pandas load when the demo runs, not when the CLI reads its defaults
    import pandas as pd

PROTOCOL_NAME = "roberts-koditschek-2021.toml"
DEMO_BY = "hopstudy demo"
SIZES = ("full", "small")
MARKER = "demo.json"
DEFAULT_SEED = 2025


def _demo_effects():
    """The synthetic lab's truth, shaped like the paper's findings: CE costs about the same with either
    foot; AD saves 10-15 % whatever its coefficient (more with the small foot, a little more with the
    stiffer spring: foot matters more than stiffness); AD jumps 1-2 mm higher; and one experiment's
    recharge is below the passive draw (an excluded experiment the report must show).

    The apex heights are the glass-bead measurements' scale (0.37-0.40 m), not the simulator's: its
    poppy-seed ground gives 0.39-0.49 m and, at the top AD coefficient with the small foot, a low
    0.23 m jump the robot did not show on glass beads."""
    from hopstudy.synth.study import StudyEffects

    return StudyEffects(small_foot_j=0.3, ad_gain_slope_per_100=0.0, ad_savings_large_foot=0.09,
                        ad_savings_small_foot=0.15, ad_savings_stiff_extra=0.01, day_sd_j=0.8,
                        experiment_sd_j=1.0, apex_ce_m=0.386, apex_small_foot_m=-0.004,
                        apex_soft_gain_m=-0.007, apex_ad_m=0.0015, apex_sd_m=0.007, nonpositive_experiments=1)


@dataclass(frozen=True)
class DemoSize:
    """How big a synthetic study to run: plan shape, pot logs, sweep."""

    days: int
    per_day: int
    min_per_condition: int | None
    pot_duration_s: float
    pot_every: int
    sweep_ad_step_kg_per_s: float
    sweep_ground_scalings: int


FULL = DemoSize(days=25, per_day=12, min_per_condition=None, pot_duration_s=215.0, pot_every=1,
                sweep_ad_step_kg_per_s=80.0, sweep_ground_scalings=5)
SMALL = DemoSize(days=6, per_day=8, min_per_condition=2, pot_duration_s=215.0, pot_every=6,
                 sweep_ad_step_kg_per_s=240.0, sweep_ground_scalings=1)


@dataclass(frozen=True)
class DemoResult:
    """What the demo did: where everything went, the report's paths, key numbers and step timings."""

    workdir: Path
    warehouse: Path
    raw_dir: Path
    report_html: Path | None
    report_pdf: Path | None
    plan_id: str
    n_experiments: int
    n_raw_files: int
    n_jumps: int
    n_accepted: int
    n_rejected: int
    savings: pd.DataFrame = field(repr=False)
    timings_s: dict[str, float] = field(default_factory=dict)
    summary: tuple[str, ...] = ()
    protocol_path: Path | None = None


def find_protocol(workdir: Path, name: str | Path = PROTOCOL_NAME) -> Path:
    """A protocol file: `name` as a path if it is one, else under the working directory's `protocols/`,
    else among the protocols shipped beside the package (the paper's by default); a bare name may leave
    out `.toml` (`sand-soft-springs`)."""
    import hopstudy

    given = Path(name)
    shipped = Path(hopstudy.__file__).resolve().parent / "data"
    names = [given.name] + ([given.name + ".toml"] if given.suffix != ".toml" else [])
    candidates = [given, workdir / given] if given.name != str(given) or given.is_file() else []
    for n in names:
        candidates += [workdir / "protocols" / n, Path.cwd() / "protocols" / n,
                       Path(hopstudy.__file__).resolve().parent.parent / "protocols" / n, shipped / n]
    for c in candidates:
        if c.is_file():
            return c
    known = ", ".join(sorted(p.stem for p in shipped.glob("*.toml")))
    raise HopstudyError(f"{name}: not found (as a path, under ./protocols or beside the hopstudy package;"
                        f" shipped: {known})")


def _is_paper(study) -> bool:
    """Whether `study` is the paper's protocol by content (its version), whatever the file is called: an
    edited copy named like the paper's gets a shape fitted to its own conditions."""
    import hopstudy
    from hopstudy.protocol import load_protocol

    shipped = Path(hopstudy.__file__).resolve().parent / "data" / PROTOCOL_NAME
    return study.sha256 == load_protocol(shipped).sha256


def demo_shape(study, size: str) -> tuple[bool, DemoSize]:
    """Whether `study` is the paper's protocol, and the demo's shape for it: the paper's fixed shape for
    the paper's content, else one fitted to its conditions."""
    if _is_paper(study):
        return True, FULL if size == "full" else SMALL
    return False, shape_for(study, size)


def shape_for(protocol, size: str) -> DemoSize:
    """The plan and pot-log shape for a protocol other than the paper's: a day holds every condition
    once (at most 12 experiments), enough days for the protocol's minimum per condition (2 each for
    'small') with a quarter more slots for extra controls, a pot log for every experiment whose length
    scales with the protocol's jumps (the paper's 25 jumps: 215 s), and a small sweep."""
    import math

    from hopstudy.plan import make_plan

    n = len(protocol.conditions())
    min_per = protocol.schedule.min_experiments_per_condition if size == "full" else \
        min(2, protocol.schedule.min_experiments_per_condition)
    per_day = max(2, min(12, n))
    days = max(2, math.ceil(1.25 * n * min_per / per_day))
    last = None
    for extra in range(12):
        try:
            make_plan(protocol, days + extra, per_day, "auto", 0, per_condition=min_per)
        except HopstudyError as exc:
            last = exc
            continue
        return DemoSize(days=days + extra, per_day=per_day, min_per_condition=min_per,
                        pot_duration_s=max(40.0, 215.0 * protocol.experiment.jumps / 25), pot_every=1,
                        sweep_ad_step_kg_per_s=0.0, sweep_ground_scalings=1)
    raise HopstudyError(f"demo: no plan of {per_day} experiments a day fits protocol {protocol.protocol_id}: {last}")


def _usable(path: Path, what: str) -> Path:
    """`path` resolved, unless it cannot be used at all (a symlink loop, a path through a file)."""
    try:
        os.stat(path)
    except FileNotFoundError:
        pass
    except OSError as exc:
        raise HopstudyError(f"{path}: cannot use as the demo's {what}: {userfiles.os_reason(exc)}") from None
    return userfiles.resolved(path)


def _stem(seed: int, study: str | None) -> str:
    """The demo's name in its warehouse, run sheets and report: `study` names another protocol's demo."""
    return f"demo-{seed}" if study is None else f"demo-{study}-{seed}"


def _prepare(workdir: Path, warehouse: Path | None, seed: int, study: str | None = None) -> tuple[Path, Path]:
    """Clear the demo's previous output (its raw folder and its own warehouse) and return both paths;
    `study` names another protocol's demo (its own folder and warehouse)."""
    from hopstudy.pipeline import check_not_in_raw

    raw_dir = workdir / "raw" / "demo" / str(seed) if study is None else workdir / "raw" / "demo" / study / str(seed)
    wh_path = Path(warehouse) if warehouse is not None else workdir / "warehouse" / f"{_stem(seed, study)}.duckdb"
    if not wh_path.is_absolute():
        wh_path = workdir / wh_path
    _usable(wh_path, "warehouse")
    check_not_in_raw(wh_path)
    marker = raw_dir / MARKER
    owned = None
    if marker.is_file():
        try:
            owned = json.loads(marker.read_text(encoding="utf-8")).get("warehouse")
        except (OSError, ValueError):
            owned = None
    if wh_path.exists() and owned != str(wh_path.resolve()):
        raise HopstudyError(f"{wh_path}: exists and was not made by this demo; the demo starts from an empty "
                            "warehouse (choose another --warehouse or remove that file)")
    if raw_dir.exists():
        shutil.rmtree(raw_dir)
    for p in (wh_path, wh_path.with_name(wh_path.name + ".wal")):
        if p.exists():
            p.unlink()
    raw_dir.mkdir(parents=True)
    wh_path.parent.mkdir(parents=True, exist_ok=True)
    marker.write_text(json.dumps({"warehouse": str(wh_path.resolve()), "seed": seed}), encoding="utf-8")
    return raw_dir, wh_path


@dataclass(frozen=True)
class Deviations:
    """What the synthetic lab did differently from the plan (so the report has deviations to show)."""

    slots: pd.DataFrame
    missing: str
    reordered: tuple[str, str]
    unplanned: str


def lab_deviations(slots: pd.DataFrame, seed: int) -> Deviations:
    """The slots as the synthetic lab ran them: one AD experiment skipped, two swapped within a day,
    one extra CE control added (noted on the sheet as unplanned)."""
    import numpy as np
    import pandas as pd

    rng = np.random.default_rng(seed + 17)
    run = slots.sort_values(["day", "slot"]).reset_index(drop=True)
    ad = run[run["controller"] == "AD"]
    days = sorted(d for d, g in ad.groupby("day") if g["condition_id"].nunique() >= 2)
    ce_days = sorted(run.loc[run["controller"] == "CE", "day"].unique())
    if len(days) < 2 or not ce_days:
        raise HopstudyError("demo: the plan is too small to show deviations")
    skip_day, swap_day, extra_day = days[len(days) // 3], days[(2 * len(days)) // 3], ce_days[len(ce_days) // 2]
    skip = ad[ad["day"] == skip_day].sample(1, random_state=rng.integers(1 << 31)).index[0]
    missing = str(run.loc[skip, "experiment_id"])
    pair = ad[ad["day"] == swap_day].sort_values("slot")
    first = pair.index[0]
    second = next(i for i in pair.index[1:] if pair.loc[i, "condition_id"] != pair.loc[first, "condition_id"])
    swapped = (str(run.loc[first, "experiment_id"]), str(run.loc[second, "experiment_id"]))
    run.loc[[first, second], "slot"] = run.loc[[second, first], "slot"].to_numpy()
    ce = run[(run["day"] == extra_day) & (run["controller"] == "CE")].iloc[[0]].copy()
    extra_id = f"D{int(extra_day):02d}-X1"
    ce["experiment_id"] = extra_id
    ce["slot"] = int(run.loc[run["day"] == extra_day, "slot"].max()) + 1
    run = pd.concat([run.drop(index=skip), ce], ignore_index=True).sort_values(["day", "slot"])
    return Deviations(run.reset_index(drop=True), missing, swapped, extra_id)


def _note_unplanned(sheet: Path, experiment_id: str) -> None:
    """Write the lab's note on the unplanned run's sheet row (ingest requires it to start 'unplanned:')."""
    with sheet.open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    fields = list(rows[0].keys())
    for row in rows:
        if row["experiment_id"] == experiment_id:
            row["notes"] = "unplanned: extra CE control after the battery was swapped"
    with sheet.open("w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fields, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)


def design_sweep_grid(protocol) -> pd.DataFrame:
    """A sweep over the protocol's own feet and stiffnesses: CE and AD coefficients from the smallest
    to twice the largest of the design, on the bed's ground and on the default ground."""
    import numpy as np
    import pandas as pd

    conditions = protocol.conditions()
    ads = [c.ad_coefficient_kg_per_s for c in conditions if c.controller == "AD"]
    coefficients = [0.0, *np.linspace(min(ads), 2 * max(ads), 5).round(2)] if ads else [0.0]
    scales = list(dict.fromkeys([protocol.bed.ground_scales, (1.0, 1.0)]))
    cells = sorted({(c.foot_radius_m, c.extension_stiffness_n_per_m) for c in conditions})
    return pd.DataFrame([{"foot_radius_m": f, "extension_stiffness_n_per_m": k, "ad_coefficient_kg_per_s": a,
                          "kg_scale": kg, "bg_scale": bg}
                         for kg, bg in scales for f, k in cells for a in coefficients])


def sweep_grid(size: DemoSize, protocol=None) -> pd.DataFrame:
    """A modest Figure 2 sweep: every foot and stiffness of the paper's grid, fewer AD steps; for
    another protocol (`size.sweep_ad_step_kg_per_s` 0), the sweep of its own design."""
    import pandas as pd

    if size.sweep_ad_step_kg_per_s <= 0 and protocol is not None:
        return design_sweep_grid(protocol)

    from hopstudy.sim.sweep import FIGURE2_GROUND_SCALES, figure2_grid

    grid = figure2_grid()
    ad = grid["ad_coefficient_kg_per_s"]
    keep = (ad % size.sweep_ad_step_kg_per_s).abs() < 1e-9
    scales = FIGURE2_GROUND_SCALES[: size.sweep_ground_scalings]
    keep &= pd.Series([(a, b) in scales for a, b in zip(grid["kg_scale"], grid["bg_scale"])], index=grid.index)
    return grid[keep].reset_index(drop=True)


class _Steps:
    """Progress of the demo's steps on a rich console (or silent)."""

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.timings: dict[str, float] = {}
        self.console = None
        if enabled:
            from rich.console import Console

            self.console = Console(stderr=True, highlight=False)

    @contextmanager
    def step(self, key: str, text: str) -> Iterator[Callable[[str], None]]:
        t0 = time.perf_counter()
        detail: list[str] = []
        if self.console is not None:
            with self.console.status(f"[bold]{text}[/bold] ...", spinner="dots"):
                yield detail.append
        else:
            yield detail.append
        dt = time.perf_counter() - t0
        self.timings[key] = dt
        if self.console is not None:
            extra = f" [dim]({'; '.join(detail)})[/dim]" if detail else ""
            self.console.print(f"[green]\u2713[/green] {text} [dim]{dt:.1f} s[/dim]{extra}")


def _flag_reason(flags) -> str:
    if flags is None:
        return "flagged"
    if isinstance(flags, (list, tuple)):
        return ", ".join(str(f) for f in flags) or "flagged"
    return str(flags) or "flagged"


def _review(wh) -> tuple[int, int]:
    """Accept the unflagged pending jumps and reject each flagged one with its flags as the reason: what
    `hopstudy review --accept-unflagged` and one `hopstudy review --reject ID ... --reason` per set of
    flags do, all in one transaction."""
    from hopstudy.review import decisions
    from hopstudy.store import report_sql

    with wh.transaction():
        accepted = decisions.accept_unflagged(wh, DEMO_BY)
        by_reason: dict[str, list[str]] = {}
        for jump_id, flags in report_sql.pending_flagged_jumps(wh):
            by_reason.setdefault(f"automatic flags: {_flag_reason(flags)}", []).append(jump_id)
        rejected = sum(decisions.decide_many(wh, "rejected", ids, DEMO_BY, reason, method="manual").n_written
                       for reason, ids in by_reason.items())
    return accepted.n_accepted, rejected


def _summary(result_tables: dict[str, pd.DataFrame], verdicts: tuple[str, ...] = ()) -> tuple[pd.DataFrame,
                                                                                               tuple[str, ...]]:
    import pandas as pd

    t4 = result_tables.get("table4_savings")
    if t4 is None or t4.empty:
        return pd.DataFrame(), ("no savings table computed",)
    t4 = t4.sort_values(["foot_radius_m", "extension_stiffness_n_per_m"]).reset_index(drop=True)
    lines = []
    for r in t4.itertuples():
        ci = (f" (95% CI {r.ci_low_pct:.1f} to {r.ci_high_pct:.1f})"
              if pd.notna(getattr(r, "ci_low_pct", None)) else "")
        lines.append(f"foot {r.foot_radius_m * 1000:.0f} mm, {r.extension_stiffness_n_per_m:.0f} N/m: "
                     f"CE {r.mean_ce:.1f} J, AD {r.mean_ad:.1f} J per jump, savings {r.savings_pct:.1f} %{ci}")
    lines.extend(verdicts)
    cols = [c for c in ("foot_radius_m", "extension_stiffness_n_per_m", "mean_ce", "mean_ad", "savings_pct",
                        "ci_low_pct", "ci_high_pct") if c in t4.columns]
    return t4[cols], tuple(lines)


def run_demo(workdir: str | Path = ".", warehouse: str | Path | None = None, seed: int = DEFAULT_SEED,
             size: str = "full", progress: bool = True, formats: tuple[str, ...] = ("html", "pdf"),
             protocol: str | Path | None = None) -> DemoResult:
    """Plan, synthesise, ingest, segment, review, predict, analyse and report a study; returns where
    it all went and the key numbers. `size='small'` runs 48 experiments with 8 pot logs (for tests).
    `protocol` (a file) runs the demo on that protocol instead of the paper's, planned by `shape_for`.

    Every step is the stage function its command calls (`hopstudy plan`, `ingest`, `jumps`, `review
    --accept-unflagged` and `--reject`, `predict`, `sweep`, `analyze`, `report`), in that order, on a
    warehouse opened by the pipeline: the demo is the CLI's pipeline on synthetic files."""
    from hopstudy.analysis import analyze
    from hopstudy.ingest_stage import ingest_paths
    from hopstudy.jumps import segment_all
    from hopstudy.pipeline import open_warehouse
    from hopstudy.plan import plan_study
    from hopstudy.predict import predict_study, sweep_file
    from hopstudy.protocol import load_protocol
    from hopstudy.report import build_report
    from hopstudy.store import report_sql
    from hopstudy.synth.study import write_study

    if size not in SIZES:
        raise HopstudyError(f"demo: size must be 'full' or 'small', not {size!r}")
    work = _usable(Path(workdir), "folder")
    steps = _Steps(progress)
    protocol_path = find_protocol(work, protocol if protocol is not None else PROTOCOL_NAME)
    study = load_protocol(protocol_path)
    paper, shape = demo_shape(study, size)
    if shape.min_per_condition is not None:
        schedule = study.schedule.model_copy(update={"min_experiments_per_condition": shape.min_per_condition})
        study = study.model_copy(update={"schedule": schedule})
    protocol = study
    study_name = None if paper else protocol.study.name
    raw_dir, wh_path = _prepare(work, Path(warehouse) if warehouse is not None else None, seed, study_name)
    stem = _stem(seed, study_name)

    with open_warehouse(wh_path, create=True) as wh:
        with steps.step("plan", f"Plan {shape.days} days x {shape.per_day} experiments (seed {seed})") as note:
            planned = plan_study(wh, protocol, shape.days, shape.per_day, "auto", seed,
                                 out_dir=work / "reports" / "run-sheets" / stem, source_path=protocol_path)
            plan = planned.plan
            note(f"{len(plan.slots)} experiments, {len(protocol.conditions())} conditions")
        with steps.step("synth", f"Write the synthetic study to {raw_dir.relative_to(work)}") as note:
            deviations = lab_deviations(plan.slots, seed)
            effects = _demo_effects()
            truth = write_study(raw_dir, deviations.slots, protocol, seed, effects,
                                pot_duration_s=shape.pot_duration_s, pot_every=shape.pot_every)
            _note_unplanned(truth.sheet_path, deviations.unplanned)
            note(f"{len(truth.experiments)} runs, {len(truth.pot_truths)} pot logs of {shape.pot_duration_s:g} s;"
                 f" {deviations.missing} skipped, {' and '.join(deviations.reordered)} swapped,"
                 f" {deviations.unplanned} unplanned")
        with steps.step("ingest", "Ingest sheet, charger logs, passive draw and pot logs") as note:
            ingested = ingest_paths(wh, [raw_dir], protocol=protocol)
            note(f"{len(ingested.files)} files")
        with steps.step("jumps", "Segment and flag the jumps") as note:
            segment_all(wh, protocol)
        with steps.step("review", f"Review the jumps automatically (as '{DEMO_BY}')") as note:
            n_acc, n_rej = _review(wh)
            note(f"{n_acc} accepted, {n_rej} rejected")
        with steps.step("predict", "Simulate the protocol's conditions and a sweep") as note:
            pred = predict_study(wh, protocol, protocol_path, mode="paper", progress=False)
            grid = sweep_grid(shape, protocol)
            sweep_file(wh, grid, mode="paper", progress=False, sweep_name="figure2" if paper else "design")
            note(f"{len(pred.predictions)} conditions, {len(grid)} sweep points; offsets "
                 + ", ".join(f"{k:.0f} N/m {v:+.1f} J" for k, v in sorted(pred.calibration_offsets_j.items())))
        with steps.step("analyze", "Analyse (the planned tables, heights, models, power)") as note:
            analysis = analyze(wh)
            note(f"{analysis.n_experiments_used} experiments, {analysis.n_jumps_used} jumps")
        with steps.step("report", "Write the report") as note:
            report = build_report(wh, formats=formats, out_dir=work / "reports", stem=f"{stem}-report")
            note(", ".join(p.name for p in report.paths))
        counts = report_sql.demo_counts(wh)
    savings, lines = _summary(dict(analysis.tables), report.verdicts)
    return DemoResult(workdir=work, warehouse=wh_path, raw_dir=raw_dir, report_html=report.html,
                      report_pdf=report.pdf, plan_id=plan.plan_id, n_experiments=counts["experiments"],
                      n_raw_files=counts["raw_files"], n_jumps=counts["jumps"], n_accepted=counts["accepted"],
                      n_rejected=counts["rejected"], savings=savings, timings_s=dict(steps.timings), summary=lines,
                      protocol_path=protocol_path)
