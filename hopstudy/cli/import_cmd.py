"""`hopstudy import DIR`: a new warehouse rebuilt from a verified Parquet export."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hopstudy.cli.common import WarehouseOpt, app, out, say_warehouse


@app.command("import")
def import_cmd(
    directory: Annotated[Path, typer.Argument(help="A folder written by `hopstudy export`.")],
    warehouse: WarehouseOpt = None,
) -> None:
    """Rebuild a warehouse from a Parquet export into a new warehouse file, after checking every table's
    file, SHA-256, row count and row fingerprint against the export's manifest.

    Example: hopstudy import exports/2021-03 --warehouse warehouse/copy.duckdb
    """
    from hopstudy.pipeline import check_not_in_raw
    from hopstudy.store import default_warehouse_path
    from hopstudy.store.transfer import import_warehouse

    target = warehouse or default_warehouse_path()
    check_not_in_raw(target)
    rep = import_warehouse(target, directory)
    say_warehouse(target)
    out.print(f"imported {len(rep.tables)} tables ({sum(rep.tables.values())} rows) from {rep.directory}")
