"""`hopstudy sweep GRID`: any grid of simulator points, to a CSV and the predictions table."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hopstudy.cli.common import WarehouseOpt, app, out, with_warehouse


@app.command()
def sweep(
    grid: Annotated[str, typer.Argument(help="Grid CSV (one point per row), or a built-in grid name: figure2.")],
    out_path: Annotated[Path | None, typer.Option("--out", help="Results CSV (the grid's columns + results).")] = None,
    mode: Annotated[str, typer.Option("--mode", help="paper (default) or published.")] = "paper",
    dask: Annotated[
        str | None, typer.Option("--dask", help="Run on a Dask distributed scheduler at this address.")
    ] = None,
    trajectory: Annotated[
        int | None,
        typer.Option("--trajectory", help="Instead of a sweep, write the trajectory of grid row N (1 = first) to --out."),
    ] = None,
    no_store: Annotated[bool, typer.Option("--no-store", help="Do not store results in the warehouse.")] = False,
    warehouse: WarehouseOpt = None,
) -> None:
    """Simulate every point of a grid; results to --out and to the `predictions` table.

    Example: hopstudy sweep grid.csv --out results.csv --mode paper
    Example: hopstudy sweep figure2 --out fig2.csv --dask tcp://10.0.0.5:8786
    Example: hopstudy sweep grid.csv --trajectory 1 --out jump1.csv
    """
    from hopstudy.predict import start_sweep, sweep_file, trajectory_file

    if trajectory is not None:
        path = trajectory_file(grid, trajectory, out_path, mode)
        out.print(f"trajectory of row {trajectory}: {path}")
        return

    pending = start_sweep(grid, mode, dask)  # the jumps run while the warehouse opens
    if no_store:
        res = sweep_file(None, pending, out_path)
    else:
        res = with_warehouse(warehouse, lambda wh: sweep_file(wh, pending, out_path))
    out.print(f"sweep {res.run_id}: {res.n_points} points, {res.n_ok} ok ({mode} mode)"
              + (f"; results: {res.out_path}" if res.out_path else "")
              + ("; stored in predictions" if res.stored else ""))
