"""What every field read from a raw file may hold, declared once (pure: no I/O).

Each number has one finite, physically plausible range; every reader parses through here, so a
value outside its range is refused with its file, line, field and value. Numbers are written as
plain decimals (sign, digits, fraction, exponent): `nan`, `inf`, `1_000` (which Python's float()
takes) and grouped digits (`2,147,483,647`) are not numbers. Range checks are written so that NaN
fails them. Experiment ids follow one pattern (they become parts of jump ids and file names).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from hopstudy.errors import HopstudyError


@dataclass(frozen=True)
class Range:
    """Plausible values of one field: `low <= v <= high` (`low < v` when `low_open`)."""

    low: float
    high: float
    unit: str = ""
    low_open: bool = False

    def holds(self, value: float) -> bool:
        """True only for a finite value inside the range (NaN and infinities never hold)."""
        above = value > self.low if self.low_open else value >= self.low
        return bool(above and value <= self.high)

    def refusal(self, value: float) -> str:
        """Why `value` is outside, in the words of the range."""
        unit = f" {self.unit}" if self.unit else ""
        if isinstance(value, float) and not math.isfinite(value):
            return "is not a finite number"
        if value > self.high:
            return f"must be at most {self.high:g}{unit}"
        return f"must be {'more than' if self.low_open else 'at least'} {self.low:g}{unit}"


# Charge a charger puts back after one 12-minute experiment or one passive-draw hang (the paper's
# are 86-350 mAh); a 4S pack holds a few thousand mAh, so 20 Ah is beyond any one recharge.
CHARGED_MAH = Range(0, 20_000, "mAh")
# A timed experiment (protocol: 0.5-600 min) or passive-draw hang (paper: 20-60 min); a day at most.
DURATION_MIN = Range(0.1, 24 * 60, "min")
STARTS = Range(1, 100)                      # switch-ons before the robot linked (paper: up to 3)
JUMPS = Range(1, 1000)                      # jumps in one experiment (protocol: 25, at most 1000)
FOOT_RADIUS_M = Range(0.005, 0.5, "m")      # as the protocol's factor levels
GAIN = Range(0, 1e6, low_open=True)         # extension and AD gains (controller units)

# String-pot log header: a 12-bit pot over a rail of centimetres to tens of metres; ~1 kHz serial.
RATE_HZ = Range(1, 100_000, "Hz")
COUNTS_PER_M = Range(100, 1_000_000, "counts/m")
ZERO_COUNTS = Range(-65_536, 65_536, "counts")
COM_OFFSET_M = Range(-3, 3, "m")
# String-pot body lines (checked inside the compiled scanner, which reads these constants).
SEQ_MAX = 65_535                            # 16-bit packet counter
T_MS_MAX = 4_294_967_295                    # 32-bit millisecond clock
COUNTS_MAX = 4_095                          # 12-bit ADC
MODE_MAX = 2                                # 0 idle, 1 compression, 2 extension
# A reboot restarts both seq and t_ms near 0: within this many seconds of the restart.
REBOOT_NEAR_ZERO_S = 10.0

# Charger logs: one record's measurements.
CHARGER_TIME_S = Range(0, 10_000_000, "s")
CHARGER_VOLTAGE_V = Range(0, 100, "V")
CHARGER_CURRENT_A = Range(-200, 200, "A")
CHARGER_CAPACITY_MAH = Range(-100_000, 100_000, "mAh")

EXPERIMENT_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")

_DECIMAL = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_WHOLE = re.compile(r"[+-]?[0-9]{1,4000}")


def _where(path: object, line: int | None) -> str:
    return f"{path}:{line}" if line is not None else f"{path}"


def shown(value: object, limit: int = 40) -> str:
    """A value as an error shows it: numbers as written (floats in %g), long text cut to `limit`."""
    text = f"{value:g}" if isinstance(value, float) else str(value)
    return text if len(text) <= limit else f"{text[:limit - 12]}... ({len(text)} characters)"


def decimal(text: str, *, decimal_comma: bool = False) -> float | None:
    """The value of a plain decimal numeral, or None when the text is not one (a decimal comma is
    read as the point when `decimal_comma`). May be out of every range (1e308): check it."""
    t = text.strip()
    if decimal_comma:
        t = t.replace(",", ".")
    if not _DECIMAL.fullmatch(t):
        return None
    return float(t)


def check(value: float, rng: Range, field: str, path: object, line: int | None) -> float:
    """`value` when it lies in `rng`, else an error naming file, line, field and value."""
    if not rng.holds(value):
        raise HopstudyError(f"{_where(path, line)}: {field} {rng.refusal(value)}, got {shown(value)}")
    return value


def number(text: str, rng: Range, field: str, path: object, line: int | None) -> float:
    """A decimal field in its plausible range, or an error naming file, line, field and value."""
    value = decimal(text)
    if value is None:
        raise HopstudyError(f"{_where(path, line)}: {field} {shown(repr(text))} is not a number")
    if not rng.holds(value):
        raise HopstudyError(f"{_where(path, line)}: {field} {rng.refusal(value)}, got {shown(text.strip())}")
    return value


def whole(text: str, rng: Range, field: str, path: object, line: int | None) -> int:
    """A whole-number field in its plausible range, or an error naming file, line, field and value."""
    t = text.strip()
    if not _WHOLE.fullmatch(t):
        raise HopstudyError(f"{_where(path, line)}: {field} {shown(repr(text))} is not a whole number")
    value = int(t)
    if not rng.holds(value):
        raise HopstudyError(f"{_where(path, line)}: {field} {rng.refusal(value)}, got {shown(value)}")
    return value


def experiment_id(text: str, path: object, line: int | None) -> str:
    """An experiment id as the plan writes them (letters, digits, `_.-`, at most 64; no `/`)."""
    if not EXPERIMENT_ID.fullmatch(text):
        raise HopstudyError(f"{_where(path, line)}: experiment id {shown(repr(text), 80)} is not a valid id (letters, digits"
                            " and _ . - only, starting with a letter or digit, at most 64)")
    return text
