"""Reading the files a user names: regular files only, each kind under a size limit.

A FIFO, device, socket or directory is refused by its stat before anything opens it (a FIFO would
block a reader forever, `/dev/zero` never ends); the size is checked against the kind's limit
before a byte is read or hashed; a symlink loop is named as one. Every refusal is one line naming
the file and the reason.
"""

from __future__ import annotations

import errno
import hashlib
import os
import stat
from pathlib import Path
from typing import BinaryIO

from hopstudy.errors import HopstudyError

MIB = 1 << 20
# Hand-written sheets and calibrations are kilobytes; a charger log at one record a second for a
# day is ~10 MB; a 12-minute pot log is ~14 MB, so 200 MB is over two hours of samples.
LIMIT_BYTES = {
    "sheet": 16 * MIB,
    "passive": 16 * MIB,
    "charger": 64 * MIB,
    "pot": 200 * MIB,
    "protocol": 1 * MIB,
    "grid": 64 * MIB,
}
_KINDS = (
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def _what(mode: int) -> str:
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")


def os_reason(exc: OSError) -> str:
    """The reason an OSError gives, in words (a symlink loop named as one)."""
    if exc.errno == errno.ELOOP:
        return "symlink loop (a link that leads back to itself)"
    return exc.strerror or str(exc)


def stat_regular(path: str | Path, kind: str | None) -> os.stat_result:
    """The stat of a regular file within the kind's size limit (links followed), else an error.
    Kind None checks no size (for reading a head only)."""
    try:
        st = os.stat(path)
    except OSError as exc:
        raise HopstudyError(f"{path}: cannot read: {os_reason(exc)}") from None
    if not stat.S_ISREG(st.st_mode):
        raise HopstudyError(f"{path}: is {_what(st.st_mode)}, not a regular file; refusing to read it")
    limit = LIMIT_BYTES[kind] if kind is not None else None
    if limit is not None and st.st_size > limit:
        raise HopstudyError(f"{path}: {st.st_size:,} bytes is more than a {kind} file may hold"
                            f" ({limit // MIB} MiB); refusing to read it")
    return st


def open_regular(path: str | Path, kind: str | None) -> BinaryIO:
    """An open binary file, checked regular and within the limit first (and again once open, so a
    file swapped for a FIFO in between is still refused; O_NONBLOCK keeps that open from blocking)."""
    stat_regular(path, kind)
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        raise HopstudyError(f"{path}: cannot read: {os_reason(exc)}") from None
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):
        os.close(fd)
        raise HopstudyError(f"{path}: is {_what(st.st_mode)}, not a regular file; refusing to read it")
    return os.fdopen(fd, "rb")


def _grew(path: str | Path, kind: str) -> HopstudyError:
    return HopstudyError(f"{path}: grew past the {LIMIT_BYTES[kind] // MIB} MiB a {kind} file may hold while"
                         " being read")


def read_bytes(path: str | Path, kind: str) -> bytes:
    """All bytes of a regular file of this kind (size limit checked before reading)."""
    limit = LIMIT_BYTES[kind]
    with open_regular(path, kind) as fh:
        try:
            data = fh.read(limit + 1)
        except OSError as exc:
            raise HopstudyError(f"{path}: cannot read: {os_reason(exc)}") from None
    if len(data) > limit:
        raise _grew(path, kind)
    return data


def read_head(path: str | Path, n: int) -> bytes:
    """The first `n` bytes of a regular file of any size (for telling its kind)."""
    with open_regular(path, None) as fh:
        try:
            return fh.read(n)
        except OSError as exc:
            raise HopstudyError(f"{path}: cannot read: {os_reason(exc)}") from None


def head_and_sha256(path: str | Path, kind: str, n: int) -> tuple[bytes, str]:
    """The first `n` bytes and the SHA-256 of the whole file, streamed (the bytes are not kept)."""
    limit = LIMIT_BYTES[kind]
    digest = hashlib.sha256()
    with open_regular(path, kind) as fh:
        try:
            head = fh.read(n)
            digest.update(head)
            size = len(head)
            for chunk in iter(lambda: fh.read(1 << 22), b""):
                size += len(chunk)
                if size > limit:
                    raise _grew(path, kind)
                digest.update(chunk)
        except OSError as exc:
            raise HopstudyError(f"{path}: cannot read: {os_reason(exc)}") from None
    return head, digest.hexdigest()


def resolved(path: str | Path) -> Path:
    """The absolute path with every link followed (never raises on a loop: reading it does)."""
    return Path(os.path.realpath(path))
