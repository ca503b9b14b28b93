"""Property-based fuzzing of every reader: damaged bytes never crash a parser (only a HopstudyError
may come out), and every line left intact is read, with its line number."""

from __future__ import annotations

import hypothesis.strategies as st
import pandas as pd
from hypothesis import HealthCheck, given, settings

from hopstudy.errors import HopstudyError
from hopstudy.ingest.detect import detect_kind
from hopstudy.ingest.icharger import checksum, read_icharger
from hopstudy.ingest.logview_csv import decode_text, read_logview_csv
from hopstudy.ingest.passive import read_passive
from hopstudy.ingest.sheet import read_sheet
from hopstudy.ingest.stringpot import read_pot_log

FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
POT_HEADER = (b"# hopstudy-stringpot 1\n# experiment: D01-E01\n# rate_hz: 1000\n# counts_per_m: 6826.67\n"
              b"# zero_counts: 0\n# com_offset_m: -0.05\nseq,t_ms,counts,mode\n")
junk = st.binary(max_size=40).map(lambda b: b.replace(b"\n", b""))
junk_text = st.text(alphabet="0123456789,;-.x\xb5 \r$#", max_size=30)
edits = st.lists(st.tuples(st.integers(0, 10**6), st.sampled_from(["replace", "insert", "drop"]),
                           st.one_of(junk, junk_text.map(lambda s: s.encode("latin-1")))), max_size=8)


def apply_edits(lines: list[bytes], plan) -> tuple[list[bytes], list[bool]]:
    """Lines after the edits, and which of them are original lines left intact."""
    out = [(line, True) for line in lines]
    for pos, kind, payload in plan:
        if not out:
            break
        i = pos % len(out)
        if kind == "replace":
            out[i] = (payload, payload == out[i][0] and out[i][1])
        elif kind == "insert":
            out.insert(i, (payload, False))
        else:
            del out[i]
    return [o[0] for o in out], [o[1] for o in out]


@FUZZ
@given(n=st.integers(1, 60), seq0=st.integers(0, 65535), plan=edits, cut=st.integers(0, 30),
       mode=st.booleans())
def test_pot_reader_never_crashes_and_keeps_every_intact_line(n, seq0, plan, cut, mode):
    rows = [f"{(seq0 + i) % 65536},{100 + i},{(37 * i) % 4096}" + (f",{i % 3}" if mode else "") for i in range(n)]
    lines, intact = apply_edits([r.encode() for r in rows], plan)
    header = POT_HEADER if mode else POT_HEADER.replace(b",mode\n", b"\n")
    data = header + b"\n".join(lines) + b"\n"
    if cut:
        data = data[:-cut] if len(data) - cut > len(header) else data
    log = read_pot_log(data)
    n_header = header.count(b"\n")
    assert log.lines_total == n_header + log.n_samples + log.lines_damaged
    body_lines = data[len(header):].split(b"\n")
    complete = len(body_lines) - 1
    kept = set(log.line_no.tolist())
    for k, ok in enumerate(intact):
        if ok and k < complete and body_lines[k] == lines[k]:
            assert n_header + 1 + k in kept, (k, lines[k])
    assert set(log.damaged_line_no.tolist()).isdisjoint(kept)


def _record(fields: list[int]) -> bytes:
    body = ("$" + ";".join(map(str, fields)) + ";").encode()
    return body + str(checksum(body)).encode()


def _covers_every_line(log, data: bytes, header_lines: int = 0) -> None:
    """Each line is a record or a damaged line (never both), or blank or a header (the CSV reader
    decodes its text first, so Unicode whitespace is blank there)."""
    lines = data.split(b"\n") if not header_lines else decode_text(data).split("\n")
    lines = lines[:-1] if not lines[-1] else lines
    records = log.records["line_no"].tolist()
    damaged = {d[0] for d in log.damaged}
    assert len(set(records)) == len(records) == log.n_records + log.n_skipped_records
    assert damaged.isdisjoint(records)
    rest = {i for i, line in enumerate(lines, start=1) if not line.strip() or line[:1] == b"@"}
    assert set(records) | damaged | rest | set(range(1, header_lines + 1)) == set(range(1, len(lines) + 1))
    assert log.lines_total == len(lines)


@FUZZ
@given(n=st.integers(1, 40), slots=st.sampled_from([6, 8, 10]), plan=edits, crlf=st.booleans(),
       header=st.booleans(), ir_every=st.integers(2, 50))
def test_icharger_reader_never_crashes_and_keeps_every_intact_record(n, slots, plan, crlf, header, ir_every):
    recs = [_record([1, 128, 1000 * i, 700, 120, 121, 118]) if i % ir_every == ir_every - 1 else
            _record([1, 1, 1000 * i, 1, 0, 100, 12000, 15000 + i, i, 300, 0] + [3800] * 4 + [0] * (slots - 4))
            for i in range(n)]
    lines, intact = apply_edits(recs, plan)
    head = [b"@Model:406DUO; Fireware:V2.19; SN:1\x00", b""] if header else []
    eol = b"\r\n" if crlf else b"\n"
    data = eol.join(head + lines) + eol
    log = read_icharger(data)
    damaged = {d[0] for d in log.damaged}
    by_line = log.records.set_index("line_no")
    for k, ok in enumerate(intact):
        if ok:
            line_no = len(head) + 1 + k
            assert line_no not in damaged
            i = recs.index(lines[k])
            row = by_line.loc[line_no]
            assert row["time_s"] == i and row["mode"] == (128 if b";128;" in lines[k] else 1)
            if row["mode"] == 1:
                assert row["capacity_mah"] == i and row["battery_v"] == (15000 + i) / 1000
                assert row["cell_mv"] == [3800] * 4 + [0] * (slots - 4) and row["raw_fields"] is pd.NA
            else:
                assert pd.isna(row["capacity_mah"]) and row["raw_fields"] == [700, 120, 121, 118]
    assert log.n_records + log.n_skipped_records >= sum(intact)
    _covers_every_line(log, data)


@FUZZ
@given(n=st.integers(1, 30), plan=edits)
def test_logview_reader_never_crashes_and_keeps_every_intact_row(n, plan):
    rows = [f"{10 * i};  15,{i:03d};  1,000;{i:7.3f}".replace(".", ",").encode() for i in range(n)]
    lines, intact = apply_edits(rows, plan)
    data = b"Zeit [s];Spannung [V];Strom [A];Ladung [mAh]\r\n" + b"\r\n".join(lines) + b"\r\n"
    log = read_logview_csv(data)
    damaged = {d[0] for d in log.damaged}
    assert not any(2 + k in damaged for k, ok in enumerate(intact) if ok)
    assert log.n_records >= sum(intact)
    by_line = log.records.set_index("line_no")
    for k, ok in enumerate(intact):
        if ok:
            i = rows.index(lines[k])
            row = by_line.loc[2 + k]
            assert (row["time_s"], row["current_a"], row["capacity_mah"]) == (10 * i, 1.0, i)
            assert row["battery_v"] == float(f"15.{i:03d}") and pd.isna(row["mode"])
    _covers_every_line(log, data, header_lines=1)


@FUZZ
@given(st.binary(max_size=400))
def test_every_reader_survives_arbitrary_bytes(data):
    for reader in (read_pot_log, read_icharger, read_logview_csv, read_sheet, read_passive, detect_kind):
        try:
            reader(data)
        except HopstudyError as exc:
            assert "\n" not in str(exc)


@FUZZ
@given(st.lists(st.tuples(st.integers(1, 3), st.integers(1, 40), st.floats(1, 120), st.text(
    alphabet="abc ,\"", max_size=12)), min_size=1, max_size=15))
def test_sheet_reader_returns_every_valid_row(rows):
    """Quotes and commas in notes round-trip (a line break in a cell is refused: see test_hostile_input)."""
    import csv
    import io
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\r\n")
    w.writerow(["experiment_id", "date", "starts", "jumps", "duration_min", "charged_mah", "notes", "extra"])
    for i, (starts, jumps, dur, note) in enumerate(rows):
        w.writerow([f"D01-E{i:02d}", "2021-03-01", starts, jumps, repr(dur), 100 + i, note, "x"])
    frame, _ = read_sheet(("\ufeff" + buf.getvalue()).encode())
    assert list(frame["experiment_id"]) == [f"D01-E{i:02d}" for i in range(len(rows))]
    assert list(frame["notes"].fillna("")) == [r[3].strip() for r in rows]
