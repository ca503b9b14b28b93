"""`hopstudy analyze`: the paper's tables 1-5, the checks beside them and the models."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hopstudy.cli.common import WarehouseOpt, app, out, with_warehouse


@app.command()
def analyze(
    protocol: Annotated[
        Path | None, typer.Option("--protocol", help="Protocol file whose design and analysis plan to follow"
                                  " (default: the stored version most usable experiments belong to).")
    ] = None,
    warehouse: WarehouseOpt = None,
) -> None:
    """Compute the paper's tables 1-5, the checks beside them and the whole-design models from the
    accepted data, into the warehouse's result tables (query them with `hopstudy sql`). Experiments of
    several designs (a design changed mid-study) are analysed one design at a time: name it with --protocol.

    Examples: hopstudy analyze --warehouse warehouse/hopstudy.duckdb ·
    hopstudy analyze --protocol protocols/pilot.toml
    """
    from hopstudy import analysis

    proto = None
    if protocol is not None:
        from hopstudy.protocol import load_protocol

        proto = load_protocol(protocol)
    report = with_warehouse(warehouse, lambda wh: analysis.analyze(wh, proto, source_path=protocol))
    out.print(f"analysis run {report.analysis_run_id} (protocol {report.protocol_id}, alpha {report.alpha:g},"
              f" {report.two_sample_procedure}) in {report.elapsed_s:.2f} s")
    out.print(f"inputs: {report.n_experiments_used} experiments used, {report.n_experiments_excluded} excluded,"
              f" {report.n_jumps_used} accepted jumps; input hash {report.input_hash[:12]}")
    for line in analysis.version_lines(report):
        out.print(line)
    for name, rows in report.table_rows.items():
        notes = report.note_rows[name]
        flag = " (exploratory)" if name in report.exploratory_tables else ""
        out.print(f"  {name}: {rows} rows" + (f", {notes} with a note" if notes else "") + flag)
    for r in report.tables["table4_savings"].itertuples():
        if r.savings_pct == r.savings_pct:
            ci = (f" [{r.ci_low_pct:.1f}, {r.ci_high_pct:.1f}]" if r.ci_low_pct == r.ci_low_pct else "")
            out.print(f"  savings {r.foot_radius_m:g} m, {r.extension_stiffness_n_per_m:g} N/m:"
                      f" {r.savings_pct:.1f} %{ci}, p = {r.p_value:.3g} ({r.test})")
