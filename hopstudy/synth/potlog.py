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

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import datetime, timedelta, timezone
from pathlib import Path

import numpy as np

from hopstudy.errors import HopstudyError
from hopstudy.synth.rows import BLOCK_ROWS, IntRows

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


# Controller mode in each phase: 0 held or resting, 1 falling, in compression, flying or caught, 2 extending.
_PHASE_MODE = (0, 0, 0, 1, 1, 2, 1, 1, 1, 0)
_RAMPED = (_LOWER, _COMPRESS, _EXTEND, _RAISE)  # phases shaped by the fraction of the phase gone by


def _top_height(t: np.ndarray, plan: _Plan, wobble) -> tuple[np.ndarray, np.ndarray]:
    """Height of the robot's top and the controller mode at physical times `t` (sorted), computed over
    the runs of samples that fall in one phase of one jump (each sample's value is what it would be
    alone: the run only makes that phase's constants scalars)."""
    n = len(plan.hold)
    g = G_M_PER_S2
    b = plan.bounds
    flat = b[:, :_N_PHASES].ravel()
    if np.all(flat[1:] >= flat[:-1]):
        starts = np.searchsorted(t, flat, side="left")
        starts[0] = 0
        runs = [(j, int(starts[j]), int(starts[j + 1]) if j + 1 < flat.size else t.size) for j in range(flat.size)]
    else:  # phases out of order: each sample's phase is the last boundary at or before it
        idx = np.clip(np.searchsorted(flat, t, side="right") - 1, 0, flat.size - 1)
        cuts = [0, *(np.flatnonzero(idx[1:] != idx[:-1]) + 1).tolist(), t.size]
        runs = [(int(idx[a]), a, c) for a, c in itertools.pairwise(cuts)]
    comp_len = b[:, _COMPRESS + 1] - b[:, _COMPRESS]
    ext_len = b[:, _EXTEND + 1] - b[:, _EXTEND]
    dec_len = b[:, _CATCH + 1] - b[:, _CATCH]
    v_catch = (plan.hand_top - plan.catch_top) * 2.0 / dec_len
    w_hand = wobble(b[:, _HAND])
    w_raise = wobble(b[:, _RAISE])
    resting = np.where(plan.missed, 0.0, 0.5)  # in the bed the hand's wobble does not reach the robot
    hand_end = plan.hand_top + resting * (w_raise - w_hand)
    h = np.empty_like(t)
    mode = np.empty(t.shape, dtype=np.uint8)
    for j, a, c in runs:
        if a >= c:
            continue
        k, ph = divmod(j, _N_PHASES)
        start = flat[j]
        end = flat[j + 1] if ph < _N_PHASES - 1 else b[k, -1]
        tt = t[a:c]
        tau = tt - start
        if ph in _RAMPED or (ph == _CATCH and plan.missed[k]):
            s = np.clip(tau / np.maximum(end - start, 1e-12), 0.0, 1.0)
        if ph == _REST:
            out = plan.clamp[k]
        elif ph == _LOWER:
            out = _cosine_ramp(plan.clamp[k], plan.hold[k], s) + wobble(tt) * s
        elif ph == _HOLD:
            out = plan.hold[k] + wobble(tt)
        elif ph == _FALL:
            out = plan.release[k] - 0.5 * g * tau**2
        elif ph == _COMPRESS:
            out = _hermite(plan.touchdown[k], -plan.v_td[k] * comp_len[k], plan.bottom[k], 0.0, s)
        elif ph == _EXTEND:
            out = _hermite(plan.bottom[k], 0.0, plan.liftoff[k], plan.v_lo[k] * ext_len[k], s)
        elif ph == _FLIGHT:
            out = plan.liftoff[k] + plan.v_lo[k] * tau - 0.5 * g * tau**2
        elif ph == _CATCH and plan.missed[k]:
            out = _hermite(plan.catch_top[k], -plan.v_land[k] * dec_len[k], plan.bed_rest[k], 0.0, s)
        elif ph == _CATCH:
            out = plan.catch_top[k] + v_catch[k] * tau - 0.5 * v_catch[k] / dec_len[k] * tau**2
        elif ph == _HAND:
            out = plan.hand_top[k] + resting[k] * (wobble(tt) - w_hand[k])
        else:
            out = (_cosine_ramp(hand_end[k], plan.clamp[k + 1], s)
                   + resting[k] * (wobble(tt) - w_raise[k]) * (1 - s))
        h[a:c] = out
        mode[a:c] = _PHASE_MODE[ph]
    after_all = t >= b[-1, -1]
    h[after_all] = plan.clamp[n]
    mode[after_all] = 0
    return h, mode


def _board_samples(n_board: int, rate_hz: int, plan: _Plan, wobble, counts_per_m: float, zero_counts: int,
                   noise: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ADC counts and controller mode of every board sample."""
    top, mode = _top_height(np.arange(n_board) / rate_hz, plan, wobble)
    counts = np.empty(n_board, dtype=np.uint16)
    for a in range(0, n_board, BLOCK_ROWS):
        b = min(a + BLOCK_ROWS, n_board)
        block = np.rint(top[a:b] * counts_per_m + zero_counts + noise[a:b])
        counts[a:b] = np.clip(block, 0, 4095, out=block)
    return counts, mode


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
    counts, mode = _board_samples(n_board, rate_hz, plan, wobble, counts_per_m, zero_counts,
                                  rng.normal(0.0, noise_counts, n_board))

    windows = plan.bounds[:, [_FALL, _CATCH]]  # physical release .. catch

    def in_window(tp: float) -> int | None:
        hit = np.flatnonzero((windows[:, 0] <= tp) & (tp <= windows[:, 1]))
        return int(hit[0]) + 1 if hit.size else None

    # Board packet numbering: seq and t_ms advance once per board sample.
    seq_start = damage.seq_start
    if damage.seq_wrap_at_s is not None:
        seq_start = (SEQ_MODULO - round(damage.seq_wrap_at_s * rate_hz)) % SEQ_MODULO
    keep = np.ones(n_board, dtype=bool)
    reboot_first = None
    if damage.reboot_at_s is not None:
        i0 = round(damage.reboot_at_s * rate_hz)
        i1 = round((damage.reboot_at_s + damage.reboot_gap_s) * rate_hz)
        if not (0 < i0 < i1 < n_board):
            raise HopstudyError("potlog: reboot must fall inside the log")
        keep[i0:i1] = False
        reboot_first = i1

    def seq_t_ms(board_index):
        """The board's packet number and clock of board samples (ints or an int64 array)."""
        seq = (seq_start + board_index) % SEQ_MODULO
        t_ms = damage.t_ms_start + board_index
        if reboot_first is not None:
            after = board_index >= reboot_first
            seq = np.where(after, (board_index - reboot_first) % SEQ_MODULO, seq)
            t_ms = np.where(after, damage.reboot_t_ms + board_index - reboot_first, t_ms)
        return seq, t_ms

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
    if damage.drops_outside:
        free = np.flatnonzero(avoid_windows(0.5))
        drop_starts += [int(i) for i in rng.choice(free, damage.drops_outside, replace=False)]
    drop_starts += [round(t * rate_hz) for t in damage.drops_at_s]
    for i in drop_starts:
        keep[i: i + damage.drop_packets] = False

    rows = np.flatnonzero(keep)
    # The ingest's timeline: t_ms / 1000, after a reboot shifted to follow on from the last sample before it.
    first1 = None if reboot_first is None else int(np.searchsorted(rows, reboot_first))

    def t_s_row(pos: int) -> float:
        t_s = int(seq_t_ms(rows[pos])[1]) / 1000.0
        return t_s if first1 is None or pos < first1 else t_s + offset

    def segment_of(row: int) -> int:
        return int(reboot_first is not None and row >= reboot_first)

    seg_start_s = [float(t_s_row(0))]
    phys_to_ts = [(rows[0] / rate_hz, t_s_row(0))]
    if first1 is not None:
        offset = t_s_row(first1 - 1) + 0.001
        seg_start_s.append(float(t_s_row(first1)))
        phys_to_ts.append((rows[first1] / rate_hz, t_s_row(first1)))

    def to_ts(tp: float) -> tuple[float, int]:
        seg = 1 if (reboot_first is not None and tp >= reboot_first / rate_hz) else 0
        p0, s0 = phys_to_ts[seg]
        return float(tp - p0 + s0), seg

    drops = []
    for i in sorted(set(drop_starts)):
        pos = np.searchsorted(rows, i)
        if pos == 0 or pos >= rows.size:
            continue
        before, after = rows[pos - 1], rows[pos]
        drops.append(DropTruth(float(t_s_row(pos - 1)), float(t_s_row(pos)), int(after - before - 1),
                               segment_of(rows[pos]), in_window(i / rate_hz)))

    # Lines, then line damage spliced in outside the windows.
    every_row = rows.size == n_board

    def block(a: int, b: int) -> list[np.ndarray]:
        board_index = np.arange(a, b) if every_row else rows[a:b]
        pick = slice(a, b) if every_row else board_index
        return [*seq_t_ms(board_index), counts[pick]] + ([mode[pick]] if mode_column else [])

    body = IntRows(block, rows.size, 4 if mode_column else 3)
    offsets = body.offsets
    n_rows = rows.size
    n_line_damage = damage.merged_lines + damage.non_ascii_lines + damage.non_numeric_lines
    chosen = np.array([], int)
    if n_line_damage:
        free_rows = np.flatnonzero(avoid_windows(0.3)[rows])
        free_rows = free_rows[(free_rows > 0) & (free_rows < n_rows - 3)]
        chosen = np.sort(rng.choice(free_rows, n_line_damage, replace=False))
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
            t_rows = rows / rate_hz
            window_rows = np.flatnonzero((t_rows > a + 0.01) & (t_rows < b - 0.01))
            inside.append(int(rng.choice(window_rows)))
        keep_out = ~np.isin(chosen, np.concatenate([np.asarray(inside) + d for d in (-2, -1, 0, 1, 2)]))
        pairs = sorted([(int(r), str(kd)) for r, kd in zip(chosen[keep_out], list(kinds[keep_out]))]
                       + [(r, "non_numeric") for r in inside])
        chosen = np.array([r for r, _ in pairs], dtype=np.int64)
        kinds = np.array([kd for _, kd in pairs], dtype=object)

    def row_text(r: int) -> str:
        return body.row(r).decode("ascii").rstrip("\n")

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
    text_of = memoryview(body.buffer)
    damaged: list[DamagedLine] = []
    bad_rows: list[int] = []
    cursor = 0
    line_no = HEADER_LINES
    for r in sorted(replacements):
        text, consumed, reason = replacements[r]
        pieces.append(text_of[offsets[cursor]: offsets[r]])
        line_no += r - cursor + 1
        pieces.append(text)
        damaged.append(DamagedLine(line_no, reason))
        bad_rows += list(range(r, r + consumed))
        cursor = r + consumed
    n_lines = line_no - HEADER_LINES + (n_rows - cursor)
    if damage.truncated_last_line:
        last = n_rows - 1
        pieces.append(text_of[offsets[cursor]: offsets[last]])
        full = text_of[offsets[last]: offsets[last + 1]]
        pieces.append(full[: max(1, len(full) // 2)])
        damaged.append(DamagedLine(HEADER_LINES + n_lines, "truncated last line"))
        bad_rows.append(last)
    else:
        pieces.append(text_of[offsets[cursor]:])
    with Path(path).open("wb") as fh:
        fh.writelines(pieces)

    bad_phys = rows[bad_rows] / rate_hz if bad_rows else np.array([])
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
