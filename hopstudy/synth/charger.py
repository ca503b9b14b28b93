"""Synthetic charger logs in the real formats: iCharger OpenFormat text and LogView CSV exports.

A 4S LiPo recharge to the storage voltage: constant current until the pack reaches the target,
then constant voltage with the current tapering; the capacity counter ends exactly at the
requested mAh, so the charged amount is known.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hopstudy.errors import HopstudyError
from hopstudy.ingest.icharger import checksum

MODELS = {6: ("406DUO", "V2.19", "V2.01"), 8: ("4010DUO", "V3.10", "V1.1"), 10: ("308DUO", "V3.18", "V2.0")}


@dataclass(frozen=True)
class ChargeCurve:
    time_s: np.ndarray
    current_a: np.ndarray
    capacity_mah: np.ndarray
    pack_v: np.ndarray


def charge_curve(charged_mah: int, rng: np.random.Generator, *, cells: int = 4, target_v: float = 15.4,
                 current_a: float = 1.0) -> ChargeCurve:
    """Per-second records of a CC/CV recharge ending at exactly `charged_mah` on the counter."""
    tau_s = rng.uniform(40.0, 90.0)
    cc_share = rng.uniform(0.55, 0.8)
    cc_s = max(5.0, cc_share * charged_mah * 3.6 / current_a)
    cv_mah_nominal = current_a * tau_s * (1 - np.exp(-3)) / 3.6
    total_nominal = current_a * cc_s / 3.6 + cv_mah_nominal
    scale = charged_mah / total_nominal if total_nominal > 0 else 1.0
    cc_s *= scale
    tau_s *= scale
    lead = 3
    n = lead + int(np.ceil(cc_s + 3 * tau_s)) + 1
    t = np.arange(n, dtype=float)
    tc = np.clip(t - lead, 0, None)
    current = np.where(tc <= cc_s, current_a, current_a * np.exp(-(tc - cc_s) / max(tau_s, 1e-9)))
    current[:lead] = 0.0
    cum = np.concatenate([[0.0], np.cumsum(current[1:]) / 3.6])
    cum *= charged_mah / cum[-1] if cum[-1] > 0 else 0.0
    capacity = np.floor(cum + 1e-9).astype(np.int64)
    capacity[-1] = charged_mah
    start_v = target_v - rng.uniform(0.12, 0.3)
    frac = np.clip(tc / cc_s, 0, 1) if cc_s > 0 else np.ones(n)
    pack = start_v + (target_v - start_v) * np.sqrt(frac) + 0.03 * current / current_a * (tc <= cc_s)
    pack = np.minimum(pack, target_v + 0.004)
    pack[tc > cc_s] = target_v + rng.normal(0, 0.002, int((tc > cc_s).sum()))
    return ChargeCurve(t, current, capacity, pack)


def _record(fields: list[int]) -> bytes:
    body = ("$" + ";".join(str(v) for v in fields) + ";").encode("ascii")
    return body + str(checksum(body)).encode("ascii")


def _records(fields: np.ndarray, eol: bytes) -> tuple[np.ndarray, np.ndarray]:
    """OpenFormat records `$f1;f2;...;checksum` + eol of the rows of `fields` (non-negative ints),
    vectorised; returns the bytes and where each record starts (and the last ends). The checksum is
    the XOR of each record's bytes from `$` through the last `;`, as `checksum` computes it."""
    from hopstudy.synth.rows import IntRows

    n, width = fields.shape
    if n and fields.min() < 0:
        raise HopstudyError(f"charger: a record field below zero ({int(fields.min())}) is not a charge curve's")

    def columns(a: int, b: int) -> list[np.ndarray]:
        return [fields[a:b, j] for j in range(width)]

    body = IntRows(columns, n, width, prefix=b"$", seps=[b";"] * width)
    xor = np.bitwise_xor.reduceat(body.buffer, body.offsets[:-1]) if n else np.zeros(0, dtype=np.uint8)
    lines = IntRows(lambda a, b: [*columns(a, b), xor[a:b]], n, width + 1, prefix=b"$",
                    seps=[b";"] * width + [eol])
    return lines.buffer, lines.offsets


def write_icharger(path: str | Path, charged_mah: int, *, seed: int, cell_slots: int = 6, channel: int = 1,
                   header: str | None = "nul", crlf: bool = True, cells: int = 4, target_v: float = 15.4,
                   finished_records: int = 0) -> float:
    """Write an OpenFormat log of one recharge; returns the pack voltage at the end of the charge."""
    rng = np.random.default_rng(seed)
    curve = charge_curve(charged_mah, rng, cells=cells, target_v=target_v)
    eol = b"\r\n" if crlf else b"\n"
    pieces: list = []
    if header is not None:
        model, fw, hw = MODELS.get(cell_slots, MODELS[6])
        sn = f"SN:{rng.integers(10**9, 10**10)}"
        text = f"@Model:{model}; Fireware:{fw}; Hardware:{hw}; {sn}".encode("ascii")
        pieces.append(text + (b"\x00" if header == "nul" else b"") + eol + eol)
    temp = int(rng.integers(250, 300))
    vin = int(rng.integers(23500, 27200))
    balance = rng.normal(0, 2.0, cells)
    n = curve.time_s.size
    spare = max(cell_slots - cells, 0)
    t_ms = (curve.time_s * 1000).astype(np.int64)
    k = np.arange(n)
    cell_mv = np.rint(curve.pack_v[:, None] * 1000 / cells + balance).astype(np.int64)
    main = np.column_stack([np.full(n, channel), np.ones(n, np.int64), t_ms, np.ones(n, np.int64),
                            np.zeros(n, np.int64), np.rint(curve.current_a * 100).astype(np.int64),
                            np.full(n, vin), np.rint(curve.pack_v * 1000).astype(np.int64),
                            curve.capacity_mah.astype(np.int64), temp + k // 60, np.zeros(n, np.int64),
                            cell_mv, np.zeros((n, spare), np.int64)])
    # Every 120 s an internal-resistance record (mode 128) follows the data record.
    ir_at = np.arange(120, n, 120)
    ir_rows = []
    for at in ir_at.tolist():
        ir = [int(v) for v in rng.integers(3, 9, cells)] + [0] * spare
        ir_rows.append([channel, 128, int(t_ms[at]), sum(ir)] + ir[: cell_slots - 2] + [int(rng.integers(20, 40))])
    end_v = float(np.rint(curve.pack_v[-1] * 1000)) / 1000.0
    finished = [[channel, 6, int((curve.time_s[-1] + 1 + j) * 1000), 1, 0, 0, vin, int(end_v * 1000), charged_mah,
                 temp, 0] + [int(end_v * 1000 / cells)] * cells + [0] * spare for j in range(finished_records)]
    main_text, main_at = _records(main, eol)
    text = memoryview(main_text)
    cursor = 0
    if ir_rows:
        ir_text, ir_starts = _records(np.array(ir_rows, dtype=np.int64), eol)
        ir_view = memoryview(ir_text)
        for m, at in enumerate(ir_at.tolist()):
            pieces += [text[cursor: main_at[at + 1]], ir_view[ir_starts[m]: ir_starts[m + 1]]]
            cursor = int(main_at[at + 1])
    pieces.append(text[cursor:])
    if finished:
        pieces.append(_records(np.array(finished, dtype=np.int64), eol)[0])
    with Path(path).open("wb") as fh:
        fh.writelines(pieces)
    return end_v


def write_logview_csv(path: str | Path, charged_mah: int, *, seed: int, target_v: float = 15.4,
                      every_s: int = 10) -> float:
    """Write a LogView CSV export (German headers, decimal comma, CRLF); returns the end voltage."""
    rng = np.random.default_rng(seed)
    curve = charge_curve(charged_mah, rng, target_v=target_v)
    idx = list(range(0, curve.time_s.size, every_s))
    if idx[-1] != curve.time_s.size - 1:
        idx.append(curve.time_s.size - 1)
    rows = ["Zeit [s];Spannung [V];Strom [A];Ladung [mAh];Leistung [W];Energie [Wh]"]
    energy = 0.0
    for k in idx:
        v, i = curve.pack_v[k], curve.current_a[k]
        energy += v * i * every_s / 3600.0
        cells = [f"{int(curve.time_s[k])}", f"{v:7.3f}", f"{i:7.3f}", f"{curve.capacity_mah[k]:7.3f}",
                 f"{v * i:7.3f}", f"{energy:7.3f}"]
        rows.append(";".join(c.replace(".", ",") for c in cells))
    Path(path).write_bytes(("\r\n".join(rows) + "\r\n").encode("ascii"))
    return float(f"{curve.pack_v[idx[-1]]:.3f}")


@dataclass(frozen=True)
class PhaseSpec:
    """One phase of a synthetic charger run: its mode (1 charge, 2 discharge, 4 wait), length, current
    magnitude, and whether its first record still carries the previous phase's final count."""

    mode: int
    seconds: int
    current_a: float
    stale_first: bool = False


def phase_records(phases: list[PhaseSpec], rng: np.random.Generator, *, cells: int = 4,
                  start_v: float = 15.0) -> tuple[list[tuple[int, int, int, int]], int]:
    """Per-second (mode, current_10mA, vbat_mV, capacity_mAh) records of consecutive phases, with the
    charger's counter: it restarts at 0 when a charge or discharge phase starts (a wait phase keeps the
    last count), and a stale first record repeats the previous phase's final count. Returns the records
    and the charge put in: the final count of the last charge phase."""
    out = []
    count = 0
    volts = start_v
    charged = None
    for n, ph in enumerate(phases):
        sign = {1: 1, 2: -1}.get(ph.mode, 0)
        steps = max(int(ph.seconds), 1)
        amps = np.rint(sign * ph.current_a * (1 + rng.normal(0, 0.01, steps)) * 100).astype(int)
        first = 1 if ph.stale_first and n > 0 and sign else 0
        amps[:first] = 0
        cum = np.concatenate([[0.0], np.cumsum((amps[1:] + amps[:-1]) / 200.0) / 3.6])
        for k in range(steps):
            if sign and k >= first:
                count = int(np.trunc(cum[k] - cum[first]))
            volts += sign * 0.002
            out.append((ph.mode, int(amps[k]), round(volts * 1000), count))
        if ph.mode == 1:
            charged = count
    return out, charged


def write_icharger_phases(path: str | Path, phases: list[PhaseSpec], *, seed: int, cell_slots: int = 6,
                          channel: int = 1, crlf: bool = True, cells: int = 4) -> int | None:
    """Write an OpenFormat log of a run made of `phases` (e.g. a cycle: charge, wait, discharge, wait,
    charge) with valid checksums and mode-128 records every 120 s; returns the charge the generator put
    in (None without a charge phase)."""
    rng = np.random.default_rng(seed)
    records, charged = phase_records(phases, rng, cells=cells)
    eol = b"\r\n" if crlf else b"\n"
    lines = []
    for k, (mode, amps, vbat, cap) in enumerate(records):
        cell_mv = [vbat // cells] * cells + [0] * (cell_slots - cells)
        lines.append(_record([channel, mode, k * 1000, 1, 0, amps, 24000, vbat, cap, 300, 0] + cell_mv))
        if k and k % 120 == 0:
            ir = [5] * cells + [0] * (cell_slots - cells)
            lines.append(_record([channel, 128, k * 1000, sum(ir)] + ir[: cell_slots - 2] + [30]))
    Path(path).write_bytes(eol.join(lines) + eol)
    return charged
