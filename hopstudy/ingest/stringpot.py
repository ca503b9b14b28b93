"""String-potentiometer serial log reader (raw-formats section 5).

The body is scanned by a compiled kernel (numba), never a Python loop per line: a 720,000-line
log parses in tens of milliseconds. Every body line ends up either as a sample or as a damaged
line with its line number and reason; time comes from the board's `t_ms`, never from line numbers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from hopstudy.errors import HopstudyError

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

REASONS = {
    NOT_ASCII: "bytes that are not ASCII",
    FIELD_COUNT: "wrong number of fields (merged or truncated line)",
    NOT_A_NUMBER: "a field that is not a number",
    OUT_OF_RANGE: "a value out of range (seq 16 bit, t_ms 32 bit, counts 12 bit, mode 0-2)",
    OUT_OF_SEQUENCE: "seq/t_ms inconsistent with the lines around it (merged line)",
    TRUNCATED: "truncated last line (no line end)",
    EMPTY: "empty line",
    STRAY_HEADER: "header line among the samples",
}

REBOOT_STEP_S = 0.001
_REQUIRED = ("rate_hz", "counts_per_m", "zero_counts", "com_offset_m")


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
    t_s: np.ndarray
    counts: np.ndarray
    height_m: np.ndarray
    com_m: np.ndarray
    mode: np.ndarray | None
    line_no: np.ndarray
    damaged_line_no: np.ndarray
    damaged_reason: np.ndarray
    damaged_excerpt: list[str]
    gap_segment: np.ndarray
    gap_t_before_s: np.ndarray
    gap_t_after_s: np.ndarray
    gap_missing_packets: np.ndarray
    gap_damaged_lines: np.ndarray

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


def _number(path: object, line: int, key: str, value: str) -> float:
    try:
        out = float(value)
    except ValueError:
        raise HopstudyError(f"{path}:{line}: header {key} is not a number: {value!r}") from None
    if not np.isfinite(out):
        raise HopstudyError(f"{path}:{line}: header {key} is not finite: {value!r}")
    return out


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
    values = {key: _number(path, fields[key][0], key, fields[key][1]) for key in _REQUIRED}
    if values["rate_hz"] <= 0 or values["counts_per_m"] == 0:
        bad = "rate_hz" if values["rate_hz"] <= 0 else "counts_per_m"
        raise HopstudyError(f"{path}:{fields[bad][0]}: header {bad} must be positive")
    file_exp = fields.get("experiment", (0, ""))[1] or None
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
        elif big or v0 > 65535 or v1 > 4294967295 or v2 > 4095 or (ncols == 4 and v3 > 2):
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
def _sequence(seq, t_ms, status, nlines, per_ms, segment):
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
            ahead = j >= 0 and k >= 0 and _consistent(seq, t_ms, j, k, per_ms)
            if ahead and not _consistent(seq, t_ms, i, j, per_ms) and t_ms[j] > t_ms[prev]:
                status[i] = 5
            else:
                seg += 1
                segment[i] = seg
                prev = i
        else:
            segment[i] = seg
            prev = i
        i = j if j >= 0 else nlines
    return seg


@numba.njit(cache=True, nogil=True)
def _gaps(seq, seg, good_line, t_s, out_seg, out_before, out_after, out_missing, out_damaged):
    ng = 0
    for i in range(1, seq.size):
        if seg[i] != seg[i - 1]:
            continue
        ds = (seq[i] - seq[i - 1]) & 0xFFFF
        if ds > 1:
            out_seg[ng] = seg[i]
            out_before[ng] = t_s[i - 1]
            out_after[ng] = t_s[i]
            out_missing[ng] = ds - 1
            out_damaged[ng] = good_line[i] - good_line[i - 1] - 1
            ng += 1
    return ng


def _segment_times(t_ms: np.ndarray, segment: np.ndarray) -> np.ndarray:
    """`t_ms / 1000`, each segment after a reboot shifted by (last `t_s` before it + 1 ms)."""
    t_s = t_ms / 1000.0
    if segment.size == 0 or segment[-1] == 0:
        return t_s
    cuts = np.flatnonzero(np.diff(segment)) + 1
    bounds = np.concatenate((cuts, [segment.size]))
    for s in range(bounds.size - 1):
        t_s[bounds[s]:bounds[s + 1]] += t_s[bounds[s] - 1] + REBOOT_STEP_S
    return t_s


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
    per_ms = header.rate_hz / 1000.0
    if nlines:
        _sequence(seq, t_ms, status, nlines, per_ms, segment)
    good = status == 0
    first_body_line = header.header_lines + 1
    line_idx = np.flatnonzero(good)
    bad_idx = np.flatnonzero(~good)
    g_seq, g_t, g_counts, g_seg = seq[good], t_ms[good], counts[good], segment[good]
    t_s = _segment_times(g_t, g_seg)
    height = (g_counts - header.zero_counts) / header.counts_per_m
    gap_cap = max(g_seq.size, 1)
    out = [np.empty(gap_cap, t) for t in (np.int64, np.float64, np.float64, np.int64, np.int64)]
    ng = _gaps(g_seq, g_seg, line_idx, t_s, *out) if g_seq.size else 0
    excerpts = []
    for i in bad_idx[:100000]:
        s = int(starts[i])
        e = data.find(b"\n", header.body_offset + s)
        e = len(data) if e < 0 else e
        excerpts.append(data[header.body_offset + s:min(e, header.body_offset + s + 80)].decode("ascii", "backslashreplace"))
    excerpts += [""] * (bad_idx.size - len(excerpts))
    return PotLog(
        header=header,
        lines_total=header.header_lines + nlines,
        segment=g_seg.astype(np.int32),
        seq=g_seq.astype(np.int32),
        t_ms=g_t,
        t_s=t_s,
        counts=g_counts.astype(np.int32),
        height_m=height,
        com_m=height + header.com_offset_m,
        mode=mode[good].astype(np.int16) if header.has_mode else None,
        line_no=(line_idx + first_body_line).astype(np.int32),
        damaged_line_no=(bad_idx + first_body_line).astype(np.int64),
        damaged_reason=status[bad_idx].astype(np.int8),
        damaged_excerpt=excerpts,
        gap_segment=out[0][:ng].astype(np.int32),
        gap_t_before_s=out[1][:ng],
        gap_t_after_s=out[2][:ng],
        gap_missing_packets=out[3][:ng],
        gap_damaged_lines=out[4][:ng],
    )
