"""Segmentation on generated pot logs with known truth (pure arrays, no warehouse)."""

from __future__ import annotations

import numpy as np
import pytest
from test_jumps_support import parse_pot_log

from hopstudy.jumps import segment_jumps
from hopstudy.synth.potlog import PotDamage, parametric_apex_com_m, write_pot_log

MARK_COM_M = 0.42 - 0.05
DROPPED_IN = (3, 11, 19)


def _segment(log, expected=25, with_gaps=True, com=None):
    s, g = log.samples, log.gaps
    kw = {}
    if with_gaps:
        kw = {"gap_t_before_s": g.t_before_s.to_numpy(), "gap_t_after_s": g.t_after_s.to_numpy(),
              "gap_damaged_lines": g.damaged_lines.to_numpy()}
    return segment_jumps(s.t_s.to_numpy(), s.com_m.to_numpy() if com is None else com,
                         release_mark_m=MARK_COM_M, segment=s.segment.to_numpy(), expected_jumps=expected, **kw)


@pytest.fixture(scope="module")
def study_log(tmp_path_factory):
    damage = PotDamage(drops_in_jumps=DROPPED_IN, drops_outside=3, merged_lines=2, non_ascii_lines=2,
                       non_numeric_lines=2, truncated_last_line=True, seq_start=41000)
    path = tmp_path_factory.mktemp("pot") / "D03-E02.log"
    truth = write_pot_log(path, "D03-E02", apex_com_m=parametric_apex_com_m(25, 21), seed=21, damage=damage)
    return truth, parse_pot_log(path)


def _assert_matches(found, truth):
    assert len(found) == len(truth)
    for j, t in zip(found, truth):
        assert abs(j.apex_m - t.apex_com_m) < 1e-3, j.jump_index
        assert j.apex_m == pytest.approx(t.apex_com_m, abs=2e-4)
        assert j.t_apex_s == pytest.approx(t.t_apex_s, abs=0.002)
        assert j.t_release_s == pytest.approx(t.t_release_s, abs=0.002)
        assert j.t_touchdown_s == pytest.approx(t.t_touchdown_s, abs=0.005)
        assert j.t_bottom_s == pytest.approx(t.t_bottom_s, abs=0.01)
        assert j.t_liftoff_s == pytest.approx(t.t_liftoff_s, abs=0.005)
        assert j.t_catch_s == pytest.approx(t.t_catch_s, abs=0.005)
        assert j.flight_s == pytest.approx(t.flight_s, abs=0.01)
        assert j.stance_s == pytest.approx(t.stance_s, abs=0.01)
        assert j.touchdown_speed_m_per_s == pytest.approx(t.touchdown_speed_m_per_s, abs=0.05)
        assert j.release_m == pytest.approx(t.release_m, abs=1e-3)


def test_every_jump_found_with_apex_within_a_millimetre(study_log):
    truth, log = study_log
    result = _segment(log)
    assert result.n_jumps == 25 and [j.jump_index for j in result.jumps] == list(range(1, 26))
    _assert_matches(result.jumps, truth.jumps)
    errors = np.array([j.apex_m - t.apex_com_m for j, t in zip(result.jumps, truth.jumps)])
    assert np.abs(errors).max() < 1e-3


def test_flags_exactly_on_the_jumps_whose_windows_hold_dropped_packets(study_log):
    truth, log = study_log
    assert sum(d.jump_index is None for d in truth.drops) == 3  # drops outside every window exist
    flagged = {j.jump_index: j.flags for j in _segment(log).jumps if j.flags}
    assert flagged == {k: ("dropped_packets",) for k in DROPPED_IN}
    assert {j.jump_index for j in truth.jumps if j.drop_in_window} == set(DROPPED_IN)


def test_gaps_inferred_from_sample_times_when_not_given(study_log):
    _truth, log = study_log
    flagged = {j.jump_index for j in _segment(log, with_gaps=False).jumps if j.flags}
    assert flagged == set(DROPPED_IN)


def test_drops_at_the_apex_and_touchdown_still_give_the_apex(tmp_path):
    apex = parametric_apex_com_m(4, 8)
    clean = write_pot_log(tmp_path / "a.log", "E", apex_com_m=apex, seed=8, duration_s=40)
    j2, j3 = clean.jumps[1], clean.jumps[2]
    damage = PotDamage(drops_at_s=(j2.t_apex_s - 0.002, j3.t_touchdown_s - 0.001), drop_packets=5)
    truth = write_pot_log(tmp_path / "b.log", "E", apex_com_m=apex, seed=8, duration_s=40, damage=damage)
    result = _segment(parse_pot_log(truth.path), expected=4)
    _assert_matches(result.jumps, truth.jumps)
    assert [j.flags for j in result.jumps] == [(), ("dropped_packets",), ("dropped_packets",), ()]


def test_a_reboot_starts_a_new_segment_and_jumps_segment_on_both_sides(tmp_path):
    apex = parametric_apex_com_m(6, 9)
    clean = write_pot_log(tmp_path / "a.log", "E", apex_com_m=apex, seed=9, duration_s=60)
    between = (clean.jumps[2].t_catch_s + clean.jumps[3].t_release_s) / 2 - 1.0
    truth = write_pot_log(tmp_path / "b.log", "E", apex_com_m=apex, seed=9, duration_s=60,
                          damage=PotDamage(reboot_at_s=between, reboot_gap_s=0.7))
    log = parse_pot_log(truth.path)
    assert set(log.samples.segment) == {0, 1}
    result = _segment(log, expected=6)
    assert [j.segment for j in result.jumps] == [0, 0, 0, 1, 1, 1]
    _assert_matches(result.jumps, truth.jumps)
    assert all(j.flags == () for j in result.jumps)
    assert result.jumps[3].t_release_s > truth.reboot_t_s


def test_jump_count_other_than_the_protocol_flags_every_jump(tmp_path):
    truth = write_pot_log(tmp_path / "a.log", "E", apex_com_m=parametric_apex_com_m(3, 1), seed=1, duration_s=30)
    log = parse_pot_log(truth.path)
    assert all(j.flags == ("jump_count",) for j in _segment(log, expected=25).jumps)
    assert all(j.flags == () for j in _segment(log, expected=3).jumps)
    assert _segment(log, expected=None).n_flagged == 0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_late_catch_above_the_bed_is_a_catch(tmp_path, seed):
    """Low jumps caught 80 ms after the apex: the hand's dip after the catch goes below the stance
    threshold, which used to read as a second landing (`no_catch`). The robot never reached the bed."""
    truth = write_pot_log(tmp_path / "a.log", "E", apex_com_m=parametric_apex_com_m(10, seed, 0.37), seed=seed,
                          duration_s=90, catch_after_apex_s=[0.08] * 10)
    assert all(j.caught and j.t_catch_s - j.t_apex_s == pytest.approx(0.08, abs=1e-3) for j in truth.jumps)
    result = _segment(parse_pot_log(truth.path), expected=10)
    assert [j.flags for j in result.jumps] == [()] * 10
    assert [j.t_catch_s for j in result.jumps] == pytest.approx([j.t_catch_s for j in truth.jumps], abs=0.005)


def test_missed_catches_are_flagged_no_catch_and_nothing_else(tmp_path):
    truth = write_pot_log(tmp_path / "a.log", "E", apex_com_m=parametric_apex_com_m(10, 4), seed=4, duration_s=90,
                          damage=PotDamage(missed_catches=(3, 8)))
    assert [j.jump_index for j in truth.jumps if not j.caught] == [3, 8]
    result = _segment(parse_pot_log(truth.path), expected=10)
    assert result.n_jumps == 10  # the second landing is not a jump of its own
    assert {j.jump_index: j.flags for j in result.jumps if j.flags} == {3: ("no_catch",), 8: ("no_catch",)}
    for k in (3, 8):
        j, t = result.jumps[k - 1], truth.jumps[k - 1]
        assert j.apex_m == pytest.approx(t.apex_com_m, abs=1e-3)  # the flight before the landing is intact


def _edited(log, truth, k, fn):
    """The trace with jump k's flight (liftoff to catch) replaced by fn(tau, truth_jump), then held
    by the hand at the last value for half a second."""
    t = log.samples.t_s.to_numpy()
    com = log.samples.com_m.to_numpy().copy()
    j = truth.jumps[k - 1]
    flight = (t >= j.t_liftoff_s) & (t <= j.t_catch_s)
    held = (t > j.t_catch_s) & (t <= j.t_catch_s + 0.5)
    com[flight] = fn(t[flight] - j.t_liftoff_s, j)
    com[held] = fn(np.full(held.sum(), j.t_catch_s - j.t_liftoff_s), j)
    return np.round(com * 6826.67) / 6826.67


def test_caught_before_the_apex_no_flight_and_a_non_ballistic_flight_are_flagged(tmp_path):
    truth = write_pot_log(tmp_path / "a.log", "E", apex_com_m=parametric_apex_com_m(4, 5), seed=5, duration_s=40)
    log = parse_pot_log(truth.path)
    v_lo = lambda j: 9.81 * j.flight_s / 2

    def caught_rising(tau, j):
        tc = 0.04
        rising = j.liftoff_m + v_lo(j) * tau - 4.905 * tau**2
        held = j.liftoff_m + v_lo(j) * tc - 4.905 * tc**2
        return np.where(tau < tc, rising, held)

    def stays_down(tau, j):
        return j.liftoff_m + 0.1 * tau

    def weak_gravity(tau, j):
        return j.liftoff_m + v_lo(j) * tau - 0.5 * 7.0 * tau**2

    expected = {1: "no_apex", 2: "no_flight", 3: "ballistic_mismatch"}
    for k, fn in ((1, caught_rising), (2, stays_down), (3, weak_gravity)):
        result = _segment(log, expected=4, com=_edited(log, truth, k, fn))
        assert result.n_jumps == 4
        flags = {j.jump_index: j.flags for j in result.jumps}
        assert expected[k] in flags[k], (k, flags)
        assert all(flags[i] == () for i in flags if i != k), flags
