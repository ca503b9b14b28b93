"""`hopstudy review`: decisions on jumps and flagged charges, in the terminal or on the local page."""

from __future__ import annotations

import getpass
import json
from typing import Annotated

import typer

from hopstudy.cli.common import WarehouseOpt, app, out, with_warehouse
from hopstudy.errors import HopstudyError


def _printed_as_data(view, fmt: str) -> bool:
    """Print `view` as CSV or JSON records when `fmt` asks for one (True), else leave it to the caller."""
    if fmt == "csv":
        typer.echo(view.to_csv(index=False), nl=False)
    elif fmt == "json":
        typer.echo(json.dumps(json.loads(view.to_json(orient="records", date_format="iso")), indent=1))
    else:
        return False
    return True


def _print_queue(frame, fmt: str) -> None:
    cols = ["position", "jump_id", "decision", "auto_flags", "apex_m", "flight_s", "decided_by", "decided_at",
            "reason"]
    view = frame[cols]
    if _printed_as_data(view, fmt):
        return
    from rich.table import Table

    table = Table(*cols)
    for r in view.itertuples(index=False):
        table.add_row(str(r.position), r.jump_id, r.decision, r.auto_flags,
                      "" if r.apex_m != r.apex_m else f"{r.apex_m:.4f}",
                      "" if r.flight_s != r.flight_s else f"{r.flight_s:.3f}",
                      r.decided_by if isinstance(r.decided_by, str) else "",
                      "" if r.decided_at is None or r.decided_at != r.decided_at else str(r.decided_at)[:19],
                      r.reason if isinstance(r.reason, str) else "")
    out.print(table)
    pending = int((view.decision == "pending").sum())
    out.print(f"{len(view)} jumps, {pending} pending")


def _charge_line(r, decision: str) -> str:
    integral = "-" if r.integrated_mah != r.integrated_mah or r.integrated_mah is None else f"{r.integrated_mah:.1f}"
    return (f"{decision:8s} {r.charger_sha256[:12]} {r.path}: {r.flag_reason} (counter {r.counter_mah:g} mAh,"
            f" integrated {integral} mAh)")


def _print_charges(frame, fmt: str) -> None:
    cols = ["charger_sha256", "path", "decision", "flag_reason", "counter_mah", "integrated_mah", "decided_by",
            "decided_at", "decision_reason", "in_use"]
    view = frame[cols]
    if _printed_as_data(view, fmt):
        return
    used, unused = view[view.in_use.astype(bool)], view[~view.in_use.astype(bool)]
    for r in used.itertuples(index=False):
        out.print(_charge_line(r, r.decision), markup=False)
    if len(unused):
        out.print("not used by any sheet or calibration (not pending review):", markup=False)
    for r in unused.itertuples(index=False):
        out.print("  " + _charge_line(r, "undecided" if r.decision == "pending" else r.decision), markup=False)
    apart = f"; {len(unused)} not used by any sheet or calibration" if len(unused) else ""
    out.print(f"{len(used)} flagged charges, {int((used.decision == 'pending').sum())} pending{apart}", markup=False)


def _print_history(frame, fmt: str) -> None:
    cols = ["decision", "decided_by", "decided_at", "method", "reason", "on_current_signal"]
    view = frame[cols]
    if _printed_as_data(view, fmt):
        return
    for r in view.itertuples(index=False):
        signal = "" if r.on_current_signal else " (on an earlier signal)"
        why = f": {r.reason}" if isinstance(r.reason, str) else ""
        out.print(f"{str(r.decided_at)[:19]} {r.decision:8s} by {r.decided_by} ({r.method}){why}{signal}", markup=False)
    out.print(f"{len(view)} decisions", markup=False)


def _print_bulk(d) -> None:
    verb = {"accepted": "accepted", "rejected": "rejected", "reset": "back to pending"}[d.decision]
    for t in d.targets:
        what = f"{len(t.jump_ids)} jumps" if t.is_experiment else "1 jump"
        out.print(f"{t.name}: {what} {verb}", markup=False)
    extra = f", {d.unchanged} already pending" if d.unchanged else ""
    why = f" ({d.reason})" if d.reason else ""
    out.print(f"{d.n_written} jump{'' if d.n_written == 1 else 's'} {verb} by {d.decided_by} at {d.decided_at:%Y-%m-%d %H:%M:%S} UTC{why}{extra}",
              markup=False)


def _decide_all(wh, accept: list[str], reject: list[str], reset: list[str], who: str, reason: str | None):
    """Every --accept, --reject and --reset of one command, in one transaction (all or nothing)."""
    from hopstudy.review import decisions

    done = []
    with wh.transaction():
        for decision, names in (("accepted", accept), ("rejected", reject), ("reset", reset)):
            if names:
                done.append(decisions.decide_many(wh, decision, names, who, reason))
    return done


@app.command()
def review(
    list_: Annotated[bool, typer.Option("--list", help="List the review queue (pending first).")] = False,
    pending: Annotated[bool, typer.Option("--pending", help="List the pending jumps only.")] = False,
    flagged: Annotated[bool, typer.Option("--flagged", help="List the jumps with an automatic flag only.")] = False,
    decided: Annotated[bool, typer.Option("--decided", help="List the accepted and rejected jumps only.")] = False,
    experiment: Annotated[
        str | None, typer.Option("--experiment", metavar="EXPERIMENT_ID", help="List one experiment's jumps.")
    ] = None,
    accept: Annotated[list[str] | None, typer.Option(
        "--accept", metavar="ID", help="Accept this jump, or every jump of this experiment (repeatable).")] = None,
    reject: Annotated[list[str] | None, typer.Option(
        "--reject", metavar="ID", help="Reject this jump or experiment (repeatable; needs --reason).")] = None,
    reset: Annotated[list[str] | None, typer.Option(
        "--reset", metavar="ID", help="Send this jump or experiment back to pending (repeatable; history kept).")] = None,
    history: Annotated[
        str | None, typer.Option("--history", metavar="JUMP_ID", help="Every decision ever made on this jump.")
    ] = None,
    reason: Annotated[str | None, typer.Option("--reason", help="Why (required with --reject).")] = None,
    accept_unflagged: Annotated[
        bool, typer.Option("--accept-unflagged", help="Accept every pending jump without an automatic flag.")
    ] = False,
    accept_charge: Annotated[
        str | None, typer.Option("--accept-charge", metavar="PATH_OR_SHA", help="Accept this flagged charge.")
    ] = None,
    reject_charge: Annotated[
        str | None, typer.Option("--reject-charge", metavar="PATH_OR_SHA", help="Reject this flagged charge.")
    ] = None,
    list_charges: Annotated[
        bool, typer.Option("--list-charges", help="List the flagged charges (pending first; those no sheet or calibration names apart).")
    ] = False,
    by: Annotated[str | None, typer.Option("--by", help="Reviewer's name (default: the login name).")] = None,
    fmt: Annotated[str, typer.Option("--format", help="With a listing: table, csv or json.")] = "table",
    port: Annotated[int, typer.Option("--port", help="Port of the review page on 127.0.0.1.")] = 8765,
    no_browser: Annotated[bool, typer.Option("--no-browser", help="Do not open a browser.")] = False,
    warehouse: WarehouseOpt = None,
) -> None:
    """Review detected jumps and flagged charges: in the terminal, or (with no action) jumps on a local page
    at 127.0.0.1.

    An ID is a jump (D03-E02/7) or a whole experiment (D03-E02: all its jumps); --accept, --reject and
    --reset repeat and go in one transaction. Examples: hopstudy review --pending --flagged ·
    hopstudy review --experiment D03-E02 · hopstudy review --accept D03-E02/7 --accept D03-E02/9 ·
    hopstudy review --accept D02-E04 --by ana · hopstudy review --reject D03-E02/8 --reason "caught before the
    apex" · hopstudy review --reset D03-E02/8 --reason "wrong jump" · hopstudy review --history D03-E02/8 ·
    hopstudy review --accept-unflagged --by ana · hopstudy review --list-charges ·
    hopstudy review --accept-charge raw/d03/charge.txt --reason "counter checked on the charger's display" --by ana
    """
    from hopstudy.review import charges, decisions

    accept, reject, reset = accept or [], reject or [], reset or []
    listing = list_ or pending or flagged or decided or experiment is not None
    deciding = bool(accept or reject or reset)
    actions = sum([listing, deciding, history is not None, accept_unflagged, accept_charge is not None,
                   reject_charge is not None, list_charges])
    if actions > 1:
        raise HopstudyError("choose one of: a listing (--list, --pending, --flagged, --decided, --experiment),"
                            " decisions (--accept, --reject, --reset), --history, --accept-unflagged,"
                            " --list-charges, --accept-charge, --reject-charge")
    if fmt not in ("table", "csv", "json"):
        raise HopstudyError(f"--format {fmt}: not supported (table, csv or json)")
    who = by or getpass.getuser()
    if accept_charge is not None or reject_charge is not None:
        decide = charges.accept_charge if accept_charge is not None else charges.reject_charge
        target = accept_charge if accept_charge is not None else reject_charge
        d = with_warehouse(warehouse, lambda wh: decide(wh, target, who, reason or ""))
        out.print(f"{d.path}: charge {d.decision} by {d.decided_by} at {d.decided_at:%Y-%m-%d %H:%M:%S} UTC"
                  f" ({d.reason}); flag was: {d.flag_reason}", markup=False)
        for path in d.passive_refitted:
            out.print(f"{path}: passive-draw fit re-made with this decision", markup=False)
    elif list_charges:
        frame = with_warehouse(warehouse, charges.flagged_charges, read_only=True)
        _print_charges(frame, fmt)
    elif listing:
        frame = with_warehouse(warehouse, lambda wh: decisions.review_queue(
            wh, pending=pending, decided=decided, flagged=flagged, experiment=experiment), read_only=True)
        _print_queue(frame, fmt)
    elif history is not None:
        frame = with_warehouse(warehouse, lambda wh: decisions.decision_history(wh, history), read_only=True)
        _print_history(frame, fmt)
    elif deciding:
        decisions.check_conflicts(accept, reject, reset)
        for d in with_warehouse(warehouse, lambda wh: _decide_all(wh, accept, reject, reset, who, reason)):
            _print_bulk(d)
    elif accept_unflagged:
        r = with_warehouse(warehouse, lambda wh: decisions.accept_unflagged(wh, who))
        out.print(f"{r.n_accepted} unflagged pending jumps accepted by {r.decided_by}"
                  f" at {r.decided_at:%Y-%m-%d %H:%M:%S} UTC" if r.n_accepted else "no unflagged jump pending: none accepted")
    else:
        from hopstudy.cli.common import say_warehouse
        from hopstudy.pipeline import locate_warehouse
        from hopstudy.review import server

        path = locate_warehouse(warehouse)
        say_warehouse(path)
        server.serve(path, port, not no_browser, reviewer=who)
