"""`hopstudy predict PROTOCOL`: the simulator over the protocol's conditions, calibrated and stored."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hopstudy.cli.common import WarehouseOpt, app, out, with_warehouse


@app.command()
def predict(
    protocol: Annotated[Path, typer.Argument(help="Protocol TOML file.")],
    mode: Annotated[str, typer.Option("--mode", help="paper (default) or published.")] = "paper",
    figure2: Annotated[bool, typer.Option("--figure2", help="Also run the paper's Figure 2 sweep.")] = False,
    dask: Annotated[str | None, typer.Option("--dask", help="Dask scheduler address.")] = None,
    warehouse: WarehouseOpt = None,
) -> None:
    """Simulate the protocol's conditions (foot x stiffness x AD coefficient) and store the predictions.

    Example: hopstudy predict protocols/roberts-koditschek-2021.toml --figure2
    """
    from hopstudy.predict import predict_study
    from hopstudy.protocol import load_protocol

    proto = load_protocol(protocol)
    res = with_warehouse(warehouse, lambda wh: predict_study(wh, proto, protocol, mode, figure2, dask))
    out.print(res.summary)
