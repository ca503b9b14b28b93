"""Typed, versioned study protocols (TOML files validated with pydantic).

A protocol is data: factors, conversions, per-experiment rules, scheduling rules, daily checks,
battery and energy conversion, the passive-draw calibration plan, the analysis plan and the
bed/robot metadata. Its version is the SHA-256 of its canonical content, so reformatting or
comments do not make a new version but any changed value does.
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from hopstudy import userfiles
from hopstudy.errors import HopstudyError

PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
# Each condition needs its own experiments (the paper: 24 conditions x 10 x 12 min); a design far
# beyond these is a typing accident, and checking it would list conditions by the million.
MAX_LEVELS = 100
MAX_CONDITIONS = 1000


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    @model_validator(mode="before")
    @classmethod
    def _no_unit_strings(cls, data: object) -> object:
        if isinstance(data, dict):
            for key, value in data.items():
                if isinstance(value, str) and key.endswith(("_m", "_mm", "_min", "_v", "_kg", "_deg", "_n_per_m")):
                    raise ValueError(
                        f"{key}: give a plain number in the unit the name states, not the text {value!r}"
                    )
        return data


def _in_range(name: str, value: float, low: float, high: float, unit: str) -> float:
    if not (low <= value <= high):
        raise ValueError(f"{name} = {value} is outside {low}-{high} {unit}; is it in {unit}?")
    return value


class Study(_Strict):
    name: str = Field(min_length=1, pattern=r"^[a-z0-9][a-z0-9._-]*$")
    title: str = Field(min_length=1)
    reference: str = ""


class Factors(_Strict):
    foot_radius_m: list[PositiveFloat] = Field(min_length=1)
    extension_gains: list[PositiveFloat] = Field(min_length=1)
    ad_gains: list[PositiveFloat] = Field(min_length=1)
    include_ce: bool = True

    @field_validator("foot_radius_m")
    @classmethod
    def _radius_in_metres(cls, values: list[float]) -> list[float]:
        for v in values:
            _in_range("foot_radius_m", v, 0.005, 0.5, "m")
        return values

    @field_validator("foot_radius_m", "extension_gains", "ad_gains")
    @classmethod
    def _distinct(cls, values: list[float]) -> list[float]:
        if len(values) > MAX_LEVELS:
            raise ValueError(f"{len(values)} levels; a factor may have at most {MAX_LEVELS}")
        if len(set(values)) != len(values):
            shown = f"{values}" if len(values) <= 20 else f"{values[:20]} ..."
            raise ValueError(f"repeated level in {shown}")
        return values

    @model_validator(mode="after")
    def _size(self) -> Factors:
        n = len(self.foot_radius_m) * len(self.extension_gains) * (len(self.ad_gains) + int(self.include_ce))
        if n > MAX_CONDITIONS:
            raise ValueError(f"the design has {n} conditions; at most {MAX_CONDITIONS} (each needs its own experiments)")
        return self


class StiffnessConversion(_Strict):
    slope_n_per_m: PositiveFloat
    intercept_n_per_m: float = Field(allow_inf_nan=False)

    def __call__(self, gain: float) -> float:
        return round(self.slope_n_per_m * gain + self.intercept_n_per_m, 10)


class DampingConversion(_Strict):
    slope_kg_per_s: PositiveFloat
    intercept_kg_per_s: float = Field(allow_inf_nan=False)

    def __call__(self, gain: float) -> float:
        return round(self.slope_kg_per_s * gain + self.intercept_kg_per_s, 10)


class Conversions(_Strict):
    stiffness: StiffnessConversion
    damping: DampingConversion


class Experiment(_Strict):
    jumps: int = Field(gt=0, le=1000)
    duration_min: PositiveFloat
    start_mark_m: PositiveFloat
    max_starts: int = Field(ge=1, le=20)

    @field_validator("duration_min")
    @classmethod
    def _minutes(cls, v: float) -> float:
        return _in_range("duration_min", v, 0.5, 600, "min")

    @field_validator("start_mark_m")
    @classmethod
    def _metres(cls, v: float) -> float:
        return _in_range("start_mark_m", v, 0.01, 3.0, "m")


class Schedule(_Strict):
    min_experiments_per_condition: int = Field(ge=1, le=10000)
    ce_every_day: bool = True
    ce_at_every_extension_gain_used: bool = True
    foot_order: Literal["large_first", "small_first", "as_listed"] = "large_first"
    stiffness_order: Literal["stiff_first", "soft_first", "as_listed"] = "stiff_first"
    auto_block_min_per_day: int = Field(default=6, ge=1)


class DailyChecks(_Strict):
    discharge_jumps_min: int = Field(ge=0)
    discharge_jumps_max: int = Field(ge=0)
    rail_max_tilt_deg: PositiveFloat
    oil_rod: bool = True

    @model_validator(mode="after")
    def _ordered(self) -> DailyChecks:
        if self.discharge_jumps_min > self.discharge_jumps_max:
            raise ValueError("discharge_jumps_min is larger than discharge_jumps_max")
        _in_range("rail_max_tilt_deg", self.rail_max_tilt_deg, 0.01, 45, "deg")
        return self


class Battery(_Strict):
    cells: int = Field(ge=1, le=24)
    chemistry: str = Field(min_length=1)
    storage_voltage_v: PositiveFloat
    conversion_voltage_v: PositiveFloat
    end_voltage_tolerance_v: PositiveFloat = 0.3

    @model_validator(mode="after")
    def _per_cell(self) -> Battery:
        for name in ("storage_voltage_v", "conversion_voltage_v"):
            per_cell = getattr(self, name) / self.cells
            if not 2.0 <= per_cell <= 4.5:
                raise ValueError(
                    f"{name} = {getattr(self, name)} V is {per_cell:.2f} V per cell for {self.cells} cells;"
                    " expected 2.0-4.5 V per cell (is it in volts?)"
                )
        return self


class PassiveDraw(_Strict):
    durations_min: list[PositiveFloat] = Field(min_length=1)
    min_points: int = Field(default=3, ge=2)
    min_r_squared: float = Field(default=0.95, ge=0, le=1)


AnalysisName = Literal[
    "table1_anova", "table2_pooled", "table3_pairwise", "table4_savings", "table5_foot_size",
    "pooled_by_stiffness", "heights_vs_ce", "several_starts", "accepted_jump_counts",
    "predictions_vs_results", "whole_design", "mixed_model", "power",
]


class Analysis(_Strict):
    """The analysis plan, declared before any data. `height_margin_mm` is the non-inferiority margin of
    apex height (AD may be at most this much lower than CE): a scientific choice with no default, so
    every plan names its own."""

    alpha: float = Field(gt=0, lt=1)
    two_sample_procedure: Literal["f_test_then_t", "welch", "student"] = "f_test_then_t"
    report_welch: bool = True
    pool_ad_coefficients: bool = True
    p_adjust: list[Literal["holm", "bh"]] = Field(default_factory=lambda: ["holm", "bh"])
    bootstrap_seed: int = 0
    height_margin_mm: PositiveFloat
    planned: list[AnalysisName] = Field(min_length=1)

    @field_validator("height_margin_mm")
    @classmethod
    def _millimetres(cls, v: float) -> float:
        return _in_range("height_margin_mm", v, 0.1, 1000, "mm")


class Bed(_Strict):
    medium: str = Field(min_length=1)
    grain_diameter_m: PositiveFloat
    depth_m: PositiveFloat
    box_length_m: PositiveFloat
    box_width_m: PositiveFloat
    wall_height_m: PositiveFloat | None = None
    volume_fraction_range: list[Annotated[float, Field(gt=0, lt=1)]] | None = None

    @field_validator("grain_diameter_m")
    @classmethod
    def _grain(cls, v: float) -> float:
        return _in_range("grain_diameter_m", v, 1e-6, 0.05, "m")

    @field_validator("volume_fraction_range")
    @classmethod
    def _low_high(cls, v: list[float] | None) -> list[float] | None:
        if v is not None and (len(v) != 2 or v[0] > v[1]):
            raise ValueError("give [low, high] with low <= high")
        return v


class Robot(_Strict):
    mass_kg: PositiveFloat
    leg_min_m: PositiveFloat
    leg_max_m: PositiveFloat
    leg_neutral_m: PositiveFloat
    foot_material: str = ""
    motors: str = ""

    @model_validator(mode="after")
    def _leg(self) -> Robot:
        if not self.leg_min_m < self.leg_neutral_m < self.leg_max_m:
            raise ValueError("leg_neutral_m must lie between leg_min_m and leg_max_m")
        _in_range("leg_max_m", self.leg_max_m, 0.01, 3.0, "m")
        return self


@dataclass(frozen=True)
class Condition:
    """One cell of the design: foot x extension gain x controller (x AD gain)."""

    protocol_id: str
    condition_id: str
    code: str
    foot_radius_m: float
    extension_gain: float
    extension_stiffness_n_per_m: float
    controller: str
    ad_gain: float | None
    ad_coefficient_kg_per_s: float | None


class Protocol(_Strict):
    study: Study
    factors: Factors
    conversions: Conversions
    experiment: Experiment
    schedule: Schedule
    daily_checks: DailyChecks
    battery: Battery
    passive_draw: PassiveDraw
    analysis: Analysis
    bed: Bed
    robot: Robot

    @model_validator(mode="after")
    def _consistent(self) -> Protocol:
        if len(self.passive_draw.durations_min) < self.passive_draw.min_points:
            raise ValueError(
                f"passive_draw.durations_min has {len(self.passive_draw.durations_min)} durations but"
                f" min_points is {self.passive_draw.min_points}"
            )
        for gain in self.factors.extension_gains:
            if self.conversions.stiffness(gain) <= 0:
                raise ValueError(f"conversions.stiffness gives a non-positive stiffness for gain {gain}")
        for gain in self.factors.ad_gains:
            if self.conversions.damping(gain) <= 0:
                raise ValueError(f"conversions.damping gives a non-positive coefficient for gain {gain}")
        if not self.factors.include_ce and (self.schedule.ce_every_day or self.schedule.ce_at_every_extension_gain_used):
            raise ValueError("factors.include_ce is false but the schedule asks for CE controls"
                             " (schedule.ce_every_day / ce_at_every_extension_gain_used)")
        return self

    @property
    def sha256(self) -> str:
        """Hash of the canonical content: the protocol's version."""
        canonical = json.dumps(self.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(canonical.encode("utf-8")).hexdigest()

    @property
    def protocol_id(self) -> str:
        return f"{self.study.name}@{self.sha256[:12]}"

    def foot_sequence(self) -> list[float]:
        feet = list(self.factors.foot_radius_m)
        if self.schedule.foot_order == "large_first":
            feet.sort(reverse=True)
        elif self.schedule.foot_order == "small_first":
            feet.sort()
        return feet

    def gain_sequence(self) -> list[float]:
        gains = list(self.factors.extension_gains)
        if self.schedule.stiffness_order == "stiff_first":
            gains.sort(key=self.conversions.stiffness, reverse=True)
        elif self.schedule.stiffness_order == "soft_first":
            gains.sort(key=self.conversions.stiffness)
        return gains

    def conditions(self) -> list[Condition]:
        """Every condition, in study order (foot, then extension gain, then CE before AD gains)."""
        sha256, protocol_id = self.sha256, self.protocol_id  # hashed once, not once per condition
        out = []
        for foot in self.foot_sequence():
            for gain in self.gain_sequence():
                controllers: list[float | None] = ([None] if self.factors.include_ce else []) + sorted(
                    self.factors.ad_gains
                )
                for ad in controllers:
                    code = f"R{_fmt(foot * 1000)}-G{_fmt(gain)}-" + ("CE" if ad is None else f"AD{_fmt(ad)}")
                    out.append(
                        Condition(
                            protocol_id=protocol_id,
                            condition_id=f"{sha256[:8]}:{code}",
                            code=code,
                            foot_radius_m=foot,
                            extension_gain=gain,
                            extension_stiffness_n_per_m=self.conversions.stiffness(gain),
                            controller="CE" if ad is None else "AD",
                            ad_gain=ad,
                            ad_coefficient_kg_per_s=None if ad is None else self.conversions.damping(ad),
                        )
                    )
        return out


def _fmt(x: float) -> str:
    return f"{x:g}".replace(".", "p")


def _field_path(loc: tuple) -> str:
    return ".".join(str(part) for part in loc if not isinstance(part, int)) or "(top level)"


def parse_protocol(text: str, source: str = "<protocol>") -> Protocol:
    """Validate TOML text; errors name the file and the field."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise HopstudyError(f"{source}: not valid TOML: {exc}") from exc
    except RecursionError:
        raise HopstudyError(f"{source}: not a protocol: tables or arrays nested too deeply to read") from None
    try:
        return Protocol.model_validate(data)
    except ValidationError as exc:
        raise HopstudyError("\n".join(_field_errors(exc, source))) from exc


def _field_errors(exc: ValidationError, source: str) -> list[str]:
    """Every invalid field, one line each naming the file and the field (a lab fixes them all in one go)."""
    lines = []
    for error in exc.errors():
        msg = " ".join(error["msg"].removeprefix("Value error, ").split())
        if error["type"] == "extra_forbidden":
            msg = "unknown field"
        elif error["type"] == "missing":
            msg = "required field is missing"
        line = f"{source}: field {_field_path(error['loc'])}: {msg}"
        if line not in lines:
            lines.append(line)
    return lines


def stored_protocol(content: dict, source: str) -> Protocol:
    """Validate a protocol stored in a warehouse; a version stored by an older hopstudy that lacks a field
    now required (say analysis.height_margin_mm) is one line per field naming `source`, with the way out."""
    try:
        return Protocol.model_validate(content)
    except ValidationError as exc:
        lines = _field_errors(exc, source)
        lines.append(f"{source}: this protocol version was stored by an older hopstudy; plan and ingest again"
                     " under a protocol file that has the field(s)")
        raise HopstudyError("\n".join(lines)) from exc


def load_protocol(path: str | Path) -> Protocol:
    """Read and validate a protocol file (a regular file of at most 1 MiB of UTF-8 text)."""
    p = Path(path)
    data = userfiles.read_bytes(p, "protocol")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise HopstudyError(f"{p}:{line}: protocol is not UTF-8 text") from None
    return parse_protocol(text, str(p))


def protocol_text_sha256(path: str | Path) -> str:
    """SHA-256 of the file's bytes (provenance of the file itself, beside the content version)."""
    return hashlib.sha256(userfiles.read_bytes(path, "protocol")).hexdigest()
