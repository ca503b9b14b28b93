"""`hopstudy record` through the real serial path: a log replayed to a pseudo-terminal (os.openpty, by
`hopstudy record ... --replay`) and recorded from it by the real command in another process, pyserial
and all; the files are then checked byte for byte and read by the real ingest and `hopstudy jumps`."""

from __future__ import annotations

import os
import re
import select
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import PROTOCOL_PATH, ROOT, fixture_path, run_cli

from hopstudy.ingest.stringpot import read_pot_log
from hopstudy.synth.potlog import PotDamage, parametric_apex_com_m, write_pot_log

ENV = {**os.environ, "PYTHONPATH": str(ROOT), "HOPSTUDY_WAREHOUSE": ""}
SPEED = "20"
RIG = ROOT / "rigs" / "example.toml"
CHARGE_406 = fixture_path("charger", "real", "dataexplorer__406Duo_4S_1500_A[Charge_0_CH1].txt")
CYCLE_X6 = fixture_path("charger", "real", "dataexplorer__X6_LiFe_10&3A[Cycle_2].txt")


@pytest.fixture(scope="module")
def bench(tmp_path_factory) -> Path:
    """A study folder with a stored, dated plan (D01-E01 ... on 2021-03-01 ...)."""
    study = tmp_path_factory.mktemp("bench")
    res = run_cli("plan", str(PROTOCOL_PATH), "--days", "20", "--per-day", "12", "--seed", "1",
                  "--start", "2021-03-01", cwd=study, env={"HOPSTUDY_WAREHOUSE": ""})
    assert res.returncode == 0, res.stderr
    return study


def _hop(*args: str, cwd: Path, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "hopstudy", *args], cwd=cwd, env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def _line(proc: subprocess.Popen, pattern: str, timeout_s: float = 60) -> re.Match:
    """The first stdout line of `proc` matching `pattern` (lines before it are skipped)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], 0.2)
        if ready:
            text = proc.stdout.readline()
            if not text:
                break
            found = re.search(pattern, text)
            if found:
                return found
    raise AssertionError(f"no line matching {pattern!r} (rc {proc.poll()}): {proc.stderr.read()[-2000:]}")


def replay(log: Path, cwd: Path, kind: str = "pot", speed: str = SPEED) -> tuple[subprocess.Popen, str]:
    proc = _hop("record", kind, "--replay", str(log), "--speed", speed, cwd=cwd)
    return proc, _line(proc, r"on (/dev/pts/\d+)").group(1)


def record_pot(port: str, out: Path, cwd: Path, *extra: str) -> subprocess.Popen:
    return _hop("record", "pot", "--port", port, "--experiment", "D01-E01", "--rig", str(RIG), "--out", str(out),
                *extra, cwd=cwd)


def _stop(*procs: subprocess.Popen) -> None:
    for proc in procs:
        if proc.poll() is None:
            proc.kill()
        proc.communicate(timeout=30)


def _wait_for_data(path: Path, n_bytes: int = 2000, timeout_s: float = 30) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists() and path.stat().st_size > n_bytes:
            return
        time.sleep(0.05)
    raise AssertionError(f"{path}: nothing recorded")


def body(data: bytes) -> bytes:
    """A pot log's lines after its column line."""
    return data[read_pot_log(data).header.body_offset:]


def make_log(path: Path, n_jumps: int, duration_s: float, seed: int = 3, **damage) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    write_pot_log(path, "D01-E01", apex_com_m=parametric_apex_com_m(n_jumps, seed), seed=seed,
                  duration_s=duration_s, damage=PotDamage(**damage))
    return path


def ingest_and_segment(bench: Path, tmp_path: Path, log: Path) -> tuple[str, int]:
    """`hopstudy ingest` and `hopstudy jumps` on a copy of the bench's warehouse: (ingest output, jumps)."""
    wh = tmp_path / "wh.duckdb"
    shutil.copy(bench / "warehouse" / "hopstudy.duckdb", wh)
    res = run_cli("ingest", str(log), "--warehouse", str(wh), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    seg = run_cli("jumps", "--warehouse", str(wh), cwd=tmp_path)
    assert seg.returncode == 0, seg.stderr
    return res.stdout, int(re.search(r": (\d+) jumps, \d+ flagged", seg.stdout).group(1))


def test_a_twelve_minute_log_arrives_byte_identical_and_the_live_jumps_are_hopstudy_jumps(bench, tmp_path):
    """720,000 lines at 20x real time (36 s): the recorded body is the log's body byte for byte, the header
    is the plan's and the rig's, and the jumps the live view completed are the jumps `hopstudy jumps` finds
    in the file (damage and drops included, so the flags and the kernels' path are exercised)."""
    log = make_log(tmp_path / "board.log", 25, 720.0, seed=11, drops_in_jumps=(4,), drops_outside=3,
                   merged_lines=2, non_numeric_lines=2)
    out = tmp_path / "rec" / "D01-E01.log"
    player, port = replay(log, tmp_path)
    rec = record_pot(port, out, bench, "--no-stop-at-jumps")
    try:
        _line(player, r"replay done: (\d+) bytes", timeout_s=120)
        rec.send_signal(signal.SIGINT)
        stdout, stderr = rec.communicate(timeout=60)
    finally:
        _stop(player, rec)
    assert rec.returncode == 0, stderr
    recorded, sent = out.read_bytes(), log.read_bytes()
    assert body(recorded) == body(sent)
    header = read_pot_log(recorded).header
    assert (header.experiment_id, header.rate_hz, header.counts_per_m, header.zero_counts, header.com_offset_m) == (
        "D01-E01", 1000, 6826.67, 0, -0.05)
    assert f"# rig: example ({RIG})\n".encode() in recorded[:header.body_offset]
    live_jumps = re.findall(r"^jump (\d+): apex", stdout, re.MULTILINE)
    summary = re.search(r"(\d[\d,]*) lines \((\d+) damaged\), (\d+) dropped packets, 0 reboots, (\d+) jumps found",
                        stdout)
    assert summary, stdout
    assert int(summary.group(1).replace(",", "")) == 720000 - 4 * 3 - 2
    assert int(summary.group(2)) == 4 and int(summary.group(3)) == 4 * 3
    assert "stopped by SIGINT" in stdout
    assert "WARNING jump 4: dropped_packets in its window: redo it" in stdout and "packet(s) dropped" in stdout
    _, found = ingest_and_segment(bench, tmp_path, out)
    assert len(live_jumps) == int(summary.group(4)) == found == 25
    assert live_jumps == [str(k) for k in range(1, 26)]


def test_recording_stops_once_the_protocols_jumps_are_done(bench, tmp_path):
    """The board goes on jumping after the four asked for (as a robot left running does): the recording
    ends after the fourth, long before the log does, however busy the machine."""
    log = tmp_path / "board.log"
    truth = write_pot_log(log, "D01-E01", apex_com_m=parametric_apex_com_m(6, 3), seed=3, duration_s=150.0)
    out = tmp_path / "D01-E01.log"
    player, port = replay(log, tmp_path)
    rec = record_pot(port, out, bench, "--jumps", "4")
    try:
        stdout, stderr = rec.communicate(timeout=60)
    finally:
        _stop(player, rec)
    assert rec.returncode == 0, stderr
    assert re.search(r"4 jumps found \(4 expected\); done after", stdout), stdout
    got = body(out.read_bytes())
    assert 0 < len(got) < len(body(log.read_bytes())) and body(log.read_bytes()).startswith(got)
    assert truth.jumps[3].t_catch_s < read_pot_log(out.read_bytes()).t_s[-1] < truth.jumps[4].t_release_s
    assert ingest_and_segment(bench, tmp_path, out)[1] == 4


def interrupted(tmp_path: Path, bench: Path, sig: int, *, at_player: bool = False):
    """Record a 60 s log at 20x and send `sig` mid-stream to the recorder (or to the replay: the port goes
    away); the recorder's (returncode, stdout, stderr) and what it left: the samples the reader gets out of
    the file and its body, checked to be what the board sent up to there, torn last line at most."""
    log = make_log(tmp_path / "board.log", 6, 60.0)
    out = tmp_path / "raw" / "D01-E01.log"
    player, port = replay(log, tmp_path)
    rec = record_pot(port, out, bench)
    try:
        _wait_for_data(out, 100_000)
        (player if at_player else rec).send_signal(sig)
        stdout, stderr = rec.communicate(timeout=30)
    finally:
        _stop(player, rec)
    recorded = out.read_bytes()
    got = body(recorded)
    assert body(log.read_bytes()).startswith(got)
    parsed = read_pot_log(recorded)
    assert parsed.n_samples == got.count(b"\n") > 5_000
    assert parsed.lines_damaged == (0 if got.endswith(b"\n") else 1)
    if parsed.lines_damaged:
        assert parsed.reason_text(parsed.damaged_reason[0]) == "truncated last line (no line end)"
    ingested, _ = ingest_and_segment(bench, tmp_path, out)
    assert "ingested" in ingested
    return rec.returncode, stdout, stderr, port


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_sigint_mid_stream_leaves_a_complete_ingestible_file(bench, tmp_path, sig):
    rc, stdout, stderr, _ = interrupted(tmp_path, bench, sig)
    assert rc == 0, stderr
    assert re.search(rf"D01-E01.log: [\d,]+ lines \(0 damaged\).*; stopped by {sig.name} after", stdout), stdout


def test_kill_9_mid_stream_keeps_every_complete_line(bench, tmp_path):
    rc, _, _, _ = interrupted(tmp_path, bench, signal.SIGKILL)
    assert rc == -signal.SIGKILL


def test_a_port_that_goes_away_ends_the_recording_with_the_file_intact(bench, tmp_path):
    rc, stdout, stderr, port = interrupted(tmp_path, bench, signal.SIGKILL, at_player=True)
    assert rc == 1
    assert re.search(rf"error: {port} went away .*cable pulled or board off\?; the file is closed and complete up to"
                     " there", stderr), stderr
    assert re.search(r"D01-E01.log: [\d,]+ lines", stdout)


def test_a_stop_keeps_the_bytes_already_at_the_port(bench, tmp_path):
    """Lines that reached the port before Ctrl-C are in the file: the recorder is frozen (SIGSTOP) while
    they arrive, so they wait in the kernel's buffer, then gets SIGINT and SIGCONT together."""
    from hopstudy.record.replay import open_pty

    data = body(make_log(tmp_path / "board.log", 2, 20.0).read_bytes())
    first, rest = data[:data.index(b"\n", 40_000) + 1], data[data.index(b"\n", 40_000) + 1:]
    rest = rest[:rest.index(b"\n", 3_000) + 1]
    master, port = open_pty()
    out = tmp_path / "D01-E01.log"
    rec = record_pot(port, out, bench, "--no-stop-at-jumps")
    try:
        os.set_blocking(master, True)
        deadline = time.monotonic() + 30
        while _slave_closed(master):
            assert time.monotonic() < deadline and rec.poll() is None, "the recorder never opened the port"
            time.sleep(0.02)
        os.write(master, first)
        _wait_for_data(out, len(first))
        while body(out.read_bytes()) != first:
            assert time.monotonic() < deadline, "the first part never arrived"
            time.sleep(0.02)
        rec.send_signal(signal.SIGSTOP)
        os.write(master, rest)
        time.sleep(0.2)
        rec.send_signal(signal.SIGINT)
        rec.send_signal(signal.SIGCONT)
        stdout, stderr = rec.communicate(timeout=30)
    finally:
        _stop(rec)
        os.close(master)
    assert rec.returncode == 0, stderr
    assert "stopped by SIGINT" in stdout
    assert body(out.read_bytes()) == first + rest


def _slave_closed(master: int) -> bool:
    poller = select.poll()
    poller.register(master, select.POLLIN | select.POLLOUT)
    return any(ev & select.POLLHUP for _, ev in poller.poll(0))


def test_a_second_record_on_the_same_port_or_output_is_refused(bench, tmp_path):
    log = make_log(tmp_path / "board.log", 6, 60.0)
    out = tmp_path / "D01-E01.log"
    player, port = replay(log, tmp_path)
    other_player, other_port = replay(log, tmp_path)
    first = record_pot(port, out, bench, "--no-stop-at-jumps")
    try:
        _wait_for_data(out)
        same_port = record_pot(port, tmp_path / "other.log", bench)
        _, err_port = same_port.communicate(timeout=30)
        same_out = record_pot(other_port, out, bench)
        _, err_out = same_out.communicate(timeout=30)
        assert same_port.returncode == 1 and f"error: {port}: port already in use" in err_port, err_port
        assert same_out.returncode == 1 and "another `hopstudy record` is writing this file" in err_out, err_out
        assert not (tmp_path / "other.log").exists()
        first.send_signal(signal.SIGINT)
        assert first.wait(timeout=30) == 0
        again = record_pot(other_port, out, bench)
        _, err_again = again.communicate(timeout=30)
        assert again.returncode == 1 and "already exists; raw files are never overwritten" in err_again
    finally:
        _stop(player, other_player, first)
    assert body(log.read_bytes()).startswith(body(out.read_bytes()))


def record_charger(port: str, out: Path, cwd: Path, *extra: str) -> subprocess.Popen:
    return _hop("record", "charger", "--port", port, "--experiment", "D01-E01", "--out", str(out), "--idle-s", "1",
                *extra, cwd=cwd)


def test_a_real_charge_log_is_recorded_whole_with_its_mah_and_the_sheet_row(bench, tmp_path):
    """The 406DUO's 4S charge (@Model line with a NUL byte, CRLF, mode-128 records) through the pty at 500x:
    the file is the charger's bytes, checksums verified live, 1117 mAh as the reader gives it, the file closed
    when the charger fell silent after the charge; `--sheet` appends the row with the paths filled in."""
    day = bench / "raw" / "2021-03-01"
    pot = day / "pot" / "D01-E01.log"
    make_log(pot, 3, 30.0)
    out = day / "charger" / "D01-E01.txt"
    sheet = day / "sheet.csv"
    player, port = replay(CHARGE_406, tmp_path, "charger", "500")
    rec = record_charger(port, out, bench, "--sheet", str(sheet))
    try:
        stdout, stderr = rec.communicate(timeout=60)
        recorded, sheet_text = out.read_bytes(), sheet.read_text()
    finally:
        _stop(player, rec)
        shutil.rmtree(bench / "raw")
    assert rec.returncode == 0, stderr
    assert recorded == CHARGE_406.read_bytes()
    assert re.search(r"D01-E01.txt: 1,0\d\d records \(0 damaged\), 1117 mAh charged; done after", stdout), stdout
    assert "charging" in stdout and "WARNING" not in stdout
    assert sheet_text == ("experiment_id,date,charged_mah,charger_log,pot_log,starts,jumps,duration_min,"
                                 "rail_ok,oiled,notes\nD01-E01,2021-03-01,,charger/D01-E01.txt,pot/D01-E01.log,,,,,,\n")


def test_the_charger_record_verifies_checksums_live_and_closes_at_the_charge_end(bench, tmp_path):
    """A cycle log (charge, wait, discharge) with one record's checksum broken: the damaged record is
    reported while recording, and the file closes at the first record after the charge (the wait)."""
    lines = CYCLE_X6.read_bytes().split(b"\n")
    lines[40] = lines[40].replace(b";3;1;", b";3;2;", 1)
    log = tmp_path / "cycle.txt"
    log.write_bytes(b"\n".join(lines))
    out = tmp_path / "charge.txt"
    player, port = replay(log, tmp_path, "charger", "100")
    rec = record_charger(port, out, bench, "--idle-s", "30")
    try:
        stdout, stderr = rec.communicate(timeout=60)
    finally:
        _stop(player, rec)
    assert rec.returncode == 0, stderr
    assert "WARNING 1 damaged record(s), last line 41: checksum does not match" in stdout
    recorded = out.read_bytes()
    assert log.read_bytes().startswith(recorded)
    last_record = [r for r in recorded.split(b"\n") if r.startswith(b"$1;")][-1]
    assert last_record.startswith(b"$1;4;")
    assert re.search(r"charge.txt: \d+ records \(1 damaged\), 95 mAh charged; done after", stdout), stdout


def _stream(expected_jumps: int = 25):
    from hopstudy.record.potstream import PotStream
    from hopstudy.record.rig import load_rig

    return PotStream("D01-E01", "2021-03-01T10:00:00-05:00", load_rig(RIG), 0.42, expected_jumps)


def test_the_column_line_follows_the_board_and_a_torn_first_line_is_kept_as_damage():
    """Connected mid-line to a board without a mode column: the torn fragment is kept (after the column line,
    where the reader counts it) and the column line says three fields; a board that sends its own column
    line gets it written once, where the header needs it."""
    stream = _stream()
    received = [b"4,2", b"867\n10,10,2867\n11,11,28", b"68\n12,12,2869\n"]
    written = b"".join(stream.feed(chunk) for chunk in received)
    log = read_pot_log(written)
    assert written.endswith(b"# rig: example (" + str(RIG).encode() + b")\nseq,t_ms,counts\n4,2867\n10,10,2867\n"
                            b"11,11,2868\n12,12,2869\n")
    assert (log.n_samples, log.lines_damaged, log.header.has_mode) == (3, 1, False)
    assert stream.finish() == b""
    own = _stream()
    written = own.feed(b"seq,t_ms,counts,mode\n0,0,2867,0\n") + own.feed(b"1,1,2867,0\n")
    assert written.count(b"seq,t_ms,counts,mode\n") == 1 and read_pot_log(written).n_samples == 2
    silent = _stream()
    assert silent.feed(b"") == b"" and read_pot_log(silent.finish()).n_samples == 0


def test_the_sheet_row_of_the_plans_run_sheet_gets_its_log_paths_in_place(bench, tmp_path):
    """The plan's run-sheet CSV already has a row per slot: the recorded paths go into that row's empty
    cells, every other line stays byte for byte; a row naming other logs is refused and left alone."""
    from hopstudy.errors import HopstudyError
    from hopstudy.record.bench import BenchPlan
    from hopstudy.record.session import append_sheet_row

    run_sheet = next((bench / "reports" / "run-sheets").glob("*-run-sheet.csv"))
    sheet = tmp_path / "raw" / "2021-03-01" / "sheet.csv"
    sheet.parent.mkdir(parents=True)
    shutil.copy(run_sheet, sheet)
    before = sheet.read_bytes().split(b"\n")
    plan = BenchPlan("D01-E02", "P", "2021-03-01", 25, 12.0, 0.42)
    append_sheet_row(sheet, plan, sheet.parent / "charger" / "D01-E02.txt", None)
    after = sheet.read_bytes().split(b"\n")
    changed = [i for i, (a, b) in enumerate(zip(before, after)) if a != b]
    assert len(after) == len(before) and changed == [2]
    assert after[2].startswith(b"D01-E02,2021-03-01,,charger/D01-E02.txt,,,,,,,,1,2,")
    assert after[2].split(b",")[11:] == before[2].split(b",")[11:]
    with pytest.raises(HopstudyError, match=r"sheet.csv:3: the row of D01-E02 already names other logs"
                                            r" \(charger_log is 'charger/D01-E02.txt'\); nothing changed"):
        append_sheet_row(sheet, plan, sheet.parent / "charger" / "again.txt", None)
    assert sheet.read_bytes().split(b"\n") == after


def test_record_needs_a_rig_and_a_planned_experiment(bench, tmp_path):
    res = run_cli("record", "pot", "--port", "/dev/null", "--experiment", "D01-E01", cwd=bench)
    assert res.returncode == 1 and "no rig calibration: give --rig FILE or --counts-per-m" in res.stderr
    res = run_cli("record", "pot", "--port", "/dev/null", "--experiment", "D01-E1", "--rig", str(RIG), cwd=bench)
    assert res.returncode == 1 and "experiment D01-E1 is not in the stored plan; did you mean D01-E01?" in res.stderr
    bad = tmp_path / "rig.toml"
    bad.write_text('counts_per_m = "6826"\nzero_counts = 0\ncom_offset_m = -0.05\n')
    res = run_cli("record", "pot", "--port", "/dev/null", "--experiment", "D01-E01", "--rig", str(bad), cwd=bench)
    assert res.returncode == 1 and f"{bad}: counts_per_m must be a number, got '6826'" in res.stderr
