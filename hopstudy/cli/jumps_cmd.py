"""`hopstudy jumps`: segment the current pot logs into jumps and flag them."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer

from hopstudy.cli.common import WarehouseOpt, app, out, with_warehouse
from hopstudy.errors import HopstudyError


@app.command()
def jumps(
    protocol: Annotated[
        Path | None, typer.Option("--protocol", help="Protocol file (default: each experiment's stored protocol).")
    ] = None,
    everything: Annotated[
        bool, typer.Option("--all", help="Segment every log again, also those whose bytes and settings are unchanged.")
    ] = False,
    warehouse: WarehouseOpt = None,
) -> None:
    """Segment the current pot logs into jumps, flag them, and write the `jumps` view. Logs already
    segmented from the same bytes with the same protocol settings keep their detections.

    Example: hopstudy jumps --warehouse warehouse/hopstudy.duckdb
    """
    from hopstudy.jumps import segment_all
    from hopstudy.protocol import load_protocol

    proto = load_protocol(protocol) if protocol is not None else None
    report = with_warehouse(warehouse, lambda wh: segment_all(wh, proto, everything=everything))
    if not report.n_logs:
        raise HopstudyError("nothing to segment: no pot log is ingested yet; ingest the day's sheets (they name"
                            " their pot logs) or the logs themselves first (hopstudy ingest raw/DAY/sheet.csv ...)")
    segmented = report.n_logs - report.n_kept
    rate = report.samples_per_s
    speed = f", {rate / 1e6:.1f} M samples/s" if segmented and math.isfinite(rate) else ""
    out.print(f"{report.n_logs} pot logs ({segmented} segmented{speed}; {report.n_kept} unchanged since their last"
              f" segmentation): {report.n_jumps} jumps, {report.n_flagged} flagged;"
              f" {report.n_stale_marked} older detections marked stale")
    if report.back_to_pending:
        shown = ", ".join(report.back_to_pending[:20])
        more = f", ... ({len(report.back_to_pending)} in all)" if len(report.back_to_pending) > 20 else ""
        out.print(f"back to pending review (their samples changed): {shown}{more}", markup=False)
    odd = report.experiments[report.experiments.jumps != report.experiments.expected_jumps]
    for row in odd.itertuples(index=False):
        out.print(f"{row.path}: {row.jumps} jumps found, {row.expected_jumps} expected (the sheet's count for the"
                  " experiment, else the protocol's)", markup=False)
