"""The synthetic string-pot log generator writes the exact serial format and tells the truth."""

from __future__ import annotations

import re

import numpy as np
import pytest
from test_jumps_support import parse_pot_log

from hopstudy.errors import HopstudyError
from hopstudy.synth.potlog import PotDamage, parametric_apex_com_m, write_pot_log

HEADER = [
    "# hopstudy-stringpot 1",
    "# experiment: D03-E02",
    "# started: 2021-03-02T10:15:07-05:00",
    "# rate_hz: 1000",
    "# counts_per_m: 6826.67",
    "# zero_counts: 0",
    "# com_offset_m: -0.05",
    "seq,t_ms,counts,mode",
]
ROW = re.compile(r"^\d+,\d+,\d+,[012]$")


def test_full_length_log_has_the_format_and_25_jumps(tmp_path):
    apex = parametric_apex_com_m(25, seed=4)
    truth = write_pot_log(tmp_path / "p.log", "D03-E02", apex_com_m=apex, seed=4)
    text = truth.path.read_text(encoding="ascii")
    lines = text.split("\n")
    assert lines[:8] == HEADER
    assert lines[-1] == ""
    body = lines[8:-1]
    assert len(body) == 720_000 == truth.n_data_lines == truth.n_good_lines
    assert all(ROW.match(line) for line in body[::997])
    assert body[0] == "0,0," + body[0].split(",")[2] + ",0"
    counts = np.array([int(line.split(",")[2]) for line in body])
    assert counts.min() >= 0 and counts.max() <= 4095
    assert len(truth.jumps) == 25
    assert np.allclose([j.apex_com_m for j in truth.jumps], apex)
    seq = np.array([int(line.split(",", 1)[0]) for line in body])
    assert seq.max() == 65535 and np.all(np.diff(seq) % 65536 == 1)


def test_truth_is_physically_consistent_with_the_samples(tmp_path):
    truth = write_pot_log(tmp_path / "p.log", "E1", apex_com_m=[0.37, 0.39, 0.40], seed=11, duration_s=40)
    log = parse_pot_log(truth.path)
    t, com = log.samples.t_s.to_numpy(), log.samples.com_m.to_numpy()
    lsb = 1 / 6826.67
    for j in truth.jumps:
        assert j.t_release_s < j.t_touchdown_s < j.t_bottom_s < j.t_liftoff_s < j.t_apex_s < j.t_catch_s
        assert j.flight_s == pytest.approx(2 * (j.t_apex_s - j.t_liftoff_s))
        assert j.apex_com_m - j.liftoff_m == pytest.approx(9.81 * j.flight_s**2 / 8)
        assert 0.415 - 0.05 <= j.release_m + 1e-9 and j.release_m <= 0.42 - 0.05 + 1e-3
        near = (t > j.t_apex_s - 0.004) & (t < j.t_apex_s + 0.004)
        assert abs(com[near].max() - j.apex_com_m) < 3 * lsb
        assert com[(t > j.t_release_s) & (t < j.t_catch_s)].min() == pytest.approx(j.bottom_m, abs=3 * lsb)
        mode = log.samples["mode"].to_numpy()
        assert set(mode[(t > j.t_touchdown_s) & (t < j.t_bottom_s - 0.002)]) == {1}
        assert set(mode[(t > j.t_bottom_s + 0.002) & (t < j.t_liftoff_s)]) == {2}


def test_damage_is_where_the_truth_says(tmp_path):
    damage = PotDamage(drops_in_jumps=(2,), drops_outside=2, merged_lines=2, non_ascii_lines=1,
                       non_numeric_lines=1, truncated_last_line=True, drop_packets=4)
    truth = write_pot_log(tmp_path / "p.log", "E1", apex_com_m=parametric_apex_com_m(4, 2), seed=2,
                          duration_s=48, damage=damage)
    raw = truth.path.read_bytes()
    assert not raw.endswith(b"\n")
    lines = raw.split(b"\n")
    bad = {d.line_no: d.reason for d in truth.damaged_lines}
    assert sorted(bad.values()) == sorted(["merged lines"] * 2 + ["non-ASCII bytes", "non-numeric field",
                                           "truncated last line"])
    for no, line in enumerate(lines[8:], start=9):
        good = re.fullmatch(rb"\d+,\d+,\d+,[012]", line) is not None and no != len(lines)
        assert good == (no not in bad), (no, line)
    assert b"\xb5" in lines[min(n for n, r in bad.items() if r == "non-ASCII bytes") - 1]
    log = parse_pot_log(truth.path)
    assert log.damaged_line_nos == tuple(sorted(bad))
    assert len(log.samples) == truth.n_good_lines
    pure = log.gaps[log.gaps.damaged_lines == 0]
    assert list(pure.t_before_s) == pytest.approx([d.t_before_s for d in truth.drops])
    assert list(pure.missing_packets) == [4, 4, 4]
    assert [d.jump_index for d in truth.drops].count(2) == 1
    assert [j.drop_in_window for j in truth.jumps] == [False, True, False, False]
    assert not any(j.damage_in_window for j in truth.jumps)


def test_reboot_starts_a_new_segment_on_a_continuous_timeline(tmp_path):
    damage = PotDamage(reboot_at_s=30.3, reboot_gap_s=0.4, seq_wrap_at_s=5.0)
    truth = write_pot_log(tmp_path / "p.log", "E1", apex_com_m=parametric_apex_com_m(6, 3), seed=3,
                          duration_s=60, damage=damage)
    log = parse_pot_log(truth.path)
    s = log.samples
    assert truth.n_segments == 2 and set(s.segment) == {0, 1}
    first = s[s.segment == 1].iloc[0]
    last = s[s.segment == 0].iloc[-1]
    assert (first.seq, first.t_ms) == (0, 0)
    assert first.t_s == pytest.approx(last.t_s + 0.001) == pytest.approx(truth.reboot_t_s)
    assert np.all(np.diff(s.t_s) > 0)
    assert len(s) == 60_000 - 400
    assert [j.segment for j in truth.jumps] == [0, 0, 0, 1, 1, 1]
    wrap = s[(s.segment == 0) & (s.t_ms == 5000)].iloc[0]
    assert wrap.seq == 0
    # A jump after the reboot: its apex sample sits at the truth's time on the ingest timeline.
    j = truth.jumps[4]
    t = s.t_s.to_numpy()
    near = (t > j.t_apex_s - 0.003) & (t < j.t_apex_s + 0.003)
    assert abs(s.com_m.to_numpy()[near].max() - j.apex_com_m) < 3 / 6826.67


def test_same_seed_same_bytes_and_bad_requests_fail(tmp_path):
    a = write_pot_log(tmp_path / "a.log", "E1", apex_com_m=[0.38, 0.39], seed=5, duration_s=20)
    b = write_pot_log(tmp_path / "b.log", "E1", apex_com_m=[0.38, 0.39], seed=5, duration_s=20)
    c = write_pot_log(tmp_path / "c.log", "E1", apex_com_m=[0.38, 0.39], seed=6, duration_s=20)
    assert a.path.read_bytes() == b.path.read_bytes() != c.path.read_bytes()
    with pytest.raises(HopstudyError):
        write_pot_log(tmp_path / "d.log", "E1", apex_com_m=[0.38] * 25, seed=1, duration_s=60)
    with pytest.raises(HopstudyError):
        write_pot_log(tmp_path / "d.log", "E1", apex_com_m=[0.38], seed=1, duration_s=20,
                      damage=PotDamage(drops_in_jumps=(2,)))
