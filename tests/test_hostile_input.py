"""Hostile and broken input: every bad file is refused with one line naming the file and the reason,
nothing hangs, nothing is half-written, and what is accepted is stored right.

A fixed corpus holds every case of the hostile-input report (malformed sheets, numbers that are not
plausible, special files, paths that leave the raw folder, bad protocols, bad ids, pot-log timelines);
each runs in process against a generated study's warehouse with the row count of every table compared
before and after, and a representative set runs through the real CLI as well (exit 1, one line, never
the catch-all `error: <ExceptionType>`, never a traceback). Hypothesis then varies numbers, sheet text,
pot-log headers and pot-log timelines. Every case runs under a timeout; FIFOs live in temporary folders.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
import resource
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import hypothesis.strategies as st
import pytest
from conftest import PROTOCOL_PATH, run_cli, stderr_after_warehouse
from hypothesis import HealthCheck, given, settings

from hopstudy.demo import run_demo
from hopstudy.errors import HopstudyError
from hopstudy.ingest import fields
from hopstudy.ingest.icharger import checksum, read_icharger
from hopstudy.ingest.logview_csv import read_logview_csv
from hopstudy.ingest.sheet import read_sheet, read_table
from hopstudy.ingest.stringpot import parse_header, read_pot_log
from hopstudy.ingest_stage import ingest_paths
from hopstudy.plan import make_plan, store_plan
from hopstudy.protocol import load_protocol
from hopstudy.sim.sweep import read_grid
from hopstudy.store.db import Warehouse
from hopstudy.synth.study import write_study

TIMEOUT_S = 30.0
CATCH_ALL = re.compile(r"^error: [A-Za-z_.]+(Error|Exception|Interrupt|Exit)\b|run with --debug for the traceback")
POT_HEADER = ("# hopstudy-stringpot 1\n# experiment: {exp}\n# rate_hz: {rate}\n# counts_per_m: {cpm}\n"
              "# zero_counts: {zero}\n# com_offset_m: {com}\nseq,t_ms,counts,mode\n")
HOSTILE_NUMBERS = ["nan", "NaN", "-nan", "inf", "-inf", "Infinity", "1e308", "-1e308", "1e999", "1_000", "1__0",
                   "2147483647", "2147483648", "-5", "0x10", "1,5", "\u0663", "12abc", "1e5e5", "--1", "+", ".",
                   "9" * 400]


# -- the study every case runs against -----------------------------------------------------------

@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """A generated full-design study (sheet, passive calibration, charger and pot logs), ingested once."""
    root = tmp_path_factory.mktemp("hostile")
    protocol = load_protocol(PROTOCOL_PATH)
    plan = make_plan(protocol, 20, 12, "auto", 3)
    truth = write_study(root / "raw", plan, protocol, seed=3, pot_duration_s=9.0, pot_jumps=1, pot_every=80,
                        charger_share=0.3)
    base = root / "base.duckdb"
    with Warehouse.open(base) as wh:
        store_plan(wh, protocol, plan)
        ingest_paths(wh, [truth.sheet_path, truth.passive_path])
    with open(truth.sheet_path, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        rows = {r["experiment_id"]: r for r in reader}
    planned = next(r for r in rows.values() if not r["charger_log"] and not r["pot_log"])
    return {"root": root, "truth": truth, "base": base, "protocol": protocol, "columns": list(reader.fieldnames),
            "row": planned | {"charged_mah": "110"}}


def table_counts(con) -> dict[str, int]:
    """Rows of every table of the warehouse."""
    names = [r[0] for r in con.execute("SELECT table_name FROM information_schema.tables"
                                       " WHERE table_type = 'BASE TABLE' ORDER BY 1").fetchall()]
    return {n: con.execute(f'SELECT count(*) FROM "{n}"').fetchone()[0] for n in names}


def guarded(fn: Callable[[], object], timeout_s: float = TIMEOUT_S):
    """fn() in a thread: its result, its exception re-raised, or a failure (not a hang) after timeout_s."""
    box: dict = {}

    def run():
        try:
            box["value"] = fn()
        except BaseException as exc:  # noqa: BLE001 -- handed to the caller, re-raised there
            box["error"] = exc

    worker = threading.Thread(target=run, daemon=True)
    worker.start()
    worker.join(timeout_s)
    if worker.is_alive():
        pytest.fail(f"hung: still running after {timeout_s:.0f} s")
    if "error" in box:
        raise box["error"]
    return box.get("value")


# -- building hostile files -----------------------------------------------------------------------

def sheet(d: Path, s: dict, name: str = "sheet.csv", rows: list[dict] | None = None, **change) -> Path:
    """A sheet in the study's columns: the given rows, or the study's planned row with `change`."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, s["columns"], lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows or [s["row"] | change])
    path = d / name
    path.write_text(buf.getvalue(), encoding="utf-8")
    return path


def sheet_text(d: Path, s: dict, body: str, name: str = "sheet.csv") -> Path:
    """A sheet whose rows are given as raw text (for quoting and field-count damage)."""
    path = d / name
    path.write_bytes((",".join(s["columns"]) + "\n" + body).encode("utf-8", "surrogateescape"))
    return path


def row_text(s: dict, **change) -> str:
    """One sheet row as raw text, fields joined by commas as given (no quoting)."""
    r = s["row"] | change
    return ",".join(str(r[c]) for c in s["columns"])


def passive(d: Path, body: str, header: str = "date,duration_min,charged_mah,charger_log") -> Path:
    path = d / "passive.csv"
    path.write_text(header + "\n" + body, encoding="utf-8")
    return path


def pot_bytes(exp: str = "D02-E03", rows: list[tuple[int, int]] | None = None, **header) -> bytes:
    values = {"exp": exp, "rate": "1000", "cpm": "6826.67", "zero": "0", "com": "-0.05"} | header
    rows = rows if rows is not None else [(i, i) for i in range(50)]
    body = "".join(f"{q % 65536},{t},{2000 + i % 40},0\n" for i, (q, t) in enumerate(rows))
    return (POT_HEADER.format(**values) + body).encode()


def pot(d: Path, name: str = "p.pot", **kw) -> Path:
    path = d / name
    path.write_bytes(pot_bytes(**kw))
    return path


def fifo(d: Path, name: str = "fifo") -> Path:
    path = d / name
    os.mkfifo(path)
    return path


def loop(d: Path, name: str = "loop") -> Path:
    path = d / name
    path.symlink_to(path.name)
    return path


def sparse(d: Path, name: str, size: int) -> Path:
    """A file of `size` bytes that takes no disk space (for the size limits)."""
    path = d / name
    with open(path, "wb") as fh:
        fh.truncate(size)
    return path


def protocol_text(**replace: str) -> str:
    text = PROTOCOL_PATH.read_text(encoding="utf-8")
    for key, value in replace.items():
        text, n = re.subn(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
        assert n == 1, key
    return text


def protocol_file(d: Path, text: str | bytes, name: str = "p.toml") -> Path:
    path = d / name
    path.write_bytes(text if isinstance(text, bytes) else text.encode("utf-8"))
    return path


def icharger_log(d: Path, capacities: list[int], name: str = "c.txt") -> Path:
    """An OpenFormat log, checksums right, one charge phase through the given capacity counts."""
    lines = []
    for i, cap in enumerate(capacities):
        body = f"$1;1;{1000 * i};1;0;250;16000;15400;{cap};250;0;3850;3850;3850;3850;0;0;".encode()
        lines.append(body + str(checksum(body)).encode())
    path = d / name
    path.write_bytes(b"\n".join(lines) + b"\n")
    return path


# -- the fixed corpus -----------------------------------------------------------------------------

@dataclass(frozen=True)
class Case:
    """A hostile input: `make(folder, study)` writes it and returns the command line; `needle` is what
    its one-line error must say (None: accepted, and `check(con, counts_before)` verifies what was stored)."""

    group: str
    name: str
    make: Callable[[Path, dict], list[str]]
    needle: str | None
    cli: bool = False
    check: Callable | None = None


def _ingest(*paths: Path | str, **opts: str) -> list[str]:
    argv = ["ingest", *map(str, paths)]
    for key, value in opts.items():
        argv += [f"--{key.replace('_', '-')}", str(value)]
    return argv


def _pot_check(exp: str, damaged: int, segments: int, reasons: set[str]) -> Callable:
    def check(con, before):
        got = con.execute("SELECT r.lines_damaged, p.n_segments FROM raw_files r JOIN pot_logs p"
                          " ON p.source_sha256 = r.sha256 WHERE p.experiment_id = ? AND r.status = 'current'",
                          [exp]).fetchall()
        assert got == [(damaged, segments)]
        found = {r[0] for r in con.execute("SELECT DISTINCT d.reason FROM damaged_lines d JOIN raw_files r"
                                           " ON r.sha256 = d.sha256 WHERE r.experiment_id = ?",
                                           [exp]).fetchall()}
        assert found == reasons
    return check


STEADY = [(i, 20_000 + i) for i in range(30)]
BACKWARDS = "t_ms not after the previous sample's, and not a reboot (seq and t_ms restarting near 0)"
# The last line of a stall sits between two lines that agree with each other: out of sequence.
BETWEEN = "seq/t_ms inconsistent with the lines around it (merged line)"

CASES = [
    # 3. sheets parsed strictly
    Case("sheet", "unbalanced quote swallows nothing",
         lambda d, s: _ingest(sheet_text(d, s, row_text(s, notes='"robot slipped') + "\n"
                                         + "".join(row_text(s, experiment_id=e) + "\n"
                                                   for e in ("D01-E03", "D01-E04", "D01-E05")))),
         r"sheet\.csv:2: unbalanced quote", cli=True),
    Case("sheet", "text after a closing quote",
         lambda d, s: _ingest(sheet_text(d, s, row_text(s, notes='"slipped" twice') + "\n")),
         r"sheet\.csv:2: text after a closing quote"),
    Case("sheet", "line break inside a quoted cell",
         lambda d, s: _ingest(sheet_text(d, s, row_text(s, notes='"two\nlines"') + "\n")),
         r"sheet\.csv:2: unbalanced quote"),
    Case("sheet", "too few fields",
         lambda d, s: _ingest(sheet_text(d, s, row_text(s).rsplit(",", 2)[0] + "\n")),
         r"sheet\.csv:2: 14 fields, the header has 16"),
    Case("sheet", "too many fields",
         lambda d, s: _ingest(sheet_text(d, s, row_text(s) + ",extra\n")), r"sheet\.csv:2: 17 fields, the header has 16"),
    Case("sheet", "grouped digits split a row", lambda d, s: _ingest(sheet_text(d, s, row_text(
        s, charged_mah="2,147,483,647") + "\n")), r"sheet\.csv:2: 19 fields, the header has 16"),
    Case("sheet", "truncated last row", lambda d, s: _ingest(sheet_text(d, s, row_text(s) + "\n" + row_text(
        s, experiment_id="D01-E03")[:40])), r"sheet\.csv:3: the last row has no line end"),
    Case("sheet", "complete last row without a line end",
         lambda d, s: _ingest(sheet_text(d, s, row_text(s))), r"sheet\.csv:2: the last row has no line end"),
    Case("sheet", "NUL byte in a row", lambda d, s: _ingest(sheet_text(d, s, row_text(s, notes="a\x00b") + "\n")),
         r"sheet\.csv:2: control character '\\x00' in the row"),
    Case("sheet", "carriage return inside a row", lambda d, s: _ingest(sheet_text(d, s, row_text(s, notes="a\rb") + "\n")),
         r"sheet\.csv:2: control character '\\r' in the row"),
    Case("sheet", "not UTF-8", lambda d, s: _ingest(sheet_text(d, s, row_text(s, notes="caf\udce9") + "\n")),
         r"sheet\.csv:2: not UTF-8 text"),
    # 2. numbers: finite and plausible, or refused naming file, line, field and value
    Case("numbers", "sheet jumps = 2^31 (was a DuckDB TransactionException)",
         lambda d, s: _ingest(sheet(d, s, jumps=str(2**31))), r"sheet\.csv:2: jumps must be at most 1000, got 2147483648",
         cli=True),
    Case("numbers", "sheet charged_mah 1e308", lambda d, s: _ingest(sheet(d, s, charged_mah="1e308")),
         r"sheet\.csv:2: charged_mah must be at most 20000 mAh, got 1e308"),
    Case("numbers", "sheet charged_mah 2,147,483,647 quoted", lambda d, s: _ingest(sheet(d, s, charged_mah="2,147,483,647")),
         r"sheet\.csv:2: charged_mah '2,147,483,647' is not a number"),
    Case("numbers", "sheet charged_mah 2147483647", lambda d, s: _ingest(sheet(d, s, charged_mah="2147483647")),
         r"sheet\.csv:2: charged_mah must be at most 20000 mAh, got 2147483647"),
    Case("numbers", "sheet charged_mah 1_000 (float() takes it)", lambda d, s: _ingest(sheet(d, s, charged_mah="1_000")),
         r"sheet\.csv:2: charged_mah '1_000' is not a number"),
    Case("numbers", "sheet duration_min nan", lambda d, s: _ingest(sheet(d, s, duration_min="nan")),
         r"sheet\.csv:2: duration_min 'nan' is not a number"),
    Case("numbers", "sheet duration_min 0", lambda d, s: _ingest(sheet(d, s, duration_min="0")),
         r"sheet\.csv:2: duration_min must be at least 0.1 min, got 0"),
    Case("numbers", "sheet starts -1", lambda d, s: _ingest(sheet(d, s, starts="-1")),
         r"sheet\.csv:2: starts must be at least 1, got -1"),
    Case("numbers", "sheet foot_radius_m inf", lambda d, s: _ingest(sheet(d, s, foot_radius_m="inf")),
         r"sheet\.csv:2: foot_radius_m 'inf' is not a number"),
    Case("numbers", "passive charged_mah 1e308 (was NaN R^2 passing the floor)",
         lambda d, s: _ingest(passive(d, "".join(f"2021-02-26,{m},{v},\n" for m, v in
                                                 ((20, 131), (30, "1e308"), (40, 240))))),
         r"passive\.csv:3: charged_mah must be at most 20000 mAh, got 1e308", cli=True),
    Case("numbers", "passive duration_min -20", lambda d, s: _ingest(passive(d, "2021-02-26,-20,131,\n")),
         r"passive\.csv:2: duration_min must be at least 0.1 min, got -20"),
    Case("numbers", "passive charged_mah NaN", lambda d, s: _ingest(passive(d, "2021-02-26,20,NaN,\n")),
         r"passive\.csv:2: charged_mah 'NaN' is not a number"),
    Case("numbers", "passive points on a line too steep to be a passive draw",
         lambda d, s: _ingest(passive(d, "2021-02-26,20,0,\n2021-02-26,20.000001,10000,\n"
                                         "2021-02-26,20.000002,20000,\n")),
         r"passive\.csv: passive-draw fit predicts \S+ mAh at 12 min, which no passive draw can be"),
    Case("numbers", "charger counter 2147483647 mAh",
         lambda d, s: _ingest(sheet(d, s, charged_mah="", charger_log=icharger_log(d, [0, 5, 2147483647]).name)),
         r"c\.txt: charged mAh must be at most 20000 mAh, got 2\.14748e\+09"),
    # 7. pot-log header values and experiment ids
    Case("pot header", "counts_per_m negative", lambda d, s: _ingest(pot(d, cpm="-6826.67")),
         r"p\.pot:4: header counts_per_m must be at least 100 counts/m, got -6826.67"),
    Case("pot header", "counts_per_m vanishing", lambda d, s: _ingest(pot(d, cpm="1e-300")),
         r"p\.pot:4: header counts_per_m must be at least 100 counts/m"),
    Case("pot header", "counts_per_m nan", lambda d, s: _ingest(pot(d, cpm="nan")),
         r"p\.pot:4: header counts_per_m 'nan' is not a number"),
    Case("pot header", "rate_hz 0", lambda d, s: _ingest(pot(d, rate="0")),
         r"p\.pot:3: header rate_hz must be at least 1 Hz, got 0"),
    Case("pot header", "rate_hz 1e9", lambda d, s: _ingest(pot(d, rate="1e9")), r"p\.pot:3: header rate_hz must be at most"),
    Case("pot header", "zero_counts 1e308", lambda d, s: _ingest(pot(d, zero="1e308")),
         r"p\.pot:5: header zero_counts must be at most 65536 counts"),
    Case("pot header", "com_offset_m 500", lambda d, s: _ingest(pot(d, com="500")),
         r"p\.pot:6: header com_offset_m must be at most 3 m, got 500"),
    Case("ids", "pot header experiment with a slash", lambda d, s: _ingest(pot(d, exp="D01-E01/7")),
         r"p\.pot:2: experiment id 'D01-E01/7' is not a valid id"),
    Case("ids", "sheet experiment id with a slash", lambda d, s: _ingest(sheet(d, s, experiment_id="D01/E01")),
         r"sheet\.csv:2: experiment id 'D01/E01' is not a valid id"),
    Case("ids", "sheet experiment id ../x", lambda d, s: _ingest(sheet(d, s, experiment_id="../x")),
         r"sheet\.csv:2: experiment id '\.\./x' is not a valid id"),
    Case("ids", "sheet experiment id of 65 characters", lambda d, s: _ingest(sheet(d, s, experiment_id="D" * 65)),
         r"sheet\.csv:2: experiment id 'D{65}' is not a valid id"),
    Case("ids", "--experiment with a slash", lambda d, s: _ingest(pot(d, exp=""), experiment="a/b"),
         r"--experiment: experiment id 'a/b' is not a valid id"),
    # 4. files, not devices; paths inside the raw folder
    Case("files", "FIFO given to ingest", lambda d, s: _ingest(fifo(d)), r"fifo: is a FIFO \(named pipe\)", cli=True),
    Case("files", "FIFO forced as a pot log", lambda d, s: _ingest(fifo(d), kind="pot"), r"fifo: is a FIFO"),
    Case("files", "/dev/zero forced as a pot log", lambda d, s: _ingest("/dev/zero", kind="pot"),
         r"/dev/zero: is a character device", cli=True),
    Case("files", "/dev/urandom given to ingest", lambda d, s: _ingest("/dev/urandom"), r"/dev/urandom: is a character"),
    Case("files", "symlink loop given to ingest", lambda d, s: _ingest(loop(d)),
         r"loop: cannot read: symlink loop", cli=True),
    Case("files", "missing file", lambda d, s: _ingest(d / "nowhere.csv"), r"nowhere\.csv: cannot read: No such file"),
    Case("files", "FIFO named as a sheet's pot log", lambda d, s: _ingest(sheet(d, s, pot_log=fifo(d, "p.pot").name)),
         r"p\.pot: is a FIFO"),
    Case("files", "FIFO named as a sheet's charger log",
         lambda d, s: _ingest(sheet(d, s, charged_mah="", charger_log=fifo(d, "c.txt").name)), r"c\.txt: is a FIFO"),
    Case("files", "FIFO named in a passive calibration",
         lambda d, s: _ingest(passive(d, f"2021-02-26,20,,{fifo(d, 'c.txt').name}\n")), r"c\.txt: is a FIFO"),
    Case("files", "folder named as a charger log",
         lambda d, s: (d / "logs").mkdir() or _ingest(sheet(d, s, charged_mah="", charger_log="logs")),
         r"logs: is a directory"),
    Case("files", "symlink loop named as a charger log",
         lambda d, s: _ingest(sheet(d, s, charged_mah="", charger_log=loop(d).name)), r"loop: cannot read: symlink loop"),
    Case("files", "pot log over the size limit (sparse)", lambda d, s: _ingest(sheet(
        d, s, pot_log=sparse(d, "big.pot", 201 << 20).name)), r"big\.pot: 210,763,776 bytes is more than a pot file"),
    Case("files", "sheet over the size limit (sparse)", lambda d, s: _ingest(sparse(d, "big.csv", 17 << 20), kind="sheet"),
         r"big\.csv: 17,825,792 bytes is more than a sheet file"),
    Case("files", "charger_log=/dev/zero leaves the raw folder",
         lambda d, s: _ingest(sheet(d, s, charged_mah="", charger_log="/dev/zero")),
         r"sheet\.csv:2: charger_log '/dev/zero' is /dev/zero, outside the raw folder"),
    Case("files", "pot_log=/dev/zero leaves the raw folder", lambda d, s: _ingest(sheet(d, s, pot_log="/dev/zero")),
         r"sheet\.csv:2: pot_log '/dev/zero' is /dev/zero, outside the raw folder"),
    Case("files", "charger_log=../../../etc/passwd", lambda d, s: _ingest(sheet(
        d, s, charged_mah="", charger_log="../../../../../../../../etc/passwd")),
         r"sheet\.csv:2: charger_log '(\.\./)+etc/passwd' is /etc/passwd, outside the raw folder", cli=True),
    Case("files", "charger_log=/etc/passwd", lambda d, s: _ingest(sheet(d, s, charged_mah="", charger_log="/etc/passwd")),
         r"charger_log '/etc/passwd' is /etc/passwd, outside the raw folder"),
    Case("files", "link inside the raw folder to /etc/passwd",
         lambda d, s: (d / "c.txt").symlink_to("/etc/passwd") or _ingest(sheet(d, s, charged_mah="", charger_log="c.txt")),
         r"charger_log 'c\.txt' is /etc/passwd, outside the raw folder"),
    Case("files", "passive charger_log outside the raw folder",
         lambda d, s: _ingest(passive(d, "2021-02-26,20,,/etc/hostname\n")),
         r"passive\.csv:2: charger_log '/etc/hostname' is /etc/hostname, outside the raw folder"),
    Case("files", "--raw-root that is a FIFO", lambda d, s: _ingest(sheet(d, s), raw_root=fifo(d)),
         r"--raw-root .*fifo: not a folder"),
    Case("files", "demo folder that is a symlink loop (was RuntimeError)",
         lambda d, s: ["demo", "--small", "--dir", str(loop(d))], r"loop: cannot use as the demo's folder: symlink loop"),
    Case("files", "demo warehouse that is a symlink loop",
         lambda d, s: ["demo", "--small", "--dir", str(d), "--warehouse", str(loop(d))],
         r"loop: cannot use as the demo's warehouse: symlink loop"),
    Case("files", "grid CSV that is a FIFO", lambda d, s: ["sweep", str(fifo(d, "grid.csv")), "--no-store"],
         r"grid\.csv: is a FIFO"),
    # 6. protocols: every error names the file
    Case("protocol", "FIFO", lambda d, s: ["protocol", "check", str(fifo(d, "p.toml"))], r"p\.toml: is a FIFO"),
    Case("protocol", "FIFO given to plan", lambda d, s: ["plan", str(fifo(d, "p.toml")), "--days", "1", "--per-day", "1"],
         r"p\.toml: is a FIFO"),
    Case("protocol", "/dev/zero", lambda d, s: ["protocol", "check", "/dev/zero"], r"/dev/zero: is a character device"),
    Case("protocol", "a folder", lambda d, s: ["protocol", "check", str(d)], r": is a directory"),
    Case("protocol", "symlink loop", lambda d, s: ["protocol", "check", str(loop(d))], r"loop: cannot read: symlink loop"),
    Case("protocol", "not UTF-8 (was UnicodeDecodeError)",
         lambda d, s: ["protocol", "check", str(protocol_file(d, protocol_text().encode().replace(b"LiPo", b"Li\xffPo")))],
         r"p\.toml:\d+: protocol is not UTF-8 text"),
    Case("protocol", "deeply nested arrays (was RecursionError)",
         lambda d, s: ["protocol", "check", str(protocol_file(d, "x = " + "[" * 20000 + "]" * 20000 + "\n"))],
         r"p\.toml: not a protocol: tables or arrays nested too deeply", cli=True),
    Case("protocol", "deeply nested inline tables",
         lambda d, s: ["protocol", "check", str(protocol_file(d, "x = " + "{a = " * 20000 + "1" + "}" * 20000 + "\n"))],
         r"p\.toml: not a protocol: tables or arrays nested too deeply"),
    Case("protocol", "over the size limit (sparse)", lambda d, s: ["protocol", "check", str(sparse(d, "p.toml", 2 << 20))],
         r"p\.toml: 2,097,152 bytes is more than a protocol file"),
    Case("protocol", "5,000 AD gains (took 51 s)", lambda d, s: ["protocol", "check", str(protocol_file(
        d, protocol_text(ad_gains="[" + ", ".join(str(g) for g in range(1, 5001)) + "]")))],
         r"p\.toml: field factors\.ad_gains: 5000 levels; a factor may have at most 100"),
    Case("protocol", "1,010 conditions", lambda d, s: ["protocol", "check", str(protocol_file(
        d, protocol_text(ad_gains="[" + ", ".join(str(g) for g in range(1, 101)) + "]",
                         extension_gains="[400, 300, 200, 100, 50]")))],
         r"p\.toml: field factors: the design has 1010 conditions; at most 1000"),
    Case("protocol", "nan duration", lambda d, s: ["protocol", "check", str(protocol_file(
        d, protocol_text(duration_min="nan")))], r"p\.toml: field experiment\.duration_min: "),
    # 7. pot-log timelines: backwards or constant time is damage, a real reboot is a segment
    Case("timeline", "constant t_ms for 1,000 lines", lambda d, s: _ingest(pot(
        d, exp="D02-E03", rows=STEADY + [(30 + k, 20_029) for k in range(1000)] + [(1030 + k, 21_030 + k)
                                                                                 for k in range(30)])),
         None, check=_pot_check("D02-E03", 1000, 1, {BACKWARDS, BETWEEN})),
    Case("timeline", "t_ms running backwards", lambda d, s: _ingest(pot(
        d, exp="D02-E04", rows=STEADY + [(30 + k, 20_029 - k) for k in range(1, 500)])),
         None, check=_pot_check("D02-E04", 499, 1, {BACKWARDS})),
    Case("timeline", "t_ms jumping back 5 s, then on", lambda d, s: _ingest(pot(
        d, exp="D02-E05", rows=STEADY + [(30 + k, 15_030 + k) for k in range(200)] + [(230 + k, 20_230 + k)
                                                                                     for k in range(30)])),
         None, check=_pot_check("D02-E05", 200, 1, {BACKWARDS, BETWEEN})),
    Case("timeline", "real reboot: seq and t_ms restart near 0", lambda d, s: _ingest(pot(
        d, exp="D02-E06", rows=STEADY + [(k, 350 + k) for k in range(30)])),
         None, check=_pot_check("D02-E06", 0, 2, set())),
    Case("timeline", "folder holding only a FIFO: skipped with a warning", lambda d, s: fifo(d) and _ingest(d), None,
         cli=True, check=lambda con, before: table_counts(con) == before or pytest.fail("the warehouse changed")),
]


def _run_in_process(wh: Warehouse, argv: list[str]):
    """The library call behind a CLI line of the corpus."""
    if argv[:2] == ["protocol", "check"]:
        return load_protocol(argv[2]).conditions()
    if argv[0] == "plan":
        return load_protocol(argv[1])
    if argv[0] == "sweep":
        return read_grid(argv[1])
    if argv[0] == "demo":
        opts = dict(zip(argv[2::2], argv[3::2]))
        return run_demo(opts["--dir"], opts.get("--warehouse"), size="small", progress=False)
    assert argv[0] == "ingest"
    paths, opts, i = [], {}, 1
    while i < len(argv):
        if argv[i].startswith("--"):
            opts[argv[i][2:].replace("-", "_")] = argv[i + 1]
            i += 2
        else:
            paths.append(Path(argv[i]))
            i += 1
    return ingest_paths(wh, paths, kind=opts.get("kind"), experiment_id=opts.get("experiment"),
                        raw_root=opts.get("raw_root"))


@pytest.fixture(scope="module")
def hostile_wh(study):
    """A copy of the study's warehouse, open for the in-process corpus."""
    db = study["root"] / "in-process.duckdb"
    shutil.copy(study["base"], db)
    with Warehouse.open(db) as wh:
        yield wh


def _case_dir(study: dict, case: Case, where: str) -> Path:
    d = study["root"] / where / f"{CASES.index(case):03d}-{re.sub(r'[^a-z0-9]+', '-', case.name.lower()).strip('-')}"
    d.mkdir(parents=True)
    return d


@pytest.mark.parametrize("case", CASES, ids=[f"{c.group}: {c.name}" for c in CASES])
def test_corpus_in_process_refused_in_one_line_and_nothing_written(case, study, hostile_wh):
    d = _case_dir(study, case, "in-process")
    argv = case.make(d, study)
    before = table_counts(hostile_wh.con)
    if case.needle is None:
        guarded(lambda: _run_in_process(hostile_wh, argv))
        case.check(hostile_wh.con, before)
        return
    with pytest.raises(HopstudyError) as err:
        guarded(lambda: _run_in_process(hostile_wh, argv))
    lines = str(err.value).splitlines()
    assert re.search(case.needle, lines[0]) and _one_line_per_bad_row(case, lines), lines
    assert table_counts(hostile_wh.con) == before


def _one_line_per_bad_row(case: Case, lines: list[str]) -> bool:
    """One line per error: a single one, or (a sheet listing every bad row) each naming the sheet and
    its own line, in line order."""
    if len(lines) == 1:
        return True
    at = [re.match(r".*sheet\.csv:(\d+): ", line) for line in lines]
    return case.group == "sheet" and all(at) and [int(m.group(1)) for m in at] == sorted(
        {int(m.group(1)) for m in at})


CLI_CASES = [c for c in CASES if c.cli]


@pytest.fixture(scope="module")
def cli_wh(study):
    db = study["root"] / "cli.duckdb"
    shutil.copy(study["base"], db)
    return db


def _counts_of(db: Path) -> dict[str, int]:
    with Warehouse.open(db, read_only=True) as wh:
        return table_counts(wh.con)


@pytest.mark.parametrize("case", CLI_CASES, ids=[f"{c.group}: {c.name}" for c in CLI_CASES])
def test_corpus_through_the_cli_exit_1_one_line_no_catch_all(case, study, cli_wh):
    d = _case_dir(study, case, "cli")
    argv = case.make(d, study)
    before = _counts_of(cli_wh)
    extra = ["--warehouse", str(cli_wh)] if argv[0] in ("ingest", "plan", "sweep") else []
    res = run_cli(*argv, *extra, cwd=d, timeout=TIMEOUT_S * 2)
    assert "Traceback" not in res.stderr and not CATCH_ALL.search(res.stderr), res.stderr
    if case.needle is None:
        assert res.returncode == 0, res.stderr
        with Warehouse.open(cli_wh, read_only=True) as wh:
            case.check(wh.con, before)
        return
    lines = stderr_after_warehouse(res)
    assert res.returncode == 1 and all(line.startswith("error: ") for line in lines), res.stderr
    assert _one_line_per_bad_row(case, [line.removeprefix("error: ") for line in lines]), res.stderr
    assert re.search(case.needle, lines[0]), lines[0]
    assert _counts_of(cli_wh) == before


def test_5000_ad_gains_are_refused_at_once_and_the_largest_design_checks_in_seconds(tmp_path):
    text = protocol_text(ad_gains="[" + ", ".join(str(g) for g in range(1, 5001)) + "]")
    t0 = time.perf_counter()
    with pytest.raises(HopstudyError, match="5000 levels; a factor may have at most 100"):
        load_protocol(protocol_file(tmp_path, text))
    assert time.perf_counter() - t0 < 5
    largest = protocol_text(ad_gains="[" + ", ".join(str(g) for g in range(1, 100)) + "]",
                            extension_gains="[400, 300, 250, 200, 150]")
    t0 = time.perf_counter()
    conditions = load_protocol(protocol_file(tmp_path, largest, "largest.toml")).conditions()
    assert len(conditions) == 1000 and time.perf_counter() - t0 < 5
    assert len({c.condition_id for c in conditions}) == 1000


def test_disk_full_during_ingest_is_one_line_naming_the_file_and_nothing_is_written(study, tmp_path):
    """The warehouse cannot grow (RLIMIT_FSIZE, as a full disk): the ingest fails naming the pot log."""
    db = tmp_path / "full.duckdb"
    shutil.copy(study["base"], db)
    log = tmp_path / "long.pot"
    log.write_bytes(pot_bytes("D02-E07", rows=[(i, i) for i in range(400_000)]))  # its WAL alone outgrows the cap
    before = _counts_of(db)
    cap = os.path.getsize(db) + (64 << 10)

    def limited():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (cap, cap))

    res = subprocess.run([sys.executable, "-m", "hopstudy", "ingest", str(log), "--warehouse", str(db)],
                         capture_output=True, text=True, timeout=TIMEOUT_S * 2, preexec_fn=limited, check=False)
    lines = stderr_after_warehouse(res)
    assert res.returncode == 1 and len(lines) == 1 and not CATCH_ALL.search(res.stderr), res.stderr
    assert lines[0].startswith(f"error: {log.resolve()}: not stored: {db}: nothing written: "), lines[0]
    assert _counts_of(db) == before


def test_a_named_log_swapped_for_a_fifo_is_refused_when_the_sheet_is_ingested_again(study, tmp_path):
    """Re-ingesting a sheet re-hashes the logs it names: one replaced by a FIFO is refused, never opened."""
    db = tmp_path / "relink.duckdb"
    shutil.copy(study["base"], db)
    exp = study["row"]["experiment_id"]
    log = pot(tmp_path, exp=exp, rows=STEADY)
    path = sheet(tmp_path, study, pot_log=log.name)
    with Warehouse.open(db) as wh:
        ingest_paths(wh, [path])
        log.unlink()
        os.mkfifo(log)
        before = table_counts(wh.con)
        with pytest.raises(HopstudyError) as err:
            guarded(lambda: ingest_paths(wh, [path]))
        assert str(err.value) == f"{log.resolve()}: is a FIFO (named pipe), not a regular file; refusing to read it"
        assert table_counts(wh.con) == before


# -- hypothesis: numbers, sheet text, pot-log headers and timelines -------------------------------

FUZZ = settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
numerals = st.one_of(
    st.sampled_from(HOSTILE_NUMBERS),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-10**12, 10**12).map(str),
    st.text(alphabet="0123456789.eE+-_, xn", min_size=1, max_size=10),
)
SHEET_NUMBERS = {"charged_mah": fields.CHARGED_MAH, "duration_min": fields.DURATION_MIN,
                 "foot_radius_m": fields.FOOT_RADIUS_M}
SHEET_WHOLE = {"starts": fields.STARTS, "jumps": fields.JUMPS}


def _plain_value(text: str, whole: bool) -> float | None:
    """What a plain numeral is worth, by Python's own parsers, or None (letters, `_`, `,`, ...)."""
    t = text.strip()
    if not t or set(t) - set("0123456789+-" if whole else "0123456789.+-eE"):
        return None
    try:
        return int(t) if whole else float(t)
    except ValueError:
        return None


def _one_row_sheet(column: str, value: str) -> bytes:
    cols = ["experiment_id", "date", "starts", "jumps", "duration_min", "charged_mah", "foot_radius_m"]
    row = {"experiment_id": "D01-E01", "date": "2021-03-01", "starts": "1", "jumps": "25", "duration_min": "12",
           "charged_mah": "110", "foot_radius_m": "0.051"} | {column: value}
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerows([cols, [row[c] for c in cols]])
    return buf.getvalue().encode()


@FUZZ
@given(column=st.sampled_from(sorted(SHEET_NUMBERS | SHEET_WHOLE)), text=numerals.filter(str.strip))
def test_a_sheet_number_is_finite_and_plausible_or_refused_naming_line_field_and_value(column, text):
    whole = column in SHEET_WHOLE
    rng = (SHEET_WHOLE | SHEET_NUMBERS)[column]
    expected = _plain_value(text, whole)
    ok = expected is not None and rng.holds(expected)  # holds() is False for NaN and infinities
    try:
        frame, _ = read_sheet(_one_row_sheet(column, text), "s.csv")
    except HopstudyError as exc:
        assert not ok, (text, str(exc))
        assert str(exc).startswith(f"s.csv:2: {column} ") and "\n" not in str(exc)
        return
    assert ok, text
    got = frame[{"charged_mah": "sheet_charged_mah", "foot_radius_m": "sheet_foot_radius_m"}.get(column, column)][0]
    assert got == expected and math.isfinite(got)


@FUZZ
@given(key=st.sampled_from(["rate_hz", "counts_per_m", "zero_counts", "com_offset_m"]), text=numerals)
def test_a_pot_header_value_is_plausible_or_refused_naming_its_line(key, text):
    lines = {"rate_hz": 3, "counts_per_m": 4, "zero_counts": 5, "com_offset_m": 6}
    short = {"rate_hz": "rate", "counts_per_m": "cpm", "zero_counts": "zero", "com_offset_m": "com"}
    expected = _plain_value(text.replace("\n", ""), False)
    rng = {"rate_hz": fields.RATE_HZ, "counts_per_m": fields.COUNTS_PER_M, "zero_counts": fields.ZERO_COUNTS,
           "com_offset_m": fields.COM_OFFSET_M}[key]
    ok = expected is not None and rng.holds(expected)
    try:
        header = parse_header(pot_bytes(**{short[key]: text}), "x.pot")
    except HopstudyError as exc:
        assert not ok, (text, str(exc))
        assert str(exc).startswith(f"x.pot:{lines[key]}: header ")
        return
    assert ok and getattr(header, key) == expected


cells = st.text(alphabet='ab ,"\r\x00', max_size=6)


@FUZZ
@given(rows=st.lists(st.lists(cells, min_size=1, max_size=5), max_size=8), ended=st.booleans())
def test_sheet_rows_are_one_line_each_or_the_error_names_a_line(rows, ended):
    """Nothing is swallowed: every non-blank line after the header is one row with that line number
    (quotes, commas, CRs and NULs anywhere), or the error names a line of the file."""
    lines = ["a,b,c"] + [",".join(r) for r in rows]
    text = "\n".join(lines) + ("\n" if ended else "")
    try:
        table = read_table(text.encode(), "t.csv")
    except HopstudyError as exc:
        m = re.match(r"t\.csv:(\d+): ", str(exc))
        assert m and 1 <= int(m.group(1)) <= len(lines), str(exc)
        return
    numbered = [(i, line) for i, line in enumerate(lines, start=1) if i > 1 and line.strip()]
    assert [line_no for line_no, _ in table.rows] == [
        i for i, line in numbered if any(v.strip() for v in next(csv.reader([line.removesuffix("\r")])))]
    for line_no, values in table.rows:
        assert list(values.values()) == [v.strip() for v in next(csv.reader([lines[line_no - 1].removesuffix("\r")]))]
    if not ended and numbered and numbered[-1][0] == len(lines):
        pytest.fail("a last row with no line end was read")


@st.composite
def timelines(draw):
    """A pot-log timeline of clean runs with stalls (constant t_ms), backward jumps that stay far from 0,
    and real reboots (seq and t_ms restart near 0); the damaged lines and the reboots it holds."""
    seq, t = draw(st.integers(0, 65535)), draw(st.integers(20_000, 10**7))
    rows, damaged, reboots = [], set(), 0
    for _ in range(draw(st.integers(3, 20))):
        rows += [(seq + k, t + k) for k in range(3)]
        seq, t = seq + 2, t + 2  # the last row written
        kind = draw(st.sampled_from(["gap", "stall", "back", "reboot"]))
        n = draw(st.integers(2, 12))  # a one-line stall is ambiguous within the seq/t_ms tolerance
        if kind == "stall":
            damaged |= set(range(len(rows), len(rows) + n))
            rows += [(seq + k, t) for k in range(1, n + 1)]
        elif kind == "back" and t > 10_001 + n + 3:
            back = draw(st.integers(n + 3, t - 10_001))  # every line before the last good one, none near 0
            damaged |= set(range(len(rows), len(rows) + n))
            rows += [(seq + k, t - back + k) for k in range(1, n + 1)]
        elif kind == "reboot" and t > 0:
            seq, t = 0, draw(st.integers(0, min(2000, t - 1)))
            reboots += 1
            continue
        seq, t = seq + n + 1, t + n + 1  # the timeline goes on (n packets later for a gap)
    rows += [(seq + k, t + k) for k in range(3)]
    return rows, damaged, reboots


@FUZZ
@given(timeline=timelines())
def test_constant_or_backward_time_is_damage_and_only_a_restart_near_zero_is_a_reboot(timeline):
    rows, damaged, reboots = timeline
    log = read_pot_log(pot_bytes(rows=rows), "x.pot")
    first_body_line = 8
    assert set((log.damaged_line_no - first_body_line).tolist()) == damaged
    assert log.n_segments == 1 + reboots and log.n_samples == len(rows) - len(damaged)
    assert (log.t_s[1:] > log.t_s[:-1]).all()


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(values=st.fixed_dictionaries({c: st.one_of(st.just(v), numerals) for c, v in
                                     (("charged_mah", "110"), ("duration_min", "12"), ("jumps", "25"))}))
def test_ingest_stores_finite_energies_or_refuses_and_writes_nothing(values, study, hostile_wh):
    """Through the whole ingest stage: a row is refused with nothing written, or stored with a finite
    energy (never inf or NaN) computed from the values as written."""
    d = study["root"] / "fuzz-ingest"
    d.mkdir(exist_ok=True)
    path = sheet(d, study, name=f"s{len(list(d.iterdir()))}.csv", **values)
    before = table_counts(hostile_wh.con)
    try:
        guarded(lambda: ingest_paths(hostile_wh, [path]))
    except HopstudyError as exc:
        assert str(exc).startswith(f"{path.resolve()}:2: ") and table_counts(hostile_wh.con) == before
        return
    got = hostile_wh.con.execute(
        "SELECT e.charged_mah, e.duration_min, e.jumps, e.joules_per_jump, e.status FROM experiments e"
        " JOIN raw_files r ON r.sha256 = e.source_sha256 WHERE r.path = ?", [str(path.resolve())]).fetchall()
    if not got:  # the same run as one already stored: skipped with a warning, nothing written
        assert table_counts(hostile_wh.con)["experiments_raw"] == before["experiments_raw"]
        return
    (charged, duration, jumps, joules, status), = got
    assert (charged, duration, jumps) == (float(values["charged_mah"]), float(values["duration_min"]),
                                          int(values["jumps"]))
    assert joules is None or math.isfinite(joules)
    assert (status == "ok") == (joules is not None)


def test_charger_numbers_out_of_range_are_damaged_lines_not_charges(tmp_path):
    """LogView rows with 1e308 or 1_000 are damaged lines (counted), never the charge; an iCharger
    counter of 2^31 - 1 is refused as an experiment's charge."""
    data = ("Zeit [s];Spannung [V];Strom [A];Ladung [mAh]\r\n0;15,0;2,5;0\r\n1;15,1;2,5;10\r\n"
            "2;15,2;2,5;1e308\r\n3;15,2;2,5;1_000\r\n").encode("latin-1")
    log = read_logview_csv(data, "l.csv")
    assert log.charged_mah == 10 and [d[:2] for d in log.damaged] == [(4, "a value out of range"),
                                                                        (5, "a field that is not a number")]
    big = read_icharger(icharger_log(tmp_path, [0, 5, 2**31 - 1]).read_bytes(), "c.txt")
    with pytest.raises(HopstudyError, match=r"^c\.txt: charged mAh must be at most 20000 mAh"):
        big.charge_for_experiment("c.txt")
