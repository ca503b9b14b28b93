"""Recorder throughput (target: at least 50x the board's real 1 kHz, so it never falls behind a real board).

    python benchmarks/bench_record.py               # one generated 12-minute log (720,000 lines)
    python benchmarks/bench_record.py --minutes 4

Two figures:
- the serial path end to end: `hopstudy record pot --replay LOG --speed 1e6` (as fast as the pty takes
  it) feeding the real `hopstudy record pot` in another process through a pseudo-terminal, live analysis
  included; timed from the first recorded byte to the replay's "done" (the recorder has read all), with the
  recorded body checked byte for byte against the log. The replay shares the 2 cores, so this is a lower
  bound of what the recorder alone keeps up with.
- the pure part alone: `PotStream.feed` in 4 kB reads plus `analyse` at the serial loop's cadence.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "HOPSTUDY_WAREHOUSE": ""}
REAL_RATE_HZ = 1000.0


def _hop(*args: str, cwd: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "hopstudy", *args], cwd=cwd, env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def serial_path(log: Path, study: Path, n_lines: int) -> float:
    from hopstudy.ingest.stringpot import read_pot_log

    player = _hop("record", "pot", "--replay", str(log), "--speed", "1e6", cwd=study)
    port = re.search(r"on (/dev/pts/\d+)", player.stdout.readline()).group(1)
    out = study / "recorded.log"
    rec = _hop("record", "pot", "--port", port, "--experiment", "D01-E01", "--rig", str(ROOT / "rigs" / "example.toml"),
               "--out", str(out), "--no-stop-at-jumps", cwd=study)
    while not (out.exists() and out.stat().st_size > 400):
        time.sleep(0.001)
    t0 = time.perf_counter()
    done = player.stdout.readline()
    t1 = time.perf_counter()
    assert done.startswith("replay done"), done + player.stderr.read()
    rec.send_signal(signal.SIGINT)
    stdout, _ = rec.communicate(timeout=120)
    player.wait(timeout=30)
    recorded, sent = out.read_bytes(), log.read_bytes()
    body = slice(read_pot_log(sent).header.body_offset, None)
    assert recorded[read_pot_log(recorded).header.body_offset:] == sent[body], "recorded body differs"
    print(f"  recorder said: {stdout.strip().splitlines()[-1]}")
    return n_lines / (t1 - t0)


def pure_part(log: Path, n_lines: int) -> float:
    from hopstudy.ingest.stringpot import read_pot_log
    from hopstudy.record.potstream import PotStream
    from hopstudy.record.rig import load_rig

    data = log.read_bytes()
    data = data[read_pot_log(data).header.body_offset:]
    stream = PotStream("D01-E01", "2021-03-01T10:00:00+00:00", load_rig(ROOT / "rigs" / "example.toml"), 0.42, 25)
    chunk = 4096
    t0 = time.perf_counter()
    next_analysis = t0 + 1.0
    for at in range(0, len(data), chunk):
        stream.feed(data[at:at + chunk])
        now = time.perf_counter()
        if now >= next_analysis:  # the serial loop's cadence: once a second, less when it costs more
            stream.analyse()
            next_analysis = now + max(1.0, 10 * (time.perf_counter() - now))
    live = stream.analyse(final=True)
    seconds = time.perf_counter() - t0
    assert live.jumps_found == 25, live
    return n_lines / seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=12.0)
    args = parser.parse_args()
    from hopstudy.synth.potlog import parametric_apex_com_m, write_pot_log

    study = Path(tempfile.mkdtemp(prefix="bench-record-"))
    try:
        plan = subprocess.run([sys.executable, "-m", "hopstudy", "plan", str(ROOT / "protocols" /
                               "roberts-koditschek-2021.toml"), "--days", "20", "--per-day", "12", "--seed", "1"],
                              cwd=study, env=ENV, capture_output=True, text=True, check=False)
        assert plan.returncode == 0, plan.stderr
        log = study / "board.log"
        n_jumps = max(1, int(args.minutes * 60 / 28.8))
        truth = write_pot_log(log, "D01-E01", apex_com_m=parametric_apex_com_m(n_jumps, 5), seed=5,
                              duration_s=args.minutes * 60)
        n_lines = truth.n_data_lines
        print(f"{n_lines:,} lines ({args.minutes:g} min at 1 kHz, {log.stat().st_size / 1e6:.1f} MB)")
        rate = serial_path(log, study, n_lines)
        print(f"serial path (pty, two processes, live analysis): {rate:,.0f} lines/s = {rate / REAL_RATE_HZ:.0f}x"
              " the real 1 kHz")
        if n_jumps == 25:
            rate = pure_part(log, n_lines)
            print(f"pure part (feed in 4 kB reads + analyse as the loop does): {rate:,.0f} lines/s ="
                  f" {rate / REAL_RATE_HZ:.0f}x the real 1 kHz")
    finally:
        shutil.rmtree(study, ignore_errors=True)


if __name__ == "__main__":
    main()
