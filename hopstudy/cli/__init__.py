"""The hopstudy command line: thin commands over the stage functions."""

from hopstudy.cli.common import app, main
from hopstudy.cli import foundation  # noqa: F401  (registers commands)

for _name in ("ingest_cmd", "jumps_cmd", "sim_cmd", "stats_cmd", "report_cmd"):
    try:
        __import__(f"hopstudy.cli.{_name}")
    except ModuleNotFoundError as _exc:
        if _exc.name != f"hopstudy.cli.{_name}":
            raise

__all__ = ["app", "main"]
