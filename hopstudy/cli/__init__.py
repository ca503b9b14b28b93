"""The hopstudy command line: one thin module per command over the stage functions.

The modules register their commands in the lab's order (the order `hopstudy --help` lists them).
"""

import importlib

from hopstudy.cli.common import app, main

COMMANDS = ("plan", "record", "ingest", "jumps", "review", "predict", "sweep", "analyze", "report", "sql", "status", "export",
            "import", "demo", "protocol")
for _command in COMMANDS:
    importlib.import_module(f"hopstudy.cli.{_command}_cmd")

__all__ = ["COMMANDS", "app", "main"]
