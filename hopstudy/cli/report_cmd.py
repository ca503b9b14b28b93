"""`hopstudy report`: the study report as self-contained HTML and PDF."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hopstudy.cli.common import WarehouseOpt, app, out, with_warehouse
from hopstudy.errors import HopstudyError


@app.command()
def report(
    fmt: Annotated[str, typer.Option("--format", help="html, pdf or both, comma separated.")] = "html,pdf",
    out_dir: Annotated[Path, typer.Option("--out", help="Folder for the report files.")] = Path("reports"),
    warehouse: WarehouseOpt = None,
) -> None:
    """Write the study report (self-contained HTML and a PDF of the same content); prints the paths.

    Example: hopstudy report --format html,pdf --out reports
    """
    from hopstudy.report import build_report, parse_formats

    parse_formats(fmt)
    result = with_warehouse(warehouse, lambda wh: build_report(_with_data(wh), formats=fmt, out_dir=out_dir))
    for caveat in result.caveats:
        out.print(f"note: {caveat}", markup=False)
    if result.html is not None:
        out.print(f"report (HTML): {result.html}  [{result.html_s:.1f} s]", markup=False)
    if result.pdf is not None:
        out.print(f"report (PDF): {result.pdf}  [{result.pdf_s:.1f} s]", markup=False)


def _with_data(wh):
    """The warehouse, once it holds an ingested experiment run: a report of a plan alone has nothing to show."""
    from hopstudy.store.report_sql import demo_counts

    if not demo_counts(wh)["experiments"]:
        raise HopstudyError(f"nothing to report: no experiment run is ingested in {wh.path} yet; ingest the day's"
                            " sheets first (hopstudy ingest raw/DAY/sheet.csv ...)")
    return wh
