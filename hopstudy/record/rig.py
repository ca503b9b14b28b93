"""The string-pot rig's calibration, from a small TOML rig file or command-line values.

A rig file (e.g. `rigs/rail-a.toml`):

    name = "rail-a"          # optional; the file's stem otherwise
    counts_per_m = 6826.67   # ADC counts per metre of string
    zero_counts = 0          # counts at height 0
    com_offset_m = -0.05     # centre of mass minus the robot's top
    rate_hz = 1000           # optional: the board's sample rate (default 1000)

Every value is checked against the pot log's plausible ranges; the recording's header names the rig.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

from hopstudy.errors import HopstudyError
from hopstudy.ingest.fields import COM_OFFSET_M, COUNTS_PER_M, RATE_HZ, ZERO_COUNTS, check

_RANGES = {"counts_per_m": COUNTS_PER_M, "zero_counts": ZERO_COUNTS, "com_offset_m": COM_OFFSET_M, "rate_hz": RATE_HZ}
_KEYS = ("name", *_RANGES)


@dataclass(frozen=True)
class Rig:
    name: str
    source: str
    counts_per_m: float
    zero_counts: float
    com_offset_m: float
    rate_hz: float = 1000.0


def _value(raw: object, key: str, where: object) -> float:
    if isinstance(raw, bool) or not isinstance(raw, (int, float)):
        raise HopstudyError(f"{where}: {key} must be a number, got {raw!r}")
    return check(float(raw), _RANGES[key], key, where, None)


def load_rig(path: Path) -> Rig:
    """A rig file; unknown or missing keys are errors naming the file."""
    try:
        content = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise HopstudyError(f"{path}: cannot read the rig file ({exc.strerror})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise HopstudyError(f"{path}: not a TOML rig file ({exc})") from None
    unknown = sorted(set(content) - set(_KEYS))
    if unknown:
        raise HopstudyError(f"{path}: unknown key(s) {', '.join(unknown)}; a rig file has {', '.join(_KEYS)}")
    missing = [k for k in ("counts_per_m", "zero_counts", "com_offset_m") if k not in content]
    if missing:
        raise HopstudyError(f"{path}: rig file has no {', '.join(missing)}")
    values = {k: _value(content[k], k, path) for k in _RANGES if k in content}
    name = str(content.get("name") or Path(path).stem)
    return Rig(name=name, source=str(path), **values)


def rig_from(path: Path | None, counts_per_m: float | None, zero_counts: float | None,
             com_offset_m: float | None, rate_hz: float | None) -> Rig:
    """The rig file with any value given on the command line in its place, or the values alone (all
    three calibration values are then needed)."""
    given = {"counts_per_m": counts_per_m, "zero_counts": zero_counts, "com_offset_m": com_offset_m,
             "rate_hz": rate_hz}
    given = {k: _value(v, k, "command line") for k, v in given.items() if v is not None}
    if path is not None:
        rig = load_rig(path)
        if not given:
            return rig
        fields = {**rig.__dict__, **given, "source": f"{rig.source} with {', '.join(sorted(given))} from options"}
        return Rig(**fields)
    missing = [f"--{k.replace('_', '-')}" for k in ("counts_per_m", "zero_counts", "com_offset_m") if k not in given]
    if missing:
        raise HopstudyError(f"no rig calibration: give --rig FILE or {', '.join(missing)}")
    return Rig(name="options", source="command line", **given)
