"""A whole synthetic study in the exact raw formats, written from a plan, with known truth.

Per planned experiment: a sheet row, a charger log (iCharger OpenFormat in several model
variants, or a LogView CSV export, or the mAh typed on the sheet), optionally a string-pot log
(with damage on some), plus a passive-draw calibration. Joules per jump follow effects like the
paper's: CE around 40 J, active damping saving 10-15 % (more with the small foot), the foot mattering
more than the extension stiffness, and day-to-day noise. The truth is computed from the bytes
written (integer charger mAh, the least-squares passive fit), independently of the ingest code.
"""

from __future__ import annotations

import csv
import datetime as dt
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from hopstudy.protocol import Protocol

SHEET_COLUMNS = ["experiment_id", "date", "charged_mah", "charger_log", "pot_log", "starts", "jumps",
                 "duration_min", "rail_ok", "oiled", "notes", "code", "foot_radius_m", "extension_gain",
                 "controller", "ad_gain"]
VARIANTS = ((6, 1, "nul", True), (6, 2, None, False), (8, 1, "plain", True), (10, 1, None, False),
            (10, 2, "nul", False), (8, 2, "nul", True))


@dataclass(frozen=True)
class StudyEffects:
    """Joules per jump: base for CE with the large foot and the stiffer gain, and what changes it."""

    ce_j: float = 40.0
    small_foot_j: float = 5.0
    soft_gain_j: float = -1.5
    ad_savings_large_foot: float = 0.105
    ad_savings_small_foot: float = 0.145
    ad_gain_slope_per_100: float = 0.01
    ad_savings_stiff_extra: float = 0.0
    apex_ce_m: float = 0.385
    apex_small_foot_m: float = 0.0
    apex_soft_gain_m: float = 0.0
    apex_ad_m: float = 0.0
    apex_sd_m: float = 0.008
    day_sd_j: float = 1.2
    experiment_sd_j: float = 1.8
    passive_a_mah: float = 20.0
    passive_b_mah_per_min: float = 5.52
    passive_sd_mah: float = 0.4
    nonpositive_experiments: int = 0


@dataclass(frozen=True)
class StudyTruth:
    out_dir: Path
    sheet_path: Path
    passive_path: Path
    experiments: pd.DataFrame
    passive_a_mah: float
    passive_b_mah_per_min: float
    pot_truths: dict = field(default_factory=dict, repr=False)
    damaged_lines: dict = field(default_factory=dict)


def _ols(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    n = x.size
    sx, sy, sxx, sxy = x.sum(), y.sum(), (x * x).sum(), (x * y).sum()
    b = (n * sxy - sx * sy) / (n * sxx - sx * sx)
    return float((sy - b * sx) / n), float(b)


def _slots(plan) -> pd.DataFrame:
    return (plan.slots if hasattr(plan, "slots") else plan).sort_values(["day", "slot"]).reset_index(drop=True)


def _joules(row, effects: StudyEffects) -> float:
    small = row["foot_radius_m"] < 0.045
    j = effects.ce_j + (effects.small_foot_j if small else 0.0) + (effects.soft_gain_j if row["extension_gain"] < 350
                                                                    else 0.0)
    if row["controller"] == "AD":
        saving = effects.ad_savings_small_foot if small else effects.ad_savings_large_foot
        saving += effects.ad_gain_slope_per_100 * (float(row["ad_gain"]) - 150.0) / 100.0
        if row["extension_gain"] >= 350:
            saving += effects.ad_savings_stiff_extra
        j *= 1.0 - saving
    return j


def _apex_mean_m(row, effects: StudyEffects) -> float:
    """Mean centre-of-mass apex of a condition's jumps."""
    m = effects.apex_ce_m
    if row["foot_radius_m"] < 0.045:
        m += effects.apex_small_foot_m
    if row["extension_gain"] < 350:
        m += effects.apex_soft_gain_m
    if row["controller"] == "AD":
        m += effects.apex_ad_m
    return m


def write_study(out_dir: str | Path, plan, protocol: Protocol, seed: int, effects: StudyEffects = StudyEffects(),
                *, start_date: dt.date = dt.date(2021, 3, 1), pot_duration_s: float | None = None,
                pot_jumps: int | None = None, pot_every: int = 1, damage_every: int = 4,
                charger_share: float = 0.8, logview_share: float = 0.25, workers: int | None = None) -> StudyTruth:
    """Write sheet.csv, passive.csv, charger/ and pot/ under out_dir; returns the truth.

    `pot_duration_s` None writes no pot logs; 720 writes full-length 12-minute logs (720,000 lines).
    The charger and pot logs are written on `workers` processes (default: every core; 1: in this
    process); the bytes are the same whatever the number.
    """
    from hopstudy.synth.files import FileJob, write_files

    out = Path(out_dir)
    (out / "charger").mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    slots = _slots(plan)
    volts = protocol.battery.conversion_voltage_v
    target_v = protocol.battery.storage_voltage_v
    jumps = protocol.experiment.jumps

    durations = np.array(protocol.passive_draw.durations_min, dtype=float)
    passive_mah = np.rint(effects.passive_a_mah + effects.passive_b_mah_per_min * durations
                          + rng.normal(0, effects.passive_sd_mah, durations.size))
    passive_path = out / "passive.csv"
    with passive_path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["date", "duration_min", "charged_mah", "notes"])
        for d, m in zip(durations, passive_mah):
            w.writerow([(start_date - dt.timedelta(days=3)).isoformat(), f"{d:g}", f"{m:g}", "clamp, motors at zero gain"])
    a, b = _ols(durations, passive_mah)

    day_noise = {d: rng.normal(0, effects.day_sd_j) for d in slots["day"].unique()}
    nonpositive = set(rng.choice(len(slots), effects.nonpositive_experiments, replace=False).tolist()) \
        if effects.nonpositive_experiments else set()
    rows, truth = [], []
    jobs: list[FileJob] = []
    charger_job: dict[int, int] = {}  # truth row -> its charger job
    pot_job: dict[str, int] = {}  # experiment -> its pot job
    potlog = None
    if pot_duration_s is not None:
        from hopstudy.synth import potlog
        (out / "pot").mkdir(exist_ok=True)
    for i, s in slots.iterrows():
        exp = s["experiment_id"]
        date = start_date + dt.timedelta(days=int(s["day"]) - 1)
        duration = protocol.experiment.duration_min if rng.random() > 0.1 else protocol.experiment.duration_min + 0.5
        j_true = _joules(s, effects) + day_noise[s["day"]] + rng.normal(0, effects.experiment_sd_j)
        passive_true = effects.passive_a_mah + effects.passive_b_mah_per_min * duration
        charged = int(np.rint(passive_true + j_true * jumps / (3.6 * volts)))
        if i in nonpositive:
            charged = int(np.floor(a + b * duration)) - int(rng.integers(1, 4))
        row = {"experiment_id": exp, "date": date.isoformat(), "charged_mah": "", "charger_log": "", "pot_log": "",
               "starts": int(rng.choice([1, 1, 1, 1, 2, 3])), "jumps": jumps, "duration_min": f"{duration:g}",
               "rail_ok": "yes", "oiled": "yes", "notes": "", "code": s["code"],
               "foot_radius_m": f"{s['foot_radius_m']:g}", "extension_gain": f"{s['extension_gain']:g}",
               "controller": s["controller"],
               "ad_gain": "" if s["controller"] == "CE" else f"{float(s['ad_gain']):g}"}
        fmt = "sheet"
        end_v = None
        if rng.random() < charger_share:
            if rng.random() < logview_share:
                name = f"charger/{exp}.csv"
                charger_job[len(truth)] = len(jobs)
                jobs.append(FileJob("logview", out / name, (charged,), {"seed": seed * 7919 + i, "target_v": target_v}))
                fmt = "logview"
            else:
                slots_n, channel, header, crlf = VARIANTS[int(rng.integers(len(VARIANTS)))]
                name = f"charger/{exp}[Storage_CH{channel}].txt"
                charger_job[len(truth)] = len(jobs)
                jobs.append(FileJob("icharger", out / name, (charged,), {
                    "seed": seed * 7919 + i, "cell_slots": slots_n, "channel": channel, "header": header, "crlf": crlf,
                    "target_v": target_v, "finished_records": int(rng.integers(0, 3))}))
                fmt = f"icharger-{slots_n}cells-ch{channel}-{header or 'noheader'}-{'crlf' if crlf else 'lf'}"
            row["charger_log"] = name
        else:
            row["charged_mah"] = str(charged)
        if potlog is not None and i % pot_every == 0:
            name = f"pot/{exp}.pot"
            n_j = pot_jumps or jumps
            damage = potlog.PotDamage()
            k = i // pot_every
            if damage_every and k % damage_every == 1:
                damage = potlog.PotDamage(drops_outside=2, drops_in_jumps=(min(2, n_j),), merged_lines=2,
                                          non_ascii_lines=1, non_numeric_lines=1, truncated_last_line=True)
            elif damage_every and k % damage_every == 2:
                damage = potlog.PotDamage(reboot_at_s=pot_duration_s * 0.55, drops_outside=1)
            pot_job[exp] = len(jobs)
            jobs.append(FileJob("pot", out / name, (exp,), {
                "apex_com_m": potlog.parametric_apex_com_m(n_j, seed + i, _apex_mean_m(s, effects), effects.apex_sd_m),
                "seed": seed * 104729 + i, "duration_s": pot_duration_s, "damage": damage}))
            row["pot_log"] = name
        rows.append(row)
        passive_fit = a + b * duration
        corrected = charged - passive_fit
        ok = corrected > 0
        truth.append({"experiment_id": exp, "condition_id": s["condition_id"], "date": date, "day": int(s["day"]),
                      "slot": int(s["slot"]), "duration_min": duration, "charged_mah": float(charged),
                      "passive_mah": passive_fit, "corrected_mah": corrected,
                      "joules_per_jump": corrected * 3.6 * volts / jumps if ok else None,
                      "status": "ok" if ok else "excluded_nonpositive_charge", "true_joules_per_jump": j_true,
                      "charger_format": fmt, "charge_end_voltage_v": end_v})
    written = write_files(jobs, workers)
    for row_index, job_index in charger_job.items():
        truth[row_index]["charge_end_voltage_v"] = written[job_index]
    pot_truths = {exp: written[k] for exp, k in pot_job.items()}
    damaged = {str(jobs[k].path.resolve()): len(written[k].damaged_lines) for k in pot_job.values()}
    sheet_path = out / "sheet.csv"
    with sheet_path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, SHEET_COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    return StudyTruth(out, sheet_path, passive_path, pd.DataFrame(truth), a, b, pot_truths, damaged)
