"""Charger logs: every real fixture gives the outcome its SOURCES table lists (charged mAh, flagged or
refused, counter and integrated current as worked out by hand); phases, counter restarts and stale
first records; discharge exports; DataExplorer CSV exports; synthetic variants."""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np
import pytest
from conftest import fixture_path
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hopstudy.errors import HopstudyError
from hopstudy.ingest.detect import detect_kind
from hopstudy.ingest.icharger import checksum, read_icharger
from hopstudy.ingest.logview_csv import read_logview_csv
from hopstudy.ingest_stage import parse_charger
from hopstudy.synth.charger import PhaseSpec, write_icharger, write_icharger_phases, write_logview_csv

REAL = fixture_path("charger", "real")


@dataclass(frozen=True)
class Expected:
    name: str
    model: str
    counter_mah: float | None
    integrated_mah: float | None
    outcome: str

    @property
    def charged_mah(self) -> float | None:
        m = re.match(r"charged (\d+)$", self.outcome)
        return float(m.group(1)) if m else (self.counter_mah if self.outcome.startswith("flagged") else None)


def sources_table() -> list[Expected]:
    rows = []
    for line in (REAL / "SOURCES.md").read_text(encoding="utf-8").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 7 and "__" in cells[0]:
            num = [None if c == "-" else float(c) for c in cells[4:6]]
            rows.append(Expected(cells[0], cells[2], num[0], num[1], cells[6]))
    return rows


EXPECTED = sources_table()


class _Raw:
    def __init__(self, path, data: bytes | None = None):
        self.path = str(path)
        self.data = path.read_bytes() if data is None else data


def test_sources_table_lists_every_fixture_and_covers_the_models():
    names = {e.name for e in EXPECTED}
    assert names == {p.name for p in REAL.iterdir() if p.name != "SOURCES.md"} and len(names) == 13
    models = {e.model for e in EXPECTED}
    assert {"406DUO", "308DUO", "4010DUO", "X6", "Akkumaster C4"} <= models
    assert {e.outcome.split(":")[0].split(" ")[0] for e in EXPECTED} == {"charged", "flagged", "refused"}


@pytest.mark.parametrize("exp", EXPECTED, ids=[e.name for e in EXPECTED])
def test_real_log_gives_the_listed_outcome(exp):
    path = REAL / exp.name
    assert detect_kind(path.read_bytes(), path) == "charger"
    log = parse_charger(_Raw(path))
    if exp.outcome.startswith("refused"):
        why = exp.outcome.split(": ", 1)[1]
        assert log.charged_mah is None and log.check is None
        with pytest.raises(HopstudyError, match=re.escape(str(path)) + ".*" + why):
            log.charge_for_experiment(path)
        return
    assert log.lines_damaged == 0 and len(log.runs) == 1
    assert log.charge_for_experiment(path) == exp.charged_mah == exp.counter_mah
    check = log.check
    assert check.counter_mah == exp.counter_mah
    assert check.integrated_mah == pytest.approx(exp.integrated_mah, abs=0.05)
    if exp.outcome.startswith("charged"):
        assert check.flag_reason is None
    else:
        assert exp.outcome.split(": ", 1)[1] in check.flag_reason


def test_the_aborted_charge_is_flagged_with_both_numbers():
    log = read_icharger((REAL / "dataexplorer__LiFe_2S_3A[Charge_0_CH1].txt").read_bytes())
    assert log.check.flag_reason == "zero charge: 0 mAh in 5 s (an aborted charge?)"
    assert (log.check.counter_mah, log.check.integrated_mah) == (0, 0)


def test_real_logs_model_variants_are_read():
    log = read_icharger((REAL / "dataexplorer__406Duo_4S_1500_A[Charge_0_CH1].txt").read_bytes())
    assert log.model == "406DUO" and log.cell_slots == 6 and log.n_skipped_records == 9
    assert log.end_voltage_v == pytest.approx(16.763)
    ch2 = read_icharger((REAL / "code-lever__LiPo[Storage_965_CH2].txt").read_bytes())
    assert ch2.channel == 2 and ch2.cell_slots == 10 and ch2.runs[0].final_mah == -603
    duo308 = read_icharger((REAL / "dataexplorer__LiFe_2.3Ah LS 8[Laden_0_CH1].txt").read_bytes())
    assert duo308.cell_slots == 8 and duo308.end_voltage_v == 7.204


def test_real_cycle_log_phases_restart_past_the_stale_first_record():
    cycle = read_icharger((REAL / "dataexplorer__X6_LiFe_10&3A[Cycle_2].txt").read_bytes())
    run = cycle.runs[0]
    got = [(p.kind, p.first_line, p.last_line, p.start_line, p.first_count_mah, p.start_mah, p.end_mah, p.restarted)
           for p in run.phases]
    # line 437: $1;2;428000;...;95;... (stale: the wait's count), line 438: ...;0;... (the restart)
    assert got == [("charge", 3, 375, 3, 0, 0, 95, False), ("wait", 376, 436, 376, 95, 95, 95, False),
                   ("discharge", 437, 809, 438, 95, 0, -149, True)]
    assert run.phases[2].integrated_mah == pytest.approx(-149.35, abs=0.005)
    assert cycle.charged_mah == 95 and run.final_mah == -149


def test_bad_checksum_is_a_counted_damaged_record_and_capacity_never_comes_from_mode_128():
    data = (REAL / "dataexplorer__406Duo_4S_1500_A[Charge_0_CH1].txt").read_bytes()
    lines = data.split(b"\r\n")
    last = lines[-2]
    lines[-2] = last.replace(b";1117;", b";1999;")
    log = read_icharger(b"\r\n".join(lines))
    assert log.damaged[0][0] == len(lines) - 1 and log.damaged[0][1] == "checksum does not match"
    assert log.charged_mah == 1117
    assert any(b";128;" in line for line in lines)


def test_concatenated_runs_are_an_error_naming_the_runs(tmp_path):
    a = (REAL / "code-lever__LiPo[Storage_952_CH1].txt").read_bytes()
    log = read_icharger(a + a)
    assert len(log.runs) == 2 and log.charged_mah is None
    with pytest.raises(HopstudyError, match=r"2 runs \(run 1 lines 1-447, run 2 lines 448-894\)"):
        log.charge_for_experiment("x.txt")


def _records(rows: list[tuple[int, int, int]]) -> bytes:
    """OpenFormat records (mode, current_10mA, capacity_mAh), one per second, valid checksums."""
    out = []
    for t, (mode, amps, cap) in enumerate(rows):
        body = f"$1;{mode};{t * 1000};1;0;{amps};12000;15400;{cap};300;0;3850;3850;3850;3850;0;0;".encode()
        out.append(body + str(checksum(body)).encode())
    return b"\n".join(out) + b"\n"


def test_cycle_charge_counts_from_the_restart_not_from_the_stale_record():
    # charge to 50, wait, discharge (stale 50, then 0 -> -40), wait (carries -40), charge (stale -40, then 0 -> 36)
    rows = ([(1, 3600, 10 * k) for k in range(6)] + [(4, 0, 50)] * 3 + [(2, -3600, 50)]
            + [(2, -3600, -10 * k) for k in range(5)] + [(4, 0, -40)] * 2 + [(1, 3600, -40)]
            + [(1, 3600, 9 * k) for k in range(5)])
    log = read_icharger(_records(rows))
    last = log.runs[0].last_charge
    assert (last.first_count_mah, last.start_mah, last.end_mah, last.restarted) == (-40, 0, 36, True)
    assert last.start_line == last.first_line + 1 and log.runs[0].n_charge_phases == 2
    assert log.charged_mah == 36 and log.check.integrated_mah == pytest.approx(40.0)
    assert log.check.flag_reason is None


def test_counter_and_integral_that_disagree_are_flagged_with_both_numbers():
    rows = [(1, 100, 0)] + [(1, 100, 30 * k) for k in range(1, 11)]  # 1 A for 10 s is 2.8 mAh, not 300
    check = read_icharger(_records(rows)).check
    assert check.counter_mah == 300 and check.integrated_mah == pytest.approx(27.78 / 10, abs=0.01)
    assert check.flag_reason == ("counter 300 mAh and integrated current 2.8 mAh disagree by 297.2 mAh (99.1 %)")


def test_an_earlier_charge_phase_left_out_of_the_count_is_flagged():
    rows = [(1, 3600, 25 * k) for k in range(5)] + [(4, 0, 100)] * 2 + [(1, 3600, 100)] + \
        [(1, 3600, 25 * k) for k in range(5)]
    check = read_icharger(_records(rows)).check
    assert check.counter_mah == 100 and "an earlier charge phase (lines 1-5, 100 mAh) is not counted" in \
        check.flag_reason


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_synthetic_runs_with_restarts_and_stale_records_give_the_charge_put_in(tmp_path, data):
    n = data.draw(st.integers(1, 6), label="phases")
    modes = [data.draw(st.sampled_from([1, 2, 4]), label="first mode")]
    for _ in range(n - 1):
        modes.append(data.draw(st.sampled_from([m for m in (1, 2, 4) if m != modes[-1]]), label="mode"))
    if 1 not in modes:
        modes[-1 if modes[-1] != 1 else 0] = 1
        if len(modes) > 1 and modes[-1] == modes[-2]:
            modes.append(4)
    phases = [PhaseSpec(m, data.draw(st.integers(3, 400), label="seconds"),
                        0.0 if m == 4 else data.draw(st.floats(0.3, 30.0), label="amps"),
                        data.draw(st.booleans(), label="stale first record")) for m in modes]
    path = tmp_path / "run.txt"
    put_in = write_icharger_phases(path, phases, seed=data.draw(st.integers(0, 2**16), label="seed"),
                                   cell_slots=data.draw(st.sampled_from([6, 8, 10]), label="cells"),
                                   crlf=data.draw(st.booleans(), label="crlf"))
    log = read_icharger(path.read_bytes())
    assert log.lines_damaged == 0 and len(log.runs[0].phases) == len(phases)
    assert log.charged_mah == put_in
    # the integral may take in one record interval more (a stale record of a count already near 0)
    assert log.check.integrated_mah == pytest.approx(put_in, abs=1.5 + max(p.current_a for p in phases) / 3.6)


def test_synthetic_x8_like_cycle_gives_the_last_charge_not_the_discharge_plus_charge(tmp_path):
    # charge, wait, discharge, wait, charge; the last charge's first record carries the discharge's count
    phases = [PhaseSpec(1, 300, 9.0), PhaseSpec(4, 60, 0.0), PhaseSpec(2, 274, 25.0, True),
              PhaseSpec(4, 30, 0.0, True), PhaseSpec(1, 274, 10.0, True)]
    path = tmp_path / "x8.txt"
    put_in = write_icharger_phases(path, phases, seed=3)
    log = read_icharger(path.read_bytes())
    run = log.runs[0]
    last = run.last_charge
    assert [p.kind for p in run.phases] == ["charge", "wait", "discharge", "wait", "charge"]
    assert last.first_count_mah == run.phases[3].end_mah < -1800 and last.start_mah == 0 and last.restarted
    assert log.charged_mah == put_in == last.end_mah and 740 < put_in < 770
    assert log.check.flag_reason is None and abs(log.check.integrated_mah - put_in) < 1.5


@pytest.mark.parametrize("slots,channel,header,crlf", [(6, 1, "nul", True), (8, 2, None, False),
                                                       (10, 1, "plain", False), (10, 2, "nul", True)])
def test_synthetic_icharger_variants_round_trip(tmp_path, slots, channel, header, crlf):
    path = tmp_path / "c.txt"
    end_v = write_icharger(path, 104, seed=slots + channel, cell_slots=slots, channel=channel, header=header,
                           crlf=crlf, finished_records=2)
    data = path.read_bytes()
    assert (b"\r\n" in data) == crlf and (b"\x00" in data) == (header == "nul")
    log = read_icharger(data)
    assert log.charged_mah == 104 and log.cell_slots == slots and log.channel == channel
    assert log.lines_damaged == 0 and log.n_skipped_records >= 1 and log.check.flag_reason is None
    assert abs(end_v - 15.4) < 0.05 and log.end_voltage_v == end_v


def test_synthetic_logview_round_trips(tmp_path):
    path = tmp_path / "c.csv"
    write_logview_csv(path, 97, seed=2)
    assert detect_kind(path.read_bytes()) == "charger"
    log = read_logview_csv(path.read_bytes())
    assert log.charged_mah == 97 and log.format == "logview" and abs(log.end_voltage_v - 15.4) < 0.05
    assert log.check.flag_reason is None


def test_logview_in_english_and_a_bad_row(tmp_path):
    text = "Time [s];Voltage [V];Current [A];Charge [mAh]\r\n0; 15,1; 1,0; 0,000\r\n10; 15,2; 1,0; x\r\n" \
           "20; 15,4; 0,5; 12,500\r\n"
    log = read_logview_csv(text.encode())
    assert log.charged_mah == 12.5 and log.damaged == ((3, "a field that is not a number", "10; 15,2; 1,0; x"),)


DATAEXPLORER = ("Akkumaster C4;Ausgang 1\r\n"
                "Zeit [sec];Spannung [V];Strom [A];Ladung [mAh];Leistung [W];Energie [Wh]\r\n"
                "0;4.535;1.500;0.000;6.803;0.002\r\n10;4.605;1.500;4.000;6.908;0.006\r\n"
                "20;4.670;1.500;8.000;7.005;0.008\r\n")


def test_dataexplorer_export_with_a_device_line_is_read_as_logview(tmp_path):
    path = tmp_path / "dataexplorer.csv"
    path.write_bytes(DATAEXPLORER.encode("latin-1"))
    assert detect_kind(path.read_bytes(), path) == "charger"
    log = parse_charger(_Raw(path))
    assert log.format == "logview" and log.model == "Akkumaster C4" and log.n_records == 3
    assert log.charged_mah == 8 and log.check.integrated_mah == pytest.approx(8.333, abs=0.001)
    assert list(log.records["line_no"]) == [3, 4, 5] and list(log.records["time_s"]) == [0, 10, 20]


def test_dataexplorer_export_with_decimal_commas_and_seconds_in_s(tmp_path):
    text = DATAEXPLORER.replace("[sec]", "[s]").replace(".", ",").replace("Akkumaster C4", "Akkumaster C4 ")
    log = read_logview_csv(text.encode("latin-1"), "x.csv")
    assert log.charged_mah == 8 and log.model == "Akkumaster C4"


def test_a_logview_header_with_no_rows_is_no_records_and_damaged_rows_say_so():
    with pytest.raises(HopstudyError, match=r"^x\.csv: charger log has no records$"):
        read_logview_csv(b"Zeit [s];Spannung [V];Strom [A];Ladung [mAh]\r\n", "x.csv").charge_for_experiment("x.csv")
    log = read_logview_csv(b"Zeit [s];Spannung [V];Strom [A];Ladung [mAh]\r\n0;a;b;c\r\n", "y.csv")
    with pytest.raises(HopstudyError, match=r"y\.csv: none of its 1 record lines is a good charger record"
                       r" \(line 2: a field that is not a number"):
        log.charge_for_experiment("y.csv")


@pytest.mark.parametrize("name", ["Akku_Entladen_3.csv", "run-entladung.csv", "LiPo Discharge 2.csv"])
def test_discharge_words_in_the_file_name_refuse_the_export(tmp_path, name):
    path = tmp_path / name
    path.write_bytes(DATAEXPLORER.encode("latin-1"))
    log = parse_charger(_Raw(path))
    assert log.charged_mah is None and log.charge_status == "discharge"
    with pytest.raises(HopstudyError, match=re.escape(str(path)) + r": a discharge log, not a charge \(the file"
                       r" name says '(entladen|entladung|discharge)'\); never counted as charged mAh"):
        log.charge_for_experiment(path)


def test_a_discharge_word_in_the_device_line_or_a_negative_current_refuses_the_export():
    device = read_logview_csv(DATAEXPLORER.replace("Ausgang 1", "Entladen").encode(), "a.csv")
    assert device.discharge_evidence == "the device line says 'Akkumaster C4;Entladen'"
    negative = DATAEXPLORER.replace(";1.500;", ";-1.500;").replace("4.670", "4.535")
    assert read_logview_csv(negative.encode(), "b.csv").discharge_evidence == "the current is negative in 3 of 3 rows"


def test_real_discharge_export_is_refused_by_its_falling_voltage():
    path = REAL / "dataexplorer__Htronic_AkkumasterC4_ErsterTest4_Entaden.csv"
    log = read_logview_csv(path.read_bytes(), path)
    assert log.discharge_evidence == "the voltage falls from 4.940 to 3.225 V over the run (a charge's rises)"
    assert log.runs[0].phases[0].kind == "discharge" and log.n_charge_phases == 0


def test_a_logview_counter_that_drops_is_refused_naming_the_line():
    text = "Zeit [s];Spannung [V];Strom [A];Ladung [mAh]\r\n0;4,5;1,5;100\r\n10;4,6;1,5;105\r\n20;4,7;1,5;3\r\n"
    with pytest.raises(HopstudyError, match=r"^c\.csv:4: the counter drops from 105 to 3 mAh \(line 3 to 4\)"):
        read_logview_csv(text.encode(), "c.csv")


def test_a_concatenated_logview_export_is_refused_naming_the_runs():
    one = (REAL / "dataexplorer__Htronic_AkkumasterC4_ErsterTest6_Laden.csv").read_bytes()
    body = one.split(b"\r\n", 1)[1]
    log = read_logview_csv(one + body, "d.csv")
    assert [(r.first_line, r.last_line, r.charged_mah) for r in log.runs] == [(2, 190, 765), (191, 379, 765)]
    with pytest.raises(HopstudyError, match=r"d\.csv: charger log holds 2 runs \(run 1 lines 2-190, run 2 lines"
                       r" 191-379\); one run per experiment"):
        log.charge_for_experiment("d.csv")


def test_charge_curve_rises_to_the_storage_voltage(tmp_path):
    path = tmp_path / "c.txt"
    write_icharger(path, 120, seed=1)
    recs = [r.split(b";") for r in path.read_bytes().split(b"\r\n") if r.startswith(b"$1;1;")]
    v = np.array([int(r[7]) for r in recs]) / 1000
    cap = np.array([int(r[8]) for r in recs])
    assert np.all(np.diff(cap) >= 0) and cap[-1] == 120 and v[0] < 15.3 and abs(v[-1] - 15.4) < 0.01
    ir_times = [int(r.split(b";")[2]) for r in path.read_bytes().split(b"\r\n") if b";128;" in r]
    assert np.all(np.diff(ir_times) == 120000)


def test_a_record_field_that_is_not_a_plain_integer_is_damaged_even_with_a_good_checksum():
    from hopstudy.ingest.icharger import checksum, read_icharger

    def line(fields: bytes) -> bytes:
        return fields + str(checksum(fields)).encode() + b"\n"

    good = b"$1;1;1000;1;0;100;12000;15000;10;250;250;3800;3800;3800;3800;0;0;"
    for odd in (b"1_000", b" 1000", b"+1000"):
        log = read_icharger(line(good) + line(good.replace(b";1000;", b";" + odd + b";")), "odd.txt")
        assert [(n, why) for n, why, _ in log.damaged] == [(2, "a field that is not a plain integer")], odd


CHARGES = [e for e in EXPECTED if not e.outcome.startswith("refused")]


@pytest.mark.parametrize("exp", CHARGES, ids=[e.name for e in CHARGES])
def test_a_log_cut_in_the_middle_of_a_record_is_flagged_as_torn(exp):
    """A real log cut a few bytes into a record near its end (the recording stopped while the charger was
    sending) gives a smaller charge: it is flagged, naming the torn line, so it waits for review. The same
    log without only its last line end is not torn: its last record is whole."""
    data = (REAL / exp.name).read_bytes()
    cut = data[:data.rfind(b"\n", 0, len(data) - 200) + 25]
    log = parse_charger(_Raw(REAL / exp.name, cut))
    n_lines = cut.count(b"\n") + 1
    assert log.torn_end == n_lines and log.damaged[-1][0] == n_lines
    assert f"the log ends in a torn record (line {n_lines}, no line end)" in log.check.flag_reason
    whole = parse_charger(_Raw(REAL / exp.name, data.rstrip(b"\r\n")))
    assert whole.torn_end is None and whole.check == parse_charger(_Raw(REAL / exp.name)).check
