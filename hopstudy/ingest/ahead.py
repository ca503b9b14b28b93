"""Raw logs read, hashed and parsed in other threads ahead of the ingest that stores them.

No warehouse here: the readers (numpy, Arrow) and DuckDB's inserts release the GIL, so the two cores
work at once while only the ingest's own thread writes. A command can start reading the files it was
given before it has loaded DuckDB and opened the warehouse (`ReadAhead.early`); the ingest then takes
that read-ahead over.
"""

from __future__ import annotations

import hashlib
import os
import stat
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from hopstudy import userfiles
from hopstudy.errors import HopstudyError
from hopstudy.ingest.detect import detect_kind
from hopstudy.ingest.stringpot import read_pot_log

if TYPE_CHECKING:
    from hopstudy.ingest.icharger import ChargeLog

ORDER = {"passive": 0, "charger": 1, "pot": 2, "sheet": 3}  # the order an ingest stores the kinds in


@dataclass(frozen=True)
class Raw:
    path: str
    data: bytes
    sha256: str
    stamp: tuple[int, int] = (-1, -1)  # the file's size and mtime (ns) just before it was read


def stamp(path: Path) -> tuple[int, int]:
    try:
        st = os.stat(path)
    except OSError:
        return (-1, -1)
    return (st.st_size, st.st_mtime_ns)


def read_raw(path: Path, kind: str) -> Raw:
    """A raw file's bytes and hash: a regular file within the kind's size limit, checked before reading."""
    before = stamp(path)
    data = userfiles.read_bytes(path, kind)
    return Raw(str(userfiles.resolved(path)), data, hashlib.sha256(data).hexdigest(), before)


def parse_charger(raw: Raw) -> ChargeLog:
    from hopstudy.ingest.icharger import read_icharger
    from hopstudy.ingest.logview_csv import decode_text, looks_like_logview, read_logview_csv

    if looks_like_logview(decode_text(raw.data[:4096])):
        return read_logview_csv(raw.data, raw.path)
    return read_icharger(raw.data, raw.path)


def read_and_parse(p: Path, kind: str, experiment_id: str | None, stored: dict[str, str]):
    """A pot or charger log read, hashed and parsed (no warehouse: this runs beside the writer). A file
    whose bytes are the stored current version is not parsed (its handler stops at `unchanged`); a
    reader's error is returned, to be raised where the handler would have parsed. A charger log's Arrow
    tables are made here too."""
    raw = read_raw(p, kind)
    if stored.get(raw.path) == raw.sha256:
        return raw, None
    try:
        if kind == "pot":
            return raw, read_pot_log(raw.data, raw.path, experiment_id)
        log = parse_charger(raw)
    except HopstudyError as exc:
        return raw, exc
    _ = log.phases_table, log.records_table  # made here, beside the writer that stores them
    return raw, log


class ReadAhead:
    """Pot and charger logs read and parsed in WORKERS threads a few files ahead of the one being stored
    (two: whenever the writer waits for a log, a second parse uses that core). At most AHEAD files wait
    in memory. `take` is called once per job, in the jobs' order, and gives them in that order."""

    AHEAD = 4
    WORKERS = 2
    KINDS = ("pot", "charger")

    def __init__(self, jobs: list[tuple[Path, str]], experiment_id: str | None, stored: dict[str, str] | None):
        """`stored`: path -> SHA-256 of each file's current version, not parsed again (None: not known yet,
        every log is parsed)."""
        self.queue = [(p, k) for p, k in jobs if k in self.KINDS]
        self.experiment_id = experiment_id
        self.stored = stored or {}
        self.futures: list[Future] = []
        self.submitted = 0
        self.pool = ThreadPoolExecutor(max_workers=self.WORKERS, thread_name_prefix="hopstudy-read") if self.queue else None
        self._fill()

    @classmethod
    def early(cls, paths, kind: str | None, experiment_id: str | None) -> ReadAhead:
        """The read-ahead of the files named (folders are left to the ingest), in the order an ingest takes
        them, started before the warehouse is open; `resume` hands it to that ingest. The one `start_early`
        began for the same arguments, if any (one begun for others is closed)."""
        if _started:
            key, started = _started.pop()
            if key == _key(paths, kind, experiment_id):
                return started
            started.close()
        jobs = []
        for p in map(Path, paths):
            try:
                if not stat.S_ISREG(os.stat(p).st_mode):
                    return cls([], experiment_id, None)
                found = kind if kind is not None else detect_kind(userfiles.read_head(p, 8192), p)
            except (OSError, HopstudyError):
                continue
            if found not in ORDER:
                return cls([], experiment_id, None)
            jobs.append((ORDER[found], str(p), p, found))
        jobs.sort()
        return cls([(p, k) for _, _, p, k in jobs], experiment_id, None)

    def resume(self, jobs: list[tuple[Path, str]], experiment_id: str | None,
               stored: dict[str, str]) -> ReadAhead | None:
        """This read-ahead for an ingest of these jobs, the logs not yet read checked against `stored`;
        None when it was started for other logs (it is then closed)."""
        if experiment_id != self.experiment_id or self.queue != [(p, k) for p, k in jobs if k in self.KINDS]:
            self.close()
            return None
        self.stored = stored
        return self

    def _fill(self) -> None:
        while self.pool is not None and self.submitted < len(self.queue) and len(self.futures) < self.AHEAD:
            p, kind = self.queue[self.submitted]
            self.futures.append(self.pool.submit(read_and_parse, p, kind, self.experiment_id, self.stored))
            self.submitted += 1

    def take(self, kind: str) -> Future | None:
        """The read-ahead of the next job of this kind (None for a kind not read ahead)."""
        if kind not in self.KINDS:
            return None
        ahead = self.futures.pop(0)
        self._fill()
        return ahead

    def close(self) -> None:
        if self.pool is not None:
            for f in self.futures:
                f.cancel()
            self.pool.shutdown(wait=True)


_started: list[tuple[tuple, ReadAhead]] = []


def _key(paths, kind: str | None, experiment_id: str | None) -> tuple:
    return tuple(str(Path(p)) for p in paths), kind, experiment_id


def start_early(paths, kind: str | None, experiment_id: str | None) -> None:
    """Begin `ReadAhead.early` of an ingest's files as the process starts, read from its raw command line
    before the CLI's own imports load; `ReadAhead.early` for the same arguments takes it over."""
    drop_started()
    _started.append((_key(paths, kind, experiment_id), ReadAhead.early(paths, kind, experiment_id)))


def drop_started() -> None:
    """Close a read-ahead `start_early` began that no ingest took (the command ended before it)."""
    while _started:
        _started.pop()[1].close()
