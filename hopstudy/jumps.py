"""Jump segmentation of string-pot height traces, apex heights and automatic flags.

Works on plain arrays (time on the ingest's `t_s` timeline, centre-of-mass height in metres, the
reboot segment of each sample, and the dropped-packet gaps), so it runs without a warehouse.

A jump is found from its stance: the trace dips well below the start mark only while the robot is
on the bed. From each dip's lowest point the search goes back to the release (a fixed-g free-fall
fit, starting at rest) and the touchdown (where the trace leaves the free-fall parabola), and
forward to the liftoff, the apex and the catch (where the trace joins and leaves one parabola fitted
over the flight). The apex is that parabola's vertex, so it is sub-sample and sits between the ends
of a plateau of equal counts; a plateau check guards the fit.

`flight_s` is the ballistic flight time the jump would have had without the catch: liftoff to the
return to liftoff height, `2 * (t_apex - t_liftoff)`. The ballistic check compares the measured rise
(apex minus liftoff height) with `g * flight_s**2 / 8`.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np
import pandas as pd

G_M_PER_S2 = 9.81

FLAG_ORDER = (
    "dropped_packets",
    "damaged_lines",
    "no_release",
    "no_flight",
    "no_apex",
    "ballistic_mismatch",
    "release_off_mark",
    "no_catch",
    "reboot_in_window",
    "jump_count",
)


@dataclass(frozen=True)
class Settings:
    """Tunable thresholds of the segmentation (defaults suit the paper's rig at 1 kHz)."""

    dip_below_mark_m: float = 0.06
    merge_dips_s: float = 0.08
    min_dip_s: float = 0.004
    search_back_s: float = 0.6
    search_forward_s: float = 0.8
    velocity_half_width: int = 4
    departure_m: float = 0.0006
    release_off_mark_m: float = 0.02
    ballistic_tolerance_m: float = 0.003
    ballistic_tolerance_frac: float = 0.08
    plateau_tolerance_m: float = 0.0015
    fit_rms_max_m: float = 0.0008
    min_flight_samples: int = 20
    min_rise_m: float = 0.005
    min_after_apex_s: float = 0.008
    catch_clearance_m: float = 0.005
    flight_g_tolerance_frac: float = 0.5
    g_m_per_s2: float = G_M_PER_S2


@dataclass(frozen=True)
class Jump:
    """One detected jump: event times (s, `t_s` timeline), centre-of-mass heights (m) and flags.

    `first_sample` / `last_sample` index the input arrays: the samples from the release to the catch
    (the jump's window), the ones a reviewer judges."""

    jump_index: int
    segment: int
    first_sample: int
    last_sample: int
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
    apex_m: float
    flight_s: float
    stance_s: float
    touchdown_speed_m_per_s: float
    rise_m: float
    ballistic_rise_m: float
    apex_fit_rms_m: float
    flags: tuple[str, ...] = field(default=())

    @property
    def auto_flags(self) -> str:
        return ",".join(self.flags)


@dataclass(frozen=True)
class Segmentation:
    """All jumps of one pot log, in time order (index from 1)."""

    jumps: tuple[Jump, ...]
    n_samples: int
    expected_jumps: int | None

    @property
    def n_jumps(self) -> int:
        return len(self.jumps)

    @property
    def n_flagged(self) -> int:
        return sum(1 for j in self.jumps if j.flags)

    def to_frame(self) -> pd.DataFrame:
        rows = []
        for j in self.jumps:
            row = asdict(j)
            row["auto_flags"] = j.auto_flags
            del row["flags"]
            rows.append(row)
        columns = [f for f in Jump.__dataclass_fields__ if f != "flags"] + ["auto_flags"]
        return pd.DataFrame(rows, columns=columns)


def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start (inclusive) and end (exclusive) indices of the True runs of `mask`."""
    edges = np.diff(mask.astype(np.int8), prepend=np.int8(0), append=np.int8(0))
    return np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)


def _velocity(t: np.ndarray, h: np.ndarray, k: int) -> np.ndarray:
    """Central-difference velocity over +-k samples, using the real sample times (gaps included)."""
    n = h.size
    if n < 2:
        return np.zeros(n)
    lo = np.clip(np.arange(n) - k, 0, n - 1)
    hi = np.clip(np.arange(n) + k, 0, n - 1)
    dt = t[hi] - t[lo]
    return np.divide(h[hi] - h[lo], dt, out=np.zeros(n), where=dt > 0)


def _quad_fit(t: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, float, float] | None:
    """Least-squares `h = c0 + c1 u + c2 u^2` with `u = t - tc`; returns (coeffs, tc, rms)."""
    n = t.size
    if n < 5:
        return None
    tc = float(t.mean())
    u = t - tc
    u2 = u * u
    s1, s2, s3, s4 = 0.0, float(u2.sum()), float(np.dot(u2, u)), float(np.dot(u2, u2))
    normal = np.array([[n, s1, s2], [s1, s2, s3], [s2, s3, s4]])
    rhs = np.array([h.sum(), np.dot(u, h), np.dot(u2, h)])
    try:
        coeffs = np.linalg.solve(normal, rhs)
    except np.linalg.LinAlgError:
        return None
    resid = coeffs[0] + coeffs[1] * u + coeffs[2] * u2 - h
    return coeffs, tc, float(np.sqrt(np.dot(resid, resid) / n))


def _free_fall_fit(t: np.ndarray, h: np.ndarray, g: float) -> tuple[float, float, float] | None:
    """Fit `h = h_r - g/2 (t - t_r)^2` (a fall from rest at t_r); returns (t_r, h_r, rms)."""
    if t.size < 5:
        return None
    tc = float(t.mean())
    u = t - tc
    y = h + 0.5 * g * u * u
    uu = float(np.dot(u, u))
    if uu <= 0:
        return None
    c1 = float(np.dot(u, y - y.mean()) / uu)
    c0 = float(y.mean())
    u_r = c1 / g
    h_r = c0 + 0.5 * g * u_r * u_r
    rms = float(np.sqrt(np.mean((c0 + c1 * u - y) ** 2)))
    return tc + u_r, h_r, rms


def _crossing(t: np.ndarray, r: np.ndarray, level: float, i: int, step: int) -> float:
    """Time where |r| reaches `level` between samples i-step and i (linear interpolation)."""
    j = i - step
    a, b = abs(r[j]), abs(r[i])
    if b == a:
        return float(t[i])
    return float(t[j] + (level - a) / (b - a) * (t[i] - t[j]))


def _departure(t: np.ndarray, r: np.ndarray, start: int, step: int, level: float) -> float | None:
    """Where the residual `r` (data minus fit) first grows away from the fit,
    walking from index `start` by `step` (+1 forward, -1 backward). The departure is found at
    `level` and `4 * level`; assuming quadratic growth the two crossings give its start."""
    window = np.abs(r[start:] if step > 0 else r[start::-1])
    if window.size < 3:
        return None
    big = window > 4 * level
    if not big.any():
        return None
    k2 = int(np.argmax(big))
    small = np.flatnonzero(window[:k2] <= level)
    if small.size == 0:
        return None
    k1 = min(int(small[-1]) + 1, k2)
    t1 = _crossing(t, r, level, start + step * k1, step)
    t2 = _crossing(t, r, 4 * level, start + step * k2, step)
    t0 = 2 * t1 - t2
    return t0 if step > 0 and t0 <= t1 or step < 0 and t0 >= t1 else t1


def _interp(t: np.ndarray, h: np.ndarray, at: float) -> float:
    i = int(np.clip(np.searchsorted(t, at), 1, t.size - 1))
    return float(np.interp(at, t[i - 1: i + 1], h[i - 1: i + 1]))


@dataclass
class _Found:
    values: dict
    flags: set


def _one_jump(t: np.ndarray, h: np.ndarray, ib: int, lo_limit: int, hi_limit: int,
              mark_m: float, s: Settings) -> _Found:
    g = s.g_m_per_s2
    flags: set[str] = set()
    nan = float("nan")
    vals = {"t_bottom_s": float(t[ib]), "bottom_m": float(h[ib])}
    a = max(lo_limit, int(np.searchsorted(t, t[ib] - s.search_back_s)))
    b = min(hi_limit, int(np.searchsorted(t, t[ib] + s.search_forward_s)))
    va = _velocity(t[a:b], h[a:b], s.velocity_half_width)  # va[i - a] is the velocity at sample i
    # Release and touchdown, before the bottom.
    i_td0 = a + int(np.argmin(va[: ib + 1 - a]))
    v_td0 = -float(va[i_td0 - a])
    t_rel = t_td = nan
    h_rel = h_td = nan
    if v_td0 > 0.2:
        tau = v_td0 / g
        t0 = t[i_td0] - tau
        sel = slice(int(np.searchsorted(t, t0 + 0.3 * tau)), int(np.searchsorted(t, t[i_td0] - 0.35 * tau)))
        fit = _free_fall_fit(t[sel], h[sel], g)
        if fit is not None and fit[2] < 0.002:
            t_rel, h_rel, _ = fit
            j0 = max(a, int(np.searchsorted(t, t_rel)) - 1)
            r = h[j0: ib + 1] - (h_rel - 0.5 * g * np.maximum(t[j0: ib + 1] - t_rel, 0.0) ** 2)
            start = max(0, int(np.searchsorted(t[j0: ib + 1], t[i_td0] - 0.25 * tau)))
            dep = _departure(t[j0: ib + 1], r, start, +1, s.departure_m)
            t_td = dep if dep is not None else float(t[i_td0])
            t_td = min(max(t_td, t_rel), float(t[ib]))
            h_td = h_rel - 0.5 * g * (t_td - t_rel) ** 2
    if not np.isfinite(t_rel):
        flags.add("no_release")
        t_td = float(t[i_td0])
        h_td = float(h[i_td0])
        first = a
        t_rel, h_rel = float(t[a]), float(h[a])
    else:
        first = max(lo_limit, int(np.searchsorted(t, t_rel, side="right")) - 1)
        if abs(h_rel - mark_m) > s.release_off_mark_m:
            flags.add("release_off_mark")
    vals.update(t_release_s=float(t_rel), release_m=float(h_rel), t_touchdown_s=float(t_td),
                touchdown_m=float(h_td), touchdown_speed_m_per_s=float(g * (t_td - t_rel))
                if "no_release" not in flags else v_td0)
    # Liftoff, apex and catch, after the bottom.
    after = va[ib - a:]
    out = dict.fromkeys(("t_liftoff_s", "t_apex_s", "t_catch_s", "liftoff_m", "apex_m", "flight_s", "stance_s",
                         "rise_m", "ballistic_rise_m", "apex_fit_rms_m"), nan)
    last = b - 1
    if after.size < 10 or after.max() < 0.3:
        flags.add("no_flight")
        vals.update(out)
        return _Found({**vals, "first": first, "last": last}, flags)
    i_lo0 = ib + int(np.argmax(after))
    down = np.flatnonzero(va[i_lo0 - a:] <= 0.0)
    if down.size == 0:
        flags.update(("no_flight", "no_apex"))
        vals.update(out)
        return _Found({**vals, "first": first, "last": last}, flags)
    i_ap0 = i_lo0 + int(down[0])
    half = 0.6 * (t[i_ap0] - t[i_lo0])
    sel = slice(int(np.searchsorted(t, t[i_ap0] - half)), int(np.searchsorted(t, t[i_ap0] + 0.02)))
    fit = _quad_fit(t[sel], h[sel])
    if fit is None or fit[0][2] >= 0:
        flags.add("no_flight")
        vals.update(out)
        return _Found({**vals, "first": first, "last": last}, flags)
    lo_i, hi_i = ib, b
    t_lo = t_catch = None
    for _ in range(2):
        coeffs, tc, _ = fit
        u = t[lo_i:hi_i] - tc
        r = h[lo_i:hi_i] - (coeffs[0] + coeffs[1] * u + coeffs[2] * u * u)
        t_vertex = tc - coeffs[1] / (2 * coeffs[2])
        k_ap = int(np.clip(np.searchsorted(t[lo_i:hi_i], t_vertex), 0, hi_i - lo_i - 1))
        t_lo = _departure(t[lo_i:hi_i], r, k_ap, -1, s.departure_m)
        t_catch = _departure(t[lo_i:hi_i], r, k_ap, +1, s.departure_m)
        t_lo = t_lo if t_lo is not None else float(t[i_lo0])
        if t_catch is None:
            flags.add("no_catch")
            t_catch = float(t[hi_i - 1])
        sel = slice(int(np.searchsorted(t, t_lo + 0.004)), int(np.searchsorted(t, t_catch - 0.004)))
        new = _quad_fit(t[sel], h[sel])
        if new is None or new[0][2] >= 0:
            break
        fit = new
    coeffs, tc, rms = fit
    n_flight = sel.stop - sel.start
    t_apex = tc - coeffs[1] / (2 * coeffs[2])
    apex = coeffs[0] - coeffs[1] ** 2 / (4 * coeffs[2])
    h_lo = _interp(t, h, t_lo)
    flight = 2.0 * (t_apex - t_lo)
    rise = apex - h_lo
    ballistic = g * flight**2 / 8.0
    last = min(hi_limit - 1, int(np.searchsorted(t, t_catch)))
    out.update(t_liftoff_s=float(t_lo), t_apex_s=float(t_apex), t_catch_s=float(t_catch), liftoff_m=h_lo,
               apex_m=float(apex), flight_s=float(flight), stance_s=float(t_lo - t_td), rise_m=float(rise),
               ballistic_rise_m=float(ballistic), apex_fit_rms_m=rms)
    fitted_g = -2.0 * coeffs[2]
    if (n_flight < s.min_flight_samples or rise < s.min_rise_m
            or abs(fitted_g - g) > s.flight_g_tolerance_frac * g):
        flags.add("no_flight")
    in_flight = slice(int(np.searchsorted(t, t_lo)), last + 1)
    top = float(h[in_flight].max()) if in_flight.stop > in_flight.start else nan
    t_after = t_catch - t_apex
    if (not (t_lo < t_apex < t_catch) or t_after < s.min_after_apex_s or rms > s.fit_rms_max_m
            or not abs(top - apex) <= s.plateau_tolerance_m):
        flags.add("no_apex")
    if abs(rise - ballistic) > max(s.ballistic_tolerance_m, s.ballistic_tolerance_frac * abs(rise)):
        flags.add("ballistic_mismatch")
    # A catch stops the fall above the bed; a flight that follows its parabola back down to the bed
    # surface (where the robot touched down, or lifted off when no touchdown was found) landed again.
    bed_m = h_td if "no_release" not in flags and np.isfinite(h_td) else h_lo
    u_catch = t_catch - tc
    catch_fit_m = coeffs[0] + coeffs[1] * u_catch + coeffs[2] * u_catch * u_catch
    if catch_fit_m < bed_m + s.catch_clearance_m:
        flags.add("no_catch")
    vals.update(out)
    return _Found({**vals, "first": first, "last": last}, flags)


def _segment_one(t: np.ndarray, h: np.ndarray, mark_m: float, s: Settings) -> list[_Found]:
    low = h < mark_m - s.dip_below_mark_m
    starts, ends = _runs(low)
    if starts.size == 0:
        return []
    keep_start = np.r_[True, t[starts[1:]] - t[ends[:-1] - 1] > s.merge_dips_s]
    group = np.cumsum(keep_start) - 1
    g_start = starts[keep_start]
    g_end = np.zeros(g_start.size, dtype=np.int64)
    np.maximum.at(g_end, group, ends)
    long_enough = t[g_end - 1] - t[g_start] >= s.min_dip_s
    g_start, g_end = g_start[long_enough], g_end[long_enough]
    found: list[_Found] = []
    for k, (a, b) in enumerate(zip(g_start.tolist(), g_end.tolist())):
        ib = a + int(np.argmin(h[a:b]))
        lo_limit = found[-1].values["last"] + 1 if found else 0
        hi_limit = int(g_start[k + 1]) if k + 1 < g_start.size else t.size
        if ib <= lo_limit:
            continue
        jump = _one_jump(t, h, ib, lo_limit, hi_limit, mark_m, s)
        if found and jump.values["t_release_s"] < found[-1].values["t_catch_s"] + 0.05:
            # No fall from rest since the last flight: the hand dipped the robot while catching it, or it
            # landed again uncaught (which the catch-height check of that jump flags). Not a new jump.
            continue
        found.append(jump)
    return found


def segment_jumps(
    t_s: np.ndarray,
    com_m: np.ndarray,
    *,
    release_mark_m: float,
    segment: np.ndarray | None = None,
    gap_t_before_s: np.ndarray | None = None,
    gap_t_after_s: np.ndarray | None = None,
    gap_damaged_lines: np.ndarray | None = None,
    expected_jumps: int | None = 25,
    settings: Settings = Settings(),
) -> Segmentation:
    """Find every jump in one pot log's trace.

    `release_mark_m` is the start mark as a centre-of-mass height (the protocol's 0.42 m on the
    pot plus the header's `com_offset_m`). Gaps are the dropped-packet gaps (`pot_gaps`); a gap with
    damaged lines inside it flags `damaged_lines` instead of `dropped_packets`. When no gaps are
    given they are inferred from the sample times."""
    t = np.ascontiguousarray(t_s, dtype=np.float64)
    h = np.ascontiguousarray(com_m, dtype=np.float64)
    n = t.size
    seg = np.zeros(n, dtype=np.int64) if segment is None else np.asarray(segment)
    cuts = np.flatnonzero(np.diff(seg)) + 1
    bounds = np.concatenate(([0], cuts, [n])).astype(np.int64)
    found: list[tuple[int, int, _Found]] = []
    for k in range(bounds.size - 1):
        a, b = int(bounds[k]), int(bounds[k + 1])
        if b - a < 10:
            continue
        for f in _segment_one(t[a:b], h[a:b], release_mark_m, settings):
            found.append((int(seg[a]), a, f))
    if gap_t_before_s is None:
        dt = np.diff(t)
        step = np.median(dt) if dt.size else 0.001
        at = np.flatnonzero((dt > 1.5 * step) & (np.diff(seg) == 0))
        gap_t_before_s, gap_t_after_s = t[at], t[at + 1]
    before = np.asarray(gap_t_before_s, dtype=float)
    after = np.asarray(gap_t_after_s, dtype=float)
    damaged = np.zeros(before.size) if gap_damaged_lines is None else np.asarray(gap_damaged_lines)
    seg_start_t = t[bounds[1:-1]] if bounds.size > 2 else np.array([])
    jumps = []
    for index, (segment_no, offset, f) in enumerate(found, start=1):
        v = f.values
        flags = set(f.flags)
        lo, hi = v["t_release_s"], v["t_catch_s"] if np.isfinite(v["t_catch_s"]) else t[offset + v["last"]]
        hit = (after > lo) & (before < hi)
        if np.any(hit & (damaged == 0)):
            flags.add("dropped_packets")
        if np.any(hit & (damaged > 0)):
            flags.add("damaged_lines")
        if np.any((seg_start_t > lo) & (seg_start_t <= hi)):
            flags.add("reboot_in_window")
        jumps.append((index, segment_no, offset, v, flags))
    count_off = expected_jumps is not None and len(jumps) != expected_jumps
    out = []
    for index, segment_no, offset, v, flags in jumps:
        if count_off:
            flags.add("jump_count")
        out.append(Jump(
            jump_index=index,
            segment=segment_no,
            first_sample=offset + int(v["first"]),
            last_sample=offset + int(v["last"]),
            **{k: float(v[k]) for k in (
                "t_release_s", "t_touchdown_s", "t_bottom_s", "t_liftoff_s", "t_apex_s", "t_catch_s",
                "release_m", "touchdown_m", "bottom_m", "liftoff_m", "apex_m", "flight_s", "stance_s",
                "touchdown_speed_m_per_s", "rise_m", "ballistic_rise_m", "apex_fit_rms_m")},
            flags=tuple(f for f in FLAG_ORDER if f in flags),
        ))
    return Segmentation(tuple(out), n, expected_jumps)


DEFAULT_EXPECTED_JUMPS = 25
DEFAULT_START_MARK_M = 0.42


def signal_sha256(t_ms: np.ndarray, counts: np.ndarray) -> str:
    """Hash of the judged samples: the window's board times and raw counts, as little-endian int64."""
    data = np.stack([np.asarray(t_ms, dtype="<i8"), np.asarray(counts, dtype="<i8")], axis=1)
    return hashlib.sha256(np.ascontiguousarray(data).tobytes()).hexdigest()


_NOTES = {
    "no_release": "no free fall from rest found before the stance",
    "no_flight": "no clear ballistic flight after the stance",
    "no_apex": "apex not clear (caught before the top, or the flight fit and the highest samples disagree)",
}


def _note(flags: tuple[str, ...], apex_m: float) -> str | None:
    parts = [_NOTES[f] for f in flags if f in _NOTES]
    if not np.isfinite(apex_m):
        parts.append("apex not computed")
    return "; ".join(parts) or None


@dataclass(frozen=True)
class JumpsReport:
    """What `segment_all` did: logs read, jumps found and flagged, detections marked stale, speed."""

    n_logs: int
    n_samples: int
    n_jumps: int
    n_flagged: int
    n_stale_marked: int
    seconds: float
    samples_per_s: float
    experiments: pd.DataFrame = field(compare=False, repr=False)
    back_to_pending: tuple[str, ...] = ()
    n_kept: int = 0


def _expected_for(wh, protocol) -> Callable[[str, str], tuple[int, float]]:
    """Per pot log (experiment id, SHA-256): the expected jump count and the start mark. The count is
    the experiment sheet's `jumps` when the sheet is ingested (the experimenter's count of what was
    performed, e.g. 24 with the reason in the notes), else the protocol's: the given protocol, the
    experiment's stored protocol, the newest stored one, or the paper's 25 jumps. The start mark
    comes from that protocol (0.42 m by default)."""
    from hopstudy.protocol import stored_protocol
    from hopstudy.store import jumps_sql, plan_sql

    by_pot, by_sheet = jumps_sql.sheet_jump_counts(wh)
    cache: dict[str | None, tuple[int, float]] = {}

    def lookup(pid: str | None) -> tuple[int, float]:
        if protocol is not None:
            return protocol.experiment.jumps, protocol.experiment.start_mark_m
        if pid not in cache:
            content = plan_sql.load_protocol_json(wh, pid) if wh.has_relation("protocols") else None
            if content is None:
                cache[pid] = (DEFAULT_EXPECTED_JUMPS, DEFAULT_START_MARK_M)
            else:
                p = stored_protocol(content, f"{wh.path}: stored protocol {pid}")
                cache[pid] = (p.experiment.jumps, p.experiment.start_mark_m)
        return cache[pid]

    by_experiment = jumps_sql.experiment_protocol_ids(wh)

    def expected(experiment_id: str, source_sha256: str) -> tuple[int, float]:
        jumps, mark_m = lookup(by_experiment.get(experiment_id))
        sheet = by_pot.get(source_sha256, by_sheet.get(experiment_id))
        return (sheet if sheet is not None else jumps), mark_m

    return expected


def _segmentation_key(expected: int | None, mark_m: float, settings: Settings) -> str:
    """What a log's detections depend on besides its bytes."""
    import hashlib

    import hopstudy

    text = f"{expected}|{mark_m!r}|{settings!r}|{hopstudy.__version__}"
    return hashlib.sha256(text.encode()).hexdigest()


_STORED_FIELDS = tuple(f for f in Jump.__dataclass_fields__ if f not in ("flags", "first_sample", "last_sample"))


def _add_detections(into: dict[str, list], result: Segmentation, trace: dict[str, np.ndarray], experiment_id: str,
                    source_sha256: str, expected: int | None, key: str) -> None:
    """Append one log's jumps to the `jump_detections` columns in `into`, with their signal hashes and
    line numbers."""
    t_ms, counts, line_no = trace["t_ms"], trace["counts"], trace["line_no"]
    for j in result.jumps:
        a, b = j.first_sample, j.last_sample
        for name in _STORED_FIELDS:
            into[name].append(getattr(j, name))
        into["auto_flags"].append(j.auto_flags)
        into["signal_sha256"].append(signal_sha256(t_ms[a: b + 1], counts[a: b + 1]))
        into["first_line_no"].append(int(line_no[a]))
        into["last_line_no"].append(int(line_no[b]))
        into["n_window_samples"].append(b - a + 1)
        into["experiment_id"].append(experiment_id)
        into["source_sha256"].append(source_sha256)
        into["jump_id"].append(f"{experiment_id}/{j.jump_index}")
        into["expected_jumps"].append(expected)
        into["segmentation_key"].append(key)
        into["note"].append(_note(j.flags, j.apex_m))


def segment_all(wh, protocol=None, settings: Settings = Settings(), everything: bool = False) -> JumpsReport:
    """Segment the current pot logs in the warehouse and store their jumps (`jump_detections`, seen
    through the `jumps` view); detections of superseded pot logs are marked stale. A log already
    segmented from the same bytes with the same expected count, start mark, thresholds and hopstudy
    version keeps its detections (the result would be identical) unless `everything` is set."""
    import time

    from hopstudy.errors import HopstudyError
    from hopstudy.store import jumps_sql

    started = time.perf_counter()
    logs = jumps_sql.current_pot_logs(wh)
    dup = logs[logs.experiment_id.duplicated(keep=False) & logs.experiment_id.notna()]
    if len(dup):
        first = dup.iloc[0]
        paths = ", ".join(dup[dup.experiment_id == first.experiment_id].path)
        raise HopstudyError(f"{paths}: two current pot logs for experiment {first.experiment_id}; "
                            "supersede one before segmenting")
    missing = logs[logs.experiment_id.isna()]
    if len(missing):
        raise HopstudyError(f"{missing.iloc[0].path}: pot log has no experiment id (header or --experiment)")
    expected_for = _expected_for(wh, protocol)
    decided_before = jumps_sql.decided_jump_ids(wh)
    n_stale = jumps_sql.mark_stale_detections(wh, list(logs.source_sha256))
    done = {} if everything else jumps_sql.segmentation_keys(wh)
    kept_counts = jumps_sql.detection_counts(wh)
    per_experiment, n_samples, n_jumps, n_flagged, seg_seconds = [], 0, 0, 0, 0.0
    n_kept = 0
    todo = {}
    for row in logs.itertuples(index=False):
        expected, mark_m = expected_for(row.experiment_id, row.source_sha256)
        key = _segmentation_key(expected, mark_m, settings)
        if done.get(row.source_sha256) == key:
            kept = kept_counts.get(row.source_sha256, (0, 0))
            per_experiment.append((row.experiment_id, row.path, kept[0], kept[1], expected))
            n_jumps += kept[0]
            n_flagged += kept[1]
            n_kept += 1
            continue
        todo[row.source_sha256] = (row, expected, mark_m, key, len(per_experiment))
        per_experiment.append(None)
    gaps_by_log = jumps_sql.pot_gaps(wh, list(todo))
    columns: dict[str, list] = {name: [] for name in (*_STORED_FIELDS, "auto_flags", "signal_sha256", "first_line_no",
                                                      "last_line_no", "n_window_samples", "experiment_id",
                                                      "source_sha256", "jump_id", "expected_jumps",
                                                      "segmentation_key", "note")}
    for sha, trace, com_offset in jumps_sql.pot_traces(wh, list(todo)):
        row, expected, mark_m, key, slot = todo[sha]
        gaps = gaps_by_log[sha]
        t0 = time.perf_counter()
        result = segment_jumps(
            trace["t_s"], trace["com_m"], release_mark_m=mark_m + com_offset, segment=trace["segment"],
            gap_t_before_s=gaps["t_before_s"], gap_t_after_s=gaps["t_after_s"],
            gap_damaged_lines=gaps["damaged_lines"], expected_jumps=expected, settings=settings,
        )
        seg_seconds += time.perf_counter() - t0
        _add_detections(columns, result, trace, row.experiment_id, sha, expected, key)
        per_experiment[slot] = (row.experiment_id, row.path, result.n_jumps, result.n_flagged, expected)
        n_samples += int(trace["t_s"].size)
        n_jumps += result.n_jumps
        n_flagged += result.n_flagged
    jumps_sql.replace_detections(wh, list(todo), pd.DataFrame(columns))
    seconds = time.perf_counter() - started
    back = tuple(sorted(decided_before - jumps_sql.decided_jump_ids(wh), key=_jump_order))
    return JumpsReport(
        n_logs=len(logs), n_samples=n_samples, n_jumps=n_jumps, n_flagged=n_flagged, n_stale_marked=n_stale,
        seconds=seconds, samples_per_s=n_samples / seg_seconds if seg_seconds > 0 else float("nan"),
        experiments=pd.DataFrame(per_experiment, columns=["experiment_id", "path", "jumps", "flagged",
                                                          "expected_jumps"]),
        back_to_pending=back, n_kept=n_kept,
    )


def _jump_order(jump_id: str) -> tuple[str, int]:
    exp, _, index = jump_id.rpartition("/")
    return exp, int(index) if index.isdigit() else 0


def flight_parabola(t_s: np.ndarray, com_m: np.ndarray, t_liftoff_s: float, t_catch_s: float,
                    n_points: int = 61) -> tuple[np.ndarray, np.ndarray] | None:
    """The parabola fitted over a flight (as the segmentation fits it), sampled on `n_points` times
    from liftoff to catch; None when the flight has too few samples."""
    t = np.asarray(t_s, dtype=float)
    h = np.asarray(com_m, dtype=float)
    sel = (t >= t_liftoff_s + 0.004) & (t <= t_catch_s - 0.004)
    fit = _quad_fit(t[sel], h[sel])
    if fit is None:
        return None
    coeffs, tc, _ = fit
    grid = np.linspace(t_liftoff_s, t_catch_s, n_points)
    u = grid - tc
    return grid, coeffs[0] + coeffs[1] * u + coeffs[2] * u * u
