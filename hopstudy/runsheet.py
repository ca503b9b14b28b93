"""Printable run sheets for a plan: HTML for the bench, CSV that doubles as the experiment sheet."""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import TYPE_CHECKING

from jinja2 import Environment, select_autoescape

from hopstudy.protocol import Protocol

if TYPE_CHECKING:  # the plan stage calls this module; a runtime import back would be a cycle
    from hopstudy.plan import Plan

STEPS = [
    "Connect the battery and switch the robot on (electronics powered, motors at zero gain).",
    "Start the timer.",
    "Connect the controller board to the laptop; extend and compress the leg to check it boots and streams.",
    "Repeat steps 1 and 3 until the length readings are right (count the starts).",
    "Begin logging data to the laptop.",
    "Remove the clamp and lower the robot to just past the start mark on the string pot.",
    "Drop the robot.",
    "Catch the robot before it touches down a second time.",
    "Replace the clamp and let the robot rest while the bed is reset (stir lightly, smooth with the slider).",
    "Repeat steps 7-9 for the protocol's number of jumps.",
    "Let the robot rest on the clamp until the full duration has passed.",
    "Cut power, put the battery on the charger (storage voltage); stop logging; load the next experiment's code.",
]

SHEET_COLUMNS = [
    "experiment_id", "date", "charged_mah", "charger_log", "pot_log", "starts", "jumps", "duration_min",
    "rail_ok", "oiled", "notes",
]
CONDITION_COLUMNS = ["day", "slot", "code", "foot_radius_m", "extension_gain", "controller", "ad_gain", "day_order"]

_TEMPLATE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>Run sheet {{ plan.plan_id }}</title>
<style>
body { font: 11pt/1.35 system-ui, sans-serif; margin: 1.5cm; }
table { border-collapse: collapse; width: 100%; margin: 0.4em 0 1.2em; }
th, td { border: 1px solid #999; padding: 2px 5px; text-align: left; }
td.blank { min-width: 4em; }
h2 { page-break-before: always; }
h2.first { page-break-before: avoid; }
.small { font-size: 9pt; color: #333; }
</style></head><body>
<h1>Run sheet — {{ protocol.study.title }}</h1>
<p class="small">Protocol {{ protocol.protocol_id }} · plan {{ plan.plan_id }} · seed {{ plan.seed }} ·
{{ plan.days }} days x {{ plan.per_day }} experiments · order {{ plan.order }} · at least
{{ plan.min_per_condition }} per condition · {{ protocol.experiment.jumps }} jumps per experiment in
{{ protocol.experiment.duration_min }} min · start mark {{ protocol.experiment.start_mark_m }} m</p>
<h3>Each experiment</h3>
<ol>{% for s in steps %}<li>{{ s }}</li>{% endfor %}</ol>
{% for day in days %}
<h2 class="{{ 'first' if loop.first else '' }}">Day {{ day.day }} — foot {{ day.foot_mm }} mm, {{ day.order }} order</h2>
<p>Before the first experiment: if no experiments ran the day before, discharge the battery by
{{ protocol.daily_checks.discharge_jumps_min }}-{{ protocol.daily_checks.discharge_jumps_max }} jumps and
recharge it to {{ protocol.battery.storage_voltage_v }} V. Rail within {{ protocol.daily_checks.rail_max_tilt_deg }}°
of vertical: ☐ · {% if protocol.daily_checks.oil_rod %}Foot rod oiled: ☐ · {% endif %}Date: ________</p>
<table><thead><tr><th>slot</th><th>experiment</th><th>condition</th><th>extension</th><th>controller</th>
<th>block</th><th>steps 1-12</th><th>starts</th><th>jumps</th><th>charged mAh</th><th>notes</th></tr></thead><tbody>
{% for r in day.rows %}<tr><td>{{ r.slot }}</td><td><b>{{ r.experiment_id }}</b></td><td>{{ r.code }}</td>
<td>gain {{ '%g' % r.extension_gain }} ({{ '%.2f' % r.extension_stiffness_n_per_m }} N/m)</td>
<td>{% if r.controller == 'CE' %}CE{% else %}AD gain {{ '%g' % r.ad_gain }} ({{ '%.2f' % r.ad_coefficient_kg_per_s }} kg/s){% endif %}</td>
<td>{{ r.block if r.block is not none else '' }}</td><td class="blank">☐☐☐☐☐☐☐☐☐☐☐☐</td>
<td class="blank"></td><td class="blank"></td><td class="blank"></td><td class="blank"></td></tr>
{% endfor %}</tbody></table>
{% endfor %}
</body></html>
"""


def run_sheet_csv(plan: Plan) -> str:
    """One row per slot: the experiment-sheet columns (blank to fill in) and the planned condition."""
    buf = io.StringIO()
    step_cols = [f"step{i:02d}" for i in range(1, len(STEPS) + 1)]
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(SHEET_COLUMNS + CONDITION_COLUMNS + step_cols)
    for r in plan.slots.itertuples(index=False):
        fill = {"experiment_id": r.experiment_id}
        cond = [r.day, r.slot, r.code, f"{r.foot_radius_m:g}", f"{r.extension_gain:g}", r.controller,
                "" if r.controller == "CE" else f"{r.ad_gain:g}", r.day_order]
        writer.writerow([fill.get(c, "") for c in SHEET_COLUMNS] + cond + [""] * len(step_cols))
    return buf.getvalue()


def run_sheet_html(plan: Plan, protocol: Protocol) -> str:
    days = []
    for day, g in plan.slots.groupby("day", sort=True):
        rows = [
            {**row, "block": None if row["block"] is None or str(row["block"]) == "<NA>" else int(row["block"])}
            for row in g.sort_values("slot").to_dict("records")
        ]
        days.append({"day": day, "foot_mm": f"{g['foot_radius_m'].iloc[0] * 1000:g}",
                     "order": g["day_order"].iloc[0], "rows": rows})
    env = Environment(autoescape=select_autoescape(default=True))
    return env.from_string(_TEMPLATE).render(plan=plan, protocol=protocol, steps=STEPS, days=days)


def write_run_sheet(plan: Plan, protocol: Protocol, out_dir: str | Path) -> tuple[Path, Path]:
    """Write `<plan_id>-run-sheet.html` and `.csv` into out_dir; returns both paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    html_path = out / f"{plan.plan_id}-run-sheet.html"
    csv_path = out / f"{plan.plan_id}-run-sheet.csv"
    html_path.write_text(run_sheet_html(plan, protocol), encoding="utf-8")
    csv_path.write_text(run_sheet_csv(plan), encoding="utf-8")
    return html_path, csv_path
