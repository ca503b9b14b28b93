"""The report: a self-contained HTML page that renders every figure in a real browser without the
network, a PDF with the same sections, and plain words where a stage has not run."""

from __future__ import annotations

import io
import re
from pathlib import Path

import pytest
from chromium_support import launch_chromium, require_chromium
from conftest import PROTOCOL_PATH, run_cli
from report_support import small_demo

FIGURES = ("fig4-energy", "fig5-apex", "fig2-sweep", "fig8-trajectory", "fig1-ground-power", "fig-passive-draw",
           "fig-predictions")


def _headings(html: str) -> list[str]:
    return [re.sub(r"<[^>]+>", "", h).strip() for h in re.findall(r"<h2[^>]*>(.*?)</h2>", html, flags=re.DOTALL)]


def test_html_renders_every_figure_offline_in_chromium():
    from PIL import Image, ImageStat

    path = require_chromium()
    run = small_demo()
    assert run.returncode == 0, run.stderr[-2000:]
    html = run.html.read_text(encoding="utf-8")
    assert not re.search(r"""(src|href)=["'](https?:)?//""", html)
    from playwright.sync_api import sync_playwright

    outside: list[str] = []

    def guard(route):
        if route.request.url.startswith(("file:", "data:", "about:")):
            route.continue_()
        else:
            outside.append(route.request.url)
            route.abort()

    with sync_playwright() as p:
        browser = launch_chromium(p, path)
        try:
            page = browser.new_page(viewport={"width": 1000, "height": 1400})
            page.route("**/*", guard)
            page.goto(run.html.as_uri(), wait_until="load")
            assert page.title().endswith("hopstudy report")
            for name in FIGURES:
                figure = page.locator(f'svg[data-figure="{name}"]')
                assert figure.count() == 1, name
                box = figure.bounding_box()
                assert box and box["width"] > 400 and box["height"] > 150, (name, box)
                image = Image.open(io.BytesIO(figure.screenshot())).convert("L")
                spread = ImageStat.Stat(image).stddev[0]
                assert spread > 12, f"{name} looks blank (pixel SD {spread:.1f})"
                assert "No measurements yet" not in figure.inner_html()
        finally:
            browser.close()
    assert outside == []


def test_pdf_has_the_same_sections_as_the_html():
    from pypdf import PdfReader

    run = small_demo()
    assert run.returncode == 0, run.stderr[-2000:]
    headings = _headings(run.html.read_text(encoding="utf-8"))
    assert len(headings) == 11 and headings[0] == "Study and protocol" and headings[-1] == "Provenance"
    reader = PdfReader(str(run.pdf))
    text = re.sub(r"\s+", " ", " ".join(page.extract_text() or "" for page in reader.pages))
    for heading in headings:
        assert heading in text, heading
    for anchor in ("Table 1.", "Table 3.", "Table 5.", "Figure 4.", "Figure 1.", "15.4 V", "SHA-256"):
        assert anchor in text, anchor
    positions = [text.index(h) for h in headings]
    assert positions == sorted(positions)


def test_pdf_provenance_is_by_day_with_digests_that_duckdb_recomputes_from_raw_files():
    import duckdb
    from pypdf import PdfReader

    run = small_demo()
    assert run.returncode == 0, run.stderr[-2000:]
    con = duckdb.connect(str(run.warehouse), read_only=True)
    try:
        files = con.execute("SELECT path, sha256 FROM raw_files").fetchall()
        by_day = con.execute(
            "WITH f AS (SELECT *, regexp_extract(regexp_replace(path, '.*/', ''), '^(D[0-9]+)-', 1) AS day"
            " FROM raw_files)"
            " SELECT day, count(*), sha256(string_agg(sha256 || chr(10), '' ORDER BY kind, path, ingested_at)),"
            " min(sha256) FROM f GROUP BY day ORDER BY day").fetchall()
    finally:
        con.close()
    pdf = re.sub(r"\s+", " ", " ".join(page.extract_text() or "" for page in PdfReader(str(run.pdf)).pages))
    html = run.html.read_text(encoding="utf-8")
    dated = [row for row in by_day if row[0]]
    assert len(dated) >= 2 and {d: n for d, n, _, _ in by_day}[""] >= 2  # sheet.csv, passive.csv
    for day, n, digest, only in dated:
        shown = only if n == 1 else digest
        assert f"{day} " in pdf and shown in pdf and shown in html, day
    for name in ("sheet.csv", "passive.csv"):
        own = next(h for path, h in files if path.endswith("/" + name))
        assert own in pdf, name
    assert f"The {len(files)} raw files one by one, each with its SHA-256: warehouse table raw_files" in pdf
    pot = [h for path, h in files if path.endswith(".pot")]
    assert not any(h in pdf for h in pot)
    assert all(h in html for _, h in files)


def test_pdf_figures_are_images_and_the_pdf_fetches_nothing_but_data_uris(tmp_path: Path):
    import subprocess

    from hopstudy.errors import HopstudyError
    from hopstudy.report import write_pdf

    run = small_demo()
    assert run.returncode == 0, run.stderr[-2000:]
    listing = subprocess.run(["pdfimages", "-list", str(run.pdf)], capture_output=True, text=True, check=True)
    drawn = [line.split() for line in listing.stdout.splitlines()[2:] if line.split()[2] == "image"]
    assert len(drawn) == len(FIGURES)
    assert all(int(w) > 600 and int(h) > 250 and int(ppi) >= 100 for _, _, _, w, h, *_, ppi, _, _, _ in drawn)
    for url in ("http://example.org/x.png", (tmp_path / "x.png").as_uri()):
        with pytest.raises(HopstudyError, match="refusing to fetch"):
            write_pdf(f'<p>x</p><img src="{url}">', tmp_path / "x.pdf")
    assert not (tmp_path / "x.pdf").exists()


def test_report_says_plainly_what_has_not_been_computed(tmp_path: Path):
    from hopstudy.plan import make_plan, store_plan
    from hopstudy.protocol import load_protocol
    from hopstudy.report import build_report
    from hopstudy.store import Warehouse

    protocol = load_protocol(PROTOCOL_PATH)
    with Warehouse.open(tmp_path / "wh.duckdb") as wh:
        store_plan(wh, protocol, make_plan(protocol, 25, 12, "auto", 5))
        result = build_report(wh, formats="html", out_dir=tmp_path / "out")
    assert result.pdf is None and result.html.is_file()
    html = result.html.read_text(encoding="utf-8")
    assert "The statistics have not been computed: run `hopstudy analyze`." in html
    assert "No predictions stored: run `hopstudy predict PROTOCOL`." in html
    assert "No raw files ingested yet." in html
    assert "Nothing has been ingested against the plan yet." in html
    assert protocol.protocol_id in html and protocol.sha256 in html
    assert _headings(html) == list(result.sections)


def test_report_command_rejects_an_unknown_format_in_one_line(tmp_path: Path):
    proc = run_cli("report", "--format", "html,docx", "--warehouse", str(tmp_path / "wh.duckdb"))
    assert proc.returncode == 1
    assert proc.stderr.strip().count("\n") == 0 and "docx" in proc.stderr


def test_condition_figure_encodes_foot_and_stiffness_and_says_when_empty():
    import pandas as pd

    from hopstudy.report.figures import condition_means_figure

    rows = [{"foot_radius_m": f, "extension_stiffness_n_per_m": k, "ad_coefficient_kg_per_s": ad, "n": 10,
             "mean_joules_per_jump": 40.0 - (ad or 0) / 100, "se_joules_per_jump": 0.5}
            for f in (0.051, 0.038) for k in (835.36, 1091.36) for ad in (None, 186.07, 850.07)]
    svg = condition_means_figure(pd.DataFrame(rows), "joules_per_jump", "joules per jump", "t")
    assert svg.startswith("<svg") and 'data-figure="t"' in svg
    for label in ("foot 51 mm, 1091 N/m", "foot 38 mm, 835 N/m", "CE", "joules per jump"):
        assert label in svg
    empty = condition_means_figure(pd.DataFrame(), "joules_per_jump", "joules per jump", "e")
    assert "No measurements yet" in empty


@pytest.mark.parametrize("bad", ["", "docx"])
def test_build_report_format_errors_are_user_errors(tmp_path: Path, bad: str):
    from hopstudy.errors import HopstudyError
    from hopstudy.report import build_report
    from hopstudy.store import Warehouse

    with Warehouse.open(tmp_path / "wh.duckdb") as wh, pytest.raises(HopstudyError, match="--format"):
        build_report(wh, formats=bad, out_dir=tmp_path)


def test_report_says_when_the_analysis_is_stale(tmp_path: Path):
    import shutil

    from hopstudy.report import build_report
    from hopstudy.review.decisions import reject
    from hopstudy.store import Warehouse

    run = small_demo()
    assert run.returncode == 0, run.stderr[-2000:]
    copy = tmp_path / "wh.duckdb"
    shutil.copy(run.warehouse, copy)
    with Warehouse.open(copy) as wh:
        fresh = build_report(wh, formats="html", out_dir=tmp_path / "before")
        jump_id = wh.con.execute("SELECT min(jump_id) FROM jumps WHERE decision = 'accepted'").fetchone()[0]
        reject(wh, jump_id, "a reviewer", "foot slipped on the rod")
        stale = build_report(wh, formats="html", out_dir=tmp_path / "after")
    assert not any("stale" in c for c in fresh.caveats)
    assert any(c.startswith("The analysis is stale") for c in stale.caveats)
    html = stale.html.read_text(encoding="utf-8")
    assert "The analysis is stale" in html and "Table 1. Does the AD coefficient matter?" in html


def test_verdicts_say_what_the_numbers_say_for_the_design():
    import pandas as pd

    from hopstudy.report.verdicts import (
        Design,
        coefficient_verdict,
        foot_verdict,
        height_verdict,
        savings_verdict,
    )

    paper = Design((0.038, 0.051), (835.36, 1091.36), (185.67, 517.67, 850.07))
    t4 = pd.DataFrame({"foot_radius_m": [0.038, 0.038, 0.051, 0.051],
                       "extension_stiffness_n_per_m": [835.36, 1091.36, 835.36, 1091.36],
                       "savings_pct": [-8.0, 14.0, 12.0, 13.0], "ci_low_pct": [-15.0, 10.0, 9.0, -1.0],
                       "ci_high_pct": [-1.0, 18.0, 15.0, 20.0], "delta_se_pct": [1.0, 1.0, 1.0, 1.0],
                       "mean_ce": 40.0, "mean_ad": 35.0, "n_ce": 10, "n_ad": 50})
    v = savings_verdict(paper, t4)
    assert v.answer == "partly" and v.sentence.startswith(
        "Partly: AD saved energy with a 95% CI above zero in 2 of 4 foot x stiffness cells; in the other 2 the "
        "interval includes zero or lies below it (savings -8.0 to 14.0 %).")
    assert "foot 38 mm, 835 N/m: -8.0 % saved (95% CI -15.0 to -1.0 %); CE 40.0 J (n = 10)" in v.details[0]
    t1 = pd.DataFrame({"foot_radius_m": [0.038, 0.051], "extension_stiffness_n_per_m": [835.36, 835.36],
                       "p_value": [0.001, 0.4], "p_holm": [0.002, 0.4], "f_statistic": [9.0, 1.0],
                       "df_between": [2, 2], "df_within": [27, 27]})
    c = coefficient_verdict(paper, t1, None, 0.05)
    assert c.sentence.startswith("Yes in 1 of 2 foot x stiffness cells (1 after Holm's adjustment): one-way ANOVA "
                                 "across the 3 AD coefficients (186, 518, 850 kg/s)")
    f = foot_verdict(paper, t4)
    assert f.answer == "not shown" and f.sentence == (
        "Stiffness changed the savings as much or more, but not clearly: the 38 mm foot instead of the 51 mm one "
        "changes the saving by -9.5 points (95% CI -11.5 to -7.5); 1091 instead of 835 N/m by +11.5 points (95% CI "
        "+9.5 to +13.5); the foot effect's interval excludes zero and the stiffness effect's excludes zero.")
    clear = foot_verdict(paper, t4.assign(savings_pct=[14.0, 15.0, 10.0, 11.0]))
    assert clear.answer == "yes" and clear.sentence.startswith(
        "Yes: the 38 mm foot instead of the 51 mm one changes the saving by +4.0 points (95% CI +2.0 to +6.0); "
        "1091 instead of 835 N/m by +1.0 points (95% CI -1.0 to +3.0)")
    pilot = Design((0.038,), (835.36,), (185.67,))
    assert coefficient_verdict(pilot, t1, None, 0.05).sentence == (
        "The design has 1 AD coefficient (186 kg/s), so whether the coefficient matters cannot be tested.")
    assert foot_verdict(pilot, t4).answer == "untestable"
    heights = pd.DataFrame({"foot_radius_m": 0.038, "extension_stiffness_n_per_m": 835.36,
                            "ad_coefficient_kg_per_s": [185.67, 517.67, 850.07], "n_ad": 200, "n_ce": 210,
                            "diff_mm": [1.0, -0.5, float("nan")], "diff_ci_low_mm": [-1.0, -4.5, float("nan")],
                            "diff_ci_high_mm": [3.0, 3.5, float("nan")], "margin_mm": 3.0,
                            "noninferiority_p_value": [0.001, 0.09, float("nan")],
                            "noninferior": [True, False, None], "equivalence_p_value": [0.004, 0.2, float("nan")]})
    h = height_verdict(Design((0.038,), (835.36,), (185.67, 517.67, 850.07)), heights, None, 0.05)
    assert h.answer == "partly"
    assert h.sentence == (
        "Partly: AD's apex height was non-inferior to CE's within 3 mm in 1 of 2 AD conditions; in the other 1 a "
        "loss of 3 mm is not ruled out (one-sided non-inferiority test at alpha 0.05, p from 0.001 to 0.090; "
        "equivalent within \u00b13 mm by TOST in 1 of 2); AD - CE was -0.5 to 1.0 mm; 1 of the 3 AD conditions had "
        "no accepted jumps on one side.")
    no_margin = height_verdict(pilot, heights.drop(columns=["margin_mm"]), None, 0.05)
    assert no_margin.answer == "untestable" and "declares no non-inferiority margin" in no_margin.sentence


def test_report_of_a_protocol_stored_by_an_older_hopstudy_says_which_field_is_missing(tmp_path: Path):
    """A warehouse whose stored protocol lacks a field now required (the apex-height margin) gets one line
    per field and the way out from `hopstudy report`, not a validation traceback."""
    import json
    import shutil

    from hopstudy.store import Warehouse

    run = small_demo()
    assert run.returncode == 0, run.stderr[-2000:]
    copy = tmp_path / "wh.duckdb"
    shutil.copy(run.warehouse, copy)
    with Warehouse.open(copy) as wh:
        for protocol_id, content in wh.con.execute("SELECT protocol_id, content_json FROM protocols").fetchall():
            old = json.loads(content)
            del old["analysis"]["height_margin_mm"]
            wh.con.execute("UPDATE protocols SET content_json = ? WHERE protocol_id = ?", [json.dumps(old), protocol_id])
    proc = run_cli("report", "--warehouse", str(copy), "--format", "html", cwd=tmp_path)
    assert proc.returncode != 0
    said = proc.stderr.strip().splitlines()
    assert any("field analysis.height_margin_mm: required field is missing" in s for s in said), proc.stderr
    assert any("older hopstudy" in s for s in said) and "Traceback" not in proc.stderr


def test_report_follows_the_analysed_protocol_not_a_newer_one_stored_after_it(tmp_path: Path):
    """A revised protocol (alpha 0.01, margin 2 mm) stored by `plan` after the data were analysed is not the
    one `analyze` followed: the report's analysis plan, verdicts and plan-versus-run are those of the
    analysed version, and a caveat names the newer one."""
    import shutil

    run = small_demo()
    assert run.returncode == 0, run.stderr[-2000:]
    copy = tmp_path / "wh.duckdb"
    shutil.copy(run.warehouse, copy)
    text = PROTOCOL_PATH.read_text(encoding="utf-8")
    revised = tmp_path / "revised.toml"
    revised.write_text(text.replace("alpha = 0.05", "alpha = 0.01").replace("height_margin_mm = 10.0",
                                                                            "height_margin_mm = 2.0"))
    assert revised.read_text() != text
    wh = ["--warehouse", str(copy)]
    proc = run_cli("plan", str(revised), "--days", "25", "--per-day", "12", "--order", "auto", "--seed", "7", *wh,
                   cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    proc = run_cli("analyze", *wh, cwd=tmp_path)
    assert proc.returncode == 0 and "alpha 0.05" in proc.stdout, proc.stdout + proc.stderr
    proc = run_cli("report", "--format", "html", "--out", str(tmp_path / "out"), *wh, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    html = next((tmp_path / "out").glob("*.html")).read_text(encoding="utf-8")
    assert "alpha = 0.05; apex-height non-inferiority margin 10 mm" in html
    assert "alpha = 0.01" not in html and "margin 2 mm" not in html and "below 0.01" not in html
    assert "none below 0.05" in html
    assert "stored after" in proc.stdout and "the version the last `hopstudy analyze` followed" in proc.stdout
    assert "25 days \u00d7 12 experiments" not in html


def test_verdicts_name_cells_without_a_confidence_interval_and_never_print_nan():
    """A cell whose saving has no CI (one AD experiment) is neither a cell whose interval includes zero nor
    a NaN in the foot-size sentence: it is said as it is, and the foot effect is over the stiffnesses
    that have both cells' standard errors."""
    import pandas as pd

    from hopstudy.report.verdicts import Design, foot_verdict, savings_verdict

    nan = float("nan")
    design = Design((0.038, 0.051), (835.36, 963.36, 1091.36), (517.67,))
    t4 = pd.DataFrame({"foot_radius_m": [0.038] * 3 + [0.051] * 3,
                       "extension_stiffness_n_per_m": [835.36, 963.36, 1091.36] * 2,
                       "savings_pct": [13.5, 11.6, 14.4, 8.3, 7.8, 6.6],
                       "ci_low_pct": [12.4, 10.2, 13.3, 7.2, nan, 5.3],
                       "ci_high_pct": [14.7, 12.9, 15.4, 9.5, nan, 7.8],
                       "delta_se_pct": [0.6, 0.7, 0.5, 0.6, nan, 0.6],
                       "mean_ce": 40.0, "mean_ad": 35.0, "n_ce": 18, "n_ad": [2, 2, 2, 2, 1, 2]})
    v = savings_verdict(design, t4)
    assert v.answer == "partly" and v.sentence == (
        "Partly: AD saved energy with a 95% CI above zero in 5 of 6 foot x stiffness cells; 1 has no bounded 95% "
        "CI (savings 6.6 to 14.4 %).")
    f = foot_verdict(design, t4)
    assert "nan" not in f.sentence
    assert ("the 38 mm foot instead of the 51 mm one changes the saving by +6.5 points (95% CI +5.4 to +7.6; "
            "over 2 of the 3 stiffnesses)") in f.sentence, f.sentence
    assert "1091 instead of 835 N/m by -0.4 points (95% CI -1.5 to +0.7);" in f.sentence, f.sentence
    none_above = savings_verdict(design, t4.assign(ci_low_pct=[-1.0, -2.0, -1.0, -1.0, nan, -1.0],
                                                    savings_pct=[1.0, 1.0, 1.0, 1.0, 1.0, nan]))
    assert none_above.answer == "not shown" and none_above.sentence == (
        "Not shown: in none of the 6 foot x stiffness cells is the 95% CI of the saving above zero; in 4 the "
        "interval includes zero; 1 has no bounded 95% CI; in 1 no saving could be computed (savings 1.0 %).")


def test_report_out_naming_a_file_is_one_line_naming_it(tmp_path: Path):
    import shutil

    run = small_demo()
    assert run.returncode == 0, run.stderr[-2000:]
    copy = tmp_path / "wh.duckdb"
    shutil.copy(run.warehouse, copy)
    taken = tmp_path / "report.html"
    taken.write_text("an earlier report\n")
    proc = run_cli("report", "--format", "html", "--out", str(taken), "--warehouse", str(copy), cwd=tmp_path)
    assert proc.returncode == 1, proc.stderr
    assert proc.stderr.strip() == f"error: {taken}: --out must name a folder for the report files, and this is a file"
    assert taken.read_text() == "an earlier report\n"


def test_factors_sentence_counts_one_ad_gain_and_no_ce_as_the_protocol_has_them():
    from hopstudy.protocol import load_protocol
    from hopstudy.report.content import _factors_text

    paper = load_protocol(PROTOCOL_PATH)
    one = paper.model_copy(update={"factors": paper.factors.model_copy(update={"ad_gains": [150],
                                                                                "include_ce": False})})
    text = _factors_text(one, 4)
    assert "x 1 controller setting (AD gain 150 (518 kg/s); 3.32 x gain + 19.67 kg/s) = 4 conditions." in text, text
    assert "CE" not in text
    assert "(CE and AD gains 50 (186 kg/s), 100" in _factors_text(paper, 24)
