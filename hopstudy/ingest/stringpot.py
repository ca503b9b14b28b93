"""String-potentiometer serial log reader (raw-formats section 5).

A clean body is read by numpy alone; any other goes through compiled kernels (numba, imported only
then), never a Python loop per line: a 720,000-line log parses in tens of milliseconds. Every body line ends up either as a sample or as a damaged
line with its line number and reason; time comes from the board's `t_ms`, never from line numbers.
"""

from __future__ import annotations

import sys
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import cached_property, partial

import numpy as np

from hopstudy.errors import HopstudyError
from hopstudy.ingest.fields import (
    COM_OFFSET_M,
    COUNTS_MAX,
    COUNTS_PER_M,
    MODE_MAX,
    RATE_HZ,
    REBOOT_NEAR_ZERO_S,
    SEQ_MAX,
    T_MS_MAX,
    ZERO_COUNTS,
    number,
)
from hopstudy.ingest.fields import experiment_id as checked_experiment_id

MAGIC = "# hopstudy-stringpot"
_KERNELS = "hopstudy.ingest.potscan_kernel"

OK = 0
NOT_ASCII = 1
FIELD_COUNT = 2
NOT_A_NUMBER = 3
OUT_OF_RANGE = 4
OUT_OF_SEQUENCE = 5
TRUNCATED = 6
EMPTY = 7
STRAY_HEADER = 8
TIME_BACKWARDS = 9

REASONS = {
    NOT_ASCII: "bytes that are not ASCII",
    FIELD_COUNT: "wrong number of fields (merged or truncated line)",
    NOT_A_NUMBER: "a field that is not a number",
    OUT_OF_RANGE: "a value out of range (seq 16 bit, t_ms 32 bit, counts 12 bit, mode 0-2)",
    OUT_OF_SEQUENCE: "seq/t_ms inconsistent with the lines around it (merged line)",
    TRUNCATED: "truncated last line (no line end)",
    EMPTY: "empty line",
    STRAY_HEADER: "header line among the samples",
    TIME_BACKWARDS: "t_ms not after the previous sample's, and not a reboot (seq and t_ms restarting near 0)",
}

REBOOT_STEP_S = 0.001
_REQUIRED = {"rate_hz": RATE_HZ, "counts_per_m": COUNTS_PER_M, "zero_counts": ZERO_COUNTS, "com_offset_m": COM_OFFSET_M}


@dataclass(frozen=True)
class PotHeader:
    version: str
    experiment_id: str | None
    started: str | None
    rate_hz: float
    counts_per_m: float
    zero_counts: float
    com_offset_m: float
    has_mode: bool
    header_lines: int
    body_offset: int


@dataclass(frozen=True)
class PotLog:
    """A parsed pot log: per-sample arrays (numpy), damaged lines and gaps."""

    header: PotHeader
    lines_total: int
    segment: np.ndarray
    seq: np.ndarray
    t_ms: np.ndarray
    counts: np.ndarray
    mode: np.ndarray | None
    line_no: np.ndarray
    segment_offset_s: np.ndarray
    damaged_line_no: np.ndarray
    damaged_reason: np.ndarray
    damaged_excerpt: list[str]
    gap_segment: np.ndarray
    gap_t_before_s: np.ndarray
    gap_t_after_s: np.ndarray
    gap_missing_packets: np.ndarray
    gap_damaged_lines: np.ndarray

    @cached_property
    def t_s(self) -> np.ndarray:
        """Monotonic seconds: `t_ms / 1000` plus the segment's offset."""
        return self.t_ms / 1000.0 + self.segment_offset_s[self.segment]

    @cached_property
    def height_m(self) -> np.ndarray:
        """Height of the robot's top: `(counts - zero_counts) / counts_per_m`."""
        return (self.counts - self.header.zero_counts) / self.header.counts_per_m

    @cached_property
    def com_m(self) -> np.ndarray:
        return self.height_m + self.header.com_offset_m

    @property
    def n_samples(self) -> int:
        return int(self.seq.size)

    @property
    def n_segments(self) -> int:
        return int(self.segment[-1]) + 1 if self.segment.size else 0

    @property
    def lines_damaged(self) -> int:
        return int(self.damaged_line_no.size)

    @property
    def n_dropped_packets(self) -> int:
        """Packets lost over the serial link: seq jumps with no damaged line inside them."""
        pure = self.gap_damaged_lines == 0
        return int(self.gap_missing_packets[pure].sum())

    def reason_text(self, code: int) -> str:
        return REASONS[int(code)]


def parse_header(data: bytes, path: object = "<pot log>", experiment_id: str | None = None) -> PotHeader:
    """Read the `#` header and the column line; errors name the file and line."""
    pos = 0
    line_no = 0
    fields: dict[str, tuple[int, str]] = {}
    version = None
    while True:
        end = data.find(b"\n", pos)
        if end < 0:
            raise HopstudyError(f"{path}:{line_no + 1}: pot log ends before its column line (seq,t_ms,counts[,mode])")
        raw = data[pos:end]
        line_no += 1
        pos = end + 1
        try:
            text = raw.decode("ascii").strip()
        except UnicodeDecodeError:
            raise HopstudyError(f"{path}:{line_no}: header line has bytes that are not ASCII") from None
        if line_no == 1:
            if not text.startswith(MAGIC):
                raise HopstudyError(f"{path}:1: not a string-pot log (first line must start with {MAGIC!r})")
            version = text[len(MAGIC):].strip() or "1"
            if version != "1":
                raise HopstudyError(f"{path}:1: unsupported string-pot log version {version!r}")
            continue
        if text.startswith("#"):
            key, sep, value = text[1:].partition(":")
            if sep:
                fields[key.strip()] = (line_no, value.strip())
            continue
        columns = [c.strip() for c in text.split(",")]
        if columns == ["seq", "t_ms", "counts", "mode"]:
            has_mode = True
        elif columns == ["seq", "t_ms", "counts"]:
            has_mode = False
        else:
            raise HopstudyError(
                f"{path}:{line_no}: expected the column line 'seq,t_ms,counts,mode' (mode optional), got {text[:60]!r}"
            )
        break
    for key in _REQUIRED:
        if key not in fields:
            raise HopstudyError(f"{path}: header has no '# {key}:' line")
    values = {key: number(fields[key][1], rng, f"header {key}", path, fields[key][0]) for key, rng in _REQUIRED.items()}
    file_exp = fields.get("experiment", (0, ""))[1] or None
    if file_exp:
        checked_experiment_id(file_exp, path, fields["experiment"][0])
    if experiment_id and file_exp and experiment_id != file_exp:
        raise HopstudyError(
            f"{path}:{fields['experiment'][0]}: log is for experiment {file_exp}, not {experiment_id}"
        )
    return PotHeader(
        version=version or "1",
        experiment_id=experiment_id or file_exp,
        started=fields.get("started", (0, ""))[1] or None,
        rate_hz=values["rate_hz"],
        counts_per_m=values["counts_per_m"],
        zero_counts=values["zero_counts"],
        com_offset_m=values["com_offset_m"],
        has_mode=has_mode,
        header_lines=line_no,
        body_offset=pos,
    )


def _segment_offsets(t_ms: np.ndarray, segment: np.ndarray) -> np.ndarray:
    """Offset per segment: 0, then (previous segment's last `t_s` + 1 ms) after each reboot."""
    n_seg = int(segment[-1]) + 1 if segment.size else 1
    offsets = np.zeros(n_seg)
    if n_seg > 1:
        cuts = np.flatnonzero(np.diff(segment)) + 1
        for k, first in enumerate(cuts, start=1):
            offsets[k] = (t_ms[first - 1] / 1000.0 + offsets[k - 1]) + REBOOT_STEP_S
    return offsets


def read_pot_log(data: bytes, path: object = "<pot log>", experiment_id: str | None = None) -> PotLog:
    """Parse a whole pot log from its bytes.

    A clean body (every line well formed, every sample consistent with the one before it: the common
    case) is read by numpy alone; anything else goes line by line through the compiled kernels, which
    give the same result on a clean body and also say what is wrong with each damaged line. Once the
    kernels are loaded (a damaged log was read in this process), every body goes to them: they read a
    clean body in less than half the numpy path's time, and numba's start-up is already paid."""
    header = parse_header(data, path, experiment_id)
    buf = np.frombuffer(data, dtype=np.uint8)[header.body_offset:]
    if _KERNELS not in sys.modules:
        log = _read_clean(header, buf)
        if log is not None:
            return log
    return _read_by_kernel(data, header, buf)


def _read_clean(header: PotHeader, buf: np.ndarray) -> PotLog | None:
    """A clean body by numpy (and Arrow's CSV reader) alone; None for any body that is not clean."""
    clean = _clean_body(buf, 4 if header.has_mode else 3, header.rate_hz / 1000.0)
    if clean is None:
        return None
    seq, t_ms, counts, mode = clean
    n = seq.size
    ds = (seq[1:] - seq[:-1]) & 0xFFFF
    at = np.flatnonzero(ds > 1) + 1
    first_line = header.header_lines + 1
    return PotLog(
        header=header,
        lines_total=header.header_lines + n,
        segment=np.zeros(n, np.int32),
        seq=seq.astype(np.int32),
        t_ms=t_ms,
        counts=counts.astype(np.int32),
        mode=mode.astype(np.int16) if header.has_mode else None,
        line_no=np.arange(first_line, first_line + n, dtype=np.int32),
        segment_offset_s=np.zeros(1),
        damaged_line_no=np.empty(0, np.int64),
        damaged_reason=np.empty(0, np.int8),
        damaged_excerpt=[],
        gap_segment=np.zeros(at.size, np.int32),
        gap_t_before_s=t_ms[at - 1] / 1000.0 + 0.0,
        gap_t_after_s=t_ms[at] / 1000.0 + 0.0,
        gap_missing_packets=(ds[at - 1] - 1).astype(np.int64),
        gap_damaged_lines=np.zeros(at.size, np.int64),
    )


def _values(column) -> np.ndarray:
    """The values of a null-free integer Arrow array as numpy, read from its buffer (pyarrow's own
    conversion imports pandas, which a pot-log ingest never needs)."""
    dtype = np.dtype(column.type.to_pandas_dtype())
    return np.frombuffer(column.buffers()[1], dtype=dtype, count=len(column), offset=dtype.itemsize * column.offset)


def _off_the_main_thread(fn):
    """fn() run on another thread when called on the main one. On the main thread pyarrow cancels a read
    when a signal arrives that a Python handler lets pass (the recorder's Ctrl-C, which stops the
    recording after the file is drained): the read would fail midway. Elsewhere it leaves signals alone."""
    if threading.current_thread() is not threading.main_thread():
        return fn()
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="hopstudy-parse") as pool:
        return pool.submit(fn).result()


def _digits(values: np.ndarray, increasing: bool = False) -> int:
    """How many digits these non-negative integers have together, written plainly (no sign, no leading
    zero); `increasing`: the values are sorted, so each power of ten is one search."""
    total = values.size
    top = int(values.max()) if values.size else 0
    power = 10
    while power <= top:
        total += values.size - int(np.searchsorted(values, power)) if increasing else int(np.count_nonzero(values >= power))
        power *= 10
    return total


# The clean body's columns as Arrow reads them: seq, t_ms, counts, mode. A value too large for its type
# is an Arrow error, so such a body goes to the kernels (which call it out of range).
_CLEAN_TYPES = ("int32", "int64", "int32", "int16")


def _clean_body(buf: np.ndarray, ncols: int, per_ms: float) -> tuple[np.ndarray, ...] | None:
    """(seq, t_ms, counts, mode) of a body whose every line is `ncols` plain integers in range, each
    sample consistent with the one before it (the kernels' rules); None for any other body.

    One line end per row, the last byte a line end; Arrow's CSV reader (strict integers, no quoting,
    empty lines kept so they fail) does the parse. Then the values' digits, the commas and the line ends
    must add up to the body's size: Arrow took every field as a non-negative integer, and any other
    way of writing one (a sign, a space, a leading zero, a carriage return) has more bytes, so only
    digits, commas and line ends are left."""
    import pyarrow as pa
    import pyarrow.csv as pa_csv

    if buf.size == 0 or buf[-1] != 10:
        return None
    n_lines = int(np.count_nonzero(buf == 10))
    n_commas = int(np.count_nonzero(buf == 44))
    if n_commas != n_lines * (ncols - 1):
        return None
    names = [f"f{i}" for i in range(ncols)]
    read = partial(
        pa_csv.read_csv, pa.py_buffer(buf), read_options=pa_csv.ReadOptions(column_names=names),
        parse_options=pa_csv.ParseOptions(quote_char=False, double_quote=False, ignore_empty_lines=False),
        convert_options=pa_csv.ConvertOptions(
            column_types={k: pa.type_for_alias(t) for k, t in zip(names, _CLEAN_TYPES)}, null_values=[]))
    try:
        table = _off_the_main_thread(read)
    except (pa.ArrowInvalid, pa.ArrowTypeError):
        return None
    if table.num_rows != n_lines or any(c.null_count for c in table.columns):
        return None
    fields = [_values(table.column(k).combine_chunks()) for k in names]
    seq, t_ms, counts = fields[0], fields[1], fields[2]
    mode = fields[3] if ncols == 4 else np.zeros(seq.size, np.int16)
    if any(f.min() < 0 for f in fields) or seq.max() > SEQ_MAX or t_ms.max() > T_MS_MAX \
            or counts.max() > COUNTS_MAX or mode.max() > MODE_MAX:
        return None
    dt = t_ms[1:] - t_ms[:-1]
    if dt.size and dt.min() <= 0:
        return None
    ds = (seq[1:] - seq[:-1]) & 0xFFFF
    if not ds.all():
        return None
    expected = dt * per_ms
    off = ds - np.round(expected).astype(np.int64)  # how far seq is from where t_ms puts it, mod 2^16
    off += 32768
    off &= 0xFFFF
    off -= 32768
    np.abs(off, out=off)
    if not np.all(off <= 2 + 0.02 * expected):
        return None
    digits = _digits(seq) + _digits(t_ms, increasing=True) + _digits(counts) + (_digits(mode) if ncols == 4 else 0)
    if digits + n_commas + n_lines != buf.size:
        return None
    return seq, t_ms, counts, mode


def _read_by_kernel(data: bytes, header: PotHeader, buf: np.ndarray) -> PotLog:
    """Any body, line by line through the compiled kernels (imported only when needed)."""
    from hopstudy.ingest.potscan_kernel import check_sequence, compact_good, find_gaps, scan_lines

    nl = int(np.count_nonzero(buf == 10))
    cap = nl + (1 if buf.size and buf[-1] != 10 else 0)
    seq = np.empty(cap, np.int64)
    t_ms = np.empty(cap, np.int64)
    counts = np.empty(cap, np.int64)
    mode = np.empty(cap, np.int64)
    status = np.empty(cap, np.int8)
    starts = np.empty(cap, np.int64)
    ncols = 4 if header.has_mode else 3
    nlines = scan_lines(buf, ncols, seq, t_ms, counts, mode, status, starts) if cap else 0
    segment = np.zeros(cap, np.int64)
    if nlines:
        check_sequence(seq, t_ms, status, nlines, header.rate_hz / 1000.0, REBOOT_NEAR_ZERO_S * 1000.0, segment)
    n_good = int(np.count_nonzero(status[:nlines] == 0))
    g_seq, g_counts, g_seg, g_line = (np.empty(n_good, np.int32) for _ in range(4))
    g_t, g_idx = np.empty(n_good, np.int64), np.empty(n_good, np.int64)
    g_mode = np.empty(n_good, np.int16)
    compact_good(status, seq, t_ms, counts, mode, segment, nlines, g_seq, g_t, g_counts, g_mode, g_seg, g_line, g_idx)
    first_body_line = header.header_lines + 1
    g_line[:] = g_idx + first_body_line
    offsets = _segment_offsets(g_t, g_seg)
    gap_cap = max(n_good, 1)
    out = [np.empty(gap_cap, t) for t in (np.int32, np.float64, np.float64, np.int64, np.int64)]
    ng = find_gaps(g_seq, g_seg, g_t, offsets, g_idx, *out) if n_good else 0
    bad_idx = np.flatnonzero(status[:nlines] != 0)
    excerpts = []
    for i in bad_idx[:100000]:
        s = header.body_offset + int(starts[i])
        e = data.find(b"\n", s)
        e = len(data) if e < 0 else e
        excerpts.append(data[s:min(e, s + 80)].decode("ascii", "backslashreplace"))
    excerpts += [""] * (bad_idx.size - len(excerpts))
    return PotLog(
        header=header,
        lines_total=header.header_lines + nlines,
        segment=g_seg,
        seq=g_seq,
        t_ms=g_t,
        counts=g_counts,
        mode=g_mode if header.has_mode else None,
        line_no=g_line,
        segment_offset_s=offsets,
        damaged_line_no=(bad_idx + first_body_line).astype(np.int64),
        damaged_reason=status[bad_idx].astype(np.int8),
        damaged_excerpt=excerpts,
        gap_segment=out[0][:ng],
        gap_t_before_s=out[1][:ng],
        gap_t_after_s=out[2][:ng],
        gap_missing_packets=out[3][:ng],
        gap_damaged_lines=out[4][:ng],
    )
