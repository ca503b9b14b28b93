"""Shared pieces of the command line: the typer app, the warehouse option, opening the warehouse for a
command, and the entry point that turns errors into one line."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, TypeVar

import typer
from rich.console import Console

from hopstudy.errors import HopstudyError

app = typer.Typer(
    name="hopstudy",
    help="Plan, ingest, review, simulate and analyse legged-robot hopping energy studies on granular media."
    " Errors are one line; add --debug anywhere on the command line for the traceback.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
protocol_app = typer.Typer(help="Check and summarise protocol files.", no_args_is_help=True)
app.add_typer(protocol_app, name="protocol")

def _console(stderr: bool = False) -> Console:
    probe = Console(stderr=stderr)
    width = None if probe.is_terminal else 200
    return Console(stderr=stderr, highlight=False, soft_wrap=True, width=width)


out = _console()
err = _console(stderr=True)

WarehouseOpt = Annotated[
    Path | None,
    typer.Option(
        "--warehouse",
        help="DuckDB warehouse file (default: $HOPSTUDY_WAREHOUSE, else the nearest warehouse/hopstudy.duckdb in"
        " this folder or one above it).",
        show_default=False,
    ),
]

T = TypeVar("T")


def debug_enabled() -> bool:
    return os.environ.get("HOPSTUDY_DEBUG", "") not in ("", "0")


def main(argv: list[str] | None = None) -> None:
    """Console entry point, and the one place errors become what the user sees: a HopstudyError raised
    by any command is one line on stderr and exit status 1, anything else one line and status 2;
    `--debug` anywhere on the command line shows the traceback instead."""
    args = list(sys.argv[1:] if argv is None else argv)
    if "--debug" in args:
        args.remove("--debug")
        os.environ["HOPSTUDY_DEBUG"] = "1"
    try:
        app(args=args, prog_name="hopstudy", standalone_mode=True)
    except HopstudyError as exc:
        if debug_enabled():
            raise
        for line in str(exc).splitlines() or [type(exc).__name__]:
            err.print(f"error: {line}", markup=False)
        sys.exit(1)
    except Exception as exc:  # one line unless --debug: the CLI's error contract
        if debug_enabled():
            raise
        err.print(f"error: {type(exc).__name__}: {exc} (run with --debug for the traceback)", markup=False)
        sys.exit(2)


def with_warehouse(path: Path | None, fn: Callable[..., T], read_only: bool = False, create: bool = False,
                   say: bool = True) -> T:
    """Open the warehouse the pipeline finds (made only with `create`: `plan`), run the stage `fn(wh)` on
    it, close it and (unless the command names it in its own summary) say on stderr which file it was;
    a failed command's error stays its one line. A warehouse made for a command that then fails (an
    infeasible plan) is removed again: a failed command leaves none behind."""
    from hopstudy.pipeline import locate_warehouse, open_warehouse

    target = locate_warehouse(path, create=create and not read_only)
    new = str(target) != ":memory:" and not (target.exists() or target.is_symlink())
    new_folders = [p for p in (target.parent, *target.parent.parents) if not p.exists()] if new else []
    try:
        with open_warehouse(target, read_only=read_only, create=create) as wh:
            result = fn(wh)
    except BaseException:
        if new:
            for leftover in (target, target.with_name(target.name + ".wal")):
                leftover.unlink(missing_ok=True)
            for folder in new_folders:  # innermost first: only the folders this command made, if still empty
                if folder.is_dir() and not any(folder.iterdir()):
                    folder.rmdir()
        raise
    if say:
        say_warehouse(target)
    return result


def say_warehouse(path: Path) -> None:
    """The one line every command gives about the warehouse it used (stderr: stdout stays the result)."""
    err.print(f"warehouse: {path}", markup=False)
