"""`hopstudy record pot` and `hopstudy record charger`: capture the bench's serial streams into raw files."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from hopstudy.cli.common import WarehouseOpt, app, err, out, with_warehouse
from hopstudy.errors import HopstudyError

record_app = typer.Typer(help="Record the string pot or the charger at the bench (serial port, live view).",
                         no_args_is_help=True)
app.add_typer(record_app, name="record")

PortOpt = Annotated[str | None, typer.Option("--port", help="Serial port, e.g. /dev/ttyUSB0.", show_default=False)]
ExperimentOpt = Annotated[str | None, typer.Option("--experiment", help="Experiment id from the plan.",
                                                   show_default=False)]
BaudOpt = Annotated[int, typer.Option("--baud", help="Baud rate.")]
OutOpt = Annotated[Path | None, typer.Option("--out", help="Output file (never overwritten).", show_default=False)]
ReplayOpt = Annotated[Path | None, typer.Option(
    "--replay", help="Play this log to a new pseudo-terminal (printed) instead of recording.", show_default=False)]
SpeedOpt = Annotated[float, typer.Option("--speed", help="Replay speed, times real time.", min=0.01)]


def _replay(log: Path, speed: float, kind: str) -> None:
    from hopstudy.record.replay import charger_replay, open_pty, play, pot_replay

    try:
        data = log.read_bytes()
    except OSError as exc:
        raise HopstudyError(f"{log}: cannot read ({exc.strerror})") from None
    plan = pot_replay(data, log) if kind == "pot" else charger_replay(data)
    master, name = open_pty()
    out.print(f"replaying {log} ({plan.duration_s:.0f} s of log) at {speed:g}x on {name}: record with"
              f" `hopstudy record {kind} --port {name} --experiment ID`", markup=False)
    sys.stdout.flush()
    play(plan, master, name, speed, say=lambda text: (out.print(text, markup=False), sys.stdout.flush()))


def _console():
    """The live view's console: a fresh one in a terminal (the panel), else the command's plain output."""
    return None if out.is_terminal else out


def _needed(port: str | None, experiment: str | None) -> tuple[str, str]:
    if port is None or experiment is None:
        missing = [n for n, v in (("--port", port), ("--experiment", experiment)) if v is None]
        raise HopstudyError(f"record needs {' and '.join(missing)} (or --replay LOG to play a log to a port)")
    return port, experiment


def _finish(summary: str, ended) -> None:
    out.print(summary, markup=False)
    if not ended.ok:
        raise HopstudyError(f"{ended.detail}; the file is closed and complete up to there")


@record_app.command("pot")
def pot(
    port: PortOpt = None,
    experiment: ExperimentOpt = None,
    baud: BaudOpt = 115200,
    out_path: OutOpt = None,
    jumps: Annotated[int | None, typer.Option("--jumps", help="Jumps to record (default: the protocol's).",
                                              min=1, show_default=False)] = None,
    max_minutes: Annotated[float | None, typer.Option(
        "--max-minutes", help="Time limit (default: the protocol's duration plus 3 min).", min=0.01,
        show_default=False)] = None,
    stop_at_jumps: Annotated[bool, typer.Option(
        "--stop-at-jumps/--no-stop-at-jumps",
        help="Stop once the jumps are done and the robot is caught (else at the time limit, Ctrl-C or the port"
             " closing).")] = True,
    rig: Annotated[Path | None, typer.Option("--rig", help="Rig file (TOML) with the pot's calibration.",
                                             show_default=False)] = None,
    counts_per_m: Annotated[float | None, typer.Option("--counts-per-m", show_default=False)] = None,
    zero_counts: Annotated[float | None, typer.Option("--zero-counts", show_default=False)] = None,
    com_offset_m: Annotated[float | None, typer.Option("--com-offset-m", show_default=False)] = None,
    rate_hz: Annotated[float | None, typer.Option("--rate-hz", help="Board sample rate (default 1000).",
                                                  show_default=False)] = None,
    replay: ReplayOpt = None,
    speed: SpeedOpt = 1.0,
    warehouse: WarehouseOpt = None,
) -> None:
    """Record the string pot: the pot-log header (plan's experiment, start time, rig calibration), then every
    line as received, with a live view of samples, drops, height and jumps; stops after the protocol's jumps,
    at the time limit, or on Ctrl-C, and prints a one-line summary.

    Example: hopstudy record pot --port /dev/ttyUSB0 --experiment D03-E02 --rig rigs/rail-a.toml
    """
    if replay is not None:
        _replay(replay, speed, "pot")
        return
    from hopstudy.record.bench import bench_plan
    from hopstudy.record.rig import rig_from
    from hopstudy.record.session import record_pot

    port, experiment = _needed(port, experiment)
    calibration = rig_from(rig, counts_per_m, zero_counts, com_offset_m, rate_hz)
    plan = with_warehouse(warehouse, lambda wh: bench_plan(wh, experiment), read_only=True)
    target = out_path or Path("raw") / plan.date / "pot" / f"{experiment}.log"
    result = record_pot(plan, calibration, port, target, baud=baud, jumps=jumps, max_minutes=max_minutes,
                        stop_at_jumps=stop_at_jumps, console=_console())
    _finish(result.summary(), result.ended)


@record_app.command("charger")
def charger(
    port: PortOpt = None,
    experiment: ExperimentOpt = None,
    baud: BaudOpt = 115200,
    out_path: OutOpt = None,
    max_minutes: Annotated[float, typer.Option("--max-minutes", help="Time limit.", min=0.01)] = 180.0,
    idle_s: Annotated[float, typer.Option(
        "--idle-s", help="After charging, a charger silent this long has finished.", min=0.1)] = 10.0,
    sheet: Annotated[Path | None, typer.Option(
        "--sheet", help="Append the experiment's row to this day's sheet (log paths filled in).",
        show_default=False)] = None,
    pot_log: Annotated[Path | None, typer.Option(
        "--pot-log", help="The experiment's pot log for the sheet row (default: raw/DATE/pot/ID.log if it exists).",
        show_default=False)] = None,
    replay: ReplayOpt = None,
    speed: SpeedOpt = 1.0,
    warehouse: WarehouseOpt = None,
) -> None:
    """Record the charger's USB stream (OpenFormat records, checksums verified live, charged mAh shown);
    the file is closed when the charge finishes. With --sheet, the experiment's row is appended to the sheet.

    Example: hopstudy record charger --port /dev/ttyACM0 --experiment D03-E02 --sheet raw/2021-03-02/sheet.csv
    """
    if replay is not None:
        _replay(replay, speed, "charger")
        return
    from hopstudy.record.bench import bench_plan
    from hopstudy.record.session import append_sheet_row, record_charger

    port, experiment = _needed(port, experiment)
    plan = with_warehouse(warehouse, lambda wh: bench_plan(wh, experiment), read_only=True)
    target = out_path or Path("raw") / plan.date / "charger" / f"{experiment}.txt"
    result = record_charger(plan, port, target, baud=baud, max_minutes=max_minutes, idle_s=idle_s, console=_console())
    out.print(result.summary(), markup=False)
    if sheet is not None:
        pot = pot_log or Path("raw") / plan.date / "pot" / f"{experiment}.log"
        row = append_sheet_row(sheet, plan, target, pot if pot.exists() else None)
        err.print(f"{sheet}: the experiment's row is now {row}", markup=False)
    if not result.ended.ok:
        raise HopstudyError(f"{result.ended.detail}; the file is closed and complete up to there")
