"""The hopstudy command line: one thin module per command over the stage functions.

The modules register their commands in the lab's order (the order `hopstudy --help` lists them). A
process run for one command registers only that one: typer builds every registered command's
parameters before it runs any, which for all of them costs more than a `status` itself. `app` has
them all.
"""

from __future__ import annotations

import importlib
import sys

from hopstudy.cli import common

COMMANDS = ("plan", "record", "ingest", "jumps", "review", "predict", "sweep", "analyze", "report", "sql", "status", "export",
            "import", "demo", "protocol")


def register(*commands: str) -> None:
    """Register these commands (default: all, in the lab's order) with the app."""
    for command in commands or COMMANDS:
        importlib.import_module(f"hopstudy.cli.{command}_cmd")


def main(argv: list[str] | None = None) -> None:
    """Console entry point: the command named first on the command line, or all of them (for `--help`,
    a mistyped name), then `common.main`."""
    args = list(sys.argv[1:] if argv is None else argv)
    named = next((a for a in args if not a.startswith("-")), None)
    register(*([named] if named in COMMANDS else []))
    common.main(args)


def __getattr__(name: str):
    if name == "app":
        register()
        return common.app
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["COMMANDS", "app", "main", "register"]
