"""`hopstudy status`: what is planned, run, ingested, damaged, pending review and stale."""

from __future__ import annotations

import json
from typing import Annotated

import typer

from hopstudy.cli.common import WarehouseOpt, app, out, with_warehouse


@app.command()
def status(
    fmt: Annotated[str, typer.Option("--format", help="table or json.")] = "table",
    warehouse: WarehouseOpt = None,
) -> None:
    """What is planned, run, ingested, damaged, pending review and stale.

    Example: hopstudy status --format json
    """
    from hopstudy.status import study_status

    st = with_warehouse(warehouse, study_status, read_only=True)
    if fmt == "json":
        typer.echo(json.dumps({"warehouse": st.warehouse, **st.sections, "analysis_stale": st.analysis_stale},
                              default=str))
    else:
        for line in st.lines():
            out.print(line, markup=False)
