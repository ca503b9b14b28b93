"""What a study stands at: planned, run, ingested, damaged, pending review, stale."""

from __future__ import annotations

from dataclasses import dataclass

from hopstudy.store.db import Warehouse
from hopstudy.store.stats_sql import analysis_is_stale
from hopstudy.store.status_sql import status_counts


@dataclass(frozen=True)
class StudyStatus:
    warehouse: str
    sections: dict[str, dict]
    analysis_stale: bool | None

    def lines(self) -> list[str]:
        """A short human summary, one line per section."""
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
            out.append(f"raw files: {r['current_files']} current ({r['sheets']} sheets, {r['charger_logs']} charger,"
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
        if "jumps" in s:
            j = s["jumps"]
            out.append(f"jumps: {j['detected']} detected, {j['flagged']} flagged; {j['pending_review']} pending review,"
                       f" {j['accepted']} accepted, {j['rejected']} rejected;"
                       f" {j.get('unsegmented_pot_logs', 0)} current pot log(s) without detections (run `hopstudy"
                       f" jumps`); history: {j.get('stale_detections', 0)} detections of superseded pot logs")
        if "predictions" in s:
            q = s["predictions"]
            out.append(f"predictions: {q['runs']} runs, {q['points']} points ({q['failed_points']} failed,"
                       f" {q['calibrated_points']} calibrated)")
        if self.analysis_stale is not None:
            out.append("analysis: " + ("stale (inputs changed since the last `hopstudy analyze`)"
                                       if self.analysis_stale else "up to date"))
        return out


def study_status(wh: Warehouse) -> StudyStatus:
    """The counts of an open warehouse (the CLI opens it read-only)."""
    sections = status_counts(wh)
    stale = None
    if "experiments" in sections:
        stale = analysis_is_stale(wh)
    return StudyStatus(str(wh.path), sections, stale)
