"""`hopstudy protocol check FILE`: validate a protocol and list its conditions."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hopstudy.cli.common import out, protocol_app


@protocol_app.command("check")
def protocol_check(file: Annotated[Path, typer.Argument(help="Protocol TOML file.")]) -> None:
    """Validate a protocol and list its conditions with converted stiffness and damping.

    Example: hopstudy protocol check protocols/roberts-koditschek-2021.toml
    """
    from hopstudy.protocol import load_protocol

    p = load_protocol(file)
    conds = p.conditions()
    out.print(f"{file}: ok — {p.study.name}, version {p.protocol_id} (sha256 {p.sha256})")
    out.print(f"{len(conds)} conditions; {p.experiment.jumps} jumps per experiment, {p.experiment.duration_min:g} min;"
              f" at least {p.schedule.min_experiments_per_condition} per condition;"
              f" energy at {p.battery.conversion_voltage_v:g} V; apex height non-inferiority margin"
              f" {p.analysis.height_margin_mm:g} mm")
    from rich.table import Table

    table = Table("condition_id", "foot_radius_m", "ext. gain", "k (N/m)", "controller", "AD gain", "d_AD (kg/s)")
    for c in conds:
        table.add_row(c.condition_id, f"{c.foot_radius_m:g}", f"{c.extension_gain:g}",
                      f"{c.extension_stiffness_n_per_m:.2f}", c.controller,
                      "" if c.ad_gain is None else f"{c.ad_gain:g}",
                      "" if c.ad_coefficient_kg_per_s is None else f"{c.ad_coefficient_kg_per_s:.2f}")
    out.print(table)
