"""Generator calls whose output bytes are pinned by SHA-256 (tests/test_synth_bytes.py): a small study
with damaged and rebooted pot logs and every charger format, and pot logs with each kind of damage."""

from __future__ import annotations

import dataclasses
import datetime as dt
import hashlib
from pathlib import Path

from hopstudy.synth.charger import PhaseSpec, write_icharger, write_icharger_phases, write_logview_csv
from hopstudy.synth.potlog import PotDamage, parametric_apex_com_m, write_pot_log

POT_CASES = {
    "demo-like": {"apex_com_m": parametric_apex_com_m(25, 2026, 0.386, 0.007), "seed": 2025 * 104729 + 1,
                      "duration_s": 215.0},
    "study-damage": {"apex_com_m": parametric_apex_com_m(25, 7), "seed": 7, "duration_s": 215.0,
                         "damage": PotDamage(drops_outside=2, drops_in_jumps=(2,), merged_lines=2, non_ascii_lines=1,
                                          non_numeric_lines=1, truncated_last_line=True)},
    "study-reboot": {"apex_com_m": parametric_apex_com_m(25, 8), "seed": 8, "duration_s": 215.0,
                         "damage": PotDamage(reboot_at_s=215.0 * 0.55, drops_outside=1)},
    "wrap-reboot": {"apex_com_m": parametric_apex_com_m(6, 3), "seed": 3, "duration_s": 60,
                        "damage": PotDamage(reboot_at_s=30.3, reboot_gap_s=0.4, seq_wrap_at_s=5.0, reboot_t_ms=777)},
    "missed-inside": {"apex_com_m": [0.37, 0.39, 0.40, 0.38], "seed": 11, "duration_s": 48, "zero_counts": 120,
                          "noise_counts": 0.8, "mode_column": False, "catch_after_apex_s": [0.05, -0.03, 0.08, 0.1],
                          "started": dt.datetime(2022, 7, 1, 9, 0, 0, tzinfo=dt.UTC),
                          "damage": PotDamage(missed_catches=(4,), damaged_in_jumps=(1, 3), merged_lines=3,
                                           non_ascii_lines=2, non_numeric_lines=2, drops_at_s=(20.5,),
                                           drop_packets=5, t_ms_start=4_000_000_000, seq_start=65000,
                                           releases_off_mark_m=((2, 0.02), (3, -0.01)))},
    "clipped-500hz": {"apex_com_m": parametric_apex_com_m(3, 9), "seed": 9, "duration_s": 30, "rate_hz": 500,
                          "zero_counts": 1300, "counts_per_m": 7000.0,
                          "damage": PotDamage(drops_outside=4, drops_in_jumps=(1, 3), truncated_last_line=True)},
    "near-zero": {"apex_com_m": [0.38, 0.39], "seed": 12, "duration_s": 20, "zero_counts": -3000, "start_mark_m": 0.43,
                      "damage": PotDamage(non_numeric_lines=3, missed_catches=(1, 2))},
}


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def truth_digest(value) -> str:
    """SHA-256 of a truth's repr with its paths reduced to file names (the folder differs per run)."""
    if dataclasses.is_dataclass(value) and hasattr(value, "path"):
        value = dataclasses.replace(value, path=Path(value.path.name))
    text = repr(value) + repr(getattr(value, "apex_top_m", ()))
    return hashlib.sha256(text.encode()).hexdigest()


def write_pot_cases(out: Path) -> dict[str, str]:
    """Each POT_CASES log written under `out`; the digests of the bytes and of the truth."""
    found = {}
    for name, kwargs in POT_CASES.items():
        truth = write_pot_log(out / f"{name}.pot", f"X-{name}", **kwargs)
        found[f"pot/{name}.pot"] = digest(truth.path)
        found[f"truth/{name}"] = truth_digest(truth)
    return found


def write_charger_cases(out: Path) -> dict[str, str]:
    found = {}
    for k, (slots, channel, header, crlf) in enumerate(((6, 1, "nul", True), (8, 2, "plain", False),
                                                         (10, 1, None, True))):
        p = out / f"ich-{k}.txt"
        end_v = write_icharger(p, 700 + 37 * k, seed=40 + k, cell_slots=slots, channel=channel, header=header,
                               crlf=crlf, finished_records=k)
        found[p.name] = f"{digest(p)} {end_v!r}"
    p = out / "lv.csv"
    end_v = write_logview_csv(p, 812, seed=44)
    found[p.name] = f"{digest(p)} {end_v!r}"
    p = out / "phases.txt"
    got = write_icharger_phases(p, [PhaseSpec(1, 300, 1.0), PhaseSpec(4, 60, 0.0), PhaseSpec(2, 200, 0.8, True),
                                    PhaseSpec(1, 250, 1.2, True)], seed=45)
    found[p.name] = f"{digest(p)} {got!r}"
    return found


def write_study_case(out: Path, protocol, **kwargs) -> dict[str, str]:
    """Two days of the paper's plan with 30 s pot logs (one in four damaged, one in four rebooted)."""
    from hopstudy.plan import make_plan
    from hopstudy.synth.study import StudyEffects, write_study

    plan = make_plan(protocol, 25, 12, "auto", 3)
    truth = write_study(out, plan.slots[plan.slots.day <= 2], protocol, seed=31,
                        effects=StudyEffects(nonpositive_experiments=1), pot_duration_s=30.0, pot_jumps=3, **kwargs)
    found = {str(p.relative_to(out)): digest(p) for p in sorted(out.rglob("*")) if p.is_file()}
    found["truth/experiments"] = hashlib.sha256(truth.experiments.to_csv().encode()).hexdigest()
    found["truth/pots"] = hashlib.sha256(" ".join(f"{k}={truth_digest(v)}" for k, v in truth.pot_truths.items())
                                         .encode()).hexdigest()
    found["truth/damaged"] = repr(sorted((Path(k).name, v) for k, v in truth.damaged_lines.items()))
    found["truth/passive"] = f"{truth.passive_a_mah!r} {truth.passive_b_mah_per_min!r}"
    return found
