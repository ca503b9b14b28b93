"""A small real study for the review CLI tests: a stored plan, its sheet, charger logs and three
short pot logs, ingested and segmented by the real stages.

The protocol asks for 5 jumps per experiment. The first pot log has 5 jumps (one with dropped
packets inside its window); the second has 4 and its sheet row says `jumps=4` (the experimenter
stopped early), so nothing is `jump_count`; the third has 4 while its sheet row says 5, so all four
are flagged `jump_count`.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

from conftest import PROTOCOL_PATH

N_JUMPS = 5
POT_S = 50.0


@dataclass(frozen=True)
class ReviewStudy:
    path: Path
    experiments: tuple[str, str, str]  # full log, short log with the sheet's count, short log without
    all_experiments: tuple[str, ...]
    dropped_jump_id: str


def build_review_study(root: Path) -> ReviewStudy:
    from hopstudy.ingest_stage import ingest_paths
    from hopstudy.jumps import segment_all
    from hopstudy.pipeline import open_warehouse
    from hopstudy.plan import plan_study
    from hopstudy.protocol import load_protocol
    from hopstudy.synth import potlog
    from hopstudy.synth.study import write_study

    root.mkdir(parents=True, exist_ok=True)
    protocol_path = root / "five.toml"
    protocol_path.write_text(PROTOCOL_PATH.read_text(encoding="utf-8")
                             .replace("jumps = 25", f"jumps = {N_JUMPS}", 1)
                             .replace("min_experiments_per_condition = 10", "min_experiments_per_condition = 1", 1))
    protocol = load_protocol(protocol_path)
    raw = root / "raw"
    wh_path = root / "wh.duckdb"
    with open_warehouse(wh_path, create=True) as wh:
        plan = plan_study(wh, protocol, 2, 12, "auto", 4, out_dir=root / "sheets", source_path=protocol_path).plan
        truth = write_study(raw, plan.slots, protocol, seed=4, pot_duration_s=POT_S, pot_every=10, damage_every=0)
        exps = sorted(truth.pot_truths)
        assert len(exps) == 3, exps
        full, counted, uncounted = exps
        potlog.write_pot_log(raw / "pot" / f"{full}.pot", full, apex_com_m=potlog.parametric_apex_com_m(N_JUMPS, 11),
                             seed=11, duration_s=POT_S, damage=potlog.PotDamage(drops_in_jumps=(2,)))
        for exp, seed in ((counted, 12), (uncounted, 13)):
            potlog.write_pot_log(raw / "pot" / f"{exp}.pot", exp, apex_com_m=potlog.parametric_apex_com_m(4, seed),
                                 seed=seed, duration_s=POT_S)
        with truth.sheet_path.open(encoding="utf-8", newline="") as fh:
            rows = list(csv.DictReader(fh))
        for row in rows:
            if row["experiment_id"] == counted:
                row["jumps"] = "4"
                row["notes"] = "battery connector came loose after jump 4"
        with truth.sheet_path.open("w", encoding="utf-8", newline="") as fh:
            w = csv.DictWriter(fh, list(rows[0]), lineterminator="\n")
            w.writeheader()
            w.writerows(rows)
        ingest_paths(wh, [raw], protocol=protocol)
        segment_all(wh, protocol)
    return ReviewStudy(wh_path, (full, counted, uncounted), tuple(plan.slots.experiment_id), f"{full}/2")
