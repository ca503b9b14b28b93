"""The serial loop of `record`: a port opened exclusively, an output created new and locked, every byte
written as it arrives, and a clean end.

Nothing is lost: received bytes go to the file with one `write` per read (a crash or `kill -9` leaves
everything received, a torn last line at most, which the reader counts as damaged) and the file is
fsynced at least once a second. A port that goes away ends the recording with the file closed; a port
or output already in use is refused before anything is written.
"""

from __future__ import annotations

import errno
import fcntl
import os
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, Self

from hopstudy.errors import HopstudyError

FSYNC_EVERY_S = 1.0
READ_TIMEOUT_S = 0.05
READ_MAX = 1 << 16
DRAIN_MAX_S = 0.5


class Stream(Protocol):
    def feed(self, data: bytes, now_s: float) -> bytes: ...
    def finish(self) -> bytes: ...
    def analyse(self, final: bool = False): ...
    def done(self, now_s: float) -> bool: ...


@dataclass(frozen=True)
class Ended:
    """How a recording ended: `reason` is done, time_limit, interrupted or port_gone."""

    reason: str
    detail: str
    bytes_written: int
    elapsed_s: float

    @property
    def ok(self) -> bool:
        return self.reason != "port_gone"


def open_port(port: str, baud: int):
    """The port, opened for exclusive use; in use or missing is a one-line error naming it."""
    import serial

    try:
        return serial.Serial(port, baud, timeout=READ_TIMEOUT_S, exclusive=True)
    except serial.SerialException as exc:
        text = str(exc)
        if "exclusively lock" in text or "Resource temporarily unavailable" in text:
            raise HopstudyError(f"{port}: port already in use (another `hopstudy record` or a serial monitor has"
                                " it); stop that one first") from None
        raise HopstudyError(f"{port}: cannot open the port ({text})") from None


def _holder(path: Path) -> bool:
    """Whether a running recording holds the lock on `path`."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError as exc:
        return exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN)
    finally:
        os.close(fd)
    return False


def _refuse_existing(path: Path) -> None:
    if _holder(path):
        raise HopstudyError(f"{path}: another `hopstudy record` is writing this file; stop that one first"
                            " or give another --out") from None
    raise HopstudyError(f"{path}: already exists; raw files are never overwritten (give another --out)") from None


def check_output(path: Path) -> None:
    """Refuse an output that exists before the port is opened: opening a board's port resets many boards."""
    if os.path.lexists(path):
        _refuse_existing(path)


def create_output(path: Path) -> int:
    """A new output file, locked for this recording (raw files are never overwritten)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_APPEND, 0o644)
    except FileExistsError:
        _refuse_existing(path)
    except OSError as exc:
        raise HopstudyError(f"{path}: cannot create the output ({exc.strerror})") from None
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    return fd


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def _read(ser) -> bytes:
    """What is waiting at the port (at least one byte, or nothing after the read timeout)."""
    return ser.read(max(1, min(ser.in_waiting, READ_MAX)))


def _keep(stream: Stream, fd: int, data: bytes, t_s: float) -> int:
    """`data` through the stream into the file; the bytes written."""
    out = stream.feed(data, t_s)
    if out:
        _write_all(fd, out)
    return len(out)


def _drain(ser, stream: Stream, fd: int, start: float, clock: Callable[[], float]) -> int:
    """On a stop, the bytes already at the port are kept: read until the line is quiet for one read
    timeout (or `DRAIN_MAX_S` pass, for a board that keeps streaming). The bytes written."""
    import serial

    written = 0
    until = clock() + DRAIN_MAX_S
    while clock() < until:
        try:
            data = _read(ser)
        except (serial.SerialException, OSError):
            break
        if not data:
            break
        written += _keep(stream, fd, data, clock() - start)
    return written


class _Stopper:
    """SIGINT and SIGTERM end the loop at the next read instead of killing the process mid-write."""

    def __init__(self) -> None:
        self.signal: int | None = None
        self._old: dict[int, object] = {}

    def __enter__(self) -> Self:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, _frame) -> None:
        self.signal = signum

    def __exit__(self, *exc) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


def record_stream(stream: Stream, port: str, baud: int, out_path: Path, *, max_s: float,
                  view: Callable[[float, bool], None] | None = None, analyse_every_s: float = 1.0,
                  refresh_s: float = 0.25, clock: Callable[[], float] = time.monotonic) -> Ended:
    """Record `port` into `out_path` through `stream` until it is done, `max_s` pass, a signal, or the
    port goes away. `view(elapsed_s, analysed)` is called at every refresh; the stream is analysed (the
    file re-read) at most every `analyse_every_s`, less often when that takes longer than a tenth of it."""
    import serial

    check_output(out_path)
    ser = open_port(port, baud)
    try:
        fd = create_output(out_path)
    except BaseException:
        ser.close()
        raise
    written = 0
    start = clock()
    last_sync = next_refresh = start
    next_analysis = start + analyse_every_s
    reason, detail = "time_limit", f"time limit of {max_s / 60:g} min reached"
    try:
        with _Stopper() as stopper:
            while True:
                try:
                    data = _read(ser)
                except (serial.SerialException, OSError) as exc:
                    reason, detail = "port_gone", f"{port} went away ({exc}); cable pulled or board off?"
                    break
                now = clock()
                if data:
                    written += _keep(stream, fd, data, now - start)
                if now - last_sync >= FSYNC_EVERY_S:
                    os.fsync(fd)
                    last_sync = now
                analysed = False
                if now >= next_analysis:
                    stream.analyse()
                    cost = clock() - now
                    next_analysis = now + max(analyse_every_s, 10 * cost)
                    analysed = True
                    if stream.done(now - start):
                        reason, detail = "done", "done"
                        break
                if stopper.signal is not None:
                    name = signal.Signals(stopper.signal).name
                    reason, detail = "interrupted", f"stopped by {name}"
                    written += _drain(ser, stream, fd, start, clock)
                    break
                if now - start >= max_s:
                    break
                if view is not None and (analysed or now >= next_refresh):
                    view(now - start, analysed)
                    next_refresh = now + refresh_s
    finally:
        tail = stream.finish()
        if tail:
            _write_all(fd, tail)
            written += len(tail)
        os.fsync(fd)
        os.close(fd)
        ser.close()
    stream.analyse(final=True)
    elapsed = clock() - start
    if view is not None:
        view(elapsed, True)
    return Ended(reason, detail, written, elapsed)
