"""The report's figures: matplotlib drawings returned as inline SVG text.

Each function takes plain DataFrames (shaped like the warehouse tables it draws) and returns an SVG
string ready to paste into HTML; text stays text (`svg.fonttype = none`) so it is sharp in print and
searchable. Under `kept_figures()` the same functions keep their matplotlib Figures instead (the
notebook entry shows the report's own figures that way). Figures are made with matplotlib's object
API, not pyplot: no backend is chosen and no global figure list is touched. Styles separate foot size by colour and marker size and extension stiffness by line
style, so the figures read in greyscale too (paper Figures 4 and 5 use the same encoding).
"""

from __future__ import annotations

import base64
import io
import math
import re
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from matplotlib.ticker import MaxNLocator

from hopstudy.energy import PassiveFit

FOOT_COLOURS = ("#1f4e8c", "#d0641c", "#2e7d32", "#7b1fa2")
STIFFNESS_STYLES = ("-", "--", ":", "-.")
FIGURE_WIDTH_IN = 6.6
_RC = {
    "font.size": 8.5,
    "axes.titlesize": 9,
    "axes.labelsize": 8.5,
    "legend.fontsize": 7.5,
    "xtick.labelsize": 7.5,
    "ytick.labelsize": 7.5,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.grid": True,
    "grid.color": "#dddddd",
    "grid.linewidth": 0.5,
    "svg.fonttype": "none",
    "font.family": "sans-serif",
    "font.sans-serif": ["DejaVu Sans", "Liberation Sans", "Arial", "sans-serif"],
}


_KEPT: ContextVar[dict[str, Figure] | None] = ContextVar("kept_figures", default=None)
_IMAGES: ContextVar[tuple[dict[str, str], bool] | None] = ContextVar("png_images", default=None)
PNG_DPI = 150
PAD_IN = 0.04
MARGIN_IN = 1.5


class ReportFigure(Figure):
    """A figure of the report. Made without pyplot, it has no backend to show it in Jupyter until one is
    chosen (`%matplotlib inline`), so it shows itself as PNG, cropped as the report crops it. While
    `_measure` is set, each draw also notes the tight box of what it drew and the renderer that drew it:
    the report crops one drawing to that box instead of drawing twice (`bbox_inches="tight"`)."""

    _measure = False
    _drawn: tuple | None = None

    def draw(self, renderer):
        super().draw(renderer)
        if self._measure:
            self._drawn = (self.get_tightbbox(renderer), renderer)

    def _repr_png_(self) -> bytes:
        buf = io.BytesIO()
        with matplotlib.rc_context(_RC):
            self.savefig(buf, format="png", dpi=120, bbox_inches="tight", pad_inches=PAD_IN)
        return buf.getvalue()


@contextmanager
def kept_figures() -> Iterator[dict[str, Figure]]:
    """Within the block every figure function keeps its Figure in the yielded dict under the figure's
    name (the report's `data-figure`, e.g. 'fig4-energy') and returns '' instead of SVG text."""
    kept: dict[str, Figure] = {}
    token = _KEPT.set(kept)
    try:
        yield kept
    finally:
        _KEPT.reset(token)


@contextmanager
def png_images(keep_svg: bool = True) -> Iterator[dict[str, str]]:
    """Within the block every figure function also draws its figure as a PNG at `PNG_DPI` and keeps it in
    the yielded dict under the figure's name, as `<img>` markup with a data: URI: the PDF's figures
    (WeasyPrint draws an image in a fraction of the time it takes to draw the same figure from SVG).
    With `keep_svg` False the functions return '' instead of SVG text (a report without HTML)."""
    images: dict[str, str] = {}
    token = _IMAGES.set((images, keep_svg))
    try:
        yield images
    finally:
        _IMAGES.reset(token)


def _draw_once(fig: Figure, fmt: str, rc: dict, **kw):
    """Draw `fig` once in `fmt` on a canvas wider than the figure by a margin on every side and return
    (output, the figure's tight box on that canvas padded by `PAD_IN` in inches, the canvas height in
    inches, renderer): the crop `bbox_inches="tight"` makes, from one drawing instead of two. Drawn again
    with a wider margin in the rare case that what was drawn reaches past `MARGIN_IN`."""
    margin_in = MARGIN_IN
    for _ in range(2):
        buf = io.BytesIO() if fmt != "svg" else io.StringIO()
        fig._measure = True
        try:
            with matplotlib.rc_context(rc):
                fig.savefig(buf, format=fmt, bbox_inches=fig.bbox_inches.padded(margin_in), **kw)
            tight, renderer = fig._drawn
        finally:
            fig._measure, fig._drawn = False, None
        tight = tight.padded(PAD_IN)
        width_in, height_in = fig.bbox_inches.width + 2 * margin_in, fig.bbox_inches.height + 2 * margin_in
        beyond = max(-tight.x0, -tight.y0, tight.x1 - width_in, tight.y1 - height_in)
        if beyond <= 0:
            break
        margin_in += beyond + 0.1
    return buf.getvalue(), tight, height_in, renderer


def _png_img(fig: Figure, name: str) -> str:
    """The figure as an `<img>` with a PNG data: URI, opaque RGB (the figure's face is white) and lightly
    compressed: WeasyPrint decodes and compresses it again when it writes the PDF."""
    from PIL import Image

    _, tight, _, renderer = _draw_once(fig, "rgba", _RC, dpi=PNG_DPI)
    pixels = np.asarray(renderer.buffer_rgba())
    rows = pixels.shape[0]
    x0, bottom = round(tight.x0 * PNG_DPI), rows - round(tight.y0 * PNG_DPI)
    x1, top = x0 + int(tight.width * PNG_DPI + 1e-6), bottom - int(tight.height * PNG_DPI + 1e-6)
    out = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(pixels[top:bottom, x0:x1, :3])).save(out, format="PNG", compress_level=1)
    data = base64.b64encode(out.getvalue()).decode("ascii")
    return f'<img class="figure-img" data-figure="{name}" alt="" src="data:image/png;base64,{data}">'


def _pt(v: float) -> str:
    return f"{v:.6f}".rstrip("0").rstrip(".")


def _svg_text(fig: Figure, name: str) -> str:
    text, tight, height_in, _ = _draw_once(fig, "svg", {"svg.hashsalt": name, **_RC}, metadata={"Date": None})
    view = " ".join(_pt(v * 72) for v in (tight.x0, height_in - tight.y1, tight.width, tight.height))
    size = f'width="{_pt(tight.width * 72)}pt" height="{_pt(tight.height * 72)}pt" viewBox="{view}"'
    text = text[text.index("<svg"):]
    return re.sub(r'<svg([^>]*?) width="[\d.]+pt" height="[\d.]+pt" viewBox="[^"]*"',
                  lambda m: f'<svg{m.group(1)} class="figure-svg" data-figure="{name}" {size}', text, count=1)


def _svg(fig: Figure, name: str) -> str:
    """Serialise a figure to an SVG element sized by CSS (ids salted by `name` so figures can share a page);
    under `png_images` also its PNG. The SVG is cropped to the figure's tight box by its viewBox."""
    kept = _KEPT.get()
    if kept is not None:
        kept[name] = fig
        return ""
    images = _IMAGES.get()
    if images is not None:
        images[0][name] = _png_img(fig, name)
        if not images[1]:
            return ""
    return _svg_text(fig, name)


def _figure(height_in: float, ncols: int = 1, nrows: int = 1, **kw):
    with matplotlib.rc_context(_RC):
        fig = ReportFigure(figsize=(FIGURE_WIDTH_IN, height_in))
        axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    return fig, axes


def _apply_rc(ax) -> None:
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)
    ax.grid(True, color="#dddddd", linewidth=0.5)
    ax.set_axisbelow(True)


def _empty(name: str, message: str, height_in: float = 1.6) -> str:
    """A framed placeholder saying why a figure could not be drawn."""
    fig, axes = _figure(height_in)
    ax = axes[0, 0]
    ax.set_axis_off()
    ax.text(0.5, 0.5, message, ha="center", va="center", wrap=True, fontsize=9, color="#555555",
            transform=ax.transAxes)
    ax.add_patch(Rectangle((0, 0), 1, 1, fill=False, ec="#bbbbbb", lw=0.8, transform=ax.transAxes))
    return _svg(fig, name)


def _foot_keys(values) -> list[float]:
    return sorted({round(float(v), 6) for v in values}, reverse=True)


def _stiffness_keys(values) -> list[float]:
    return sorted({round(float(v), 6) for v in values}, reverse=True)


def _foot_label(radius_m: float) -> str:
    return f"foot {radius_m * 1000:.0f} mm"


def _stiffness_label(k: float) -> str:
    return f"{k:.0f} N/m"


def condition_means_figure(summary: pd.DataFrame, value: str, ylabel: str, name: str, scale: float = 1.0,
                           title: str | None = None) -> str:
    """Mean +- SE of `value` per condition against the AD coefficient (CE drawn at 0 kg/s), one line per
    foot x extension stiffness. `summary` columns: foot_radius_m, extension_stiffness_n_per_m,
    ad_coefficient_kg_per_s (NaN or 0 for CE), n, mean_<value>, se_<value>."""
    mean_col, se_col = f"mean_{value}", f"se_{value}"
    data = summary.dropna(subset=[mean_col]) if mean_col in summary.columns else summary.iloc[0:0]
    if data.empty:
        return _empty(name, "No measurements yet for this figure.")
    data = data.assign(ad=pd.to_numeric(data["ad_coefficient_kg_per_s"], errors="coerce").fillna(0.0))
    fig, axes = _figure(3.4)
    ax = axes[0, 0]
    _apply_rc(ax)
    feet = _foot_keys(data["foot_radius_m"])
    stiffs = _stiffness_keys(data["extension_stiffness_n_per_m"])
    offsets = np.linspace(-6, 6, max(1, len(feet) * len(stiffs)))
    i = 0
    for fi, foot in enumerate(feet):
        for si, k in enumerate(stiffs):
            part = data[np.isclose(data["foot_radius_m"], foot) & np.isclose(data["extension_stiffness_n_per_m"], k)]
            part = part.sort_values("ad")
            if part.empty:
                continue
            x = part["ad"].to_numpy() + offsets[i]
            i += 1
            y = part[mean_col].to_numpy() * scale
            se = part[se_col].fillna(0).to_numpy() * scale if se_col in part.columns else None
            ax.errorbar(x, y, yerr=se, color=FOOT_COLOURS[fi % 4], ls=STIFFNESS_STYLES[si % 4], lw=1.1,
                        marker="o", mfc="white", mew=1.1, ms=4.5 + 2.5 * (len(feet) - 1 - fi), capsize=2.5,
                        elinewidth=0.8, label=f"{_foot_label(foot)}, {_stiffness_label(k)}")
    ads = sorted(data["ad"].unique())
    ax.set_xticks(ads)
    ax.set_xticklabels(["CE\n(0)" if a == 0 else f"{a:.0f}" for a in ads])
    ax.set_xlabel("active damping coefficient d_AD (kg/s); CE = compression-extension control")
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title, loc="left")
    ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.01), frameon=False, ncol=2, handlelength=2.6,
              columnspacing=1.2, borderaxespad=0.0)
    return _svg(fig, name)


def sweep_figure(sweep: pd.DataFrame, name: str = "fig2-sweep") -> str:
    """Simulated joules per jump against the AD coefficient, one panel per ground scaling (kg x, bg x),
    lines per foot x extension stiffness (paper Figure 2). Columns as the `predictions` table."""
    if sweep is None or sweep.empty:
        return _empty(name, "No simulated sweep stored (run `hopstudy sweep figure2`).")
    data = sweep.copy()
    data["ad"] = pd.to_numeric(data["ad_coefficient_kg_per_s"], errors="coerce").fillna(0.0)
    ok = data[data["status"] == "ok"]
    if ok.empty:
        return _empty(name, "Every point of the stored sweep failed; no energies to draw.")
    scales = sorted({(float(a), float(b)) for a, b in zip(data["kg_scale"], data["bg_scale"])},
                    key=lambda s: (s != (1.0, 1.0), s))
    ncols = min(3, len(scales))
    nrows = math.ceil(len(scales) / ncols)
    fig, axes = _figure(2.25 * nrows + 0.35, ncols=ncols, nrows=nrows, sharex=True)
    feet = _foot_keys(data["foot_radius_m"])
    stiffs = _stiffness_keys(data["extension_stiffness_n_per_m"])
    handles = {}
    for idx, (kgs, bgs) in enumerate(scales):
        ax = axes[idx // ncols, idx % ncols]
        _apply_rc(ax)
        part = ok[np.isclose(ok["kg_scale"], kgs) & np.isclose(ok["bg_scale"], bgs)]
        for fi, foot in enumerate(feet):
            for si, k in enumerate(stiffs):
                line = part[np.isclose(part["foot_radius_m"], foot)
                            & np.isclose(part["extension_stiffness_n_per_m"], k)].sort_values("ad")
                if line.empty:
                    continue
                (h,) = ax.plot(line["ad"], line["joules"], color=FOOT_COLOURS[fi % 4], ls=STIFFNESS_STYLES[si % 4],
                               lw=1.2, marker="o" if len(line) <= 8 else None, ms=3)
                ce = line[line["ad"] == 0]
                if not ce.empty:
                    ax.plot(ce["ad"], ce["joules"], marker="s", ms=4, color=FOOT_COLOURS[fi % 4], ls="none")
                handles[f"{_foot_label(foot)}, {_stiffness_label(k)}"] = h
        failed = int(((data["status"] != "ok") & np.isclose(data["kg_scale"], kgs)
                      & np.isclose(data["bg_scale"], bgs)).sum())
        label = "nominal ground" if (kgs, bgs) == (1.0, 1.0) else f"k_g x{kgs:g}, d_g x{bgs:g}"
        ax.set_title(label + (f" ({failed} failed)" if failed else ""), loc="left")
        if idx % ncols == 0:
            ax.set_ylabel("simulated J per jump")
        if idx // ncols == nrows - 1 or idx + ncols >= len(scales):
            ax.set_xlabel("d_AD (kg/s); 0 = CE")
            ax.tick_params(labelbottom=True)
    for idx in range(len(scales), nrows * ncols):
        ax = axes[idx // ncols, idx % ncols]
        ax.set_axis_off()
        if handles:
            ax.legend(list(handles.values()), list(handles.keys()), loc="center", frameon=False)
            handles = {}
    if handles:
        fig.legend(list(handles.values()), list(handles.keys()), loc="lower center", ncol=len(handles),
                   frameon=False, bbox_to_anchor=(0.5, -0.06))
    fig.tight_layout()
    fig.set_layout_engine(None)
    return _svg(fig, name)


def trajectory_figure(ce: pd.DataFrame | None, ad: pd.DataFrame | None, leg_length_m: float, caption: str,
                      name: str = "fig8-trajectory") -> str:
    """Body and foot height against time through stance and flight, CE dashed and AD dotted (paper
    Figure 8). Frames as `hopstudy.sim.trajectory` returns them."""
    if ce is None or ad is None or ce.empty or ad.empty:
        return _empty(name, "No simulated trajectory available.")
    fig, axes = _figure(3.0)
    ax = axes[0, 0]
    _apply_rc(ax)
    for traj, style, label in ((ce, "--", "CE"), (ad, ":", "AD")):
        ax.plot(traj["t_s"], traj["x_b_m"] + leg_length_m, color="#1f4e8c", ls=style, lw=1.5,
                label=f"body centre of mass, {label}")
        ax.plot(traj["t_s"], traj["x_f_m"], color="#b3261e", ls=style, lw=1.5, label=f"foot, {label}")
        lift = traj[traj["phase"] == "flight"]["t_s"]
        if not lift.empty:
            ax.axvline(float(lift.iloc[0]), color="#888888", ls=style, lw=0.7)
    ax.axhline(0.0, color="#444444", lw=0.8)
    ax.text(ax.get_xlim()[1], 0.003, "bed surface", ha="right", va="bottom", fontsize=7, color="#444444")
    ax.set_xlabel("time from touchdown (s); thin vertical lines: liftoff")
    ax.set_ylabel("height above the undisturbed bed (m)")
    ax.set_title(caption, loc="left")
    ax.legend(loc="upper left", frameon=False, ncol=2)
    return _svg(fig, name)


def ground_power_figure(ce: pd.DataFrame | None, ad: pd.DataFrame | None,
                        ground: tuple[np.ndarray, np.ndarray, np.ndarray] | None, caption: str,
                        name: str = "fig1-ground-power") -> str:
    """The ground's power function (paper Eq. 2) as filled contours over foot position x foot velocity,
    with the CE and AD stance trajectories through it (paper Figure 1). `ground` is (x_f, v_f, P[i, j])
    as the predict stage stored it."""
    if ce is None or ad is None or ce.empty or ad.empty or ground is None:
        return _empty(name, "No simulated trajectory available.")
    stance = [t[t["phase"] == "stance"] for t in (ce, ad)]
    x_f, v_f, power = ground
    fig, axes = _figure(3.4)
    ax = axes[0, 0]
    floor = float(np.percentile(power, 2))
    levels = MaxNLocator(nbins=14).tick_values(floor, 0.0)
    levels = levels[levels <= 0.0]
    cs = ax.contourf(v_f, x_f, np.clip(power, levels[0], 0.0), levels=levels, cmap="viridis")
    cbar = fig.colorbar(cs, ax=ax, pad=0.02)
    cbar.set_label("ground power dE/dt (W), Eq. 2")
    cbar.ax.tick_params(labelsize=7)
    for s, style, label in ((stance[0], "--", "CE stance"), (stance[1], ":", "AD stance")):
        ax.plot(s["v_f_m_per_s"], s["x_f_m"], color="white", ls="-", lw=3.0, alpha=0.8)
        ax.plot(s["v_f_m_per_s"], s["x_f_m"], color="#b3261e" if label.startswith("CE") else "black",
                ls=style, lw=1.6, label=label)
        ax.plot(s["v_f_m_per_s"].iloc[0], s["x_f_m"].iloc[0], marker="o", color="black", ms=3.5)
    ax.set_xlabel("foot velocity v_f (m/s); negative = into the bed")
    ax.set_ylabel("foot position x_f (m); 0 = bed surface")
    ax.set_title(caption, loc="left")
    ax.legend(loc="lower right", frameon=True, framealpha=0.85)
    ax.set_xlim(v_f.min(), v_f.max())
    ax.set_ylim(x_f.min(), 0.0)
    return _svg(fig, name)


def passive_fit_figure(points: pd.DataFrame | None, fit: PassiveFit | None, planned_duration_min: float,
                       name: str = "fig-passive-draw") -> str:
    """Charge drawn with the robot idle against duration, with the fitted line and its prediction band;
    the protocol's experiment duration is marked (raw-formats section 4)."""
    if points is None or points.empty or fit is None:
        return _empty(name, "No passive-draw calibration ingested yet.")
    fig, axes = _figure(2.7)
    ax = axes[0, 0]
    _apply_rc(ax)
    x = points["duration_min"].to_numpy(dtype=float)
    y = points["charged_mah"].to_numpy(dtype=float)
    grid = np.linspace(0.0, max(x.max(), planned_duration_min) * 1.05, 100)
    line = fit.at(grid)
    band = fit.prediction_band(grid)
    if band is not None:
        ax.fill_between(grid, band[0], band[1], color="#1f4e8c", alpha=0.15, label="95% prediction band")
    ax.plot(grid, line, color="#1f4e8c", lw=1.3,
            label=f"fit: {fit.a_mah:.2f} mAh + {fit.b_mah_per_min:.3f} mAh/min x t (R\u00b2 = {fit.r_squared:.4f})")
    ax.plot(x, y, "o", color="#d0641c", ms=4.5, label=f"calibration runs (n = {len(x)})")
    p = fit.at(planned_duration_min)
    ax.plot([planned_duration_min], [p], marker="D", color="black", ms=5, ls="none",
            label=f"experiment ({planned_duration_min:g} min): {p:.1f} mAh")
    ax.set_xlabel("duration with the robot idle (min)")
    ax.set_ylabel("charge to recharge (mAh)")
    ax.legend(loc="upper left", frameon=False)
    return _svg(fig, name)


def predictions_figure(rows: pd.DataFrame | None, name: str = "fig-predictions") -> str:
    """Measured joules per jump (mean +- SE) beside the raw and calibrated simulator predictions, per
    condition. Columns: label, measured_mean_j, measured_se_j, predicted_j, calibrated_j."""
    if rows is None or rows.empty:
        return _empty(name, "No predictions stored (run `hopstudy predict PROTOCOL`).")
    fig, axes = _figure(3.0)
    ax = axes[0, 0]
    _apply_rc(ax)
    xs = np.arange(len(rows))
    ax.errorbar(xs, rows["measured_mean_j"], yerr=rows["measured_se_j"].fillna(0), fmt="o", color="black",
                ms=4, capsize=2, label="measured mean +- SE")
    ax.plot(xs, rows["predicted_j"], "x", color="#888888", ms=5, label="simulated (raw)")
    if rows["calibrated_j"].notna().any():
        ax.plot(xs, rows["calibrated_j"], "s", mfc="none", color="#d0641c", ms=5,
                label="simulated + CE calibration offset")
    ax.set_xticks(xs)
    ax.set_xticklabels(rows["label"], rotation=90, fontsize=6.5)
    ax.set_ylabel("joules per jump")
    ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), frameon=False, ncol=3)
    return _svg(fig, name)
