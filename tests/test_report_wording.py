"""No sentence of the report carries the paper's design as fixed text: every report template and
builder under hopstudy/report/ is searched for number words and the paper's counts and levels,
outside quotations of the paper (the arguments of `paper_says`) and docstrings."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

REPORT = Path(__file__).resolve().parents[1] / "hopstudy" / "report"

NUMBER_WORDS = r"two|three|four|five|six|seven|eight|nine|ten|eleven|twelve|fifteen|twenty|thirty|dozen|both|twice|pair of"
DESIGN_NOUNS = (r"AD coefficients?|coefficients|feet|foot sizes|foot radii|stiffness(?:es)?|gains|tests|jumps|"
                r"experiments|conditions|days|cells|combinations|min\b|minutes|pairs")
PATTERNS = [
    re.compile(rf"\b(?:{NUMBER_WORDS})\b(?!-)", re.IGNORECASE),
    re.compile(rf"\b\d+\s+(?:{DESIGN_NOUNS})", re.IGNORECASE),
    # the paper's levels: feet, stiffnesses (and its tables' labels), AD coefficients, voltage, duration
    re.compile(r"0\.051|0\.038|\b51\s*mm|\b38\s*mm|\b835|\b1,?091|\b1,100|\b850\b|\b186\b|\b352\b|\b518\b|\b684\b|"
               r"15\.4|12-min|\b24 |\b25\b|\b20 tests"),
]


def _docstrings(tree: ast.AST) -> set[int]:
    ids = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                ids.add(id(first.value))
    return ids


def _quoted(tree: ast.AST) -> set[int]:
    """Constants inside `paper_says(...)` calls: the paper quoted as the paper."""
    ids = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            name = node.func.id if isinstance(node.func, ast.Name) else getattr(node.func, "attr", "")
            if name == "paper_says":
                ids.update(id(sub) for sub in ast.walk(node))
    return ids


def python_texts(source: str) -> list[tuple[int, str]]:
    """(line, text) of every string literal of a builder, f-strings' literal parts included, except
    docstrings and quotations of the paper."""
    tree = ast.parse(source)
    skip = _docstrings(tree) | _quoted(tree)
    return [(node.lineno, node.value) for node in ast.walk(tree)
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in skip]


def template_texts(source: str) -> list[tuple[int, str]]:
    """(line, text) of a template's lines outside `{# paper #} ... {# /paper #}` blocks."""
    source = re.sub(r"\{# paper #\}.*?\{# /paper #\}", lambda m: "\n" * m.group(0).count("\n"), source,
                    flags=re.DOTALL)
    return list(enumerate(source.splitlines(), start=1))


def findings(texts: list[tuple[int, str]]) -> list[tuple[int, str, str]]:
    return [(line, m.group(0), text.strip()[:120]) for line, text in texts for pattern in PATTERNS
            for m in pattern.finditer(text)]


def _files() -> list[Path]:
    files = sorted(p for p in REPORT.rglob("*") if p.suffix in (".py", ".j2"))
    assert {p.name for p in files} >= {"content.py", "tables.py", "figures.py", "verdicts.py", "report.html.j2"}
    return files


@pytest.mark.parametrize("path", _files(), ids=lambda p: str(p.relative_to(REPORT)))
def test_no_fixed_counts_of_the_papers_design_outside_quotations(path: Path):
    source = path.read_text(encoding="utf-8")
    found = findings(python_texts(source) if path.suffix == ".py" else template_texts(source))
    assert found == [], "\n".join(f"{path.name}:{line}: {hit!r} in {text!r}" for line, hit, text in found)


def test_the_search_finds_the_papers_design_and_skips_quotations():
    builder = '''
def caption(n):
    """Docstrings may say the paper's five coefficients."""
    a = "One-way ANOVA across the five AD coefficients"
    b = f"Twenty tests over {n} cells"
    c = "25 jumps per experiment"
    d = f"{n} tests"
    e = paper_says("p = 0.29 to 0.47 across the five coefficients", "Table 1")
    f = "the two feet at 835 N/m"
    return a, b, c, d, e, f
'''
    hits = sorted((line, hit) for line, hit, _ in findings(python_texts(builder)))
    assert hits == [(4, "five"), (5, "Twenty"), (6, "25"), (6, "25 jumps"), (9, "835"), (9, "two")]
    template = "<p>{# paper #}the paper ran five coefficients{# /paper #}</p>\n<p>Table 1 across five</p>"
    assert [(line, hit) for line, hit, _ in findings(template_texts(template))] == [(2, "five")]
