"""Helpers for the jumps, review and pot-log generator tests.

`parse_pot_log` reads a pot log independently of the ingest stage (plain Python and numpy,
skipping damaged lines the way raw-formats section 5 says) into the `pot_samples` / `pot_gaps`
shapes, so the generator and the segmentation are checked without the ingest's code;
`load_into_warehouse` puts a log into a warehouse through the real ingest.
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


def load_into_warehouse(wh: Warehouse, path: Path) -> str:
    """Ingest one pot log with the real ingest stage; returns the outcome ('ingested', 'unchanged',
    'new_version')."""
    from hopstudy.ingest_stage import ingest_paths

    report = ingest_paths(wh, [Path(path)], kind="pot")
    return report.files[0].outcome
