"""Read-only SQL for analysts (`hopstudy sql`).

Read-only by construction: the connection opens the warehouse file read-only with every way out of
it switched off (external access, extension install and autoload, spilling to a temp folder, Python
replacement scans) and the configuration locked, so no statement can turn any of it back on. On top
of that only queries run: SELECT (with WITH, FROM, VALUES, DESCRIBE, SHOW, SUMMARIZE, PIVOT ... IN)
and EXPLAIN [ANALYZE] of such a query, judged on the parsed statement, never on the text's first
word. A row limit, a memory limit and a time limit keep a runaway query from taking the machine.
"""

from __future__ import annotations

import re
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import duckdb

from hopstudy.errors import HopstudyError, first_line
from hopstudy.store.db import Warehouse

_QUERY_HELP = ("`hopstudy sql` runs queries only: SELECT, WITH, FROM, VALUES, DESCRIBE, SHOW, SUMMARIZE"
               " and EXPLAIN [ANALYZE] of a query (use the hopstudy commands to change data)")
_UNITS = {"": 1, "B": 1, "KB": 10**3, "MB": 10**6, "GB": 10**9, "TB": 10**12,
          "KIB": 2**10, "MIB": 2**20, "GIB": 2**30, "TIB": 2**40}
_MEMORY = re.compile(r"^\s*(\d+(?:\.\d+)?)\s*([KMGT]I?B|B)?\s*$", re.IGNORECASE)
# Below this a query cannot even open the warehouse's catalog comfortably.
_MIN_MEMORY_BYTES = 64 * 10**6
_MAX_TIMEOUT_S = 86_400.0  # a day; longer waits overflow the timer


@dataclass(frozen=True)
class QueryResult:
    """Rows of the last statement as plain Python values (lists stay lists, NULL is None).

    `cut_at` is the row limit when the query had more rows than that (the rows are the first `cut_at`),
    else None."""

    columns: tuple[str, ...]
    types: tuple[str, ...]
    rows: list[tuple]
    cut_at: int | None = None


def parse_memory(text: str) -> int:
    """Bytes in a size like `1GB`, `512MB`, `1.5GiB` (decimal units as DuckDB reads them)."""
    m = _MEMORY.match(text)
    if not m:
        raise HopstudyError(f"sql: --memory-limit must be a size such as 512MB or 2GB, not {text!r}")
    size = int(float(m.group(1)) * _UNITS[(m.group(2) or "").upper()])
    if size < _MIN_MEMORY_BYTES:
        raise HopstudyError(f"sql: --memory-limit {text} is too small (at least 64MB)")
    return size


def _closed_config(memory_bytes: int) -> dict[str, object]:
    """Settings applied as the connection opens; `_lock` makes them final for the connection's lifetime."""
    return {
        "enable_external_access": False,   # no file, URL, ATTACH, COPY, INSTALL/LOAD outside the warehouse
        "autoinstall_known_extensions": False,
        "autoload_known_extensions": False,
        "allow_community_extensions": False,
        "python_enable_replacements": False,  # no scanning of Python variables by name
        "temp_directory": "",                 # no spill files beside the warehouse: over the limit is an error
        "memory_limit": f"{memory_bytes}B",
    }


def _lock(con: duckdb.DuckDBPyConnection, warehouse: Path) -> None:
    """Session settings (a connection-level option cannot go in the open config), then lock them all.

    The settings that keep the connection closed are read back, so a DuckDB that ignored one fails here.
    DuckDB itself allows the warehouse file and its WAL names (and refuses a COPY onto them); nothing
    else may be on its allowed lists."""
    con.execute("SET enable_progress_bar = false")  # stderr is for errors and the row-limit note
    con.execute("SET lock_configuration = true")
    external, locked, dirs, paths, autoinstall, autoload = con.execute(
        "SELECT current_setting('enable_external_access'), current_setting('lock_configuration'),"
        " current_setting('allowed_directories'), current_setting('allowed_paths'),"
        " current_setting('autoinstall_known_extensions'), current_setting('autoload_known_extensions')"
    ).fetchone()
    own = all(Path(p).name.startswith(warehouse.name) for p in paths)
    if external or not locked or dirs or not own or autoinstall or autoload:
        raise HopstudyError("sql: could not close the connection to files and extensions"
                            f" (external access {external}, locked {locked}, allowed {dirs + paths})")


def _words(sql: str) -> list[tuple[int, str]]:
    """The statement's tokens as (offset, text), comments left out."""
    tokens = [(off, kind) for off, kind in duckdb.tokenize(sql) if kind.name != "comment"]
    ends = [off for off, _ in tokens[1:]] + [len(sql)]
    return [(off, sql[off:end].strip()) for (off, _), end in zip(tokens, ends)]


def _explained(con: duckdb.DuckDBPyConnection, sql: str) -> str:
    """Kind of the statement an EXPLAIN [ANALYZE] [(options)] wraps (`SELECT` for a plain query)."""
    words = _words(sql)
    i = 1
    if i < len(words) and words[i][1].upper() in ("ANALYZE", "ANALYSE"):
        i += 1
    starts = [i]
    if i < len(words) and words[i][1] == "(":  # either an option list or a parenthesised query
        depth = 0
        for j in range(i, len(words)):
            depth += words[j][1].count("(") - words[j][1].count(")")
            if depth == 0:
                starts.append(j + 1)
                break
    for start in starts:
        if start >= len(words):
            continue
        try:
            inner = con.extract_statements(sql[words[start][0]:])
        except duckdb.Error:
            continue
        if len(inner) == 1:
            return _kind(con, inner[0])
    return "unrecognised"


def _kind(con: duckdb.DuckDBPyConnection, st) -> str:
    try:
        kind = st.type.name
    except ValueError:  # a statement type the Python client has no name for (UPDATE EXTENSIONS, ...)
        return "unrecognised"
    if kind == "EXPLAIN":
        inner = _explained(con, st.query)
        return "EXPLAIN" if inner == "SELECT" else f"EXPLAIN of {inner}"
    return kind


def _lead(sql: str) -> str:
    text = " ".join(sql.split())
    return text if len(text) <= 40 else text[:37] + "..."


def _check_statements(con: duckdb.DuckDBPyConnection, sql: str) -> list:
    try:
        statements = con.extract_statements(sql)
    except duckdb.Error as exc:
        raise HopstudyError(f"sql: {first_line(exc)}") from exc
    if not statements:
        raise HopstudyError("sql: no statement given")
    for st in statements:
        kind = _kind(con, st)
        if kind not in ("SELECT", "EXPLAIN"):
            hint = " (a PIVOT names its values: PIVOT t ON c IN (...))" if kind == "MULTI" else ""
            raise HopstudyError(f"sql: refused `{_lead(st.query)}` (statement type {kind}): {_QUERY_HELP}{hint}")
    return statements


def _address_space_now() -> int | None:
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


@contextmanager
def _address_space_cap(extra_bytes: int) -> Iterator[None]:
    """Cap this process's address space at its current size plus `extra_bytes` for the block.

    DuckDB's memory limit covers its buffers, not the vectors of a huge list or string being handed to
    Python (`SELECT range(100000000)` takes 7 GB that way); the cap turns that into an allocation error.
    Only the soft limit changes, and it is put back afterwards. Where the platform has no such limit
    (no /proc, no RLIMIT_AS) the block runs uncapped."""
    try:
        import resource
    except ImportError:
        yield
        return
    now = _address_space_now()
    if now is None:
        yield
        return
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    cap = now + extra_bytes
    if hard != resource.RLIM_INFINITY:
        cap = min(cap, hard)
    if soft != resource.RLIM_INFINITY:
        cap = min(cap, soft)
    resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def _size_text(n_bytes: int) -> str:
    return f"{n_bytes / 10**9:g} GB" if n_bytes >= 10**9 else f"{n_bytes / 10**6:g} MB"


def read_only_query(
    path: str | Path | None,
    sql: str,
    *,
    row_limit: int,
    timeout_s: float,
    memory_limit: str,
    wait_s: float = 3.0,
) -> QueryResult:
    """Run one or more queries on a locked-down read-only connection; the last one's rows are returned.

    At most `row_limit` rows come back (`cut_at` says when there were more); a query still running after
    `timeout_s` seconds is interrupted; DuckDB may use `memory_limit` and the process twice that on top of
    what it holds when the warehouse is open. The caller states all three (the CLI's defaults are in
    `hopstudy sql --help`). A warehouse another process is writing is waited for up to `wait_s`."""
    if row_limit < 1:
        raise HopstudyError(f"sql: --limit must be at least 1, not {row_limit}")
    if not 0 < timeout_s <= _MAX_TIMEOUT_S:
        raise HopstudyError(f"sql: --timeout must be more than 0 and at most {_MAX_TIMEOUT_S:g} seconds,"
                            f" not {timeout_s:g}")
    memory_bytes = parse_memory(memory_limit)
    with Warehouse.open(path, read_only=True, wait_s=wait_s, config=_closed_config(memory_bytes)) as wh:
        _lock(wh.con, wh.path)
        statements = _check_statements(wh.con, sql)
        timed_out, done = threading.Event(), threading.Event()

        def interrupt() -> None:
            # Interrupt until the main thread is done: one interrupt between two statements would be lost.
            if done.wait(timeout_s):
                return
            timed_out.set()
            while True:
                wh.con.interrupt()
                if done.wait(0.05):
                    return

        timer = threading.Thread(target=interrupt, name="sql-time-limit", daemon=True)
        timer.start()
        try:
            with _address_space_cap(2 * memory_bytes):
                result = None
                for st in statements:
                    result = wh.con.execute(st.query)
                description = result.description or []
                rows = result.fetchmany(row_limit + 1) if description else []
        except (duckdb.Error, MemoryError) as exc:
            if timed_out.is_set():
                raise HopstudyError(
                    f"sql: stopped after {timeout_s:g} s (the time limit; --timeout to change it)") from exc
            if isinstance(exc, (duckdb.OutOfMemoryException, MemoryError)):
                raise HopstudyError(
                    f"sql: the query needs more than the {_size_text(memory_bytes)} memory limit"
                    " (aggregate or filter in SQL, select fewer rows or smaller columns, or raise --memory-limit)"
                ) from exc
            if isinstance(exc, duckdb.PermissionException):
                raise HopstudyError(f"sql: refused: {first_line(exc)} (`hopstudy sql` reads the warehouse"
                                    " and nothing else)") from exc
            raise HopstudyError(f"sql: {first_line(exc)}") from exc
        finally:
            done.set()
            timer.join()
    cut_at = row_limit if len(rows) > row_limit else None
    return QueryResult(tuple(d[0] for d in description), tuple(str(d[1]) for d in description),
                       rows[:row_limit], cut_at)
