"""`hopstudy ingest PATH...`: raw sheets, charger logs, passive calibrations and pot logs."""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Annotated

import typer

from hopstudy.cli.common import WarehouseOpt, app, err, out, with_warehouse


@app.command()
def ingest(
    paths: Annotated[list[Path], typer.Argument(help="Raw files or folders (kind detected by content).")],
    kind: Annotated[str | None, typer.Option("--kind", help="Force the kind: sheet, charger, passive or pot.")] = None,
    experiment: Annotated[
        str | None, typer.Option("--experiment", help="Experiment id for a pot log whose header has none.")
    ] = None,
    protocol: Annotated[
        Path | None, typer.Option("--protocol", help="Protocol file (default: the stored plan's protocol).")
    ] = None,
    raw_root: Annotated[
        Path | None,
        typer.Option("--raw-root", help="Folder the charger_log and pot_log paths of sheets and calibrations may"
                     " lie in, besides the folder of the file naming them (default: that folder only)."),
    ] = None,
    warehouse: WarehouseOpt = None,
) -> None:
    """Ingest raw files into the warehouse, one transaction per file; the same bytes again change nothing.

    A bad file is refused with every reason (each bad row of a sheet, by line) and the other files go
    on; the summary counts what was ingested, unchanged and refused, and the exit status is 1 if any
    file was refused.

    Only regular files are read (a FIFO, device or folder is refused before it is opened), each kind
    under a size limit. The charger_log and pot_log a sheet or calibration names must resolve, links
    followed, inside the folder tree of that sheet (or of --raw-root); anything else is refused.

    Example: hopstudy ingest raw/2021-03/sheet.csv raw/2021-03/passive.csv

    Example: hopstudy ingest raw/2021-03/sheet.csv --raw-root raw   (its logs may lie anywhere under raw/)
    """
    from hopstudy.ingest.ahead import ReadAhead

    early = ReadAhead.early(paths, kind, experiment)  # the first logs are read while DuckDB loads and the warehouse opens
    try:
        from hopstudy.ingest_stage import ingest_paths

        proto = None
        if protocol:
            from hopstudy.protocol import load_protocol

            proto = load_protocol(protocol)
        used, report = with_warehouse(warehouse, lambda wh: (wh.path, ingest_paths(
            wh, paths, kind=kind, experiment_id=experiment, protocol=proto, raw_root=raw_root, keep_going=True,
            early=early)), say=False)
    finally:
        early.close()
    for f in report.files:
        damage = f", {f.lines_damaged} damaged line(s)" if f.lines_damaged else ""
        out.print(f"{f.outcome:11s} {f.kind:7s} v{f.version} {f.path} ({f.lines_total} lines{damage})", markup=False)
    for c in report.changes:
        out.print(f"changed: {c}", markup=False)
    for w in report.warnings:
        out.print(f"warning: {w}", markup=False)
    for f in report.flagged_charges:
        out.print(f"flagged: {f.line()}", markup=False)
    pending = sum(f.pending for f in report.flagged_charges)
    if pending:
        out.print(f"{pending} flagged charge(s) excluded until accepted: hopstudy review --list-charges, then"
                  " --accept-charge PATH --reason TEXT or --reject-charge PATH --reason TEXT", markup=False)
    if report.missing_planned:
        out.print(f"planned but not run: {len(report.missing_planned)} ({', '.join(report.missing_planned[:10])}"
                  f"{', ...' if len(report.missing_planned) > 10 else ''})", markup=False)
    if report.unplanned_runs:
        out.print(f"unplanned runs: {', '.join(report.unplanned_runs)}", markup=False)
    for r in report.refused:
        out.print(f"{'refused':11s} {r.path}", markup=False)
        for reason in r.reasons:
            err.print(f"error: {reason}", markup=False)
    outcomes = Counter(f.outcome for f in report.files)
    out.print("summary: " + ", ".join(f"{n} {outcome.replace('_', ' ')}" for outcome, n in sorted(outcomes.items()))
              + f"{', ' if outcomes else ''}{len(report.refused)} refused (warehouse: {used})", markup=False)
    if report.refused:
        raise typer.Exit(1)
