"""`hopstudy plan PROTOCOL ...`: a schedule that obeys every rule, stored, and its run sheet."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hopstudy.cli.common import WarehouseOpt, app, err, out, with_warehouse


@app.command()
def plan(
    protocol: Annotated[Path, typer.Argument(help="Protocol TOML file.")],
    days: Annotated[int, typer.Option("--days", help="Number of experiment days.")],
    per_day: Annotated[int, typer.Option("--per-day", help="Experiments per day.")],
    order: Annotated[str, typer.Option("--order", help="Within-day order: random, block or auto.")] = "auto",
    seed: Annotated[int, typer.Option("--seed", help="Seed of the randomisation.")] = 0,
    per_condition: Annotated[
        int | None, typer.Option("--per-condition", help="Target experiments per condition (>= the protocol's).")
    ] = None,
    out_dir: Annotated[Path, typer.Option("--out", help="Folder for the run sheet.")] = Path("reports/run-sheets"),
    replan_from: Annotated[
        str | None, typer.Option("--replan", help="Re-plan this stored plan from --from-day on, keeping earlier days.")
    ] = None,
    from_day: Annotated[int | None, typer.Option("--from-day", help="First day to plan anew (with --replan).")] = None,
    start: Annotated[
        str | None, typer.Option("--start", help="Date of day 1 (YYYY-MM-DD; with --replan, of the first new day);"
                                 " later days on the following weekdays. Printed on the run sheet.")
    ] = None,
    weekends: Annotated[bool, typer.Option("--weekends", help="Days follow on every calendar day, weekends too.")
                        ] = False,
    warehouse: WarehouseOpt = None,
) -> None:
    """Plan a study and write its run sheet (HTML and CSV); prints the run sheet's path.

    Example: hopstudy plan protocols/roberts-koditschek-2021.toml --days 25 --per-day 12 --order auto --seed 7
    --start 2025-06-02

    After deviations: hopstudy plan PROTOCOL --replan P1234567890 --from-day 9 --days 18 --per-day 12 --seed 8
    (days 1-8 stay as they ran; --days counts the new days).
    """
    import datetime as dt

    from hopstudy.errors import HopstudyError
    from hopstudy.plan import plan_study
    from hopstudy.protocol import load_protocol

    try:
        first = None if start is None else dt.date.fromisoformat(start)
    except ValueError:
        raise HopstudyError(f"plan: --start must be a date YYYY-MM-DD, not {start!r}") from None
    proto = load_protocol(protocol)
    result = with_warehouse(warehouse, lambda wh: plan_study(
        wh, proto, days, per_day, order, seed, per_condition, out_dir, replan_from, from_day, protocol,
        start=first, weekends=weekends), create=True)
    out.print(f"plan {result.plan.plan_id}: {len(result.plan.slots)} experiments over {result.plan.days} days"
              f" ({'stored' if result.stored else 'already stored'} in {result.warehouse_path})")
    out.print(f"run sheet: {result.html_path}")
    out.print(f"run sheet (CSV): {result.csv_path}")
    out.print(f"passive-draw calibration sheet (CSV): {result.passive_csv_path}")
    dates = sorted(result.plan.dates.values())
    out.print(f"dates: {dates[0]} to {dates[-1]}" if dates else "dates: none (give --start YYYY-MM-DD to date the days)")
    for line in result.warnings:
        err.print(f"warning: {line}", markup=False)
