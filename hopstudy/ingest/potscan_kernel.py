"""The pot-log body's compiled kernels (numba), for logs the reader's vectorised path cannot take.

A clean log (every line well formed, every sample consistent with the one before it) is read by numpy
alone in `stringpot`; these kernels handle everything else line by line, and are imported only then,
so a process that reads clean logs never pays numba's start-up.
"""

from __future__ import annotations

import numba
import numpy as np

from hopstudy.ingest.fields import COUNTS_MAX, MODE_MAX, SEQ_MAX, T_MS_MAX


@numba.njit(cache=True, nogil=True)
def scan_lines(buf, ncols, seq, t_ms, counts, mode, status, starts):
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
def check_sequence(seq, t_ms, status, nlines, per_ms, near_ms, segment):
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
def compact_good(status, seq, t_ms, counts, mode, segment, nlines, o_seq, o_t, o_counts, o_mode, o_seg, o_line, o_idx):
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
def find_gaps(seq, seg, t_ms, offsets, good_idx, out_seg, out_before, out_after, out_missing, out_damaged):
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
