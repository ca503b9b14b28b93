"""False-positive and false-negative rates of every automatic jump flag, on generated pot logs with
known truth.

    python benchmarks/flag_rates.py                      # 300 experiments of 25 jumps (about 3 min)
    python benchmarks/flag_rates.py --experiments 40 --seed 3 --markdown --per-jump-csv /tmp/flags.csv

Each experiment is a pot log in the serial format written by `hopstudy.synth.potlog`, read by the
real reader (`hopstudy.ingest.stringpot`) and segmented by `hopstudy.jumps.segment_jumps` with the
count the sheet gives. Faults are injected where the generator can inject them, each on its own
jumps, and their truth comes from the generator:

| flag | a jump is truly positive when |
| --- | --- |
| `dropped_packets` | packets were dropped inside its release-to-catch window |
| `damaged_lines` | a damaged line lies inside its window |
| `no_catch` | nobody caught it: it fell back onto the bed |
| `no_apex` | it was caught before its apex |
| `release_off_mark` | it was released more than 2 cm from the start mark |
| `reboot_in_window` | the board rebooted inside its window (or its samples fell in the reboot's gap) |
| `jump_count` | its log holds a number of jumps other than the sheet's |
| `no_release`, `no_flight`, `ballistic_mismatch` | never (no fault of that kind is generated): false positives only |

A jump caught before its apex has no clear flight either, so it is left out of the `no_flight`,
`ballistic_mismatch` and `no_catch` counts. Detected jumps are matched to generated ones by the
time of their lowest point (within 50 ms); a generated jump the segmentation did not find counts
as a false negative of every flag it should have had, and is listed as `not found`.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from hopstudy.ingest.stringpot import read_pot_log
from hopstudy.jumps import FLAG_ORDER, segment_jumps
from hopstudy.synth.potlog import COM_OFFSET_M, START_MARK_M, PotDamage, parametric_apex_com_m, write_pot_log

PROTOCOL_JUMPS = 25
DURATION_S = 230.0
MATCH_S = 0.05
NOT_GENERATED = ("no_release", "no_flight", "ballistic_mismatch")
LEFT_OUT_WHEN_CAUGHT_EARLY = ("no_flight", "ballistic_mismatch", "no_catch")


@dataclass(frozen=True)
class Scenario:
    """What one generated experiment holds: its jump count, the sheet's count and its faults."""

    n_jumps: int
    sheet_jumps: int
    damage: PotDamage
    catch_after_apex_s: tuple[float, ...] | None


def scenario(index: int, seed: int, jumps: int = PROTOCOL_JUMPS, duration_s: float = DURATION_S) -> Scenario:
    """A random mix of faults for experiment `index`, each on jumps of its own (reproducible)."""
    rng = np.random.default_rng([seed, index])
    n = jumps
    sheet = jumps
    roll = rng.random()
    if roll < 0.08:
        n = jumps + int(rng.choice([-1, 1]))  # the sheet still says the protocol's count
    elif roll < 0.14:
        n = sheet = jumps - 1  # stopped early, and the sheet says so
    free = list(rng.permutation(np.arange(1, n + 1)))

    def take(p: float, most: int) -> tuple[int, ...]:
        if rng.random() >= p:
            return ()
        k = int(rng.integers(1, most + 1))
        return tuple(sorted(int(free.pop()) for _ in range(min(k, len(free) - 1))))

    drops = take(0.35, 3)
    damaged = take(0.25, 2)
    missed = take(0.25, 2)
    early = take(0.15, 1)
    off_mark = take(0.15, 2)
    reboot = None
    if rng.random() < 0.12:
        reboot = float(rng.uniform(0.15, 0.85) * duration_s)
    catch = None
    if early:
        catch = [float(x) for x in rng.uniform(0.035, 0.07, n)]
        for k in early:
            catch[k - 1] = -float(rng.uniform(0.02, 0.05))
        catch = tuple(catch)
    damage = PotDamage(
        drops_in_jumps=drops, drops_outside=int(rng.integers(0, 3)), damaged_in_jumps=damaged,
        merged_lines=int(rng.integers(0, 3)), non_ascii_lines=int(rng.integers(0, 2)),
        missed_catches=missed, releases_off_mark_m=tuple((k, float(rng.choice([-1, 1]) * rng.uniform(0.03, 0.045)))
                                                         for k in off_mark),
        reboot_at_s=reboot,
    )
    return Scenario(n, sheet, damage, catch)


def _truth(truth, sc: Scenario, mark_com_m: float) -> pd.DataFrame:
    rows = []
    reboot = sc.damage.reboot_at_s
    for j in truth.jumps:
        row = {f: False for f in FLAG_ORDER}
        end_s = j.t_catch_s if np.isfinite(j.t_catch_s) else j.t_liftoff_s + j.flight_s
        if reboot is not None and end_s > reboot:  # after the reboot the t_s timeline lost the gap
            end_s += sc.damage.reboot_gap_s - 0.001
        row.update(
            dropped_packets=j.drop_in_window, damaged_lines=j.damage_in_window, no_catch=not j.caught,
            no_apex=not j.apex_reached, release_off_mark=abs(j.release_m - mark_com_m) > 0.02,
            reboot_in_window=reboot is not None and j.segment == 0
            and j.t_release_s <= reboot + sc.damage.reboot_gap_s and reboot <= end_s,
            jump_count=len(truth.jumps) != sc.sheet_jumps,
        )
        rows.append({"jump_index": j.jump_index, "t_bottom_s": j.t_bottom_s, "apex_reached": j.apex_reached,
                     **{f"truth_{f}": v for f, v in row.items()}})
    return pd.DataFrame(rows)


def measure_one(path: Path, experiment_id: str, index: int, seed: int, jumps: int = PROTOCOL_JUMPS,
                duration_s: float = DURATION_S) -> pd.DataFrame:
    """Generate, read and segment one experiment; one row per generated jump (and per spurious
    detection) with the truth and the flags raised."""
    sc = scenario(index, seed, jumps, duration_s)
    truth = write_pot_log(path, experiment_id, apex_com_m=parametric_apex_com_m(sc.n_jumps, seed * 1009 + index),
                          seed=seed * 7919 + index, duration_s=duration_s, damage=sc.damage,
                          catch_after_apex_s=sc.catch_after_apex_s)
    log = read_pot_log(path.read_bytes(), path)
    path.unlink()
    mark_com_m = START_MARK_M + COM_OFFSET_M
    found = segment_jumps(log.t_s, log.com_m, release_mark_m=mark_com_m, segment=log.segment,
                          gap_t_before_s=log.gap_t_before_s, gap_t_after_s=log.gap_t_after_s,
                          gap_damaged_lines=log.gap_damaged_lines, expected_jumps=sc.sheet_jumps)
    table = _truth(truth, sc, mark_com_m)
    table["found"] = False
    for f in FLAG_ORDER:
        table[f"flag_{f}"] = False
    spurious = []
    t_bottom = table.t_bottom_s.to_numpy()
    for j in found.jumps:
        k = int(np.argmin(np.abs(t_bottom - j.t_bottom_s)))
        if abs(t_bottom[k] - j.t_bottom_s) > MATCH_S or table.at[k, "found"]:
            spurious.append(j)
            continue
        table.at[k, "found"] = True
        for f in j.flags:
            table.at[k, f"flag_{f}"] = True
    table["experiment"] = experiment_id
    table["spurious"] = False
    if spurious:
        extra = pd.DataFrame([{"jump_index": j.jump_index, "experiment": experiment_id, "spurious": True,
                               "found": True, "apex_reached": True,
                               **{f"truth_{f}": False for f in FLAG_ORDER},
                               **{f"flag_{f}": f in j.flags for f in FLAG_ORDER}} for j in spurious])
        table = pd.concat([table, extra], ignore_index=True)
    return table


def rates(jumps: pd.DataFrame) -> pd.DataFrame:
    """Per flag: positives, negatives, true / false positives and negatives, and the two rates."""
    out = []
    real = jumps[~jumps.spurious]
    for f in FLAG_ORDER:
        rows = real[real.apex_reached] if f in LEFT_OUT_WHEN_CAUGHT_EARLY else real
        truth, flag, found = rows[f"truth_{f}"], rows[f"flag_{f}"], rows.found
        tp = int((truth & flag).sum())
        fn = int((truth & ~flag).sum())
        fp = int((~truth & flag & found).sum())
        tn = int((~truth & ~flag & found).sum())
        out.append({
            "flag": f, "positives": tp + fn, "negatives": fp + tn, "tp": tp, "fn": fn, "fp": fp, "tn": tn,
            "fn_not_found": int((truth & ~found).sum()),
            "fp_rate": fp / (fp + tn) if fp + tn else float("nan"),
            "fn_rate": fn / (tp + fn) if tp + fn else float("nan"),
        })
    return pd.DataFrame(out)


def run(n_experiments: int = 300, seed: int = 2021, jumps: int = PROTOCOL_JUMPS, duration_s: float = DURATION_S,
        workdir: Path | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Measure `n_experiments` generated experiments; returns (per-jump table, rates table)."""
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        tables = [measure_one(Path(tmp) / f"E{i:03d}.pot", f"D{i // 12 + 1:02d}-E{i % 12 + 1:02d}", i, seed, jumps,
                              duration_s) for i in range(n_experiments)]
    per_jump = pd.concat(tables, ignore_index=True)
    return per_jump, rates(per_jump)


def _pct(x: float) -> str:
    return "n/a" if np.isnan(x) else f"{100 * x:.2f} %"


def format_table(table: pd.DataFrame, per_jump: pd.DataFrame, markdown: bool) -> str:
    real = per_jump[~per_jump.spurious]
    lines = []
    head = ["flag", "truly positive", "flagged of those", "false negatives (not found)", "FN rate",
            "truly negative", "false positives", "FP rate"]
    rows = [[r.flag, str(r.positives), str(r.tp), f"{r.fn} ({r.fn_not_found})", _pct(r.fn_rate), str(r.negatives),
             str(r.fp), _pct(r.fp_rate) + (" (none generated)" if r.flag in NOT_GENERATED else "")]
            for r in table.itertuples()]
    if markdown:
        lines.append("| " + " | ".join(head) + " |")
        lines.append("|" + "---|" * len(head))
        lines += ["| " + " | ".join(r) + " |" for r in rows]
    else:
        widths = [max(len(x) for x in col) for col in zip(head, *rows)]
        lines.append("  ".join(h.ljust(w) for h, w in zip(head, widths)))
        lines += ["  ".join(x.ljust(w) for x, w in zip(r, widths)) for r in rows]
    lines.append("")
    lines.append(f"{per_jump.experiment.nunique()} experiments, {len(real)} generated jumps, "
                 f"{int(real.found.sum())} found, {int((~real.found).sum())} not found, "
                 f"{int(per_jump.spurious.sum())} spurious detections")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--experiments", type=int, default=300)
    ap.add_argument("--seed", type=int, default=2021)
    ap.add_argument("--jumps", type=int, default=PROTOCOL_JUMPS)
    ap.add_argument("--duration-s", type=float, default=DURATION_S)
    ap.add_argument("--markdown", action="store_true", help="print the table as Markdown")
    ap.add_argument("--per-jump-csv", type=Path, help="also write the per-jump truth and flags here")
    args = ap.parse_args(argv)
    started = time.perf_counter()
    per_jump, table = run(args.experiments, args.seed, args.jumps, args.duration_s)
    if args.per_jump_csv is not None:
        per_jump.to_csv(args.per_jump_csv, index=False)
    print(format_table(table, per_jump, args.markdown))
    print(f"seed {args.seed}, {args.duration_s:g} s logs, {time.perf_counter() - started:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
