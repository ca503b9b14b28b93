"""The report stage: one self-contained HTML file (figures as inline SVG, CSS inline) and a PDF of the
same content rendered by WeasyPrint, built from whatever the warehouse holds. The PDF is laid out from
its own rendering of the template: figures as PNG images and the raw files by day with a digest per
day (WeasyPrint spends seconds on inline SVG and on a 500-row table); it names where the file-by-file
list with every SHA-256 is (the HTML report and the warehouse table raw_files).

What has not been computed (no predictions, analysis stale or never run, no jumps reviewed) is said
plainly in the report instead of failing the build.
"""

from __future__ import annotations

import gc
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field
from datetime import UTC, datetime
from importlib import resources
from pathlib import Path

import jinja2

from hopstudy.errors import HopstudyError
from hopstudy.report.content import FIGURE_NAMES, collect
from hopstudy.report.figures import png_images
from hopstudy.report.tables import pdf_column_widths

FORMATS = ("html", "pdf")


@dataclass(frozen=True)
class ReportPaths:
    """What `build_report` wrote: the files, the section headings both carry, timings, caveats."""

    html: Path | None
    pdf: Path | None
    sections: tuple[str, ...]
    html_s: float
    pdf_s: float
    caveats: tuple[str, ...] = field(default=())
    verdicts: tuple[str, ...] = field(default=())

    @property
    def paths(self) -> tuple[Path, ...]:
        return tuple(p for p in (self.html, self.pdf) if p is not None)


def _environment() -> jinja2.Environment:
    return jinja2.Environment(
        loader=jinja2.PackageLoader("hopstudy.report", "templates"),
        autoescape=jinja2.select_autoescape(["html", "j2"]),
        trim_blocks=True,
        lstrip_blocks=True,
        undefined=jinja2.StrictUndefined,
    )


def render_html(ctx: dict, for_pdf: bool = False) -> str:
    """The report's HTML for a collected context (see `content.collect`). `for_pdf` gives the markup the
    PDF is laid out from: the same content with the provenance by group (the file-by-file list, 500-odd
    rows, stays in the HTML and the warehouse, where the PDF names it); give it the figures as images
    (`figures.png_images`) in `ctx["figures"]`."""
    css = resources.files("hopstudy.report").joinpath("templates", "report.css").read_text(encoding="utf-8")
    return _environment().get_template("report.html.j2").render(css=css, for_pdf=for_pdf, pdf_widths=pdf_column_widths,
                                                                **ctx)


def parse_formats(formats: Sequence[str] | str) -> tuple[str, ...]:
    """The report formats asked for (html, pdf), refused with one line when unknown or none."""
    if isinstance(formats, str):
        formats = [f for f in formats.split(",")]
    chosen = tuple(dict.fromkeys(f.strip().lower() for f in formats if f.strip()))
    bad = [f for f in chosen if f not in FORMATS]
    if bad or not chosen:
        raise HopstudyError(f"report: --format takes html and/or pdf (comma separated), not {','.join(bad) or 'nothing'}")
    return chosen


def write_pdf(html: str, path: Path, base_url: str | None = None) -> Path:
    """Render the report HTML to PDF with WeasyPrint. Only data: URIs (the figures) are read; any other
    URL stops the build (the report must be self-contained, no network, no files)."""
    import logging

    from weasyprint import HTML
    from weasyprint.urls import FatalURLFetchingError, URLFetcher

    logging.getLogger("weasyprint").setLevel(logging.ERROR)
    logging.getLogger("fontTools").setLevel(logging.ERROR)

    class InlineOnly(URLFetcher):
        def fetch(self, url, headers=None):
            if not url.startswith("data:"):
                raise FatalURLFetchingError(f"report: refusing to fetch {url[:80]} (the report must be self-contained)")
            return super().fetch(url, headers)

    try:
        HTML(string=html, base_url=base_url, url_fetcher=InlineOnly(fail_on_errors=True)).write_pdf(str(path))
    except FatalURLFetchingError as e:
        raise HopstudyError(str(e)) from None
    return path


@contextmanager
def _earlier_objects_frozen() -> Iterator[None]:
    """Within the block Python's full garbage collections leave alone every object made before it (the
    warehouse's frames, an analysis run in the same process): WeasyPrint makes enough objects to set off
    several full collections per PDF, each of which would otherwise walk the whole heap (about a second
    on the whole demo study). Objects made within the block are collected as usual."""
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


def build_report(wh, formats: Sequence[str] | str = ("html", "pdf"), out_dir: str | Path = "reports",
                 stem: str | None = None, now: datetime | None = None) -> ReportPaths:
    """Collect the study from `wh` and write `<stem>.html` and/or `<stem>.pdf` into `out_dir`
    (stem default: `report-<study name>`). Returns the paths, the section headings and timings."""
    chosen = parse_formats(formats)
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise HopstudyError(f"{out}: --out must name a folder for the report files, and this is a file")
    with _earlier_objects_frozen():
        return _build_report(wh, chosen, out_dir, stem, now)


def _build_report(wh, chosen: tuple[str, ...], out_dir: str | Path, stem: str | None, now: datetime | None) -> ReportPaths:
    t0 = time.perf_counter()
    now = now or datetime.now(UTC)
    with png_images(keep_svg="html" in chosen) if "pdf" in chosen else nullcontext({}) as images:
        ctx = collect(wh, now=now)
    html = render_html(ctx) if "html" in chosen else ""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stem = stem or f"report-{ctx['study_slug']}"
    html_path = None
    if "html" in chosen:
        html_path = out / f"{stem}.html"
        tmp = html_path.with_suffix(".html.tmp")
        tmp.write_text(html, encoding="utf-8")
        tmp.replace(html_path)
    t1 = time.perf_counter()
    pdf_path = None
    if "pdf" in chosen:
        pdf_path = out / f"{stem}.pdf"
        tmp = pdf_path.with_suffix(".pdf.tmp")
        pdf_figures = {key: images[FIGURE_NAMES[key]] for key in ctx["figures"]}
        write_pdf(render_html({**ctx, "figures": pdf_figures}, for_pdf=True), tmp)
        tmp.replace(pdf_path)
    t2 = time.perf_counter()
    return ReportPaths(html=html_path, pdf=pdf_path, sections=tuple(s["title"] for s in ctx["sections"]),
                       html_s=t1 - t0, pdf_s=t2 - t1, caveats=tuple(ctx["caveats"]),
                       verdicts=tuple(v.line for v in ctx["verdicts"]))


__all__ = ["ReportPaths", "build_report", "parse_formats", "render_html", "write_pdf"]
