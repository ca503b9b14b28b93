"""Charger logs: the real fixture files give the mAh their SOURCES table lists; synthetic variants."""

from __future__ import annotations

import re

import numpy as np
import pytest
from conftest import fixture_path

from hopstudy.errors import HopstudyError
from hopstudy.ingest.detect import detect_kind
from hopstudy.ingest.icharger import checksum, read_icharger
from hopstudy.ingest.logview_csv import read_logview_csv
from hopstudy.ingest.stage import parse_charger
from hopstudy.synth.charger import write_icharger, write_logview_csv

REAL = fixture_path("charger", "real")


def sources_table() -> list[tuple[str, float | None]]:
    rows = []
    for line in (REAL / "SOURCES.md").read_text(encoding="utf-8").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 4 and "__" in cells[0]:
            m = re.match(r"^(\d+)$", cells[3])
            rows.append((cells[0], float(m.group(1)) if m else None))
    return rows


class _Raw:
    def __init__(self, path):
        self.path = str(path)
        self.data = path.read_bytes()


def test_sources_table_lists_every_fixture():
    names = {name for name, _ in sources_table()}
    assert names == {p.name for p in REAL.iterdir() if p.name != "SOURCES.md"} and len(names) == 5


@pytest.mark.parametrize("name,expected", sources_table())
def test_real_log_gives_the_listed_charge(name, expected):
    path = REAL / name
    assert detect_kind(path.read_bytes(), path) == "charger"
    log = parse_charger(_Raw(path))
    assert log.lines_damaged == 0 and len(log.runs) == 1
    if expected is None:
        assert log.charged_mah is None and log.charge_status == "no_charge_phase"
        with pytest.raises(HopstudyError, match=re.escape(name) + ".*no charge phase"):
            log.charge_for_experiment(path)
    else:
        assert log.charged_mah == expected and log.charge_for_experiment(path) == expected


def test_real_logs_model_variants_are_read():
    log = read_icharger((REAL / "dataexplorer__406Duo_4S_1500_A[Charge_0_CH1].txt").read_bytes())
    assert log.model == "406DUO" and log.cell_slots == 6 and log.n_skipped_records == 9
    assert log.end_voltage_v == pytest.approx(16.763)
    ch2 = read_icharger((REAL / "code-lever__LiPo[Storage_965_CH2].txt").read_bytes())
    assert ch2.channel == 2 and ch2.cell_slots == 10 and ch2.runs[0].final_mah == -603
    cycle = read_icharger((REAL / "dataexplorer__X6_LiFe_10&3A[Cycle_2].txt").read_bytes())
    assert cycle.runs[0].n_charge_phases == 1 and cycle.runs[0].final_mah == -149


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


def test_cycle_run_charges_from_where_the_last_charge_phase_began():
    recs = []
    for t, (mode, cap) in enumerate([(1, 0), (1, 50), (4, 50), (2, 20), (2, -30), (1, -29), (1, 10), (6, 10)]):
        body = f"$1;{mode};{t * 1000};1;0;100;12000;15400;{cap};300;0;3850;3850;3850;3850;0;0;".encode()
        recs.append(body + str(checksum(body)).encode())
    log = read_icharger(b"\n".join(recs) + b"\n")
    assert log.runs[0].n_charge_phases == 2 and log.charged_mah == 10 - (-30)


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
    assert log.lines_damaged == 0 and log.n_skipped_records >= 1
    assert abs(end_v - 15.4) < 0.05 and log.end_voltage_v == end_v


def test_synthetic_logview_round_trips(tmp_path):
    path = tmp_path / "c.csv"
    write_logview_csv(path, 97, seed=2)
    assert detect_kind(path.read_bytes()) == "charger"
    log = read_logview_csv(path.read_bytes())
    assert log.charged_mah == 97 and log.format == "logview" and abs(log.end_voltage_v - 15.4) < 0.05


def test_logview_in_english_and_a_bad_row(tmp_path):
    text = "Time [s];Voltage [V];Current [A];Charge [mAh]\r\n0; 15,1; 1,0; 0,000\r\n10; 15,2; 1,0; x\r\n" \
           "20; 15,4; 0,5; 12,500\r\n"
    log = read_logview_csv(text.encode())
    assert log.charged_mah == 12.5 and log.damaged == ((3, "a field that is not a number", "10; 15,2; 1,0; x"),)


def test_charge_curve_rises_to_the_storage_voltage(tmp_path):
    path = tmp_path / "c.txt"
    write_icharger(path, 120, seed=1)
    recs = [r.split(b";") for r in path.read_bytes().split(b"\r\n") if r.startswith(b"$1;1;")]
    v = np.array([int(r[7]) for r in recs]) / 1000
    cap = np.array([int(r[8]) for r in recs])
    assert np.all(np.diff(cap) >= 0) and cap[-1] == 120 and v[0] < 15.3 and abs(v[-1] - 15.4) < 0.01
    ir_times = [int(r.split(b";")[2]) for r in path.read_bytes().split(b"\r\n") if b";128;" in r]
    assert np.all(np.diff(ir_times) == 120000)
