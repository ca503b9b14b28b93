"""The pot reader's two paths agree: a clean body read by numpy alone gives exactly what the compiled
kernels give on the same bytes, and any body the numpy path cannot take goes to the kernels."""

from __future__ import annotations

import dataclasses

import hypothesis.strategies as st
import numpy as np
from hypothesis import given, settings

from hopstudy.ingest import stringpot
from hopstudy.synth.potlog import PotDamage, parametric_apex_com_m, write_pot_log

HEADER = (b"# hopstudy-stringpot 1\n# experiment: D01-E01\n# started: 2021-03-02T10:15:07-05:00\n"
          b"# rate_hz: 1000\n# counts_per_m: 6826.67\n# zero_counts: 0\n# com_offset_m: -0.05\n")


def assert_same(a: stringpot.PotLog, b: stringpot.PotLog) -> None:
    for f in dataclasses.fields(stringpot.PotLog):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype, f.name
            np.testing.assert_array_equal(x, y, err_msg=f.name)
        else:
            assert x == y, f.name


def both(data: bytes) -> tuple[stringpot.PotLog, stringpot.PotLog, bool]:
    """(the numpy path's log, else the kernels'; the kernels'; whether the numpy path took it). The numpy
    path is called by name: `read_pot_log` skips it once the kernels are loaded, as they are here."""
    header = stringpot.parse_header(data)
    body = np.frombuffer(data, dtype=np.uint8)[header.body_offset:]
    kernel = stringpot._read_by_kernel(data, header, body)
    numpy_log = stringpot._read_clean(header, body)
    assert_same(stringpot.read_pot_log(data), kernel)
    return numpy_log or kernel, kernel, numpy_log is not None


@settings(max_examples=300, deadline=None)
@given(n=st.integers(1, 300), seq0=st.integers(0, 65535), t0=st.integers(0, 5000), mode=st.booleans(),
       gaps=st.lists(st.tuples(st.integers(0, 299), st.integers(1, 40)), max_size=4),
       edit=st.sampled_from(["none", "crlf", "blank", "letter", "big", "backwards", "reboot", "cut", "hash", "zeros", "quote",
                             "plus", "minus", "space", "tab", "cr", "bom", "bigmode"]),
       at=st.integers(0, 299))
def test_numpy_path_equals_the_kernels(n, seq0, t0, mode, gaps, edit, at):
    skip = dict(gaps)
    lines, seq, t = [], seq0, t0
    for i in range(n):
        if i in skip:
            seq, t = seq + skip[i], t + skip[i]
        fields = [seq & 0xFFFF, t, (i * 37) % 4096] + ([i % 3] if mode else [])
        lines.append(",".join(map(str, fields)).encode())
        seq, t = seq + 1, t + 1
    k = at % n
    if edit == "blank":
        lines.insert(k, b"")
    elif edit == "letter":
        lines[k] = lines[k][:-1] + b"x"
    elif edit == "big":
        lines[k] = b"99999999999," + lines[k].split(b",", 1)[1]
    elif edit == "backwards" and k > 0:
        lines[k] = b",".join([lines[k].split(b",")[0], b"0", *lines[k].split(b",")[2:]])
    elif edit == "reboot":
        lines[k:] = [b",".join([str(j).encode(), str(j).encode(), *ln.split(b",")[2:]])
                     for j, ln in enumerate(lines[k:])]
    elif edit == "zeros":
        lines[k] = b"00" + lines[k]
    elif edit == "quote":
        lines[k] = b'"' + lines[k].replace(b",", b'","', 1) + b'"'
    elif edit == "hash":
        lines.insert(k, b"# stray")
    elif edit in ("plus", "minus", "space", "tab"):  # a value Arrow may read as a number, written with more bytes
        head, _, tail = lines[k].rpartition(b",")
        lines[k] = head + b"," + {"plus": b"+", "minus": b"-0", "space": b" ", "tab": b"\t"}[edit] + tail
    elif edit == "cr":
        lines[k] = lines[k].replace(b",", b"\r,", 1)
    elif edit == "bom":
        lines[0] = b"\xef\xbb\xbf" + lines[0]
    elif edit == "bigmode" and mode:
        lines[k] = lines[k].rpartition(b",")[0] + b",40000"
    columns = b"seq,t_ms,counts,mode\n" if mode else b"seq,t_ms,counts\n"
    sep = b"\r\n" if edit == "crlf" else b"\n"
    body = sep.join(lines) + (b"" if edit == "cut" else sep)
    auto, kernel, took = both(HEADER + columns + body)
    assert_same(auto, kernel)
    if edit in ("crlf", "blank", "letter", "big", "hash", "cut", "reboot", "zeros", "quote", "plus", "minus", "space",
                "tab", "cr", "bom") and not (edit == "reboot" and k == 0) or edit == "bigmode" and mode:
        assert not took, edit


def test_the_synthetic_study_logs_take_the_numpy_path_and_agree(tmp_path):
    clean = tmp_path / "clean.log"
    write_pot_log(clean, "D01-E01", apex_com_m=parametric_apex_com_m(25, 1), seed=4, duration_s=240.0)
    auto, kernel, took = both(clean.read_bytes())
    assert took and auto.n_samples > 50_000
    assert_same(auto, kernel)
    damaged = tmp_path / "damaged.log"
    write_pot_log(damaged, "D01-E01", apex_com_m=parametric_apex_com_m(25, 1), seed=4, duration_s=240.0,
                  damage=PotDamage(drops_outside=2, merged_lines=1, non_numeric_lines=2, reboot_at_s=120.0))
    auto, kernel, took = both(damaged.read_bytes())
    assert not took and auto.lines_damaged >= 3
    assert_same(auto, kernel)
