"""Report tables: DataFrames turned into captioned, formatted rows for the HTML template.

A column spec names a source column, its header (with units) and how to print it; columns a table
does not have are skipped, so the report keeps working as stages add columns. Cells that could not
be computed print as an em dash and the row's `note` says why.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import pandas as pd

DASH = "\u2014"
EXPLORATORY = "Exploratory: outside the protocol's declared analysis plan."


def _is_missing(v: Any) -> bool:
    if v is None:
        return True
    try:
        return bool(pd.isna(v))
    except (TypeError, ValueError):
        return False


def p_text(p: float, alpha: float | None = None, short: bool = False) -> str:
    """A p-value as the report prints it: "< 0.001", else three decimals (two from 0.1 on with `short`);
    where that rounding would put it on the other side of alpha (0.0496 as 0.050 at alpha 0.05, beside a
    verdict that it is below), as many more decimals as keep it on its own side."""
    if p < 0.001:
        return "< 0.001"
    decimals = 2 if short and p >= 0.1 else 3
    text = f"{p:.{decimals}f}"
    while alpha is not None and decimals < 9 and (float(text) < alpha) != (p < alpha):
        decimals += 1
        text = f"{p:.{decimals}f}"
    return text


def fmt_p(v: Any, alpha: float | None = None) -> str:
    if _is_missing(v):
        return DASH
    return p_text(float(v), alpha).replace("< ", "<\u00a0")


def fmt_num(digits: int) -> Callable[[Any], str]:
    def f(v: Any) -> str:
        if _is_missing(v):
            return DASH
        try:
            return f"{float(v):,.{digits}f}"
        except (TypeError, ValueError):
            return str(v)
    return f


def fmt_int(v: Any) -> str:
    if _is_missing(v):
        return DASH
    try:
        return f"{round(float(v)):,}"
    except (TypeError, ValueError):
        return str(v)


def fmt_foot(v: Any) -> str:
    return DASH if _is_missing(v) else f"{float(v) * 1000:.0f}\u00a0mm"


def fmt_stiffness(v: Any) -> str:
    return "pooled" if _is_missing(v) else f"{float(v):,.0f}\u00a0N/m"


def fmt_ad(v: Any) -> str:
    return "pooled" if _is_missing(v) else ("CE" if float(v) == 0 else f"{float(v):,.0f}\u00a0kg/s")


def fmt_mm(v: Any) -> str:
    return DASH if _is_missing(v) else f"{float(v) * 1000:.1f}"


def fmt_text(v: Any) -> str:
    if _is_missing(v):
        return ""
    if isinstance(v, float) and v.is_integer():
        return str(int(v))
    return str(v)


def fmt_yes_no(v: Any) -> str:
    return DASH if _is_missing(v) else ("yes" if bool(v) else "no")


def fmt_ci(low: Any, high: Any, digits: int = 1) -> str:
    if _is_missing(low) or _is_missing(high):
        return DASH
    return f"[{float(low):.{digits}f},\u00a0{float(high):.{digits}f}]"


P = fmt_p
F1, F2, F3, F4 = fmt_num(1), fmt_num(2), fmt_num(3), fmt_num(4)
I = fmt_int
T = fmt_text
FOOT = fmt_foot
K = fmt_stiffness
AD = fmt_ad
MM = fmt_mm
YN = fmt_yes_no


@dataclass
class Table:
    """A rendered table: title, caption, header row, body rows (strings), note and emphasis flags."""

    key: str
    title: str
    caption: str
    headers: list[str]
    rows: list[list[str]]
    significant: list[bool] = field(default_factory=list)
    note: str = ""
    missing: str = ""
    truncated: int = 0
    footnotes: list[tuple[int, str]] = field(default_factory=list)
    nowrap: list[bool] = field(default_factory=list)
    paper: str = ""


def build_table(key: str, title: str, df: pd.DataFrame | None, spec: Sequence[tuple[str, str, Callable]],
                caption: str = "", missing: str = "", alpha: float | None = None, p_column: str = "p_value",
                limit: int | None = None, note: str = "", paper: Any = None) -> Table:
    """Format `df` by `spec` (column, header, formatter). A None/empty frame gives a table that says
    `missing`; rows with p < alpha in `p_column` are marked significant; `limit` caps the body rows;
    `paper` (a `paper_says` quotation) is printed beside the table as the paper's. A table whose rows the
    analysis marked exploratory says so in its caption."""
    quoted = "" if paper is None else str(paper)
    if df is not None and not df.empty and "exploratory" in df.columns and df["exploratory"].eq(True).all():
        caption = f"{caption} {EXPLORATORY}".strip()
    if df is None or df.empty:
        return Table(key, title, caption, [], [], missing=missing or "Not computed yet.", note=note, paper=quoted)
    cols = [(c, h, f) for c, h, f in spec if c in df.columns]
    shown = df if limit is None else df.head(limit)
    shown_p = (lambda v: fmt_p(v, alpha)) if alpha is not None else fmt_p
    rows = [[(shown_p if f is P else f)(r[c]) for c, _, f in cols] for _, r in shown.iterrows()]
    footnotes: dict[str, int] = {}
    if "note" in shown.columns and shown["note"].notna().any():
        marks = []
        for text in shown["note"]:
            if _is_missing(text) or not str(text).strip():
                marks.append("")
                continue
            number = footnotes.setdefault(str(text).strip(), len(footnotes) + 1)
            marks.append(str(number))
        for row, mark in zip(rows, marks):
            row.append(mark)
        cols.append(("note", "note", T))
    sig = []
    if alpha is not None and p_column in df.columns:
        sig = [(not _is_missing(p)) and float(p) < alpha for p in shown[p_column]]
    numeric = {P, F1, F2, F3, F4, I, FOOT, K, AD, MM}
    return Table(key, title, caption, [h for _, h, _ in cols], rows, sig, note=note,
                 truncated=max(0, len(df) - len(shown)), footnotes=[(n, t) for t, n in footnotes.items()],
                 nowrap=[f in numeric for _, _, f in cols], paper=quoted)


def sort_design(df: pd.DataFrame | None) -> pd.DataFrame | None:
    """Order rows as the paper's tables do: small foot first, soft spring first, AD coefficient up."""
    if df is None or df.empty:
        return df
    keys = [c for c in ("foot_radius_m", "extension_stiffness_n_per_m", "ad_coefficient_kg_per_s") if c in df.columns]
    if not keys:
        return df
    return df.sort_values(keys, na_position="last", kind="stable").reset_index(drop=True)


def finite(v: Any) -> bool:
    """A number that is neither missing nor infinite (False for anything that is not a number)."""
    try:
        return not _is_missing(v) and math.isfinite(float(v))
    except (TypeError, ValueError):
        return False


PDF_TABLE_WIDTH_PT = (210 - 14 - 14) / 25.4 * 72
_CELL_PADDING_PT = 2 * 1.6 / 25.4 * 72
_CELL_FONT_PT = 8.0
_BREAKS = re.compile(r" |(?<=-)(?=[^\d\s])")


@lru_cache(maxsize=2)
def _font(bold: bool):
    from PIL import ImageFont

    name = "DejaVuSans-Bold.ttf" if bold else "DejaVuSans.ttf"
    return ImageFont.truetype(str(_dejavu_folder() / name), 1000)


def _dejavu_folder() -> Path:
    """The DejaVu fonts matplotlib ships (DejaVu Sans is the report's first choice of font)."""
    import matplotlib

    return Path(matplotlib.get_data_path()) / "fonts" / "ttf"


@lru_cache(maxsize=8192)
def _text_pt(text: str, bold: bool) -> float:
    return _font(bold).getlength(text) / 1000 * _CELL_FONT_PT if text else 0.0


def pdf_column_widths(t: Table, width_pt: float = PDF_TABLE_WIDTH_PT) -> list[float] | None:
    """Column widths, in % of the table, close to those WeasyPrint's automatic table layout gives `t` at
    `width_pt` (CSS 2.1 auto layout: min- and max-content widths from DejaVu Sans metrics at the cells'
    8 pt, then the width shared out as WeasyPrint does). With them the PDF lays its tables out with
    `table-layout: fixed`, which spares WeasyPrint measuring every cell twice before laying it out. None
    when the table is too wide to fit (its words alone overflow the width): the automatic layout decides."""
    n = len(t.headers)
    nowrap = t.nowrap + [False] * (n - len(t.nowrap))
    lo, hi = [0.0] * n, [0.0] * n
    for j, header in enumerate(t.headers):
        hi[j] = _text_pt(header, True)
        lo[j] = max((_text_pt(w, True) for w in _BREAKS.split(header)), default=0.0)
    for row in t.rows:
        for j, cell in enumerate(row[:n]):
            whole = _text_pt(cell, False)
            hi[j] = max(hi[j], whole)
            lo[j] = max(lo[j], whole if nowrap[j] else max((_text_pt(w, False) for w in _BREAKS.split(cell)), default=0.0))
    lo = [v + _CELL_PADDING_PT for v in lo]
    hi = [v + _CELL_PADDING_PT for v in hi]
    if sum(hi) <= width_pt:
        widths = [h + (width_pt - sum(hi)) * h / sum(hi) for h in hi]
    elif sum(lo) < width_pt:
        ratio = (width_pt - sum(lo)) / (sum(hi) - sum(lo))
        widths = [a + (b - a) * ratio for a, b in zip(lo, hi)]
    else:
        return None
    total = sum(widths)
    return [round(100 * w / total, 2) for w in widths]
