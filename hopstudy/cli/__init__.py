"""The hopstudy command line: one thin module per command over the stage functions.

The modules register their commands in the lab's order (the order `hopstudy --help` lists them). A
process run for one command registers only that one: typer builds every registered command's
parameters before it runs any, which for all of them costs more than a `status` itself. `app` has
them all. An ingest's read-ahead begins before typer and the command's modules load (`early_ingest`).
"""

from __future__ import annotations

import importlib
import sys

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
    early = early_ingest(args) if named == "ingest" else None
    if early is not None:
        from hopstudy.ingest import ahead

        ahead.start_early(*early)
    try:
        from hopstudy.cli import common

        register(*([named] if named in COMMANDS else []))
        common.main(args)
    finally:
        if early is not None:
            ahead.drop_started()


# `hopstudy ingest`'s options that take a value; `--debug` and `--` are the others it knows
_INGEST_VALUES = ("--kind", "--experiment", "--protocol", "--raw-root", "--warehouse")


def early_ingest(args: list[str]) -> tuple[list[str], str | None, str | None] | None:
    """The paths, --kind and --experiment of an `ingest` command line, read by hand; None for one this
    reading is not sure of (`--help`, an option it does not know, a value missing). typer still reads the
    command line, and the read-ahead is used only for the paths, kind and experiment typer finds."""
    rest = args[args.index("ingest") + 1:]
    paths: list[str] = []
    values: dict[str, str] = {}
    i = 0
    while i < len(rest):
        arg = rest[i]
        i += 1
        if arg == "--":
            paths += rest[i:]
            break
        if not arg.startswith("-") or arg == "-":
            paths.append(arg)
            continue
        name, eq, value = arg.partition("=")
        if name == "--debug" and not eq:
            continue
        if name not in _INGEST_VALUES or name in values:
            return None
        if not eq:
            if i == len(rest):
                return None
            value = rest[i]
            i += 1
        values[name] = value
    return (paths, values.get("--kind"), values.get("--experiment")) if paths else None


def __getattr__(name: str):
    if name == "app":
        from hopstudy.cli import common

        register()
        return common.app
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["COMMANDS", "app", "early_ingest", "main", "register"]
