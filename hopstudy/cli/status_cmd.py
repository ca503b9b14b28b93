"""`hopstudy status`: what is planned, run, ingested and reviewed per day, what is damaged or stale, and
the next command to run."""

from __future__ import annotations

import json
from typing import Annotated

import typer

from hopstudy.cli.common import WarehouseOpt, app, out, with_warehouse

FORMATS = ("table", "json")


@app.command()
def status(
    fmt: Annotated[str, typer.Option("--format", help="table or json (nothing else).")] = "table",
    warehouse: WarehouseOpt = None,
) -> None:
    """What is planned, run, ingested and reviewed per day, damaged, pending review and stale; and what to run next.

    Example: hopstudy status --format json
    """
    from hopstudy.errors import HopstudyError
    from hopstudy.status import study_status

    if fmt not in FORMATS:
        raise HopstudyError(f"status: --format must be table or json, not {fmt!r}")
    st = with_warehouse(warehouse, study_status, read_only=True)
    if fmt == "json":
        typer.echo(json.dumps(st.as_json(), default=str))
    else:
        for line in st.lines():
            out.print(line, markup=False)
