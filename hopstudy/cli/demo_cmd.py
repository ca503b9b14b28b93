"""`hopstudy demo`: the whole pipeline on a synthetic study, from nothing to the report."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hopstudy.cli.common import app, out
from hopstudy.demo import DEFAULT_SEED


@app.command()
def demo(
    seed: Annotated[int, typer.Option("--seed", help="Seed of the plan and of the synthetic study.")] = DEFAULT_SEED,
    small: Annotated[bool, typer.Option("--small", help="A small study (fewer experiments and pot logs), for tests.")]
    = False,
    workdir: Annotated[Path, typer.Option("--dir", help="Where raw/, warehouse/ and reports/ go.")] = Path("."),
    warehouse: Annotated[
        Path | None,
        typer.Option("--warehouse", help="Warehouse file for the demo (default: warehouse/demo-SEED.duckdb).",
                     show_default=False),
    ] = None,
    protocol: Annotated[
        Path | None,
        typer.Option("--protocol", help="Run the demo on this protocol file instead of the paper's.",
                     show_default=False),
    ] = None,
) -> None:
    """Run the whole pipeline on a synthetic study, from nothing to the report; prints the report's paths.

    Re-running starts fresh: the demo rebuilds raw/demo/SEED/, its own warehouse and its report
    (reports/demo-SEED-report.html and .pdf); it never overwrites a warehouse it did not make.

    Example: hopstudy demo
    Example: hopstudy demo --small --seed 7
    Example: hopstudy demo --protocol protocols/sand-soft-springs.toml
    """
    from hopstudy.demo import run_demo

    result = run_demo(workdir, warehouse=warehouse, seed=seed, size="small" if small else "full", progress=True,
                      protocol=protocol)
    out.print(f"demo study: {result.n_experiments} experiments, {result.n_raw_files} raw files in {result.raw_dir},"
              f" {result.n_jumps} jumps ({result.n_accepted} accepted, {result.n_rejected} rejected)", markup=False)
    for line in result.summary:
        out.print(f"  {line}", markup=False)
    out.print(f"warehouse: {result.warehouse}", markup=False)
    out.print(f"total {sum(result.timings_s.values()):.0f} s", markup=False)
    if result.report_html is not None:
        out.print(f"report (HTML): {result.report_html}", markup=False)
    if result.report_pdf is not None:
        out.print(f"report (PDF): {result.report_pdf}", markup=False)
