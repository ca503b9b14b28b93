"""The walls between hopstudy's packages, as code: the import contracts in pyproject.toml checked by
import-linter (imports inside functions count), and what import-linter cannot say, checked on the
syntax tree: SQL text lives only under hopstudy/store/, only the pipeline opens the warehouse, the
demo runs the commands' stage functions in the commands' order, and the CLI starts without the
heavy libraries."""

from __future__ import annotations

import ast
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import ROOT

PACKAGE = ROOT / "hopstudy"
# A string literal that is a SQL statement (not prose that starts with a keyword).
SQL = re.compile(
    r"^\s*(SELECT\b[\s\S]*\bFROM\b|INSERT\s+INTO\b|UPDATE\s+\w+\s+SET\b|DELETE\s+FROM\b"
    r"|CREATE\s+(OR\s+REPLACE\s+)?(TEMP\w*\s+)?(TABLE|VIEW|INDEX|SEQUENCE|MACRO|SCHEMA)\b"
    r"|WITH\s+(RECURSIVE\s+)?\w+\s+AS\s*\(|DROP\s+(TABLE|VIEW)\b|ALTER\s+TABLE\b|COPY\s+\w+\s+(TO|FROM)\b)",
    re.IGNORECASE)
HEAVY = ("pandas", "scipy", "statsmodels", "numba", "matplotlib", "weasyprint", "dask", "pyarrow")


def _lint_imports(root: Path) -> subprocess.CompletedProcess:
    """import-linter on the package under `root`, with the contracts of that tree's pyproject.toml."""
    code = ("import sys; from importlinter.cli import lint_imports; "
            "sys.exit(lint_imports(config_filename='pyproject.toml', no_cache=True, no_logo=True))")
    env = {**os.environ, "PYTHONPATH": str(root)}
    return subprocess.run([sys.executable, "-c", code], cwd=root, env=env, capture_output=True, text=True,
                          timeout=300, check=False)


def _copy_tree(tmp_path: Path) -> Path:
    copy = tmp_path / "tree"
    shutil.copytree(PACKAGE, copy / "hopstudy", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", copy / "pyproject.toml")
    return copy


def test_import_contracts_hold():
    run = _lint_imports(ROOT)
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-2000:]
    assert "BROKEN" not in run.stdout and re.search(r"Contracts: \d+ kept, 0 broken", run.stdout)


@pytest.mark.parametrize(("module", "line", "contract", "where"), [
    ("sim/model.py", "    from hopstudy.store import sim_sql\n",
     "Statistics and simulator are pure", "hopstudy.sim.model -> hopstudy.store.sim_sql"),
    ("report/content.py", "    from hopstudy.sim.model import trajectory\n",
     "The report reads through the store only", "hopstudy.report.content -> hopstudy.sim.model"),
    ("report/tables.py", "    import duckdb\n",
     "Only the store talks to DuckDB", "hopstudy.report.tables -> duckdb"),
    ("store/db.py", "    from hopstudy.cli import common\n",
     "Nothing imports the CLI", "hopstudy.store.db -> hopstudy.cli.common"),
    ("protocol.py", "    from hopstudy.plan import make_plan\n",
     "No import cycles", ".plan"),
])
def test_a_deliberate_violation_breaks_its_contract(tmp_path, module, line, contract, where):
    """The walls can fail: one import added inside a function of a copy of the package breaks the
    contract it crosses, and import-linter names the importing line."""
    tree = _copy_tree(tmp_path)
    target = tree / "hopstudy" / module
    target.write_text(target.read_text(encoding="utf-8") + "\n\ndef _crossing_the_wall():\n" + line,
                      encoding="utf-8")
    run = _lint_imports(tree)
    assert run.returncode == 1, run.stdout[-3000:]
    broken = run.stdout[run.stdout.index("Broken contracts"):]
    assert contract in broken and where in broken, broken[:3000]


def _python_files(*exclude: str):
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE).as_posix()
        if not rel.startswith(exclude):
            yield rel, ast.parse(path.read_text(encoding="utf-8"), filename=str(path))


def sql_literals(tree: ast.AST) -> list[tuple[int, str]]:
    """(line, text) of every string literal (f-string parts included) that reads as a SQL statement."""
    found = []
    parts = {id(v) for node in ast.walk(tree) if isinstance(node, ast.JoinedStr) for v in node.values}
    for node in ast.walk(tree):
        if id(node) in parts:
            continue
        if isinstance(node, ast.JoinedStr):
            text = "".join(v.value if isinstance(v, ast.Constant) else "{}" for v in node.values)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            text = node.value
        else:
            continue
        if SQL.match(text):
            found.append((node.lineno, text.strip().splitlines()[0][:60]))
    return sorted(found)


def test_sql_text_lives_only_in_the_store():
    outside = {rel: hits for rel, tree in _python_files("store/") if (hits := sql_literals(tree))}
    assert outside == {}
    inside = sum(len(sql_literals(tree)) for rel, tree in _python_files() if rel.startswith("store/"))
    assert inside > 50  # the check sees the store's statements, so it would see them elsewhere


def test_the_sql_check_catches_a_statement_outside_the_store():
    tree = ast.parse('def f(con, run):\n    return con.execute(f"SELECT joules FROM predictions WHERE run_id = {run}")\n'
                     'HELP = "SELECT statement(s) to run."\nQ = """\n  with t as (select 1) select * from t"""\n')
    assert [line for line, _ in sql_literals(tree)] == [2, 4]


def _calls(tree: ast.AST) -> list[tuple[int, int, str]]:
    """(line, column, dotted name) of every call, in source order."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            parts, f = [], node.func
            while isinstance(f, ast.Attribute):
                parts.append(f.attr)
                f = f.value
            if isinstance(f, ast.Name):
                parts.append(f.id)
            out.append((node.lineno, node.col_offset, ".".join(reversed(parts))))
    return sorted(out)


def test_only_the_pipeline_opens_the_warehouse():
    """Stage functions take an open Warehouse: `Warehouse.open` is called by the store itself and the
    pipeline's `open_warehouse`, which only the CLI, the demo, the review page (a connection per
    request) and the notebook entry (a read-only connection per read) call."""
    openers = {}
    for rel, tree in _python_files():
        for _, _, name in _calls(tree):
            if name.endswith(("Warehouse.open", "open_warehouse")):
                openers.setdefault(name.rsplit(".", 1)[-1], set()).add(rel.split("/")[0] if "/" in rel else rel)
    assert openers["open"] <= {"store", "pipeline.py"}
    assert openers["open_warehouse"] <= {"cli", "demo.py", "review", "notebook.py"}


def test_the_demo_runs_the_commands_stage_functions_in_the_commands_order():
    from hopstudy.pipeline import STAGES

    stage_calls = {"plan": "plan_study", "ingest": "ingest_paths", "jumps": "segment_all",
                   "review": "accept_unflagged", "predict": "predict_study", "analyze": "analyze",
                   "report": "build_report"}
    assert tuple(stage_calls) == STAGES
    demo = ast.parse((PACKAGE / "demo.py").read_text(encoding="utf-8"))
    functions = {f.name: f for f in demo.body if isinstance(f, ast.FunctionDef)}
    called = [name.rsplit(".", 1)[-1] for _, _, name in _calls(functions["run_demo"])]
    called = [("accept_unflagged" if c == "_review" else c) for c in called]
    review = [name.rsplit(".", 1)[-1] for _, _, name in _calls(functions["_review"])]
    assert {"accept_unflagged", "decide_many"} <= set(review)
    order = [c for c in called if c in stage_calls.values()]
    assert order == list(stage_calls.values())
    assert "sweep_file" in called and "open_warehouse" in called
    cli_uses = {node.attr if isinstance(node, ast.Attribute) else node.id
                for rel, tree in _python_files() if rel.startswith("cli/")
                for node in ast.walk(tree) if isinstance(node, (ast.Attribute, ast.Name))}
    for name in [*stage_calls.values(), "decide_many", "sweep_file"]:
        assert name in cli_uses, f"the demo calls {name}, which no command calls"


def test_commands_start_without_the_heavy_libraries():
    """`hopstudy --help`, `status` and `sql` import only what they use: the CLI's modules load none of
    pandas, scipy, statsmodels, numba, matplotlib, weasyprint, dask, pyarrow; nor do the status and
    sql stages; a reader imports neither the store nor DuckDB."""
    probe = ("import importlib, json, sys\n"
             "for name in sys.argv[1:]: importlib.import_module(name)\n"
             "print(json.dumps(sorted(sys.modules)))")

    def loaded(*modules: str) -> set[str]:
        run = subprocess.run([sys.executable, "-c", probe, *modules], cwd=ROOT, capture_output=True, text=True,
                             env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=120, check=True)
        return set(json.loads(run.stdout))

    from hopstudy.cli import COMMANDS

    command = {m.split(".")[0] for m in loaded("hopstudy.cli", *(f"hopstudy.cli.{c}_cmd" for c in COMMANDS),
                                                 "hopstudy.status", "hopstudy.store.query", "hopstudy.pipeline")}
    assert "duckdb" in command and command & set(HEAVY) == set()
    reader = loaded("hopstudy.ingest.stringpot", "hopstudy.ingest.sheet", "hopstudy.ingest.detect")
    assert "hopstudy.ingest.stringpot" in reader
    assert {m for m in reader if m.split(".")[0] in ("duckdb", "statsmodels", "matplotlib")
            or m.startswith(("scipy.stats", "hopstudy.store"))} == set()


def test_the_notebook_entry_loads_nothing_at_import_and_nothing_inside_uses_it():
    """`import hopstudy` gives `hopstudy.open` without DuckDB, pandas or the other heavy libraries; only the
    package's __init__ imports hopstudy.notebook, and no module calls `hopstudy.open` (so the edge the import
    contracts ignore carries no dependency of the package's own)."""
    probe = "import json, sys, hopstudy; print(json.dumps([callable(hopstudy.open), sorted(sys.modules)]))"
    run = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=120, check=True)
    is_callable, modules = json.loads(run.stdout)
    assert is_callable and {m.split(".")[0] for m in modules} & {"duckdb", *HEAVY} == set()
    assert "hopstudy.notebook" not in modules
    users = []
    for rel, tree in _python_files():
        for node in ast.walk(tree):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or "", *(f"{node.module}.{a.name}" for a in node.names)]
                     if isinstance(node, ast.ImportFrom) else [])
            if "hopstudy.notebook" in names and rel != "__init__.py":
                users.append(rel)
        users += [rel for _, _, name in _calls(tree) if name == "hopstudy.open"]
    assert users == []


def test_cli_modules_are_named_for_their_commands():
    """One module per command, `cli/<command>_cmd.py` (a command group such as `record pot` / `record charger`
    is one command), each registered in the lab's order."""
    from hopstudy.cli import COMMANDS

    found = {}
    for path in sorted((PACKAGE / "cli").glob("*_cmd.py")):
        names = []
        for node in ast.parse(path.read_text(encoding="utf-8")).body:
            for deco in getattr(node, "decorator_list", []):
                if isinstance(deco, ast.Call) and isinstance(deco.func, ast.Attribute) and deco.func.attr == "command":
                    group = deco.func.value.id if isinstance(deco.func.value, ast.Name) else ""
                    given = deco.args[0].value if deco.args else node.name.replace("_", "-")
                    names.append({"protocol_app": "protocol", "record_app": "record"}.get(group, given))
        found[path.stem.removesuffix("_cmd")] = list(dict.fromkeys(names))  # a group's commands name it once
    assert {stem: [stem] for stem in found} == found
    assert sorted(COMMANDS) == sorted(found)


OTHER_KINDS = {"hopstudy.ingest.icharger", "hopstudy.ingest.logview_csv", "hopstudy.ingest.sheet",
               "hopstudy.ingest.passive", "hopstudy.energy", "hopstudy.protocol"}


def test_ingesting_a_clean_pot_log_needs_neither_pandas_nor_the_kernels(tmp_path):
    """The common ingest (one clean pot log) runs the whole command in a process that never loads pandas,
    scipy, statsmodels or numba: a lab re-ingests hundreds of these, and pandas' import alone costs
    more than the parse. Nor pydantic (typer's conversion of the command's values, the protocol's
    models), nor the readers and fits of the other kinds of raw file, nor the other commands' modules,
    nor rich (plain lines need none) or pyarrow.compute (the samples are made in their stored types)."""
    from hopstudy.pipeline import open_warehouse
    from hopstudy.synth.potlog import parametric_apex_com_m, write_pot_log

    log = tmp_path / "D01-E01.pot"
    write_pot_log(log, "D01-E01", apex_com_m=parametric_apex_com_m(3, 1), seed=1, duration_s=30.0)
    db = tmp_path / "study.duckdb"
    open_warehouse(db, create=True).close()
    probe = ("import json, sys\n"
             "from hopstudy.cli import main\n"
             "sys.argv = ['hopstudy', 'ingest', sys.argv[1], '--warehouse', sys.argv[2]]\n"
             "try:\n    main()\nexcept SystemExit as exc:\n    assert not exc.code, exc.code\n"
             "print(json.dumps(sorted(sys.modules)))")
    run = subprocess.run([sys.executable, "-c", probe, str(log), str(db)], cwd=tmp_path, capture_output=True,
                         text=True, env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=120, check=True)
    loaded = set(json.loads(run.stdout.splitlines()[-1]))
    assert "ingested" in run.stdout and "hopstudy.ingest.stringpot" in loaded
    assert {m.split(".")[0] for m in loaded} & {"pandas", "scipy", "statsmodels", "numba", "matplotlib"} == set()
    assert {m for m in loaded if m.split(".")[0] in ("pydantic", "rich") or m in OTHER_KINDS} == set()
    assert "pyarrow.compute" not in loaded
    assert {m for m in loaded if m.startswith("hopstudy.cli.") and m.endswith("_cmd")} == {"hopstudy.cli.ingest_cmd"}
    with open_warehouse(db, read_only=True) as wh:
        assert wh.con.execute("SELECT count(*) FROM pot_samples").fetchone()[0] > 29000
