"""Printable run sheets for a plan: HTML for the bench (printed A4 landscape, one day per page), a CSV
that doubles as the experiment sheet, and a CSV for the passive-draw calibration runs."""

from __future__ import annotations

import csv
import datetime as dt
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
# The order rule hopstudy.plan follows, printed on the sheet (keep the two in step).
ORDER_RULE = (
    "Large-foot days come before small-foot days and, within a foot, the stiffer extension gain first."
    " Within a day the experiments run in the printed slot order: randomised, or in blocks that hold"
    " each condition once, shuffled. Where the plan has more CE slots than the minimum (extra CE"
    " controls), they are shared out over that gain's days by their number of slots, and on such a"
    " gain the day's CE runs are put at random gaps (drawn with the plan's seed) among its AD runs, one"
    " in each equal stretch of the day: never two side by side while there are AD runs to separate"
    " them, never after the day's last AD run, never bunched at the end."
)

PASSIVE_COLUMNS = ["date", "duration_min", "charged_mah", "charger_log", "notes"]

# The day table's columns: (heading, the experiment sheet's column it is copied into, or "", width %).
# The widths add up to 100 with a fixed table layout, so the table never runs past the page.
DAY_COLUMNS = [
    ("slot", "", 3.0), ("experiment", "experiment_id", 6.5), ("condition", "", 9.0), ("extension", "", 8.5),
    ("controller", "", 9.5), ("block", "", 3.5), ("steps 1-12", "", 8.0), ("starts", "starts", 4.0),
    ("jumps", "jumps", 4.0), ("duration min", "duration_min", 6.0), ("charged mAh", "charged_mah", 6.0),
    ("charger log file", "charger_log", 10.0), ("pot log file", "pot_log", 9.5), ("notes", "notes", 12.5),
]
PASSIVE_TABLE = [
    ("run", "", 4.0), ("duration min", "duration_min", 8.0), ("date", "date", 12.0),
    ("charged mAh", "charged_mah", 10.0), ("charger log file", "charger_log", 24.0), ("notes", "notes", 42.0),
]

_TEMPLATE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>Run sheet {{ plan.plan_id }}</title>
<style>
@page { size: A4 landscape; margin: 10mm 10mm 12mm;
        @bottom-right { content: "{{ plan.plan_id }} · page " counter(page) " of " counter(pages);
                        font: 7pt "DejaVu Sans", "Liberation Sans", Arial, sans-serif; } }
body { font: 10pt/1.3 "DejaVu Sans", "Liberation Sans", Arial, sans-serif; margin: 1.5cm; }
table { border-collapse: collapse; width: 100%; table-layout: fixed; margin: 0.3em 0 0.8em; }
thead { display: table-header-group; }
tr { break-inside: avoid; page-break-inside: avoid; }
th, td { border: 1px solid #888; padding: 2px 3px; text-align: left; vertical-align: top;
         overflow-wrap: anywhere; hyphens: auto; }
th { background: #eee; font-weight: bold; }
th small { display: block; font-weight: normal; color: #444; font-size: 6pt; hyphens: none; overflow-wrap: normal; }
tbody td { height: 8mm; }
.boxes { letter-spacing: 0.5px; }
.page { break-before: page; page-break-before: always; }
.small { font-size: 8.5pt; color: #222; }
.rule { border-left: 3px solid #555; padding-left: 6px; }
.nodate { font-weight: bold; }
code { white-space: nowrap; }
h1 { font-size: 15pt; margin: 0 0 0.3em; } h2 { font-size: 12pt; margin: 0 0 0.3em; } h3 { font-size: 10.5pt; margin: 0.6em 0 0.2em; }
ol { margin: 0.2em 0; padding-left: 1.6em; }
@media print {
  body { margin: 0; font-size: 8pt; line-height: 1.25; }
  table { font-size: 7.5pt; }
  th { font-size: 7pt; hyphens: auto; }
  .small { font-size: 7.5pt; }
}
</style></head><body>
<h1>Run sheet — {{ protocol.study.title }}</h1>
<p class="small">Protocol {{ protocol.protocol_id }} · plan {{ plan.plan_id }} · seed {{ plan.seed }} ·
{{ plan.days }} days x {{ plan.per_day }} experiments · order {{ plan.order }} · at least
{{ plan.min_per_condition }} per condition{% if extra_ce %} ({{ extra_ce }} extra CE controls){% endif %} ·
{{ protocol.experiment.jumps }} jumps per experiment in {{ protocol.experiment.duration_min }} min ·
start mark {{ protocol.experiment.start_mark_m }} m ·
{% if first_date %}days {{ first_date }} to {{ last_date }}{% else %}<span class="nodate">this plan has no dates</span>
(plan with --start YYYY-MM-DD to print them); write each day's date on its page{% endif %}</p>
<h3>Order of the experiments</h3>
<p class="small rule">{{ order_rule }}</p>
<h3>Each experiment (tick a box per step)</h3>
<ol class="small">{% for s in steps %}<li>{{ s }}</li>{% endfor %}</ol>
<h3>Files and the experiment sheet</h3>
<p class="small">Each day's rows go into that day's experiment sheet (the CSV run sheet,
{{ csv_name }}, has the columns; its rows carry the planned condition). Write the file columns as paths
relative to the sheet's folder, e.g. <code>raw/DATE/sheet.csv</code> with <code>charger/D01-E01.txt</code>
(column <code>charger_log</code>: the charger's log of the recharge after the run; or leave it blank and write
the charger's mAh in <code>charged_mah</code>) and <code>pot/D01-E01.pot</code> (column <code>pot_log</code>:
the laptop's string-pot log of the run). The daily checks go into <code>rail_ok</code> and <code>oiled</code>.</p>

<section class="page passive">
<h2>Passive-draw calibration — {{ passive.durations|length }} runs, {{ passive.total_min }} min on the clamp</h2>
<p class="small">Every joule per jump is the charger's mAh minus the passive draw over the run's duration, so these
runs come first (before day 1, or on any day before the first analysis). For each run: start from a battery
recharged to {{ protocol.battery.storage_voltage_v }} V; hang the robot from its clamp, powered, motors at zero gain,
for the run's duration on the timer (no jumps); cut power and recharge the battery to the storage voltage;
write down the mAh the charger put back. Fit: mAh = a + b x minutes over at least {{ protocol.passive_draw.min_points }}
runs with R² of at least {{ protocol.passive_draw.min_r_squared }}; it gives the correction at the
{{ protocol.experiment.duration_min }}-min experiment duration. Sheet: {{ passive_name }} (columns
{{ passive_columns|join(', ') }}); ingest it with <code>hopstudy ingest</code>.</p>
<table><colgroup>{% for _, _, w in passive_table %}<col style="width: {{ w }}%">{% endfor %}</colgroup>
<thead><tr>{% for h, c, _ in passive_table %}<th>{{ h }}{% if c %}<small>{{ c }}</small>{% endif %}</th>{% endfor %}</tr></thead>
<tbody>{% for d in passive.durations %}<tr><td>{{ loop.index }}</td><td>{{ d }}</td><td></td><td></td><td></td><td></td></tr>
{% endfor %}</tbody></table>
</section>
{% for day in days %}
<section class="page day">
<h2>Day {{ day.day }} — {% if day.date %}{{ day.date_long }}{% else %}date ____________ (no date in the plan){% endif %} —
foot {{ day.foot_mm }} mm, {{ day.order }} order, {{ day.rows|length }} experiments ({{ day.n_ce }} CE)</h2>
<p class="small">Before the first experiment: if no experiments ran the day before, discharge the battery by
{{ protocol.daily_checks.discharge_jumps_min }}-{{ protocol.daily_checks.discharge_jumps_max }} jumps and
recharge it to {{ protocol.battery.storage_voltage_v }} V. Rail within {{ protocol.daily_checks.rail_max_tilt_deg }}°
of vertical (rail_ok): ☐ · {% if protocol.daily_checks.oil_rod %}Foot rod oiled (oiled): ☐ · {% endif %}Sheet:
<code>raw/{{ day.date or 'DATE' }}/sheet.csv</code> · Run the rows in slot order.</p>
<table><colgroup>{% for _, _, w in day_columns %}<col style="width: {{ w }}%">{% endfor %}</colgroup>
<thead><tr>{% for h, c, _ in day_columns %}<th>{{ h }}{% if c %}<small>{{ c }}</small>{% endif %}</th>{% endfor %}</tr></thead><tbody>
{% for r in day.rows %}<tr><td>{{ r.slot }}</td><td><b>{{ r.experiment_id }}</b></td><td>{{ r.code }}</td>
<td>gain {{ '%g' % r.extension_gain }} ({{ '%.2f' % r.extension_stiffness_n_per_m }} N/m)</td>
<td>{% if r.controller == 'CE' %}CE{% else %}AD gain {{ '%g' % r.ad_gain }} ({{ '%.2f' % r.ad_coefficient_kg_per_s }} kg/s){% endif %}</td>
<td>{{ r.block if r.block is not none else '' }}</td><td class="boxes">☐☐☐☐☐☐ ☐☐☐☐☐☐</td>
<td></td><td></td><td></td><td></td><td></td><td></td><td></td></tr>
{% endfor %}</tbody></table>
</section>
{% endfor %}
</body></html>
"""


def _long_date(iso: str) -> str:
    d = dt.date.fromisoformat(iso)
    return f"{d:%A} {d.day} {d:%B %Y} ({iso})"


def run_sheet_csv(plan: Plan) -> str:
    """One row per slot: the experiment-sheet columns (the date filled in where the plan has one, the
    rest blank to fill in) and the planned condition."""
    buf = io.StringIO()
    step_cols = [f"step{i:02d}" for i in range(1, len(STEPS) + 1)]
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(SHEET_COLUMNS + CONDITION_COLUMNS + step_cols)
    for r in plan.slots.itertuples(index=False):
        fill = {"experiment_id": r.experiment_id, "date": plan.dates.get(int(r.day), "")}
        cond = [r.day, r.slot, r.code, f"{r.foot_radius_m:g}", f"{r.extension_gain:g}", r.controller,
                "" if r.controller == "CE" else f"{r.ad_gain:g}", r.day_order]
        writer.writerow([fill.get(c, "") for c in SHEET_COLUMNS] + cond + [""] * len(step_cols))
    return buf.getvalue()


def passive_sheet_csv(protocol: Protocol) -> str:
    """The passive-draw calibration sheet to fill in: one row per protocol duration."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(PASSIVE_COLUMNS)
    for d in protocol.passive_draw.durations_min:
        writer.writerow(["", f"{d:g}", "", "", ""])
    return buf.getvalue()


def _names(plan: Plan) -> tuple[str, str, str]:
    stem = f"{plan.plan_id}-run-sheet"
    return f"{stem}.html", f"{stem}.csv", f"{plan.plan_id}-passive.csv"


def run_sheet_html(plan: Plan, protocol: Protocol) -> str:
    days = []
    for day, g in plan.slots.groupby("day", sort=True):
        rows = [
            {**row, "block": None if row["block"] is None or str(row["block"]) == "<NA>" else int(row["block"])}
            for row in g.sort_values("slot").to_dict("records")
        ]
        date = plan.dates.get(int(day))
        days.append({"day": day, "foot_mm": f"{g['foot_radius_m'].iloc[0] * 1000:g}",
                     "order": g["day_order"].iloc[0], "rows": rows, "date": date,
                     "date_long": _long_date(date) if date else "", "n_ce": int((g["controller"] == "CE").sum())})
    n_ad = int((plan.slots["controller"] == "AD").sum())
    ce_needed = plan.min_per_condition * sum(1 for c in protocol.conditions() if c.controller == "CE")
    extra_ce = max(0, len(plan.slots) - n_ad - ce_needed)
    durations = [f"{d:g}" for d in protocol.passive_draw.durations_min]
    passive = {"durations": durations, "total_min": f"{sum(protocol.passive_draw.durations_min):g}"}
    _, csv_name, passive_name = _names(plan)
    dates = sorted(plan.dates.values())
    env = Environment(autoescape=select_autoescape(default=True))
    return env.from_string(_TEMPLATE).render(
        plan=plan, protocol=protocol, steps=STEPS, days=days, order_rule=ORDER_RULE, extra_ce=extra_ce,
        passive=passive, passive_table=PASSIVE_TABLE, passive_columns=PASSIVE_COLUMNS, day_columns=DAY_COLUMNS,
        csv_name=csv_name, passive_name=passive_name, first_date=dates[0] if dates else "",
        last_date=dates[-1] if dates else "")


def write_run_sheet(plan: Plan, protocol: Protocol, out_dir: str | Path) -> tuple[Path, Path, Path]:
    """Write `<plan_id>-run-sheet.html` and `.csv` and `<plan_id>-passive.csv` into out_dir; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    html_name, csv_name, passive_name = _names(plan)
    paths = out / html_name, out / csv_name, out / passive_name
    paths[0].write_text(run_sheet_html(plan, protocol), encoding="utf-8")
    paths[1].write_text(run_sheet_csv(plan), encoding="utf-8")
    paths[2].write_text(passive_sheet_csv(protocol), encoding="utf-8")
    return paths
