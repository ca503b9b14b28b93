"""Writing a synthetic study's raw files on every core: each file is one job whose bytes depend only
on its own arguments (its own seed), so the files are the same whatever the number of workers.

The workers are `python -m hopstudy.synth.files` processes fed pickled jobs on stdin, one at a time as
each finishes, and answering on stdout: nothing of the caller (its main script, its threads, an
open warehouse) is copied or re-run in them.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

from hopstudy.errors import HopstudyError

KINDS = ("pot", "icharger", "logview")
_IN_FLIGHT = 2  # jobs queued per worker, so that it never waits for the next one


@dataclass(frozen=True)
class FileJob:
    """One raw file to write: `kind` names the writer (synth.potlog.write_pot_log, synth.charger's
    write_icharger or write_logview_csv), `args` its positional arguments after the path, `kwargs`
    the rest."""

    kind: str
    path: Path
    args: tuple = ()
    kwargs: dict = field(default_factory=dict)


def write_file(job: FileJob):
    """Write one job's file; returns what its writer returns (a PotTruth or the charge's end voltage)."""
    if job.kind == "pot":
        from hopstudy.synth.potlog import write_pot_log

        return write_pot_log(job.path, *job.args, **job.kwargs)
    from hopstudy.synth.charger import write_icharger, write_logview_csv

    if job.kind == "icharger":
        return write_icharger(job.path, *job.args, **job.kwargs)
    if job.kind == "logview":
        return write_logview_csv(job.path, *job.args, **job.kwargs)
    raise HopstudyError(f"synth: no writer for {job.kind!r} ({job.path}); known: {', '.join(KINDS)}")


def default_workers() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _send(stream, message) -> None:
    data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(len(data).to_bytes(8, "little") + data)
    stream.flush()


def _receive(fd: int):
    """One message from the raw descriptor `fd` (read exactly: no bytes of the next one are taken)."""

    def exactly(n: int) -> bytes:
        chunks = []
        while n:
            chunk = os.read(fd, n)
            if not chunk:
                raise EOFError
            chunks.append(chunk)
            n -= len(chunk)
        return b"".join(chunks)

    return pickle.loads(exactly(int.from_bytes(exactly(8), "little")))


def write_files(jobs: list[FileJob], workers: int | None = None) -> list:
    """Write every job's file, on `workers` processes (default: every core; 1: in this process);
    returns the writers' results in the order of `jobs`. A job that fails raises its error here."""
    workers = default_workers() if workers is None else workers
    if workers < 1:
        raise HopstudyError(f"synth: workers must be at least 1, got {workers}")
    if workers == 1 or len(jobs) < 2:
        return [write_file(job) for job in jobs]
    import selectors

    package_root = str(Path(__file__).resolve().parents[2])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (package_root, os.environ.get("PYTHONPATH"))
                                                      if p)}
    procs = [subprocess.Popen([sys.executable, "-m", "hopstudy.synth.files"], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, env=env) for _ in range(min(workers, len(jobs)))]
    results: list = [None] * len(jobs)
    pending = iter(enumerate(jobs))
    busy = dict.fromkeys(range(len(procs)), 0)

    def feed(w: int) -> None:
        """The next job to worker `w`; none left: its stdin closes, so it ends after what it has."""
        task = next(pending, None)
        if task is None:
            procs[w].stdin.close()
            return
        _send(procs[w].stdin, task)
        busy[w] += 1

    try:
        with selectors.DefaultSelector() as sel:
            for w, proc in enumerate(procs):
                sel.register(proc.stdout, selectors.EVENT_READ, w)
            for _ in range(_IN_FLIGHT):
                for w, proc in enumerate(procs):
                    if not proc.stdin.closed:
                        feed(w)
            while any(busy.values()):
                for key, _ in sel.select():
                    w = key.data
                    try:
                        index, ok, value = _receive(procs[w].stdout.fileno())
                    except EOFError:
                        sel.unregister(procs[w].stdout)
                        if not busy[w]:
                            continue
                        raise HopstudyError(f"synth: worker {procs[w].pid} ended with jobs unfinished"
                                            f" (exit code {procs[w].wait()})") from None
                    if not ok:
                        raise value
                    results[index] = value
                    busy[w] -= 1
                    if not procs[w].stdin.closed:
                        feed(w)
    finally:
        for proc in procs:
            if not proc.stdin.closed:
                proc.stdin.close()
            if proc.poll() is None and any(busy.values()):
                proc.kill()
            proc.wait()
            proc.stdout.close()
    return results


def _serve() -> None:
    """A worker: read (index, job) pickles from stdin until it closes; answer (index, ok, result) on
    stdout, which is the answers' alone (anything printed goes to stderr)."""
    source, sink = sys.stdin.fileno(), os.fdopen(os.dup(sys.stdout.fileno()), "wb")
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())
    while True:
        try:
            index, job = _receive(source)
        except EOFError:
            return
        try:
            answer = (index, True, write_file(job))
        except Exception as exc:  # noqa: BLE001 - any failure is handed to the caller, which raises it
            answer = (index, False, exc)
        try:
            _send(sink, answer)
        except Exception:  # noqa: BLE001 - an answer that does not pickle goes back as its text
            _send(sink, (index, False, HopstudyError(f"synth: {job.path}: {answer[2]!r}")))


if __name__ == "__main__":
    _serve()
