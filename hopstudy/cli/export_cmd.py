"""`hopstudy export DIR`: the warehouse as Parquet files with a verifying manifest."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hopstudy.cli.common import WarehouseOpt, app, out, with_warehouse


@app.command("export")
def export_cmd(
    directory: Annotated[Path, typer.Argument(help="Folder to write the Parquet files into.")],
    warehouse: WarehouseOpt = None,
) -> None:
    """Write every warehouse table to Parquet (one file per table) into a new folder, plus a manifest with
    the schema version and each file's row count, SHA-256 and row fingerprint.

    Example: hopstudy export exports/2021-03
    """
    from hopstudy.store.transfer import export_warehouse

    rep = with_warehouse(warehouse, lambda wh: export_warehouse(wh, directory), read_only=True)
    out.print(f"exported {len(rep.tables)} tables ({sum(rep.tables.values())} rows, schema {rep.schema_version})"
              f" to {rep.directory}")
