"""The pure part of `record pot`: bytes received from the board in, the pot log's bytes and the live state out.

The file is the header of raw-formats section 5 followed by every received byte, in order. The column line
is the board's own when it sends one, else chosen from the first data line (3 fields: no mode column);
bytes before that first whole line (a line torn by connecting mid-stream) follow the column line, where the
reader counts them as damaged. The live state comes from the same code that ingests and segments the file
afterwards (`read_pot_log`, `segment_jumps`), run again on the growing file at each refresh, so the jumps
shown while recording are the ones `hopstudy jumps` finds in the file.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from hopstudy.jumps import Settings
from hopstudy.record.rig import Rig

_DATA_LINE = re.compile(rb"\s*[0-9]+,[0-9]+,[0-9]+(,[0-9]+)?\s*")
_COLUMN_LINE = re.compile(rb"\s*seq,t_ms,counts(,mode)?\s*")
_UNDECIDED_LIMIT = 1 << 16
WINDOW_FINAL_S = 1.0


@dataclass(frozen=True)
class LiveJump:
    """A jump whose window is complete: the trace runs past its search window."""

    jump_index: int
    t_release_s: float
    apex_m: float
    flags: tuple[str, ...]


@dataclass(frozen=True)
class PotLive:
    """What the live view shows, from the file as written so far."""

    lines: int
    samples: int
    damaged_lines: int
    dropped_packets: int
    reboots: int
    board_s: float
    com_m: float | None
    jumps: tuple[LiveJump, ...]
    jumps_found: int
    warnings: tuple[str, ...] = field(default=())


def _plain(value: float) -> str:
    """A plain decimal numeral the reader takes back exactly (no exponent, no lost digits)."""
    if float(value).is_integer():
        return str(int(value))
    text = repr(float(value))
    return format(value, ".17f").rstrip("0") if "e" in text else text


def pot_header(experiment_id: str, started: str, rig: Rig) -> bytes:
    """The '#' lines of raw-formats section 5, naming the rig (without the column line)."""
    return (
        "# hopstudy-stringpot 1\n"
        f"# experiment: {experiment_id}\n"
        f"# started: {started}\n"
        f"# rate_hz: {_plain(rig.rate_hz)}\n"
        f"# counts_per_m: {_plain(rig.counts_per_m)}\n"
        f"# zero_counts: {_plain(rig.zero_counts)}\n"
        f"# com_offset_m: {_plain(rig.com_offset_m)}\n"
        f"# rig: {rig.name} ({rig.source})\n"
    ).encode("ascii", "replace")


class PotStream:
    """Turns received bytes into file bytes (`feed`) and the file so far into live state (`analyse`)."""

    def __init__(self, experiment_id: str, started: str, rig: Rig, start_mark_m: float,
                 expected_jumps: int, settings: Settings | None = None):
        self.experiment_id = experiment_id
        self.rig = rig
        self.release_mark_m = start_mark_m + rig.com_offset_m
        self.expected_jumps = expected_jumps
        self.settings = settings or Settings()
        self._header = pot_header(experiment_id, started, rig)
        self._pending = bytearray()
        self._file = bytearray()
        self._body_lines = 0
        self._seen_gaps = 0
        self._seen_reboots = 0
        self._seen_jumps = 0
        self.live = PotLive(0, 0, 0, 0, 0, 0.0, None, (), 0)

    @property
    def header_written(self) -> bool:
        return bool(self._file)

    def feed(self, data: bytes, now_s: float = 0.0) -> bytes:
        """The bytes to append to the file for `data` just received (nothing until the column line is known)."""
        if self._file:
            self._file += data
            self._body_lines += data.count(b"\n")
            return data
        self._pending += data
        column, cut = self._decide()
        if column is None:
            return b""
        return self._start(column, cut)

    def finish(self) -> bytes:
        """The bytes still owed at the end: the header (with the full column line) when nothing decided it."""
        if self._file:
            return b""
        return self._start(b"seq,t_ms,counts,mode\n", None)

    def _decide(self) -> tuple[bytes | None, tuple[int, int] | None]:
        """The column line and, when the board sent it, where it sits in the pending bytes."""
        start = 0
        while True:
            end = self._pending.find(b"\n", start)
            if end < 0:
                break
            line = bytes(self._pending[start:end]).rstrip(b"\r")
            if _COLUMN_LINE.fullmatch(line):
                return b"", (start, end + 1)
            if _DATA_LINE.fullmatch(line):
                n_fields = line.count(b",") + 1
                return (b"seq,t_ms,counts,mode\n" if n_fields == 4 else b"seq,t_ms,counts\n"), None
            start = end + 1
        if len(self._pending) > _UNDECIDED_LIMIT:
            return b"seq,t_ms,counts,mode\n", None
        return None, None

    def _start(self, column: bytes, cut: tuple[int, int] | None) -> bytes:
        pending = bytes(self._pending)
        if cut is not None:
            a, b = cut
            column, pending = pending[a:b], pending[:a] + pending[b:]
        self._pending.clear()
        out = self._header + column + pending
        self._file += out
        self._body_lines += pending.count(b"\n")
        return out

    def current_com_m(self) -> float | None:
        """Centre-of-mass height from the last whole line received (None before one)."""
        end = self._file.rfind(b"\n")
        start = self._file.rfind(b"\n", 0, end) + 1 if end > 0 else -1
        if start < 0:
            return None
        fields = bytes(self._file[start:end]).split(b",")
        if len(fields) < 3 or not fields[2].strip().isdigit():
            return self.live.com_m
        return (int(fields[2]) - self.rig.zero_counts) / self.rig.counts_per_m + self.rig.com_offset_m

    def analyse(self, final: bool = False) -> PotLive:
        """Read the file so far (whole lines) as `hopstudy ingest` will, segment it as `hopstudy jumps`
        will, and note what is new since the last call: dropped packets, a reboot, jumps now complete (all
        of them when the recording is `final`)."""
        from hopstudy.ingest.stringpot import read_pot_log
        from hopstudy.jumps import segment_jumps

        if not self._file:
            return self.live
        end = self._file.rfind(b"\n") + 1
        log = read_pot_log(bytes(self._file[:end]), "<recording>", self.experiment_id)
        t_s = log.t_s
        seg = segment_jumps(
            t_s, log.com_m, release_mark_m=self.release_mark_m, segment=log.segment,
            gap_t_before_s=log.gap_t_before_s, gap_t_after_s=log.gap_t_after_s,
            gap_damaged_lines=log.gap_damaged_lines, expected_jumps=None, settings=self.settings,
        )
        t_end = float(t_s[-1]) if t_s.size else 0.0
        horizon = self.settings.search_forward_s + WINDOW_FINAL_S
        final = tuple(LiveJump(j.jump_index, j.t_release_s, j.apex_m, j.flags)
                      for j in seg.jumps if final or j.t_bottom_s + horizon <= t_end)
        warnings = []
        reboots = max(log.n_segments - 1, 0)
        for k in range(self._seen_gaps, int(log.gap_missing_packets.size)):
            what = "lost in damaged line(s)" if log.gap_damaged_lines[k] else "dropped"
            warnings.append(f"t={log.gap_t_before_s[k]:.1f} s: {int(log.gap_missing_packets[k])} packet(s) {what}")
        if reboots > self._seen_reboots:
            warnings.append(f"t={t_end:.1f} s: the board rebooted (seq and t_ms restarted); redo the jump in"
                            " progress")
        for j in final[self._seen_jumps:]:
            bad = [f for f in j.flags if f in ("dropped_packets", "damaged_lines", "reboot_in_window")]
            if bad:
                warnings.append(f"jump {j.jump_index}: {', '.join(bad)} in its window: redo it")
        self._seen_gaps = int(log.gap_missing_packets.size)
        self._seen_reboots = reboots
        self._seen_jumps = len(final)
        self.live = PotLive(
            lines=self._body_lines, samples=log.n_samples, damaged_lines=log.lines_damaged,
            dropped_packets=log.n_dropped_packets, reboots=reboots, board_s=t_end,
            com_m=float(log.com_m[-1]) if log.n_samples else None, jumps=final, jumps_found=seg.n_jumps,
            warnings=tuple(warnings))
        return self.live

    def done(self, now_s: float = 0.0) -> bool:
        """The protocol's jumps are complete and the robot is off the bed (caught, held or on the clamp)."""
        com = self.current_com_m()
        return (len(self.live.jumps) >= self.expected_jumps and com is not None
                and com > self.release_mark_m - self.settings.dip_below_mark_m)
