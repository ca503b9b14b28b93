"""The second shipped protocol (one foot on sand, three extension gains, two AD gains) end to end:
planned, simulated, written by hopstudy.synth, ingested, segmented, reviewed, analysed and reported
by `hopstudy demo --protocol`, and its report's counts and verdict sentences checked against the
warehouse it was built from."""

from __future__ import annotations

import atexit
import html as htmllib
import re
import shutil
import tempfile
from functools import lru_cache
from pathlib import Path

import duckdb
from conftest import ROOT, run_cli

from hopstudy.protocol import load_protocol

PROTOCOL = ROOT / "protocols" / "sand-soft-springs.toml"
SEED = 5


@lru_cache(maxsize=1)
def _run():
    work = Path(tempfile.mkdtemp(prefix="hopstudy-sand-"))
    atexit.register(shutil.rmtree, work, True)
    proc = run_cli("demo", "--protocol", str(PROTOCOL), "--seed", str(SEED), cwd=work, timeout=600)
    return work, proc


def _text(markup: str) -> str:
    markup = re.sub(r"<svg.*?</svg>", " ", markup, flags=re.DOTALL)
    return re.sub(r"\s+", " ", htmllib.unescape(re.sub(r"<[^>]+>", " ", markup)))


def _ours(markup: str) -> str:
    """The report's text without the paper's quotations."""
    return _text(re.sub(r'<p class="paper">.*?</p>', " ", markup, flags=re.DOTALL))


def _table(wh: Path, name: str):
    con = duckdb.connect(str(wh), read_only=True)
    try:
        return con.execute(f"SELECT * FROM {name}").df()
    finally:
        con.close()


def test_the_shipped_package_carries_the_second_protocol_too():
    shipped = ROOT / "hopstudy" / "data" / PROTOCOL.name
    assert PROTOCOL.resolve() == shipped.resolve()  # the file under protocols/ is the packaged one
    protocol = load_protocol(PROTOCOL)
    assert len(protocol.factors.foot_radius_m) == 1 and len(protocol.factors.extension_gains) == 3
    assert len(protocol.factors.ad_gains) == 2 and len(protocol.conditions()) == 9
    assert protocol.bed.ground_scales == (2.0, 1.5)


def test_a_ground_scaling_must_be_a_positive_multiple(tmp_path: Path):
    from hopstudy.errors import HopstudyError

    bad = tmp_path / "bad.toml"
    bad.write_text(PROTOCOL.read_text(encoding="utf-8").replace("kg_scale = 2.0", "kg_scale = 0"), encoding="utf-8")
    try:
        load_protocol(bad)
    except HopstudyError as exc:
        assert str(exc).splitlines() == [f"{bad}: field bed.kg_scale: Input should be greater than 0"]
    else:
        raise AssertionError("kg_scale = 0 was accepted")


def test_second_protocol_report_has_its_own_counts_and_verdicts():
    work, proc = _run()
    assert proc.returncode == 0, proc.stderr[-2000:]
    stem = f"demo-sand-soft-springs-{SEED}"
    html_path, pdf_path = work / "reports" / f"{stem}-report.html", work / "reports" / f"{stem}-report.pdf"
    wh = work / "warehouse" / f"{stem}.duckdb"
    assert f"report (HTML): {html_path}" in proc.stdout and f"report (PDF): {pdf_path}" in proc.stdout
    markup = html_path.read_text(encoding="utf-8")
    text, ours = _text(markup), _ours(markup)

    assert ("1 foot radius (38 mm) x 3 extension gains (300 (835 N/m), 250 (707 N/m), 200 (579 N/m); "
            "2.56 x gain + 67.36 N/m) x 3 controller settings (CE and AD gains 50 (186 kg/s), 150 (518 kg/s)")\
        in text and "= 9 conditions." in text
    assert "dry play sand (sieved)" in text and "k_g x2 and damping d_g x1.5" in text
    assert "Table 1. Does the AD coefficient matter? One-way ANOVA across the 2 AD coefficients" in text
    t3 = _table(wh, "table3_pairwise")
    assert len(t3) == 6 and f"{t3['p_value'].notna().sum()} tests: unadjusted p" in text
    one_foot = ("The design has a single foot (38 mm), so foot size is not a factor of this study and cannot be "
                "compared with stiffness.")
    assert text.count(one_foot) == 2  # the verdict and the foot section, which has no table of dashes
    assert "Table 5." not in text and 'data-table="table5"' not in markup
    for baked in ("five", "Twenty", "two feet", "24 conditions", "25 jumps", "0.051"):
        assert baked not in ours, baked

    t4 = _table(wh, "table4_savings").sort_values("extension_stiffness_n_per_m")
    assert len(t4) == 3 and (t4["ci_low_pct"] > 0).all()
    lo, hi = t4["savings_pct"].min(), t4["savings_pct"].max()
    assert ("Does active damping save energy? Yes: AD used less energy per jump than CE in 3 of 3 extension "
            f"stiffnesses (foot 38 mm), each 95% CI above zero (savings {lo:.1f} to {hi:.1f} %).") in text
    for r in t4.itertuples():
        assert (f"{r.extension_stiffness_n_per_m:.0f} N/m: {r.savings_pct:.1f} % saved (95% CI {r.ci_low_pct:.1f} "
                f"to {r.ci_high_pct:.1f} %)") in text
    t1 = _table(wh, "table1_anova")
    verdict = "yes" if (t1["p_value"] < 0.05).any() else "no"
    lead = "No detectable effect: one-way ANOVA across the 2 AD coefficients (186, 518 kg/s) in 3 extension " \
           "stiffnesses (foot 38 mm)" if verdict == "no" else "Yes in"
    assert f"Does the AD coefficient matter? {lead}" in text

    heights = _table(wh, "heights_vs_ce")
    protocol = load_protocol(PROTOCOL)
    margin = getattr(protocol.analysis, "height_margin_mm", None)
    if margin is None:
        assert ("Does active damping keep the jump height? Not tested: the protocol declares no non-inferiority "
                "margin (analysis.height_margin_mm)") in text
    else:
        good = int(heights["noninferior"].sum())
        assert good == len(heights) == 6
        assert (f"Does active damping keep the jump height? Yes: AD's apex height was non-inferior to CE's within "
                f"{margin:g} mm in 6 of 6 AD conditions") in text
    pred = _table(wh, "predictions")
    run = pred[pred["sweep_name"].str.startswith("protocol:")]
    assert len(run) == 9 and (run["kg_scale"] == 2.0).all() and (run["bg_scale"] == 1.5).all()
    assert run["calibrated_joules"].notna().all()  # calibrated on the bed's own ground, not the default one
    sweep = pred[pred["sweep_name"] == "design"]
    assert {(a, b) for a, b in zip(sweep["kg_scale"], sweep["bg_scale"])} == {(2.0, 1.5), (1.0, 1.0)}
    sim = re.search(r"Does the simulator predict what was measured\? (.*?\.) ", text)
    assert sim and "orders the savings of the 3 extension stiffnesses (foot 38 mm) as measured in" in sim.group(1)
    assert "the per-stiffness CE calibration" in sim.group(1) and "measured 95% CI" in sim.group(1)

    from pypdf import PdfReader

    assert pdf_path.read_bytes()[:5] == b"%PDF-"
    pdf = re.sub(r"\s+", " ", " ".join(p.extract_text() or "" for p in PdfReader(str(pdf_path)).pages))
    for sentence in ("Does active damping save energy? Yes:", "The design has a single foot (38 mm)",
                     "One-way ANOVA across the 2 AD coefficients", "= 9 conditions."):
        assert sentence in pdf, sentence


def test_a_shipped_protocol_is_found_by_its_name_from_any_folder(tmp_path, monkeypatch):
    """`hopstudy demo --protocol sand-soft-springs` from an empty folder finds the shipped file (the
    `.toml` may be left out); an unknown name says which protocols are shipped."""
    import pytest

    from hopstudy.demo import find_protocol
    from hopstudy.errors import HopstudyError

    monkeypatch.chdir(tmp_path)
    for name in ("sand-soft-springs", "sand-soft-springs.toml"):
        found = find_protocol(tmp_path, name)
        assert found.name == "sand-soft-springs.toml" and found.read_bytes() == PROTOCOL.read_bytes()
    with pytest.raises(HopstudyError, match=r"^sand-soft: not found .*shipped: roberts-koditschek-2021,"
                                            r" sand-soft-springs\)$"):
        find_protocol(tmp_path, "sand-soft")


def test_second_protocol_report_names_its_own_procedure_and_its_unplanned_tables():
    """The sand protocol tests with Welch's t and leaves Table 3 and the models out of its plan: Table 2's
    caption names Welch's test, not the paper's F-test-then-t, and every table the analysis marked
    exploratory says so."""
    work, proc = _run()
    assert proc.returncode == 0, proc.stderr[-2000:]
    markup = (work / "reports" / f"demo-sand-soft-springs-{SEED}-report.html").read_text(encoding="utf-8")
    text = _ours(markup)
    assert "pooled against the CE experiments of the same foot and stiffness: Welch's t-test, the protocol's " \
           "two-sample procedure" in text
    assert "F-test-then-t procedure, with Welch's result beside it" not in text
    planned = set(load_protocol(PROTOCOL).analysis.planned)
    assert "table3_pairwise" not in planned and "table1_anova" in planned
    t3 = _table(work / "warehouse" / f"demo-sand-soft-springs-{SEED}.duckdb", "table3_pairwise")
    assert t3["exploratory"].all()
    label = "Exploratory: outside the protocol's declared analysis plan."
    assert re.search(r"adjusted over the table\. " + re.escape(label), text)
    assert not re.search(r"Energy per jump across the AD coefficients, CE excluded\. " + re.escape(label), text)
