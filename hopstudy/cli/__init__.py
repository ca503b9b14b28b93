"""The hopstudy command line: thin commands over the stage functions."""

from hopstudy.cli import (  # noqa: F401  (each module registers its commands)
    foundation,
    ingest_cmd,
    jumps_cmd,
    report_cmd,
    sim_cmd,
    stats_cmd,
)
from hopstudy.cli.common import app, main

__all__ = ["app", "main"]
