"""The command line converts its values as typer does, without pydantic where none is needed: every
parameter of every command, given the values a lab types (and the defaults), gets from
`plain_conversion` what typer's own pydantic conversion gives, error messages included."""

from __future__ import annotations

from pathlib import Path

import pytest
import typer
import typer.main
from typer._click.exceptions import BadParameter
from typer._coercion import build_runtime_param

from hopstudy.cli import app
from hopstudy.cli.common import _TYPERS_OWN, plain_conversion


def _parameters():
    """(command, parameter, click context) of every parameter of every command and subcommand."""
    def walk(command, name):
        ctx = typer.Context(command)
        for param in command.params:
            if hasattr(param, "type_descriptor"):
                yield name, param, ctx
        for sub_name, sub in getattr(command, "commands", {}).items():
            yield from walk(sub, f"{name} {sub_name}".strip())
    yield from walk(typer.main.get_command(app), "")


PARAMETERS = list(_parameters())


def _values(annotation, tmp_path: Path) -> list:
    existing_file = tmp_path / "sheet.csv"
    existing_file.write_text("x\n")
    paths = ["raw/2021-03/sheet.csv", "", ".", "~/study", "a b/ü.pot", str(existing_file), str(tmp_path),
             existing_file]
    words = ["sheet", "", " padded ", "ünïcode", "--not-an-option", "SELECT count(*) FROM experiments"]
    return {str: words, Path: paths, int: [0, 7, "7", " 7", "1_000", "7.0", "seven", True],
            float: [0.5, 3, "0.5", "1e-3", "nan", "half"], bool: ["true", "0", "maybe"],
            list[str]: [("a", "b"), (), ("",)], list[Path]: [(paths[0], paths[5]), (), ("",), (existing_file,)],
            }[annotation]


def _outcome(runtime, value, param, ctx):
    try:
        converted = runtime.coerce(value, param=param, ctx=ctx)
        return "value", type(converted), repr(converted)
    except BadParameter as exc:
        return "error", exc.format_message()


def test_every_command_parameter_is_one_of_the_kinds_checked_here():
    kinds = {p.type_descriptor.annotation for _, p, _ in PARAMETERS}
    assert kinds <= {str, Path, int, float, bool, list[str], list[Path]}
    assert {str, Path, list[Path]} <= kinds


@pytest.mark.parametrize(("command", "param", "ctx"), PARAMETERS,
                         ids=[f"{c or 'hopstudy'}:{p.name}" for c, p, _ in PARAMETERS])
def test_the_commands_values_convert_as_typer_converts_them(tmp_path, command, param, ctx):
    desc = param.type_descriptor
    typers_own = build_runtime_param(desc)
    ours = param.get_runtime_param()
    assert type(ours) is not type(typers_own)  # the conversion the commands run is hopstudy's
    for value in _values(desc.annotation, tmp_path) + ([param.default] if param.default is not None else []):
        assert _outcome(ours, value, param, ctx) == _outcome(typers_own, value, param, ctx), (command, value)


@pytest.mark.parametrize(("annotation", "value"), [
    (str, "sheet"), (Path, "raw/x.pot"), (Path, Path("raw")), (list[Path], ("a.pot", "b.pot")),
    (list[str], ("x",)), (int, 7), (float, 0.5),
])
def test_the_values_a_lab_types_need_no_pydantic(annotation, value):
    """A str, a path, a list of them and an unbounded number's default are converted by hopstudy; only
    text for a number (or a bounded one) goes to typer's own conversion."""
    info = typer.models.OptionInfo()
    assert plain_conversion(annotation, info, value) is not _TYPERS_OWN
    assert plain_conversion(int, info, "7") is _TYPERS_OWN
    assert plain_conversion(int, typer.models.OptionInfo(min=0), 7) is _TYPERS_OWN
    assert plain_conversion(Path, typer.models.OptionInfo(resolve_path=True), "x") is _TYPERS_OWN
