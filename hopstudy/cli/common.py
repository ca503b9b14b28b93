"""Shared pieces of the command line: the typer app, the warehouse option, opening the warehouse for a
command, and the entry point that turns errors into one line."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Annotated, Any, TypeVar, get_args, get_origin

import typer
import typer.core

from hopstudy.cli.console import Console
from hopstudy.errors import HopstudyError

_TYPERS_OWN = object()


def plain_conversion(annotation: Any, info: Any, value: Any, param: Any = None, ctx: Any = None) -> Any:
    """typer's conversion of a command-line value when it needs no pydantic, else `_TYPERS_OWN`: a str for
    a str; a str or path for a path (typer's own checks of it run); an int or float left as it is for a
    number without bounds (a default); a list of str or paths item by item."""
    if info.parser is not None or info.path_type is not None or info.allow_dash or info.resolve_path:
        return _TYPERS_OWN
    if get_origin(annotation) is list:
        items = value if isinstance(value, (list, tuple)) else [value]
        done = [plain_conversion(get_args(annotation)[0], info, item, param, ctx) for item in items]
        return _TYPERS_OWN if _TYPERS_OWN in done else done
    if annotation is str and type(value) is str:
        return value
    if annotation is Path and (type(value) is str or isinstance(value, Path)):
        return coerce_cli_path(Path(value), info, path_type=Path, param=param, ctx=ctx)
    if annotation in (int, float) and type(value) is annotation and info.min is None and info.max is None:
        return value
    return _TYPERS_OWN


try:
    from typer._coercion import RuntimeParam, build_runtime_param
    from typer._param_types import coerce_cli_path
except ImportError:  # a typer that converts values without pydantic: nothing to spare
    RuntimeParam = None

if RuntimeParam is not None and getattr(typer.core, "build_runtime_param", None) is build_runtime_param:

    @dataclass(frozen=True)
    class _PlainFirst(RuntimeParam):
        """One parameter's conversion: `plain_conversion` where it applies, else typer's own, built when
        first needed. typer 0.29 builds a pydantic TypeAdapter for every parameter of the command run
        (even one left at None) and importing pydantic costs more than an ingest's parse."""

        descriptor: Any = None

        @cached_property
        def _typers_own(self) -> RuntimeParam:
            return build_runtime_param(self.descriptor)

        def _coerce_value(self, value: Any, param: Any, ctx: Any) -> Any:
            done = plain_conversion(self.annotation, self.parameter_info, value, param, ctx)
            return self._typers_own._coerce_value(value, param=param, ctx=ctx) if done is _TYPERS_OWN else done

    def _plain_first(descriptor: Any) -> RuntimeParam:
        if descriptor.file_annotation is not None:
            return build_runtime_param(descriptor)
        return _PlainFirst(descriptor.parameter_info, descriptor.annotation, descriptor)

    typer.core.build_runtime_param = _plain_first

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

out = Console()
err = Console(stderr=True)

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
