"""Replay a pot or charger log to a pseudo-terminal, paced by the log's own clock, so a recording can be
practised (and tested) through the real serial path.

A pot log is played as the board sends it: its body lines only (the laptop writes the header), each at its
`t_ms` (the reader's `t_s` timeline, so a reboot does not stall the replay). A charger log is played whole,
each record at its `time_ms`. The replay waits until a reader opens the port and has set it up, and after the last byte
until the reader has taken everything in (nothing unread for 0.1 s); then it holds the port open until
the reader closes it (or it is stopped), so the end of a replay is not a pulled cable.
"""

from __future__ import annotations

import fcntl
import os
import select
import signal
import struct
import termios
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

DRAIN_TIMEOUT_S = 30.0
QUIET_S = 0.1
# A reader sets the port up just after opening it and pyserial then discards what is waiting, so bytes sent
# in that moment would be missing from the recording's start (as a board's are before the laptop connects).
# A probe of its lock could collide with it taking the lock, so the replay waits this long instead.
SETTLE_S = 0.25


@dataclass(frozen=True)
class ReplayPlan:
    """The bytes to send, where each line ends, and when (seconds on the log's clock, from 0)."""

    data: bytes
    line_end: np.ndarray
    at_s: np.ndarray

    @property
    def duration_s(self) -> float:
        return float(self.at_s[-1]) if self.at_s.size else 0.0


def _line_ends(data: bytes) -> np.ndarray:
    ends = np.flatnonzero(np.frombuffer(data, np.uint8) == 10) + 1
    if not data.endswith(b"\n") and data:
        ends = np.append(ends, len(data))
    return ends.astype(np.int64)


def _hold_times(n_lines: int, index: np.ndarray, t_s: np.ndarray) -> np.ndarray:
    """Per line, the time of the last timed line at or before it (lines before the first: the first's)."""
    at = np.full(n_lines, -1, np.int64)
    at[index] = np.arange(index.size)
    filled = np.maximum.accumulate(at)
    filled[filled < 0] = 0
    times = t_s[filled] if t_s.size else np.zeros(n_lines)
    return times - (times[0] if n_lines else 0.0)


def pot_replay(data: bytes, path: object = "<pot log>") -> ReplayPlan:
    from hopstudy.ingest.stringpot import read_pot_log

    log = read_pot_log(data, path)
    body = data[log.header.body_offset:]
    ends = _line_ends(body)
    index = log.line_no.astype(np.int64) - log.header.header_lines - 1
    return ReplayPlan(body, ends, _hold_times(ends.size, index, log.t_s))


def charger_replay(data: bytes) -> ReplayPlan:
    """Each record at its `time_ms`; a time that goes back (a new run) continues the clock."""
    ends = _line_ends(data)
    index, times = [], []
    offset = last = 0.0
    start = 0
    for i, end in enumerate(ends.tolist()):
        fields = data[start:end].split(b";")
        start = end
        if len(fields) > 3 and fields[0].startswith(b"$") and fields[2].strip().isdigit():
            t = int(fields[2]) / 1000.0
            if t + offset < last:
                offset = last - t
            last = t + offset
            index.append(i)
            times.append(last)
    return ReplayPlan(data, ends, _hold_times(ends.size, np.asarray(index, np.int64), np.asarray(times)))


def open_pty() -> tuple[int, str]:
    """A pseudo-terminal in raw mode: its master (kept here) and the path a recorder opens."""
    master, slave = os.openpty()
    tty.setraw(slave)
    name = os.ttyname(slave)
    os.close(slave)
    os.set_blocking(master, False)
    return master, name


def _reader_attached(master: int) -> bool:
    """A pty master reports a hang-up while no one has the other end open."""
    poller = select.poll()
    poller.register(master, select.POLLIN | select.POLLOUT)
    return not any(ev & select.POLLHUP for _, ev in poller.poll(0))


def _unread(name: str) -> int:
    fd = os.open(name, os.O_RDONLY | os.O_NOCTTY | os.O_NONBLOCK)
    try:
        return struct.unpack("i", fcntl.ioctl(fd, termios.TIOCINQ, b"\0\0\0\0"))[0]
    finally:
        os.close(fd)


class _Quit:
    def __init__(self) -> None:
        self.asked = False
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handle)

    def _handle(self, *_):
        self.asked = True


def play(plan: ReplayPlan, master: int, name: str, speed: float, *, hold: bool = True,
         say: Callable[[str], None] = print, clock: Callable[[], float] = time.monotonic) -> int:
    """Send `plan` to the pty at `speed` times its real pace; returns the bytes the reader took in."""
    quit_ = _Quit()
    while not _reader_attached(master):
        if quit_.asked:
            return 0
        time.sleep(0.02)
    time.sleep(SETTLE_S)
    poller = select.poll()
    poller.register(master, select.POLLOUT)
    sent = line = 0
    n = plan.line_end.size
    t0 = clock()
    while line < n and not quit_.asked:
        due = int(np.searchsorted(plan.at_s, (clock() - t0) * speed, side="right"))
        if due <= line:
            wait = (plan.at_s[line] / speed) - (clock() - t0)
            time.sleep(min(max(wait, 0.0), 0.01))
            continue
        end = int(plan.line_end[due - 1])
        while sent < end and not quit_.asked:
            events = poller.poll(100)
            if any(ev & select.POLLHUP for _, ev in events):
                say(f"replay: the reader closed {name} after {sent} of {len(plan.data)} bytes")
                return sent
            if events:
                try:
                    sent += os.write(master, plan.data[sent:end])
                except BlockingIOError:
                    pass
        line = due
    deadline = clock() + DRAIN_TIMEOUT_S
    quiet_since = None
    while _reader_attached(master) and clock() < deadline:
        if _unread(name):
            quiet_since = None
        elif quiet_since is None:
            quiet_since = clock()
        elif clock() - quiet_since >= QUIET_S:
            break
        time.sleep(0.01)
    say(f"replay done: {sent} bytes sent to {name}")
    while hold and _reader_attached(master) and not quit_.asked:
        time.sleep(0.05)
    return sent
