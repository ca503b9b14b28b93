"""How the report is drawn cheaply without looking different: each figure drawn once per format and cropped
as `bbox_inches="tight"` crops it; the PDF's tables at the column widths WeasyPrint's automatic layout
would give them; no frozen objects left behind by a build."""

from __future__ import annotations

import base64
import gc
import io
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from hopstudy.report import figures, tables


def _condition_rows() -> pd.DataFrame:
    return pd.DataFrame([{"foot_radius_m": f, "extension_stiffness_n_per_m": k, "ad_coefficient_kg_per_s": ad,
                          "n": 10, "mean_joules_per_jump": 40.0 - (ad or 0) / 100 + f * 10,
                          "se_joules_per_jump": 0.5}
                         for f in (0.051, 0.038) for k in (835.36, 1091.36) for ad in (None, 186.07, 517.67, 850.07)])


def _sweep_rows() -> pd.DataFrame:
    rows = []
    for kgs, bgs in ((1.0, 1.0), (0.5, 0.5), (2.0, 2.0)):
        for f in (0.051, 0.038):
            for k in (835.36, 1091.36):
                for ad in (0.0, 250.0, 500.0, 750.0, 1000.0):
                    rows.append({"kg_scale": kgs, "bg_scale": bgs, "foot_radius_m": f, "extension_stiffness_n_per_m": k,
                                 "ad_coefficient_kg_per_s": ad, "status": "ok", "joules": 30 + f * 100 - ad / 100})
    return pd.DataFrame(rows)


def _kept(make) -> figures.Figure:
    with figures.kept_figures() as kept:
        make()
    (fig,) = kept.values()
    return fig


@pytest.mark.parametrize("make", [
    lambda: figures.condition_means_figure(_condition_rows(), "joules_per_jump", "joules per jump", "fig4-energy"),
    # three panels in one row: the legend hangs below the figure, outside the figure's own canvas
    lambda: figures.sweep_figure(_sweep_rows(), "fig2-sweep"),
], ids=["conditions", "sweep-legend-below"])
def test_each_figure_is_drawn_once_per_format_and_cropped_as_bbox_tight_would(make):
    from PIL import Image

    fig = _kept(make)
    draws = []
    plain_draw = fig.draw

    def counted(renderer):
        draws.append(type(renderer).__name__)
        return plain_draw(renderer)

    fig.draw = counted
    svg = figures._svg_text(fig, "t")
    img = figures._png_img(fig, "t")
    png = Image.open(io.BytesIO(base64.b64decode(re.search(r'src="data:image/png;base64,([^"]+)"', img).group(1))))
    assert len(draws) == 2, draws
    del fig.draw

    with_tight = io.StringIO()
    with figures.matplotlib.rc_context({"svg.hashsalt": "t", **figures._RC}):
        fig.savefig(with_tight, format="svg", bbox_inches="tight", pad_inches=figures.PAD_IN)
    size = r'width="([\d.]+)pt" height="([\d.]+)pt" viewBox="([^"]+)"'
    want_w, want_h, _ = re.search(size, with_tight.getvalue()).groups()
    got_w, got_h, box = re.search(size, svg).groups()
    assert float(got_w) == pytest.approx(float(want_w), abs=1e-3)
    assert float(got_h) == pytest.approx(float(want_h), abs=1e-3)
    assert [float(v) for v in box.split()][2:] == pytest.approx([float(got_w), float(got_h)], abs=1e-3)
    assert 'class="figure-svg" data-figure="t"' in svg

    tight_png = io.BytesIO()
    with figures.matplotlib.rc_context(figures._RC):
        fig.savefig(tight_png, format="png", dpi=figures.PNG_DPI, bbox_inches="tight", pad_inches=figures.PAD_IN)
    reference = Image.open(tight_png).convert("RGB")
    assert png.mode == "RGB" and png.size == reference.size
    difference = np.abs(np.asarray(png, dtype=int) - np.asarray(reference, dtype=int))
    assert difference.mean() < 8, difference.mean()  # the same drawing, at most a sub-pixel shift apart


def _tables_in(box, kind):
    if isinstance(box, kind):
        yield box
    for child in getattr(box, "children", None) or []:
        yield from _tables_in(child, kind)


def test_pdf_column_widths_are_those_of_weasyprints_automatic_layout():
    from importlib import resources

    from weasyprint import HTML
    from weasyprint.formatting_structure import boxes

    wide = pd.DataFrame({"condition": [f"R51-G400-AD{ad}" for ad in (50, 100, 150, 200)],
                         "foot_radius_m": 0.038, "extension_stiffness_n_per_m": 1091.36,
                         "diff_j": [-6.1, -6.47, -5.2, -4.0], "ci": ["-6.10 [-6.72,\u00a0-5.47]"] * 4,
                         "p_value": [0.0001, 0.02, 0.2, 0.9], "scope": "overall_within_condition",
                         "extra": "a longer explanation that has to wrap over several lines in its cell"})
    narrow = wide[["condition", "foot_radius_m", "p_value"]]
    spec = [("condition", "condition", tables.T), ("foot_radius_m", "foot radius", tables.FOOT),
            ("extension_stiffness_n_per_m", "extension stiffness", tables.K),
            ("diff_j", "AD - CE (J) [95% CI]", tables.F2), ("ci", "interval", tables.T),
            ("p_value", "p", tables.P), ("scope", "scope", tables.T), ("extra", "note on the row", tables.T)]
    css = resources.files("hopstudy.report").joinpath("templates", "report.css").read_text(encoding="utf-8")
    for frame in (wide, narrow):
        t = tables.build_table("t", "", frame, spec)
        cells = "".join("<tr>" + "".join(f'<td{" class=nw" if nw else ""}>{c}</td>' for c, nw in zip(row, t.nowrap))
                        + "</tr>" for row in t.rows)
        markup = (f'<html><style>{css}</style><body><table><thead><tr>{"".join(f"<th>{h}</th>" for h in t.headers)}'
                  f"</tr></thead><tbody>{cells}</tbody></table></body></html>")
        table = next(_tables_in(HTML(string=markup).render().pages[0]._page_box, boxes.TableBox))
        assert table.width * 0.75 == pytest.approx(tables.PDF_TABLE_WIDTH_PT, abs=0.5)  # the page's text width
        auto_pt = [w * 0.75 for w in table.column_widths]
        ours_pt = [p / 100 * table.width * 0.75 for p in tables.pdf_column_widths(t, table.width * 0.75)]
        assert ours_pt == pytest.approx(auto_pt, abs=1.0), (auto_pt, ours_pt)


def test_a_table_whose_words_overflow_keeps_the_automatic_layout():
    frame = pd.DataFrame({f"c{i}": ["unbreakable_" * 3] for i in range(12)})
    t = tables.build_table("t", "", frame, [(f"c{i}", f"c{i}", tables.T) for i in range(12)])
    assert tables.pdf_column_widths(t) is None


def test_a_report_build_leaves_no_object_frozen(tmp_path: Path):
    from conftest import PROTOCOL_PATH

    from hopstudy.plan import make_plan, store_plan
    from hopstudy.protocol import load_protocol
    from hopstudy.report import build_report
    from hopstudy.store import Warehouse

    protocol = load_protocol(PROTOCOL_PATH)
    with Warehouse.open(tmp_path / "wh.duckdb") as wh:
        store_plan(wh, protocol, make_plan(protocol, 25, 12, "auto", 5))
        before = gc.get_freeze_count()
        result = build_report(wh, formats="html,pdf", out_dir=tmp_path / "out")
    assert result.pdf.is_file() and before == 0 and gc.get_freeze_count() == 0
