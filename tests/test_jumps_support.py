"""Loading synthetic pot logs into the ingest's table shapes, for the jumps and review tests.

Until the ingest stage is in the tree, these helpers parse a pot log with plain Python and numpy
(skipping damaged lines the way raw-formats section 5 says) and write `raw_files`, `pot_logs`,
`pot_samples` and `pot_gaps` rows shaped as the ingest contract states. Only test warehouses get
these tables from here.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from hopstudy.store.db import Warehouse

_ROW = re.compile(rb"^(\d+),(\d+),(\d+)(?:,(\d+))?$")


@dataclass(frozen=True)
class LoadedLog:
    sha256: str
    experiment_id: str
    samples: pd.DataFrame
    gaps: pd.DataFrame
    damaged_line_nos: tuple[int, ...]
    header: dict


def parse_pot_log(path: Path) -> LoadedLog:
    data = Path(path).read_bytes()
    sha = hashlib.sha256(data).hexdigest()
    header: dict[str, str] = {}
    lines = data.split(b"\n")
    ends_with_newline = data.endswith(b"\n")
    if ends_with_newline:
        lines = lines[:-1]
    rows, line_nos, damaged = [], [], []
    for no, line in enumerate(lines, start=1):
        if line.startswith(b"#"):
            key, _, value = line[1:].decode("ascii").partition(":")
            header[key.strip()] = value.strip()
            continue
        if line.startswith(b"seq"):
            continue
        m = _ROW.match(line)
        if m is None or (no == len(lines) and not ends_with_newline):
            damaged.append(no)
            continue
        rows.append([int(g) if g is not None else 0 for g in m.groups()])
        line_nos.append(no)
    arr = np.array(rows, dtype=np.int64)
    seq, t_ms, counts, mode = arr.T
    segment = np.concatenate([[0], np.cumsum(np.diff(t_ms) < 0)])
    t_s = t_ms / 1000.0
    for k in range(1, int(segment.max()) + 1):
        first = np.flatnonzero(segment == k)[0]
        t_s[segment == k] += t_s[first - 1] + 0.001
    cpm = float(header["counts_per_m"])
    zero = int(header["zero_counts"])
    height = (counts - zero) / cpm
    experiment_id = header["experiment"]
    samples = pd.DataFrame({
        "source_sha256": sha, "experiment_id": experiment_id, "segment": segment, "seq": seq,
        "t_ms": t_ms, "t_s": t_s, "counts": counts, "height_m": height,
        "com_m": height + float(header["com_offset_m"]), "mode": mode, "line_no": line_nos,
    })
    step = (np.diff(seq) % 65536)
    same = np.diff(segment) == 0
    at = np.flatnonzero(same & (step > 1))
    lines_between = np.diff(np.asarray(line_nos)) - 1
    gaps = pd.DataFrame({
        "source_sha256": sha, "segment": segment[at], "t_before_s": t_s[at], "t_after_s": t_s[at + 1],
        "missing_packets": step[at] - 1, "damaged_lines": lines_between[at],
    })
    return LoadedLog(sha, experiment_id, samples, gaps, tuple(damaged), header)


_TABLES = """
CREATE TABLE IF NOT EXISTS raw_files (path TEXT, sha256 TEXT, kind TEXT, bytes BIGINT, lines_total BIGINT,
    lines_damaged BIGINT, ingested_at TIMESTAMPTZ DEFAULT now(), status TEXT, version INTEGER, experiment_id TEXT);
CREATE TABLE IF NOT EXISTS pot_logs (source_sha256 TEXT, path TEXT, experiment_id TEXT, started TEXT,
    rate_hz DOUBLE, counts_per_m DOUBLE, zero_counts DOUBLE, com_offset_m DOUBLE, has_mode BOOLEAN,
    n_samples BIGINT, n_segments INTEGER, n_dropped_packets BIGINT, lines_total BIGINT, lines_damaged BIGINT,
    header_lines INTEGER, status TEXT DEFAULT 'current');
CREATE TABLE IF NOT EXISTS pot_samples (source_sha256 TEXT, experiment_id TEXT, segment INTEGER, seq INTEGER,
    t_ms BIGINT, t_s DOUBLE, counts INTEGER, height_m DOUBLE, com_m DOUBLE, mode SMALLINT, line_no INTEGER);
CREATE TABLE IF NOT EXISTS pot_gaps (source_sha256 TEXT, segment INTEGER, t_before_s DOUBLE, t_after_s DOUBLE,
    missing_packets BIGINT, damaged_lines BIGINT);
"""


def has_ingest_tables(wh: Warehouse) -> bool:
    found = wh.con.execute(
        "SELECT count(*) FROM information_schema.tables WHERE table_name IN ('pot_samples', 'pot_gaps', 'pot_logs')"
    ).fetchone()[0]
    return found == 3


def load_into_warehouse(wh: Warehouse, path: Path, loaded: LoadedLog | None = None) -> LoadedLog:
    """Put one pot log into the warehouse as the ingest would; an older version of the same path
    becomes 'superseded'."""
    log = loaded or parse_pot_log(path)
    with wh.transaction() as con:
        if not has_ingest_tables(wh):
            con.execute(_TABLES)
        existing = con.execute("SELECT count(*) FROM raw_files WHERE sha256 = ?", [log.sha256]).fetchall()[0][0]
        if existing:
            return log
        con.execute("UPDATE raw_files SET status = 'superseded' WHERE path = ? AND kind = 'pot'", [str(path)]).fetchall()
        con.execute(
            "UPDATE pot_logs SET status = 'stale' WHERE path = ? AND source_sha256 <> ?", [str(path), log.sha256]
        ).fetchall()
        n_lines = len(log.samples) + len(log.damaged_line_nos)
        version = con.execute("SELECT count(*) + 1 FROM raw_files WHERE path = ?", [str(path)]).fetchall()[0][0]
        raw = pd.DataFrame([{
            "path": str(path), "sha256": log.sha256, "kind": "pot", "bytes": Path(path).stat().st_size,
            "lines_total": n_lines + 8, "lines_damaged": len(log.damaged_line_nos), "status": "current",
            "version": version, "experiment_id": log.experiment_id,
        }])
        pure = log.gaps.damaged_lines == 0
        pot = pd.DataFrame([{
            "source_sha256": log.sha256, "path": str(path), "experiment_id": log.experiment_id,
            "started": log.header.get("started"), "rate_hz": float(log.header["rate_hz"]),
            "counts_per_m": float(log.header["counts_per_m"]), "zero_counts": float(log.header["zero_counts"]),
            "com_offset_m": float(log.header["com_offset_m"]), "has_mode": True, "n_samples": len(log.samples),
            "n_segments": int(log.samples.segment.max()) + 1,
            "n_dropped_packets": int(log.gaps.missing_packets[pure].sum()), "lines_total": n_lines + 8,
            "lines_damaged": len(log.damaged_line_nos), "header_lines": 8, "status": "current",
        }])
        for table, frame in (("raw_files", raw), ("pot_logs", pot)):
            con.register("frame_df", frame)
            con.execute(f"INSERT INTO {table} BY NAME SELECT * FROM frame_df").fetchall()
            con.unregister("frame_df")
        samples = log.samples
        gaps = log.gaps
        con.register("samples_df", samples)
        con.execute("INSERT INTO pot_samples BY NAME SELECT * FROM samples_df").fetchall()
        con.unregister("samples_df")
        if len(gaps):
            con.register("gaps_df", gaps)
            con.execute("INSERT INTO pot_gaps BY NAME SELECT * FROM gaps_df").fetchall()
            con.unregister("gaps_df")
    return log
