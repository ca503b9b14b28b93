"""The run sheet the bench prints: dates, the passive-draw section, file columns, A4 landscape pages that
cut nothing (checked on the PDF WeasyPrint makes of it), and where the extra CE controls go."""

from __future__ import annotations

import datetime as dt
import re
import subprocess
from html import unescape
from pathlib import Path

import pytest

from hopstudy.plan import check_plan, lab_dates, make_plan, replan
from hopstudy.protocol import load_protocol
from hopstudy.runsheet import (
    DAY_COLUMNS,
    ORDER_RULE,
    PASSIVE_TABLE,
    passive_sheet_csv,
    run_sheet_csv,
    run_sheet_html,
)
from tests.conftest import PROTOCOL_PATH, run_cli

A4_LANDSCAPE_PT = (841.89, 595.28)


def pilot_protocol(tmp_path: Path, min_per_condition: int = 5, jumps: int = 25) -> Path:
    """A pilot: one foot, one extension gain, two AD coefficients (plus CE), `min_per_condition` each."""
    text = PROTOCOL_PATH.read_text(encoding="utf-8")
    for old, new in [("jumps = 25", f"jumps = {jumps}"), ("foot_radius_m = [0.051, 0.038]", "foot_radius_m = [0.051]"),
                     ("extension_gains = [400, 300]", "extension_gains = [400]"),
                     ("ad_gains = [50, 100, 150, 200, 250]", "ad_gains = [100, 200]"),
                     ("min_experiments_per_condition = 10",
                      f"min_experiments_per_condition = {min_per_condition}")]:
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / f"pilot-{min_per_condition}-{jumps}.toml"
    path.write_text(text, encoding="utf-8")
    return path


def pdf_pages(pdf: Path) -> list[dict]:
    """Each page of the PDF as poppler reads it: its size and its words with their boxes."""
    html = subprocess.run(["pdftotext", "-bbox", str(pdf), "-"], capture_output=True, text=True, check=True).stdout
    pages = []
    for m in re.finditer(r'<page width="([\d.]+)" height="([\d.]+)">(.*?)</page>', html, re.DOTALL):
        words = [(float(x0), float(y0), float(x1), float(y1), unescape(w)) for x0, y0, x1, y1, w in re.findall(
            r'<word xMin="([\d.]+)" yMin="([\d.]+)" xMax="([\d.]+)" yMax="([\d.]+)">(.*?)</word>', m.group(3))]
        pages.append({"width": float(m.group(1)), "height": float(m.group(2)), "words": words,
                      "text": " ".join(w[4] for w in words)})
    return pages


def render_pdf(html_path: Path) -> list[dict]:
    from weasyprint import HTML

    pdf = html_path.with_suffix(".pdf")
    HTML(filename=str(html_path)).write_pdf(str(pdf))
    return pdf_pages(pdf)


def plan_through_cli(tmp_path: Path, protocol: Path, *args: str) -> tuple[str, Path]:
    res = run_cli("plan", str(protocol), *args, "--out", str(tmp_path / "sheets"),
                  "--warehouse", str(tmp_path / "w.duckdb"))
    assert res.returncode == 0, res.stderr
    plan_id = res.stdout.split()[1].rstrip(":")
    return plan_id, tmp_path / "sheets" / f"{plan_id}-run-sheet.html"


def assert_day_pages(pages: list[dict], days: int, per_day: int, dates: list[str] | None):
    """Page 1 the order rule and steps, page 2 the passive-draw runs, then each day on pages of its own
    with every column heading and every word inside the page."""
    headings = [w for h, col, _ in DAY_COLUMNS for w in (*h.split(), col) if w]
    assert pages[1]["text"].startswith("Passive-draw calibration")
    day_pages = {}
    for i, page in enumerate(pages):
        assert (page["width"], page["height"]) == pytest.approx(A4_LANDSCAPE_PT, abs=0.5)
        for x0, y0, x1, y1, word in page["words"]:
            assert 0 <= x0 and x1 <= page["width"] and y1 <= page["height"], (i + 1, word, x1)
        m = re.match(r"Day (\d+) — ", page["text"])
        if m:
            day_pages.setdefault(int(m.group(1)), []).append(i)
        if i >= 2:  # every day page, continuation pages too, repeats the whole heading row
            words = set(page["text"].split())
            assert [h for h in headings if h not in words] == [], f"page {i + 1} lacks headings"
    assert sorted(day_pages) == list(range(1, days + 1))
    assert all(len(v) == 1 for v in day_pages.values())
    for day, (i,) in day_pages.items():
        text = pages[i]["text"]
        ids = re.findall(r"\bD\d+-E\d+\b", text)
        assert ids == [f"D{day:02d}-E{s:02d}" for s in range(1, per_day + 1)], (day, ids)
        assert "charger_log" in text and "pot_log" in text and "notes" in text
        if dates:
            assert f"({dates[day - 1]})" in text and f"raw/{dates[day - 1]}/sheet.csv" in text
        else:
            assert "(no date in the plan)" in text


def test_pilot_sheet_prints_a_page_per_day_with_dates_and_nothing_cut(tmp_path):
    _, html = plan_through_cli(tmp_path, pilot_protocol(tmp_path), "--days", "3", "--per-day", "6",
                               "--seed", "4", "--start", "2025-06-02")
    pages = render_pdf(html)
    assert len(pages) == 2 + 3
    assert_day_pages(pages, 3, 6, ["2025-06-02", "2025-06-03", "2025-06-04"])
    assert "Monday 2 June 2025" in pages[2]["text"] and "days 2025-06-02 to 2025-06-04" in pages[0]["text"]
    assert "never after the day's last AD run" in pages[0]["text"].replace("’", "'")
    passive = pages[1]["text"]
    for heading, col, _ in PASSIVE_TABLE:
        assert heading in passive and col in passive
    assert re.search(r"1 20 2 24 3 30 4 40 5 50 6 60", passive) and "224 min on the clamp" in passive


def test_paper_plan_sheet_fits_every_day_on_its_page_undated(tmp_path):
    """The demo's shape (25 days x 12, extra CE controls), made without dates: the sheet says so."""
    _, html = plan_through_cli(tmp_path, PROTOCOL_PATH, "--days", "25", "--per-day", "12", "--seed", "2025")
    pages = render_pdf(html)
    assert len(pages) == 2 + 25
    assert "this plan has no dates" in pages[0]["text"]
    assert_day_pages(pages, 25, 12, None)


def test_the_page_check_fails_on_a_sheet_without_the_print_layout(tmp_path):
    """The check above catches what the old sheet did: no fixed layout, so the columns run off the page."""
    _, html = plan_through_cli(tmp_path, pilot_protocol(tmp_path), "--days", "3", "--per-day", "6", "--seed", "4")
    text = html.read_text(encoding="utf-8")
    old = text.replace("table-layout: fixed;", "").replace("size: A4 landscape;", "size: A4 portrait;")
    old = re.sub(r"<colgroup>.*?</colgroup>", "", old).replace("overflow-wrap: anywhere;", "")
    old = old.replace("body { margin: 0; font-size: 8pt;", "body { margin: 0; font-size: 11pt;").replace(
        "table { font-size: 7.5pt; }", "table { font-size: 11pt; }").replace("th { font-size: 7pt;", "th {")
    broken = tmp_path / "old.html"
    broken.write_text(old, encoding="utf-8")
    with pytest.raises(AssertionError):
        assert_day_pages(render_pdf(broken), 3, 6, None)


def test_sheet_csv_and_html_carry_the_plan_dates(tmp_path, protocol):
    friday = dt.date(2025, 6, 6)
    assert [d.isoformat() for d in lab_dates(friday, 3)] == ["2025-06-06", "2025-06-09", "2025-06-10"]
    assert [d.isoformat() for d in lab_dates(friday, 3, weekends=True)] == ["2025-06-06", "2025-06-07", "2025-06-08"]
    saturday = dt.date(2025, 6, 7)  # day 1 is on the date asked for, later days on weekdays
    assert [d.isoformat() for d in lab_dates(saturday, 3)] == ["2025-06-07", "2025-06-09", "2025-06-10"]
    assert make_plan(protocol, 25, 12, "auto", 1, start=saturday).dates[1] == "2025-06-07"
    undated = make_plan(protocol, 25, 12, "auto", 1)
    dated = make_plan(protocol, 25, 12, "auto", 1, start=friday)
    assert undated.plan_id == "P07758f97fd" != dated.plan_id  # an undated plan keeps its id (for this protocol version)
    assert undated.slots.drop(columns="plan_id").equals(dated.slots.drop(columns="plan_id")) and undated.dates == {}
    assert dated.dates[1] == "2025-06-06" and dated.dates[2] == "2025-06-09" and dated.dates[25] == "2025-07-10"
    rows = [line.split(",") for line in run_sheet_csv(dated).splitlines()[1:]]
    assert {(r[0][:3], r[1]) for r in rows if r[0].startswith(("D01", "D02"))} == {
        ("D01", "2025-06-06"), ("D02", "2025-06-09")}
    assert all(r[1] == "" for r in (line.split(",") for line in run_sheet_csv(undated).splitlines()[1:]))
    html = run_sheet_html(dated, protocol)
    assert "Friday 6 June 2025 (2025-06-06)" in html and "Monday 9 June 2025 (2025-06-09)" in html
    assert "this plan has no dates" in run_sheet_html(undated, protocol)
    ran = dated.slots[dated.slots["day"] < 9].groupby("condition_id").size().to_dict()
    later = replan(protocol, dated, ran, from_day=9, days=17, per_day=12, seed=3)
    assert {d: later.dates[d] for d in (1, 8)} == {1: "2025-06-06", 8: "2025-06-17"}
    assert later.dates[9] == "2025-06-18" and len(later.dates) == 25  # the days after the kept ones


def test_dates_are_stored_with_the_plan_and_kept_by_a_replan(tmp_path):
    plan_id, _ = plan_through_cli(tmp_path, PROTOCOL_PATH, "--days", "25", "--per-day", "12", "--seed", "1",
                                  "--start", "2025-06-06", "--weekends")
    res = run_cli("sql", f"SELECT min(date), max(date), count(*) FROM plan_days WHERE plan_id = '{plan_id}'",
                  "--format", "csv", "--warehouse", str(tmp_path / "w.duckdb"))
    assert res.stdout.splitlines()[1] == "2025-06-06,2025-06-30,25"
    new_id, _ = plan_through_cli(tmp_path, PROTOCOL_PATH, "--replan", plan_id, "--from-day", "5", "--days", "22",
                                    "--per-day", "12", "--seed", "2", "--weekends")
    res = run_cli("sql", f"SELECT day, date FROM plan_days WHERE plan_id = '{new_id}' AND day IN (4, 5, 26)"
                  " ORDER BY day", "--format", "csv", "--warehouse", str(tmp_path / "w.duckdb"))
    assert res.stdout.splitlines()[1:] == ["4,2025-06-09", "5,2025-06-10", "26,2025-07-01"]
    bad = run_cli("plan", str(PROTOCOL_PATH), "--days", "25", "--per-day", "12", "--start", "2025-13-01",
                  "--warehouse", str(tmp_path / "w.duckdb"))
    assert bad.returncode == 1 and bad.stderr.strip() == "error: plan: --start must be a date YYYY-MM-DD, not '2025-13-01'"


def test_passive_section_and_file_columns_are_on_the_sheet(protocol):
    plan = make_plan(protocol, 25, 12, "auto", 1)
    html = run_sheet_html(plan, protocol)
    assert "Passive-draw calibration — 6 runs, 224 min on the clamp" in html
    assert "motors at zero gain" in html and "at least 3" in html and "0.95" in html
    for heading, column, _ in DAY_COLUMNS:
        assert f"<th>{heading}" in html and (not column or f"<small>{column}</small>" in html)
    assert ORDER_RULE.replace("'", "&#39;") in html
    lines = passive_sheet_csv(protocol).splitlines()
    assert lines == ["date,duration_min,charged_mah,charger_log,notes"] + [f",{d},,," for d in (20, 24, 30, 40, 50, 60)]


def _ce_pattern(group) -> str:
    return "".join("C" if c == "CE" else "a" for c in group.sort_values("slot")["controller"])


@pytest.mark.parametrize("min_per", [3, 4, 5])
@pytest.mark.parametrize("order", ["random", "block", "auto"])
def test_extra_ce_controls_are_spread_through_each_pilot_day(tmp_path, min_per, order):
    """3 days x 6 with 3 conditions: 18 - 3 x min_per extra CE controls. No day ends with more than two
    CE runs in a row, and no day has all its CE runs after its AD runs (the issue found D03-E03..E06)."""
    protocol = load_protocol(pilot_protocol(tmp_path, min_per))
    for seed in range(60):
        plan = make_plan(protocol, 3, 6, order, seed)
        assert check_plan(protocol, plan) == []
        counts = plan.slots.groupby("code").size().to_dict()
        assert counts["R51-G400-AD100"] == counts["R51-G400-AD200"] == min_per
        assert counts["R51-G400-CE"] == 18 - 2 * min_per
        for day, g in plan.slots.groupby("day"):
            s = _ce_pattern(g)
            assert len(s) - len(s.rstrip("C")) <= 2, (seed, day, s)
            assert s.find("C") < s.rfind("a"), (seed, day, s)
            if s.count("C") <= s.count("a"):  # enough AD runs to separate them: no two CE side by side
                assert "CC" not in s, (seed, day, s)


def test_extra_controls_are_shared_over_the_days_and_plans_without_them_are_unchanged(protocol):
    """The paper's protocol: seed 2025 at 25 x 12 has 60 extra CE controls; before, they filled whole days
    (D06, D13, D19 and D25 were all CE). Plans with no extra controls are byte for byte as before. The pins
    name the protocol's version (its hash is in every plan and condition id): with the apex-height margin
    added to the protocol they were re-taken, after checking every schedule slot for slot against the
    previous version's."""
    plan = make_plan(protocol, 25, 12, "auto", 2025)
    assert plan.plan_id == "P1e03b369b8"  # the id under the current protocol version (it names the protocol)
    per_day = plan.slots.groupby("day")["controller"].apply(lambda c: int((c == "CE").sum()))
    assert per_day.min() >= 3 and per_day.max() <= 5 and per_day.sum() == 100
    for _, g in plan.slots.groupby("day"):
        assert "CC" not in _ce_pattern(g)
    assert make_plan(protocol, 20, 12, "block", 3).plan_sha256 == (
        "63c5892e46060c5ea113634c784fa08c546fadb1088a175511a8d7b862658cf2")
    assert make_plan(protocol, 40, 6, "random", 2).plan_sha256 == (
        "212eda825bace9001b2ee2bb9071bb911f08a36570f0fd837f697ca753f7fc52")
    assert make_plan(protocol, 20, 12, "auto", 2025).plan_sha256 == (
        "7e4b9c04592f7c33b4bb1ecc7423ae4b4085942ab472e39d42f5e52dd6eae6ba")
