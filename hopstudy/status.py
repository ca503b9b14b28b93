"""What a study stands at: planned, run, ingested, reviewed per day, damaged, stale, and what to run next."""

from __future__ import annotations

from dataclasses import dataclass, field

from hopstudy.store.db import Warehouse
from hopstudy.store.stats_sql import analysis_is_stale, last_analysis_run
from hopstudy.store.status_sql import status_counts

NOT_RUN = "not run yet"
STALE = "stale"
UP_TO_DATE = "up to date"

DAY_HEADINGS = ("day", "date", "planned", "run", "ingested", "segmented", "reviewed", "pending jumps")


@dataclass(frozen=True)
class NextStep:
    command: str
    reason: str


@dataclass(frozen=True)
class StudyStatus:
    warehouse: str
    sections: dict[str, dict]
    analysis: str | None  # NOT_RUN, STALE, UP_TO_DATE; None when nothing is ingested
    next_steps: list[NextStep] = field(default_factory=list)

    @property
    def analysis_stale(self) -> bool | None:
        """True when inputs changed since the last analysis, False when up to date, None before the first."""
        return None if self.analysis in (None, NOT_RUN) else self.analysis == STALE

    def as_json(self) -> dict:
        return {"warehouse": self.warehouse, **self.sections, "analysis": self.analysis,
                "analysis_stale": self.analysis_stale,
                "next": [{"command": s.command, "reason": s.reason} for s in self.next_steps]}

    def lines(self) -> list[str]:
        """A short human summary: one line per section, a table of the days, then what to run next."""
        s = self.sections
        out = [f"warehouse {self.warehouse}"]
        p = s["plan"]
        out.append(f"plan: {p['planned_experiments']} experiments over {p['planned_days']} days"
                   f" (latest plan {p['latest_plan'] or 'none'}; {p['plans']} plan(s) stored)")
        if "experiments" in s:
            e = s["experiments"]
            out.append(f"experiments: {e['run']} run, {e['usable']} usable, {e['excluded']} excluded,"
                       f" {e.get('missing', 0)} planned but missing, {e['unplanned']} unplanned;"
                       f" history: {e.get('superseded_versions', 0)} superseded version(s) of"
                       f" {e.get('corrected_experiments', 0)} corrected experiment(s)")
        if "raw_files" in s:
            r = s["raw_files"]
            unused = s.get("charges", {}).get("not_used", 0)
            charger = f"{r['charger_logs']} charger" + (f" ({unused} not named by any sheet or calibration)"
                                                         if unused else "")
            out.append(f"raw files: {r['current_files']} current ({r['sheets']} sheets, {charger},"
                       f" {r['passive_calibrations']} passive, {r['pot_logs']} pot; {r.get('charger_records', 0)} charger records),"
                       f" {r['superseded_versions']} superseded;"
                       f" {r['lines_damaged']} of {r['lines_total']} lines damaged in {r['files_with_damage']} files")
        if "charges" in s:
            c = s["charges"]
            out.append(f"charges: {c['current']} current, {c['flagged']} flagged ({c['pending']} pending review,"
                       f" {c['accepted']} accepted, {c['rejected']} rejected; flagged charges stay out of the energy"
                       " tables until accepted)")
            for f in c.get("flagged_charges", []):
                integral = "-" if f["integrated_mah"] is None else f"{f['integrated_mah']:.1f}"
                counter = "-" if f["counter_mah"] is None else f"{f['counter_mah']:g}"
                out.append(f"  {f['decision']}: {f['path']}: {f['flag_reason']} (counter {counter} mAh,"
                           f" integrated {integral} mAh)")
            out.extend(_not_used_lines(c.get("not_used_charges", [])))
        if "jumps" in s:
            j = s["jumps"]
            out.append(f"jumps: {j['detected']} detected, {j['flagged']} flagged; {j['pending_review']} pending review,"
                       f" {j['accepted']} accepted, {j['rejected']} rejected;"
                       f" {j.get('unsegmented_pot_logs', 0)} current pot log(s) without detections;"
                       f" history: {j.get('stale_detections', 0)} detections of superseded pot logs")
        if "predictions" in s:
            q = s["predictions"]
            out.append(f"predictions: {q['runs']} runs, {q['points']} points ({q['failed_points']} failed,"
                       f" {q['calibrated_points']} calibrated)")
        if self.analysis is not None:
            out.append("analysis: " + {NOT_RUN: "not run yet", STALE: "stale (inputs changed since the last"
                                       " `hopstudy analyze`)", UP_TO_DATE: "up to date"}[self.analysis])
        out.extend(_day_table(s.get("days", [])))
        for i, step in enumerate(self.next_steps):
            out.append(f"{'next' if i == 0 else 'then'}: {step.command}  ({step.reason})")
        return out


def _not_used_lines(logs: list[dict]) -> list[str]:
    """The charger logs no current sheet row or calibration point names (ingested before their sheet, or
    no longer named after a correction): apart from the study's charges and never pending review."""
    if not logs:
        return []
    head = (f"{len(logs)} charger log{'' if len(logs) == 1 else 's'} not named by any sheet or calibration"
            " (not counted above, not pending review):")
    out = [head]
    for f in logs:
        flag = ""
        if f["flag_reason"] is not None:
            decided = "no decision yet" if f["decision"] == "pending" else f"{f['decision']}, the decision is kept"
            flag = f": flagged: {f['flag_reason']} ({decided})"
        out.append(f"  not used: {f['path']}{flag}")
    return out


def _day_table(days: list[dict]) -> list[str]:
    """The days as aligned columns; `ran on` dates stand in (marked *) where the plan has none."""
    if not days:
        return []
    rows = [DAY_HEADINGS]
    for d in days:
        date = d["date"] or (f"{d['ran_on']}*" if d["ran_on"] else "-")
        rows.append((str(d["day"]), date, *(str(d[k]) for k in
                                             ("planned", "run", "ingested", "segmented", "reviewed", "pending_jumps"))))
    widths = [max(len(r[i]) for r in rows) for i in range(len(DAY_HEADINGS))]
    lines = ["  ".join(c.ljust(w) if i < 2 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths))).rstrip()
             for r in rows]
    if any(d["date"] is None and d["ran_on"] for d in days):
        lines.append("* the date the day's experiments ran (the plan has no dates)")
    return lines


def next_steps(sections: dict[str, dict], analysis: str | None) -> list[NextStep]:
    """The commands that move the study on, most urgent first: the data in hand is finished (passive
    calibration, segmentation, review) before the next day's sheet, then the analysis and the report."""
    plan = sections["plan"]
    if not plan["latest_plan"]:
        return [NextStep("hopstudy plan PROTOCOL.toml --days N --per-day M --seed S --start YYYY-MM-DD",
                         "no plan stored yet")]
    steps = []
    e = sections.get("experiments", {})
    if e.get("missing_passive"):
        steps.append(NextStep("hopstudy ingest raw/passive.csv",
                              f"{e['missing_passive']} experiment(s) wait for the passive-draw calibration sheet"
                              " (the run sheet's passive section)"))
    j = sections.get("jumps", {})
    if j.get("unsegmented_pot_logs"):
        steps.append(NextStep("hopstudy jumps", f"{j['unsegmented_pot_logs']} pot log(s) not segmented yet"))
    if j.get("pending_review"):
        steps.append(NextStep("hopstudy review", f"{j['pending_review']} jump(s) pending review"))
    if sections.get("charges", {}).get("pending"):
        steps.append(NextStep("hopstudy review --list-charges",
                              f"{sections['charges']['pending']} flagged charge(s) pending review"))
    todo = [d for d in sections.get("days", []) if d["run"] == 0]
    if todo:
        d = todo[0]
        steps.append(NextStep(f"hopstudy ingest raw/{d['date'] or 'DATE'}/sheet.csv",
                              f"day {d['day']}{' (' + d['date'] + ')' if d['date'] else ''} has no sheet ingested"
                              f" yet; {len(todo)} planned day(s) without one"))
    if analysis in (NOT_RUN, STALE):
        steps.append(NextStep("hopstudy analyze", "the analysis has not run yet" if analysis == NOT_RUN
                              else "inputs changed since the last analysis"))
    if analysis is not None:
        steps.append(NextStep("hopstudy report", "the tables and figures as HTML and PDF"))
    return steps


def study_status(wh: Warehouse) -> StudyStatus:
    """The counts of an open warehouse (the CLI opens it read-only) and the next commands to run."""
    sections = status_counts(wh)
    analysis = None
    if sections.get("experiments", {}).get("run"):
        if last_analysis_run(wh) is None:
            analysis = NOT_RUN
        else:
            analysis = STALE if analysis_is_stale(wh) else UP_TO_DATE
    return StudyStatus(str(wh.path), sections, analysis, next_steps(sections, analysis))
