"""String-potentiometer serial log reader (raw-formats section 5).

The body is scanned by a compiled kernel (numba), never a Python loop per line: a 720,000-line
log parses in tens of milliseconds. Every body line ends up either as a sample or as a damaged
line with its line number and reason; time comes from the board's `t_ms`, never from line numbers.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numba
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


@numba.njit(cache=True, nogil=True)
def _scan(buf, ncols, seq, t_ms, counts, mode, status, starts):
    """Parse every body line; returns the number of lines. Arrays are sized for the line count."""
    n = buf.size
    pos = 0
    li = 0
    while pos < n:
        starts[li] = pos
        field = 0
        val = 0
        ndig = 0
        nonascii = False
        notnum = False
        big = False
        first = buf[pos]
        v0 = 0
        v1 = 0
        v2 = 0
        v3 = 0
        while pos < n and buf[pos] != 10:
            c = buf[pos]
            if c >= 48 and c <= 57:
                if ndig < 11:
                    val = val * 10 + (c - 48)
                ndig += 1
            elif c == 44:
                if ndig == 0:
                    notnum = True
                if ndig > 10:
                    big = True
                if field == 0:
                    v0 = val
                elif field == 1:
                    v1 = val
                elif field == 2:
                    v2 = val
                field += 1
                val = 0
                ndig = 0
            elif c == 13 and (pos + 1 == n or buf[pos + 1] == 10):
                pass
            elif c >= 128:
                nonascii = True
            else:
                notnum = True
            pos += 1
        terminated = pos < n
        pos += 1
        if ndig == 0:
            notnum = True
        if ndig > 10:
            big = True
        if field == 0:
            v0 = val
        elif field == 1:
            v1 = val
        elif field == 2:
            v2 = val
        elif field == 3:
            v3 = val
        code = 0
        length = pos - 1 - starts[li]
        if length == 0 or (length == 1 and first == 13):
            code = 7
        elif nonascii:
            code = 1
        elif first == 35:
            code = 8
        elif field + 1 != ncols:
            code = 2
        elif notnum:
            code = 3
        elif big or v0 > SEQ_MAX or v1 > T_MS_MAX or v2 > COUNTS_MAX or (ncols == 4 and v3 > MODE_MAX):
            code = 4
        if not terminated and code != 7:
            code = 6
        status[li] = code
        seq[li] = v0
        t_ms[li] = v1
        counts[li] = v2
        mode[li] = v3
        li += 1
    return li


@numba.njit(cache=True, nogil=True)
def _consistent(seq, t_ms, a, b, per_ms):
    if t_ms[b] <= t_ms[a]:
        return False
    ds = (seq[b] - seq[a]) & 0xFFFF
    if ds == 0:
        return False
    expected = (t_ms[b] - t_ms[a]) * per_ms
    diff = (ds - np.int64(np.round(expected))) & 0xFFFF
    if diff >= 32768:
        diff -= 65536
    return abs(diff) <= 2 + 0.02 * expected


@numba.njit(cache=True, nogil=True)
def _reboot(seq, t_ms, prev, i, j, per_ms, near_ms):
    """Line i restarts the board: t_ms falls back (strictly) to near 0, seq restarts near 0 too, and
    the next good line j continues from it. Constant or backwards time alone is not a reboot."""
    if not (t_ms[i] < t_ms[prev] and t_ms[i] <= near_ms):
        return False
    if seq[i] > min(SEQ_MAX, near_ms * per_ms + 16):
        return False
    return j >= 0 and _consistent(seq, t_ms, i, j, per_ms)


@numba.njit(cache=True, nogil=True)
def _sequence(seq, t_ms, status, nlines, per_ms, near_ms, segment):
    """Mark lines that break the seq/t_ms timeline as damaged and number the reboot segments."""
    nxt = np.full(nlines + 2, -1, np.int64)
    following = -1
    for i in range(nlines - 1, -1, -1):
        nxt[i] = following
        if status[i] == 0:
            following = i
    prev = -1
    seg = 0
    i = 0
    while i < nlines and status[i] != 0:
        i += 1
    while i < nlines:
        j = nxt[i]
        k = nxt[j] if j >= 0 else -1
        if prev >= 0 and _consistent(seq, t_ms, prev, i, per_ms):
            if (j >= 0 and not _consistent(seq, t_ms, i, j, per_ms) and k >= 0
                    and _consistent(seq, t_ms, j, k, per_ms) and _consistent(seq, t_ms, prev, j, per_ms)):
                status[i] = 5
            else:
                segment[i] = seg
                prev = i
        elif prev < 0:
            ahead = j >= 0 and k >= 0 and _consistent(seq, t_ms, j, k, per_ms)
            if ahead and not _consistent(seq, t_ms, i, j, per_ms):
                status[i] = 5
            else:
                segment[i] = 0
                prev = i
        elif j >= 0 and _consistent(seq, t_ms, prev, j, per_ms):
            status[i] = 5
        elif t_ms[i] <= t_ms[prev]:
            if _reboot(seq, t_ms, prev, i, j, per_ms, near_ms):
                seg += 1
                segment[i] = seg
                prev = i
            elif j >= 0 and t_ms[j] > t_ms[prev]:
                status[i] = 5
            else:
                status[i] = 9
        else:
            segment[i] = seg
            prev = i
        i = j if j >= 0 else nlines
    return seg


@numba.njit(cache=True, nogil=True)
def _compact(status, seq, t_ms, counts, mode, segment, nlines, o_seq, o_t, o_counts, o_mode, o_seg, o_line, o_idx):
    n = 0
    for i in range(nlines):
        if status[i] == 0:
            o_seq[n] = seq[i]
            o_t[n] = t_ms[i]
            o_counts[n] = counts[i]
            o_mode[n] = mode[i]
            o_seg[n] = segment[i]
            o_idx[n] = i
            n += 1
    return n


@numba.njit(cache=True, nogil=True)
def _gaps(seq, seg, t_ms, offsets, good_idx, out_seg, out_before, out_after, out_missing, out_damaged):
    ng = 0
    for i in range(1, seq.size):
        if seg[i] != seg[i - 1]:
            continue
        ds = (seq[i] - seq[i - 1]) & 0xFFFF
        if ds > 1:
            out_seg[ng] = seg[i]
            out_before[ng] = t_ms[i - 1] / 1000.0 + offsets[seg[i]]
            out_after[ng] = t_ms[i] / 1000.0 + offsets[seg[i]]
            out_missing[ng] = ds - 1
            out_damaged[ng] = good_idx[i] - good_idx[i - 1] - 1
            ng += 1
    return ng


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
    """Parse a whole pot log from its bytes."""
    header = parse_header(data, path, experiment_id)
    buf = np.frombuffer(data, dtype=np.uint8)[header.body_offset:]
    nl = int(np.count_nonzero(buf == 10))
    cap = nl + (1 if buf.size and buf[-1] != 10 else 0)
    seq = np.empty(cap, np.int64)
    t_ms = np.empty(cap, np.int64)
    counts = np.empty(cap, np.int64)
    mode = np.empty(cap, np.int64)
    status = np.empty(cap, np.int8)
    starts = np.empty(cap, np.int64)
    ncols = 4 if header.has_mode else 3
    nlines = _scan(buf, ncols, seq, t_ms, counts, mode, status, starts) if cap else 0
    segment = np.zeros(cap, np.int64)
    if nlines:
        _sequence(seq, t_ms, status, nlines, header.rate_hz / 1000.0, REBOOT_NEAR_ZERO_S * 1000.0, segment)
    n_good = int(np.count_nonzero(status[:nlines] == 0))
    g_seq, g_counts, g_seg, g_line = (np.empty(n_good, np.int32) for _ in range(4))
    g_t, g_idx = np.empty(n_good, np.int64), np.empty(n_good, np.int64)
    g_mode = np.empty(n_good, np.int16)
    _compact(status, seq, t_ms, counts, mode, segment, nlines, g_seq, g_t, g_counts, g_mode, g_seg, g_line, g_idx)
    first_body_line = header.header_lines + 1
    g_line[:] = g_idx + first_body_line
    offsets = _segment_offsets(g_t, g_seg)
    gap_cap = max(n_good, 1)
    out = [np.empty(gap_cap, t) for t in (np.int32, np.float64, np.float64, np.int64, np.int64)]
    ng = _gaps(g_seq, g_seg, g_t, offsets, g_idx, *out) if n_good else 0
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
