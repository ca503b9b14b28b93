"""The pure part of `record charger`: the charger's USB stream (OpenFormat records, raw-formats section 2)
written as received, read live by the same reader `hopstudy ingest` uses (checksums verified), and the
charge's end recognised: a record after the charge phase in another mode (finished, wait, discharge,
error), or the charger silent for a while after charging."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ChargerLive:
    lines: int
    records: int
    damaged: int
    mode: str | None
    charged_mah: float | None
    battery_v: float | None
    charge_seen: bool
    ended_charge: bool
    last_damage: str | None = None


class ChargerStream:
    """Bytes in, the same bytes out (`feed`); the log so far read as `hopstudy ingest` reads it (`analyse`)."""

    def __init__(self, idle_s: float = 10.0):
        self.idle_s = idle_s
        self._file = bytearray()
        self._last_data_s: float | None = None
        self.live = ChargerLive(0, 0, 0, None, None, None, False, False)

    def feed(self, data: bytes, now_s: float) -> bytes:
        if data:
            self._file += data
            self._last_data_s = now_s
        return data

    def finish(self) -> bytes:
        return b""

    def analyse(self, final: bool = False) -> ChargerLive:
        from hopstudy.ingest.icharger import CHARGE, MODE_NAMES, read_icharger

        end = self._file.rfind(b"\n") + 1
        log = read_icharger(bytes(self._file[:end]), "<recording>")
        run = log.runs[-1] if log.runs else None
        phase = run.phases[-1] if run and run.phases else None
        charge = run.last_charge if run else None
        ended = charge is not None and phase is not None and phase.mode != CHARGE
        last = log.damaged[-1] if log.damaged else None
        self.live = ChargerLive(
            lines=self._file[:end].count(b"\n"), records=log.n_records, damaged=log.lines_damaged,
            mode=(MODE_NAMES.get(phase.mode, str(phase.mode)) if phase else None),
            charged_mah=charge.counted_mah if charge else None,
            battery_v=phase.end_voltage_v if phase else None, charge_seen=charge is not None, ended_charge=ended,
            last_damage=f"line {last[0]}: {last[1]}" if last else None)
        return self.live

    def done(self, now_s: float) -> bool:
        """The charge has finished: another mode followed it, or the charger fell silent after it."""
        if self.live.ended_charge:
            return True
        idle = self._last_data_s is not None and now_s - self._last_data_s >= self.idle_s
        return self.live.charge_seen and idle
