"""String-pot log reader and pot_samples storage, on logs written in the exact serial format."""

from __future__ import annotations

import numpy as np
import pytest

from hopstudy.errors import HopstudyError
from hopstudy.ingest.stringpot import read_pot_log
from hopstudy.ingest_stage import ingest_paths
from hopstudy.store.db import Warehouse
from hopstudy.synth.potlog import PotDamage, parametric_apex_com_m, write_pot_log

HEADER = (
    "# hopstudy-stringpot 1\n# experiment: D03-E02\n# started: 2021-03-02T10:15:07-05:00\n# rate_hz: 1000\n"
    "# counts_per_m: 6826.67\n# zero_counts: 0\n# com_offset_m: -0.05\n"
)


def tiny_log(rows: list[str], columns: str = "seq,t_ms,counts,mode", end: str = "\n") -> bytes:
    return (HEADER + columns + "\n" + "\n".join(rows) + end).encode("latin-1")


def clean_rows(n: int, seq0: int = 0, t0: int = 0) -> list[str]:
    return [f"{(seq0 + i) % 65536},{t0 + i},{2000 + i % 50},{i % 3}" for i in range(n)]


def test_clean_log_parses_every_line_with_heights_from_counts():
    log = read_pot_log(tiny_log(clean_rows(20)))
    assert log.n_samples == 20 and log.lines_damaged == 0 and log.lines_total == 28
    assert log.line_no.tolist() == list(range(9, 29))
    assert log.height_m[0] == 2000 / 6826.67 and log.com_m[0] == 2000 / 6826.67 - 0.05
    assert log.t_s[-1] == 0.019 and log.header.experiment_id == "D03-E02"


def test_each_kind_of_damage_is_counted_with_its_line_and_time_is_not_shifted():
    rows = clean_rows(40)
    rows[5] = "5,5,20\xb505,2"            # not ASCII
    rows[10] = "10,10,2010,0" + "13,2013,1"[2:]  # merged: too many fields
    rows[15] = "15,15,2O15,0"              # not a number
    rows[20] = ""                          # empty
    rows[25] = "25,25,9999,1"              # counts beyond 12 bits
    rows[30] = "30,99999,2030,0"           # t_ms out of sequence with its neighbours
    rows[39] = "39,39,20"                  # truncated last line
    log = read_pot_log(tiny_log(rows, end=""))
    bad = dict(zip(log.damaged_line_no.tolist(), log.damaged_reason.tolist()))
    assert sorted(bad) == [8 + i for i in (6, 11, 16, 21, 26, 31, 40)]
    assert [bad[8 + i] for i in (6, 11, 16, 21, 26, 31, 40)] == [1, 2, 3, 7, 4, 5, 6]
    assert log.n_samples + log.lines_damaged + 8 == log.lines_total
    assert np.all(log.t_s == log.t_ms / 1000.0)
    assert log.gap_missing_packets.tolist() == [1] * 6 and log.n_dropped_packets == 0


def test_seq_wrap_is_not_a_gap_and_a_dropped_packet_is():
    rows = clean_rows(10, seq0=65530)
    del rows[7]
    log = read_pot_log(tiny_log(rows))
    assert log.n_segments == 1 and log.lines_damaged == 0
    assert log.gap_missing_packets.tolist() == [1] and log.n_dropped_packets == 1
    assert log.gap_t_before_s.tolist() == [0.006] and log.gap_t_after_s.tolist() == [0.008]


def test_reboot_starts_a_segment_placed_after_the_previous_one():
    rows = clean_rows(10, t0=5000) + clean_rows(5)
    log = read_pot_log(tiny_log(rows))
    assert log.segment.tolist() == [0] * 10 + [1] * 5 and log.lines_damaged == 0
    assert log.t_s[10] == pytest.approx(5.009 + 0.001) and np.all(np.diff(log.t_s) > 0)
    assert log.gap_missing_packets.size == 0


def test_mode_column_may_be_absent():
    log = read_pot_log(tiny_log([f"{i},{i},{2000 + i}" for i in range(5)], columns="seq,t_ms,counts"))
    assert log.mode is None and log.n_samples == 5


@pytest.mark.parametrize("text,needle", [
    ("# something else\n", ":1: not a string-pot log"),
    (HEADER.replace("# counts_per_m: 6826.67\n", "") + "seq,t_ms,counts,mode\n", "no '# counts_per_m:'"),
    (HEADER + "a,b,c\n", ":8: expected the column line"),
    (HEADER.replace("6826.67", "many") + "seq,t_ms,counts\n", ":5: header counts_per_m 'many' is not a number"),
])
def test_bad_header_is_one_error_naming_file_and_line(text, needle):
    with pytest.raises(HopstudyError, match=needle):
        read_pot_log(text.encode(), "x.pot")


def test_generated_log_with_all_damage_matches_its_truth(tmp_path):
    damage = PotDamage(drops_outside=3, drops_in_jumps=(2,), merged_lines=3, non_ascii_lines=2,
                       non_numeric_lines=2, truncated_last_line=True, reboot_at_s=40.0, seq_wrap_at_s=20.0)
    truth = write_pot_log(tmp_path / "p.pot", "D01-E01", apex_com_m=parametric_apex_com_m(4, 1), seed=5,
                          duration_s=70.0, damage=damage)
    log = read_pot_log((tmp_path / "p.pot").read_bytes())
    assert sorted(log.damaged_line_no.tolist()) == sorted(d.line_no for d in truth.damaged_lines)
    assert log.n_samples == truth.n_good_lines and log.n_segments == truth.n_segments == 2
    assert log.n_dropped_packets == sum(d.missing for d in truth.drops)
    starts = [log.t_s[log.segment == k][0] for k in range(2)]
    assert starts == list(truth.segment_start_s)


def test_pot_log_is_stored_whole_and_same_bytes_change_nothing(tmp_path):
    path = tmp_path / "p.pot"
    path.write_bytes(tiny_log(clean_rows(30)[:12] + ["12,12,x,0"] + clean_rows(30)[13:]))
    with Warehouse.open(tmp_path / "w.duckdb") as wh:
        rep = ingest_paths(wh, [path])
        assert rep.ingested == (str(path.resolve()),) and rep.damaged == {str(path.resolve()): 1}
        n, lines = wh.con.execute("SELECT count(*), count(DISTINCT line_no) FROM pot_samples").fetchone()
        assert n == lines == 29
        assert wh.con.execute("SELECT line_no, reason FROM damaged_lines").fetchall() == [
            (21, "a field that is not a number")]
        row = wh.con.execute("SELECT n_samples, n_dropped_packets, lines_damaged FROM pot_logs").fetchone()
        assert row == (29, 0, 1)
        again = ingest_paths(wh, [path])
        assert again.unchanged == (str(path.resolve()),)
        assert wh.con.execute("SELECT count(*) FROM pot_samples").fetchone()[0] == 29
        assert wh.con.execute("SELECT count(*) FROM raw_files").fetchone()[0] == 1


SIGNALS_DURING_READS = """import json, os, signal, sys, threading, time
import numpy as np
from hopstudy.ingest.stringpot import read_pot_log
data = open(sys.argv[1], "rb").read()
want = read_pot_log(data)
seen = []
signal.signal(signal.SIGINT, lambda signum, frame: seen.append(signum))  # as the recorder's stop does
done = threading.Event()
def send():
    while not done.is_set():
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.002)
sender = threading.Thread(target=send)
sender.start()
outcomes = []
try:
    for _ in range(20):
        try:
            got = read_pot_log(data)
            outcomes.append("same" if np.array_equal(got.t_ms, want.t_ms) and np.array_equal(got.counts, want.counts)
                            else "differs")
        except BaseException as exc:
            outcomes.append(type(exc).__name__)
finally:
    done.set()
    sender.join()
    time.sleep(0.05)
print(json.dumps({"outcomes": outcomes, "signals": len(seen)}))
"""


def test_a_signal_the_process_handles_does_not_cancel_a_read(tmp_path):
    """The recorder handles Ctrl-C itself (it drains the port, then stops) and reads the file so far for
    its live view: a signal arriving during that read must reach the handler and leave the read whole
    (pyarrow cancels a read on the main thread when a Python handler is installed)."""
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    log = tmp_path / "D01-E01.pot"
    write_pot_log(log, "D01-E01", apex_com_m=parametric_apex_com_m(3, 1), seed=1, duration_s=120.0)
    root = Path(__file__).resolve().parents[1]
    run = subprocess.run([sys.executable, "-c", SIGNALS_DURING_READS, str(log)], capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(root)}, timeout=120, check=True)
    seen = json.loads(run.stdout.splitlines()[-1])
    assert seen["outcomes"] == ["same"] * 20 and seen["signals"] > 20
