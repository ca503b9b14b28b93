"""Synthetic string-pot logs in the exact serial format (raw-formats section 5), with known truth.

An experiment is rest on the clamp, the experimenter lowering the robot to just past the start
mark, release, free fall, touchdown on the bed, stance (compression to the lowest point, then
extension), liftoff, ballistic flight through the apex, a catch before the second touchdown and
the raise back onto the clamp; repeated `n_jumps` times. The signal is sampled at `rate_hz`,
quantised by the 12-bit ADC, and damage (dropped packets, merged / non-ASCII / non-numeric /
truncated lines, a reboot, a 16-bit `seq` wrap) can be injected where the tests want it.

All times in the returned truth are on the ingest's `t_s` timeline: `t_ms / 1000` in segment 0;
after a reboot, segment k's `t_s` is its `t_ms / 1000` plus (last `t_s` of segment k-1 + 0.001).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import datetime, timedelta, timezone
from pathlib import Path

import numpy as np

from hopstudy.errors import HopstudyError

G_M_PER_S2 = 9.81
COUNTS_PER_M = 6826.67
COM_OFFSET_M = -0.05
START_MARK_M = 0.42
SEQ_MODULO = 65536
HEADER_LINES = 8  # seven '#' lines and the column header

_DEFAULT_STARTED = datetime(2021, 3, 2, 10, 15, 7, tzinfo=timezone(timedelta(hours=-5)))


@dataclass(frozen=True)
class PotDamage:
    """Where the log is damaged. Drop and reboot times are on the physical clock (the log's own
    time before any reboot); line damage is placed at random outside every jump window, except one
    non-numeric line inside the window of each jump in `damaged_in_jumps`. `missed_catches` are
    jumps nobody catches (they land on the bed again); `releases_off_mark_m` holds (jump, metres)
    pairs: that jump is released that far above (+) or below (-) the usual hold just past the mark."""

    drops_in_jumps: tuple[int, ...] = ()
    drops_outside: int = 0
    drops_at_s: tuple[float, ...] = ()
    drop_packets: int = 3
    merged_lines: int = 0
    non_ascii_lines: int = 0
    non_numeric_lines: int = 0
    truncated_last_line: bool = False
    reboot_at_s: float | None = None
    reboot_gap_s: float = 0.5
    reboot_t_ms: int = 0
    seq_start: int = 0
    seq_wrap_at_s: float | None = None
    t_ms_start: int = 0
    missed_catches: tuple[int, ...] = ()
    damaged_in_jumps: tuple[int, ...] = ()
    releases_off_mark_m: tuple[tuple[int, float], ...] = ()


@dataclass(frozen=True)
class JumpTruth:
    """One generated jump; heights are centre-of-mass metres, times on the `t_s` timeline."""

    jump_index: int
    segment: int
    t_release_s: float
    t_touchdown_s: float
    t_bottom_s: float
    t_liftoff_s: float
    t_apex_s: float
    t_catch_s: float
    release_m: float
    touchdown_m: float
    bottom_m: float
    liftoff_m: float
    apex_com_m: float
    flight_s: float
    stance_s: float
    touchdown_speed_m_per_s: float
    drop_in_window: bool
    damage_in_window: bool
    caught: bool = True
    apex_reached: bool = True


@dataclass(frozen=True)
class DropTruth:
    """Packets the laptop never received: `missing` packets between two received ones."""

    t_before_s: float
    t_after_s: float
    missing: int
    segment: int
    jump_index: int | None


@dataclass(frozen=True)
class DamagedLine:
    line_no: int
    reason: str


@dataclass(frozen=True)
class PotTruth:
    path: Path
    experiment_id: str
    started: datetime
    rate_hz: int
    counts_per_m: float
    zero_counts: int
    com_offset_m: float
    start_mark_m: float
    jumps: tuple[JumpTruth, ...]
    drops: tuple[DropTruth, ...]
    damaged_lines: tuple[DamagedLine, ...]
    n_data_lines: int
    n_good_lines: int
    n_segments: int
    segment_start_s: tuple[float, ...]
    reboot_t_s: float | None = None
    apex_top_m: tuple[float, ...] = field(default=(), repr=False)


def parametric_apex_com_m(n_jumps: int, seed: int, mean_m: float = 0.385, sd_m: float = 0.008) -> np.ndarray:
    """Apex heights of the centre of mass for a plausible experiment (clipped to 0.36-0.41 m)."""
    rng = np.random.default_rng(seed)
    return np.clip(rng.normal(mean_m, sd_m, n_jumps), 0.36, 0.41)


def _hermite(p0, m0, p1, m1, s):
    s2 = s * s
    s3 = s2 * s
    return (2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * m0 + (-2 * s3 + 3 * s2) * p1 + (s3 - s2) * m1


def _cosine_ramp(a, b, s):
    return a + (b - a) * 0.5 * (1.0 - np.cos(np.pi * s))


# Phases of one jump, in order; each starts at a boundary time.
_REST, _LOWER, _HOLD, _FALL, _COMPRESS, _EXTEND, _FLIGHT, _CATCH, _HAND, _RAISE = range(10)
_N_PHASES = 10


@dataclass(frozen=True)
class _Plan:
    bounds: np.ndarray  # (n_jumps, 11): start of each phase, then end of the raise
    clamp: np.ndarray  # (n_jumps + 1,)
    hold: np.ndarray
    release: np.ndarray
    touchdown: np.ndarray
    bottom: np.ndarray
    liftoff: np.ndarray
    v_td: np.ndarray
    v_lo: np.ndarray
    apex_top: np.ndarray
    catch_top: np.ndarray
    hand_top: np.ndarray
    missed: np.ndarray  # jumps not caught: they land on the bed again and are lifted from it
    v_land: np.ndarray  # speed of a missed jump's second touchdown (0 for caught ones)
    bed_rest: np.ndarray  # where a missed jump comes to rest in the bed


def _plan(apex_com_m: np.ndarray, duration_s: float, com_offset_m: float, start_mark_m: float,
          rng: np.random.Generator, wobble, catch_after_apex_s=None, missed_catches=(),
          releases_off_mark_m=()) -> _Plan:
    n = len(apex_com_m)
    period = duration_s / n
    if period < 8.5:
        raise HopstudyError(f"potlog: {n} jumps need at least {8.5 * n:.0f} s, got duration_s={duration_s}")
    g = G_M_PER_S2
    clamp = start_mark_m + rng.uniform(0.04, 0.06, n + 1)
    hold = start_mark_m - rng.uniform(0.001, 0.005, n)
    for k, offset_m in releases_off_mark_m:
        if not 1 <= k <= n:
            raise HopstudyError(f"potlog: releases_off_mark_m names jump {k}, log has {n}")
        hold[k - 1] += offset_m
    bed_top = start_mark_m - 0.05 + rng.uniform(-0.003, 0.003, n)
    t_low = rng.uniform(1.5, 2.5, n)
    t_hold = rng.uniform(0.3, 1.0, n)
    start = np.arange(n) * period + rng.uniform(0.5, period - 7.5, n)
    release = hold + wobble(start + t_low + t_hold)
    t_fall = np.sqrt(2.0 * (release - bed_top) / g)
    v_td = g * t_fall
    depth = rng.uniform(0.035, 0.05, n)
    bottom = bed_top - depth
    liftoff = bed_top - rng.uniform(0.003, 0.012, n)
    apex_top = np.asarray(apex_com_m, dtype=float) - com_offset_m
    if np.any(apex_top <= liftoff + 0.01):
        raise HopstudyError("potlog: every apex must be at least 1 cm above liftoff")
    v_lo = np.sqrt(2.0 * g * (apex_top - liftoff))
    t_comp = 1.7 * depth / v_td
    t_ext = 1.7 * (liftoff - bottom) / v_lo
    t_up = v_lo / g
    t_after_apex = rng.uniform(0.35, 0.75, n) * t_up
    if catch_after_apex_s is not None:
        t_after_apex = np.asarray(catch_after_apex_s, dtype=float).copy()
        if t_after_apex.shape != (n,) or np.any(t_after_apex <= -0.8 * t_up) or np.any(t_after_apex == 0):
            raise HopstudyError(f"potlog: catch_after_apex_s needs {n} non-zero times, each after the first"
                                " fifth of the rise (negative: caught before the apex)")
        if np.any(apex_top - 0.5 * g * t_after_apex**2 <= bed_top):
            raise HopstudyError("potlog: a catch after the robot is back on the bed is a missed catch"
                                " (use PotDamage.missed_catches)")
    missed = np.zeros(n, dtype=bool)
    for k in missed_catches:
        if not 1 <= k <= n:
            raise HopstudyError(f"potlog: missed_catches names jump {k}, log has {n}")
        missed[k - 1] = True
    # A missed catch: the flight goes on down to the bed, a second (shallower) stance stops it there.
    t_to_bed = np.sqrt(2.0 * (apex_top - bed_top) / g)
    t_after_apex = np.where(missed, t_to_bed, t_after_apex)
    t_flight = t_up + t_after_apex
    catch_top = apex_top - 0.5 * g * t_after_apex**2
    v_catch = g * t_after_apex
    t_dec = rng.uniform(0.04, 0.07, n)
    hand_top = catch_top - v_catch * t_dec / 2.0
    bed_rest = bed_top - 0.6 * depth
    v_land = np.where(missed, v_catch, 0.0)
    t_dec = np.where(missed, 1.7 * (bed_top - bed_rest) / np.maximum(v_land, 1e-9), t_dec)
    hand_top = np.where(missed, bed_rest, hand_top)
    t_hand = rng.uniform(0.3, 0.8, n)
    t_raise = rng.uniform(1.0, 2.0, n)
    lengths = np.stack([t_low, t_hold, t_fall, t_comp, t_ext, t_flight, t_dec, t_hand, t_raise], axis=1)
    bounds = np.empty((n, _N_PHASES + 1))
    bounds[:, 0] = np.r_[0.0, start[:-1] + lengths[:-1].sum(axis=1)] if n else 0.0
    bounds[:, 1] = start
    bounds[:, 2:] = start[:, None] + np.cumsum(lengths, axis=1)
    return _Plan(bounds, clamp, hold, release, bed_top, bottom, liftoff, v_td, v_lo, apex_top, catch_top, hand_top,
                 missed, v_land, bed_rest)


def _hand_wobble(rng: np.random.Generator):
    """The experimenter's hand: a few small slow wobbles (about half a millimetre), as a function of time."""
    amp = rng.uniform(0.1e-3, 0.25e-3, 3)
    freq = rng.uniform(1.5, 7.0, 3)
    phase = rng.uniform(0.0, 2 * np.pi, 3)

    def wobble(t):
        t = np.asarray(t, dtype=float)
        return sum(amp[j] * np.sin(2 * np.pi * freq[j] * t + phase[j]) for j in range(3))

    return wobble


def _top_height(t: np.ndarray, plan: _Plan, wobble) -> tuple[np.ndarray, np.ndarray]:
    """Height of the robot's top and the controller mode at physical times `t` (sorted)."""
    n = len(plan.hold)
    g = G_M_PER_S2
    b = plan.bounds
    flat = b[:, :_N_PHASES].ravel()
    idx = np.searchsorted(flat, t, side="right") - 1
    after_all = t >= b[-1, -1]
    idx = np.clip(idx, 0, flat.size - 1)
    jump = idx // _N_PHASES
    phase = idx % _N_PHASES
    start = flat[idx]
    end = np.where(phase < _N_PHASES - 1, flat[np.minimum(idx + 1, flat.size - 1)], b[jump, -1])
    tau = t - start
    s = np.clip(tau / np.maximum(end - start, 1e-12), 0.0, 1.0)
    jit = wobble(t)
    h = np.empty_like(t)
    mode = np.zeros(t.shape, dtype=np.int64)

    def put(ph, values_fn, mode_value=0):
        sel = np.flatnonzero(phase == ph)
        if sel.size:
            h[sel] = values_fn(sel, jump[sel])
            mode[sel] = mode_value

    put(_REST, lambda i, k: plan.clamp[k])
    put(_LOWER, lambda i, k: _cosine_ramp(plan.clamp[k], plan.hold[k], s[i]) + jit[i] * s[i])
    put(_HOLD, lambda i, k: plan.hold[k] + jit[i])
    put(_FALL, lambda i, k: plan.release[k] - 0.5 * g * tau[i] ** 2, 1)
    comp_len = b[:, _COMPRESS + 1] - b[:, _COMPRESS]
    ext_len = b[:, _EXTEND + 1] - b[:, _EXTEND]
    put(_COMPRESS, lambda i, k: _hermite(plan.touchdown[k], -plan.v_td[k] * comp_len[k], plan.bottom[k], 0.0, s[i]), 1)
    put(_EXTEND, lambda i, k: _hermite(plan.bottom[k], 0.0, plan.liftoff[k], plan.v_lo[k] * ext_len[k], s[i]), 2)
    put(_FLIGHT, lambda i, k: plan.liftoff[k] + plan.v_lo[k] * tau[i] - 0.5 * g * tau[i] ** 2, 1)
    dec_len = b[:, _CATCH + 1] - b[:, _CATCH]
    v_catch = (plan.hand_top - plan.catch_top) * 2.0 / dec_len
    put(_CATCH, lambda i, k: np.where(
        plan.missed[k], _hermite(plan.catch_top[k], -plan.v_land[k] * dec_len[k], plan.bed_rest[k], 0.0, s[i]),
        plan.catch_top[k] + v_catch[k] * tau[i] - 0.5 * v_catch[k] / dec_len[k] * tau[i] ** 2), 1)
    w_hand = wobble(b[:, _HAND])
    w_raise = wobble(b[:, _RAISE])
    resting = np.where(plan.missed, 0.0, 0.5)  # in the bed the hand's wobble does not reach the robot
    put(_HAND, lambda i, k: plan.hand_top[k] + resting[k] * (jit[i] - w_hand[k]), 1)
    hand_end = plan.hand_top + resting * (w_raise - w_hand)
    put(_RAISE, lambda i, k: _cosine_ramp(hand_end[k], plan.clamp[k + 1], s[i])
        + resting[k] * (jit[i] - w_raise[k]) * (1 - s[i]))
    if after_all.any():
        h[after_all] = plan.clamp[n]
        mode[after_all] = 0
    return h, mode


def _digits(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Right-aligned ASCII digits (N, W) of non-negative ints and the mask of significant ones."""
    v = np.asarray(values).astype(np.uint32)
    width = len(str(int(v.max()))) if v.size else 1
    chars = np.empty((v.size, width), dtype=np.uint8)
    ndig = np.ones(v.size, dtype=np.int64)
    for w in range(width - 1, -1, -1):
        q = v // 10
        chars[:, w] = (v - q * 10).astype(np.uint8) + 48
        v = q
        if w:
            ndig += v > 0
    mask = np.arange(width)[None, :] >= (width - ndig)[:, None]
    return chars, mask


def format_rows(columns: Sequence[np.ndarray]) -> tuple[bytes, np.ndarray]:
    """CSV rows `a,b,c\\n` of non-negative ints, vectorised; returns the bytes and each row's length."""
    n = len(columns[0])
    parts, masks = [], []
    for j, col in enumerate(columns):
        d, m = _digits(np.asarray(col))
        parts.append(d)
        masks.append(m)
        sep = np.full((n, 1), ord("," if j < len(columns) - 1 else "\n"), dtype=np.uint8)
        parts.append(sep)
        masks.append(np.ones((n, 1), dtype=bool))
    chars = np.concatenate(parts, axis=1)
    mask = np.concatenate(masks, axis=1)
    return chars[mask].tobytes(), mask.sum(axis=1)


def write_pot_log(
    path: str | Path,
    experiment_id: str,
    *,
    apex_com_m: Sequence[float],
    seed: int,
    duration_s: float = 720.0,
    rate_hz: int = 1000,
    damage: PotDamage = PotDamage(),
    started: datetime = _DEFAULT_STARTED,
    counts_per_m: float = COUNTS_PER_M,
    zero_counts: int = 0,
    com_offset_m: float = COM_OFFSET_M,
    start_mark_m: float = START_MARK_M,
    noise_counts: float = 0.35,
    mode_column: bool = True,
    catch_after_apex_s: Sequence[float] | None = None,
) -> PotTruth:
    """Write one experiment's pot log to `path` (one jump per entry of `apex_com_m`); return its truth.

    `catch_after_apex_s` fixes each jump's time from the apex to the catch (by default 35-75 % of
    its rise time; negative: caught that long before the apex, which it never reaches);
    `damage.missed_catches` lets jumps fall back onto the bed uncaught."""
    rng = np.random.default_rng(seed)
    apex = np.asarray(apex_com_m, dtype=float)
    n_jumps = apex.size
    if n_jumps == 0:
        raise HopstudyError("potlog: at least one jump is needed")
    wobble = _hand_wobble(rng)
    plan = _plan(apex, duration_s, com_offset_m, start_mark_m, rng, wobble, catch_after_apex_s,
                 damage.missed_catches, damage.releases_off_mark_m)
    n_board = round(duration_s * rate_hz)
    t_phys = np.arange(n_board) / rate_hz
    top, mode = _top_height(t_phys, plan, wobble)
    counts = np.rint(top * counts_per_m + zero_counts + rng.normal(0.0, noise_counts, n_board))
    counts = np.clip(counts, 0, 4095).astype(np.int64)

    windows = plan.bounds[:, [_FALL, _CATCH]]  # physical release .. catch

    def in_window(tp: float) -> int | None:
        hit = np.flatnonzero((windows[:, 0] <= tp) & (tp <= windows[:, 1]))
        return int(hit[0]) + 1 if hit.size else None

    # Board packet numbering: seq and t_ms advance once per board sample.
    seq_start = damage.seq_start
    if damage.seq_wrap_at_s is not None:
        seq_start = (SEQ_MODULO - round(damage.seq_wrap_at_s * rate_hz)) % SEQ_MODULO
    keep = np.ones(n_board, dtype=bool)
    segment = np.zeros(n_board, dtype=np.int64)
    board_index = np.arange(n_board, dtype=np.int64)
    seq = (seq_start + board_index) % SEQ_MODULO
    t_ms = damage.t_ms_start + board_index
    reboot_first = None
    if damage.reboot_at_s is not None:
        i0 = round(damage.reboot_at_s * rate_hz)
        i1 = round((damage.reboot_at_s + damage.reboot_gap_s) * rate_hz)
        if not (0 < i0 < i1 < n_board):
            raise HopstudyError("potlog: reboot must fall inside the log")
        keep[i0:i1] = False
        segment[i1:] = 1
        seq[i1:] = (board_index[i1:] - i1) % SEQ_MODULO
        t_ms[i1:] = damage.reboot_t_ms + board_index[i1:] - i1
        reboot_first = i1

    def avoid_windows(margin_s: float) -> np.ndarray:
        ok = np.ones(n_board, dtype=bool)
        for a, b in windows:
            ok[max(0, int((a - margin_s) * rate_hz)): int((b + margin_s) * rate_hz) + 1] = False
        ok[: 5 * rate_hz // 1000 + 5] = False
        ok[-(damage.drop_packets + 5):] = False
        if reboot_first is not None:
            ok[int((damage.reboot_at_s - margin_s) * rate_hz): reboot_first + int(margin_s * rate_hz)] = False
        return ok

    drop_starts: list[int] = []
    for k in damage.drops_in_jumps:
        if not 1 <= k <= n_jumps:
            raise HopstudyError(f"potlog: drops_in_jumps names jump {k}, log has {n_jumps}")
        a, b = windows[k - 1]
        drop_starts.append(int(rng.uniform(a + 0.01, b - 0.01) * rate_hz))
    free = np.flatnonzero(avoid_windows(0.5))
    drop_starts += [int(i) for i in rng.choice(free, damage.drops_outside, replace=False)]
    drop_starts += [round(t * rate_hz) for t in damage.drops_at_s]
    for i in drop_starts:
        keep[i: i + damage.drop_packets] = False

    rows = np.flatnonzero(keep)
    seg_rows = segment[rows]
    # The ingest's timeline.
    t_s_rows = t_ms[rows] / 1000.0
    seg_start_s = [float(t_s_rows[0])]
    phys_to_ts = [(t_phys[rows[0]], t_s_rows[0])]
    if reboot_first is not None:
        first1 = np.searchsorted(rows, reboot_first)
        offset = t_s_rows[first1 - 1] + 0.001
        t_s_rows[first1:] += offset
        seg_start_s.append(float(t_s_rows[first1]))
        phys_to_ts.append((t_phys[rows[first1]], t_s_rows[first1]))

    def to_ts(tp: float) -> tuple[float, int]:
        seg = 1 if (reboot_first is not None and tp >= t_phys[reboot_first]) else 0
        p0, s0 = phys_to_ts[seg]
        return float(tp - p0 + s0), seg

    drops = []
    for i in sorted(set(drop_starts)):
        pos = np.searchsorted(rows, i)
        if pos == 0 or pos >= rows.size:
            continue
        before, after = rows[pos - 1], rows[pos]
        drops.append(DropTruth(float(t_s_rows[pos - 1]), float(t_s_rows[pos]), int(after - before - 1),
                               int(seg_rows[pos]), in_window(t_phys[i])))

    # Lines, then line damage spliced in outside the windows.
    cols = [seq[rows], t_ms[rows], counts[rows]] + ([mode[rows]] if mode_column else [])
    body, lengths = format_rows(cols)
    offsets = np.concatenate([[0], np.cumsum(lengths)])
    n_rows = rows.size
    free_rows = np.flatnonzero(avoid_windows(0.3)[rows])
    free_rows = free_rows[(free_rows > 0) & (free_rows < n_rows - 3)]
    n_line_damage = damage.merged_lines + damage.non_ascii_lines + damage.non_numeric_lines
    chosen = np.sort(rng.choice(free_rows, n_line_damage, replace=False)) if n_line_damage else np.array([], int)
    # Keep chosen rows apart so a merge never swallows another damaged row.
    if chosen.size and np.any(np.diff(chosen) < 3):
        chosen = chosen[np.r_[True, np.diff(chosen) >= 3]]
    kinds = rng.permutation(["merged"] * damage.merged_lines + ["non_ascii"] * damage.non_ascii_lines
                            + ["non_numeric"] * damage.non_numeric_lines)[: chosen.size]
    if damage.damaged_in_jumps:
        inside = []
        for k in damage.damaged_in_jumps:
            if not 1 <= k <= n_jumps:
                raise HopstudyError(f"potlog: damaged_in_jumps names jump {k}, log has {n_jumps}")
            a, b = windows[k - 1]
            window_rows = np.flatnonzero((t_phys[rows] > a + 0.01) & (t_phys[rows] < b - 0.01))
            inside.append(int(rng.choice(window_rows)))
        keep_out = ~np.isin(chosen, np.concatenate([np.asarray(inside) + d for d in (-2, -1, 0, 1, 2)]))
        pairs = sorted([(int(r), str(kd)) for r, kd in zip(chosen[keep_out], list(kinds[keep_out]))]
                       + [(r, "non_numeric") for r in inside])
        chosen = np.array([r for r, _ in pairs], dtype=np.int64)
        kinds = np.array([kd for _, kd in pairs], dtype=object)

    def row_text(r: int) -> str:
        return body[offsets[r]: offsets[r + 1]].decode("ascii").rstrip("\n")

    replacements: dict[int, tuple[bytes, int, str]] = {}  # first row -> (bytes, rows consumed, reason)
    for r, kind in zip(chosen.tolist(), kinds.tolist()):
        fields = row_text(r).split(",")
        if kind == "merged":
            nxt = row_text(r + 1).split(",")
            head = ",".join(fields[:2] + [fields[2][:2]])
            tail = ",".join([nxt[1][-2:]] + nxt[2:])
            replacements[r] = ((head + tail + "\n").encode("ascii"), 2, "merged lines")
        elif kind == "non_ascii":
            text = row_text(r).encode("ascii")
            cut = len(text) - 2
            replacements[r] = (text[:cut] + bytes([0xB5]) + text[cut + 1:] + b"\n", 1, "non-ASCII bytes")
        else:
            counts_text = fields[2]
            fields[2] = counts_text[:1] + "O" + counts_text[2:] if len(counts_text) > 1 else "x"
            replacements[r] = ((",".join(fields) + "\n").encode("ascii"), 1, "non-numeric field")

    header = (
        "# hopstudy-stringpot 1\n"
        f"# experiment: {experiment_id}\n"
        f"# started: {started.isoformat()}\n"
        f"# rate_hz: {rate_hz}\n"
        f"# counts_per_m: {counts_per_m}\n"
        f"# zero_counts: {zero_counts}\n"
        f"# com_offset_m: {com_offset_m}\n"
        + ("seq,t_ms,counts,mode\n" if mode_column else "seq,t_ms,counts\n")
    ).encode("ascii")
    pieces = [header]
    damaged: list[DamagedLine] = []
    bad_rows: list[int] = []
    cursor = 0
    line_no = HEADER_LINES
    for r in sorted(replacements):
        text, consumed, reason = replacements[r]
        pieces.append(body[offsets[cursor]: offsets[r]])
        line_no += r - cursor + 1
        pieces.append(text)
        damaged.append(DamagedLine(line_no, reason))
        bad_rows += list(range(r, r + consumed))
        cursor = r + consumed
    n_lines = line_no - HEADER_LINES + (n_rows - cursor)
    if damage.truncated_last_line:
        last = n_rows - 1
        pieces.append(body[offsets[cursor]: offsets[last]])
        full = body[offsets[last]: offsets[last + 1]]
        pieces.append(full[: max(1, len(full) // 2)])
        damaged.append(DamagedLine(HEADER_LINES + n_lines, "truncated last line"))
        bad_rows.append(last)
    else:
        pieces.append(body[offsets[cursor]:])
    Path(path).write_bytes(b"".join(pieces))

    bad_phys = t_phys[rows[bad_rows]] if bad_rows else np.array([])
    jumps = []
    for k in range(n_jumps):
        b = plan.bounds[k]
        t_rel, seg = to_ts(b[_FALL])
        t_lo = to_ts(b[_FLIGHT])[0]
        t_up = plan.v_lo[k] / G_M_PER_S2
        jumps.append(JumpTruth(
            jump_index=k + 1,
            segment=seg,
            t_release_s=t_rel,
            t_touchdown_s=to_ts(b[_COMPRESS])[0],
            t_bottom_s=to_ts(b[_EXTEND])[0],
            t_liftoff_s=t_lo,
            t_apex_s=float(t_lo + t_up),
            t_catch_s=float("nan") if plan.missed[k] else to_ts(b[_CATCH])[0],
            release_m=float(plan.release[k] + com_offset_m),
            touchdown_m=float(plan.touchdown[k] + com_offset_m),
            bottom_m=float(plan.bottom[k] + com_offset_m),
            liftoff_m=float(plan.liftoff[k] + com_offset_m),
            apex_com_m=float(apex[k]),
            flight_s=float(2.0 * t_up),
            stance_s=float(b[_FLIGHT] - b[_COMPRESS]),
            touchdown_speed_m_per_s=float(plan.v_td[k]),
            drop_in_window=any(d.jump_index == k + 1 for d in drops),
            damage_in_window=bool(np.any((bad_phys >= b[_FALL]) & (bad_phys <= b[_CATCH]))),
            caught=not plan.missed[k],
            apex_reached=bool(plan.bounds[k, _CATCH] - plan.bounds[k, _FLIGHT] > t_up),
        ))
    return PotTruth(
        path=Path(path),
        experiment_id=experiment_id,
        started=started,
        rate_hz=rate_hz,
        counts_per_m=counts_per_m,
        zero_counts=zero_counts,
        com_offset_m=com_offset_m,
        start_mark_m=start_mark_m,
        jumps=tuple(jumps),
        drops=tuple(drops),
        damaged_lines=tuple(damaged),
        n_data_lines=n_lines,
        n_good_lines=n_lines - len(damaged),
        n_segments=len(seg_start_s),
        segment_start_s=tuple(seg_start_s),
        reboot_t_s=seg_start_s[1] if len(seg_start_s) > 1 else None,
        apex_top_m=tuple(float(x) for x in plan.apex_top),
    )
