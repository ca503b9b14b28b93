"""The live view of a recording (rich): a panel redrawn in a terminal, plain event lines otherwise (a log
file or a test reading stdout gets each completed jump and each warning once)."""

from __future__ import annotations

from rich.console import Console, Group
from rich.live import Live
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from hopstudy.record.chargerstream import ChargerStream
from hopstudy.record.potstream import LiveJump, PotStream

SHOWN_JUMPS = 8


def _clock(seconds: float) -> str:
    seconds = max(seconds, 0.0)
    return f"{int(seconds // 60):02d}:{int(seconds % 60):02d}"


def _jump_text(j: LiveJump) -> str:
    apex = f"{j.apex_m:.3f} m" if j.apex_m == j.apex_m else "not found"
    return f"jump {j.jump_index}: apex {apex}, flags {', '.join(j.flags) or 'none'}"


class _View:
    """Shared driving: a rich Live in a terminal, event lines otherwise."""

    def __init__(self, console: Console, title: str):
        self.console = console
        self.title = title
        self.live: Live | None = None
        self.warnings: list[str] = []
        if console.is_terminal:
            self.live = Live(console=console, auto_refresh=False, transient=False)
            self.live.start()

    def _event(self, text: str, style: str = "") -> None:
        if self.live is None:
            self.console.print(text, markup=False, highlight=False, style=style or None)

    def _warn(self, text: str) -> None:
        self.warnings.append(text)
        self._event(f"WARNING {text}")

    def _draw(self, body) -> None:
        if self.live is not None:
            self.live.update(Panel(body, title=self.title, expand=True), refresh=True)

    def close(self) -> None:
        if self.live is not None:
            self.live.stop()
            self.live = None


class PotView(_View):
    def __init__(self, console: Console, stream: PotStream, port: str, out: str, max_s: float, duration_s: float):
        super().__init__(console, f"hopstudy record pot · {stream.experiment_id}")
        self.stream, self.port, self.out, self.max_s, self.duration_s = stream, port, out, max_s, duration_s
        self._shown = 0

    def __call__(self, elapsed_s: float, analysed: bool) -> None:
        live = self.stream.live
        if analysed:
            for w in live.warnings:
                self._warn(w)
            for j in live.jumps[self._shown:]:
                self._event(_jump_text(j))
            self._shown = len(live.jumps)
        if self.live is None:
            return
        com = self.stream.current_com_m()
        lines = [
            Text(f"{self.port} -> {self.out}"),
            Text(f"elapsed {_clock(elapsed_s)}   remaining {_clock(self.duration_s - elapsed_s)} of the protocol's"
                 f" {_clock(self.duration_s)}   time limit {_clock(self.max_s)}   board clock {live.board_s:.1f} s"),
            Text(f"samples {live.samples:,}   damaged lines {live.damaged_lines}   dropped packets"
                 f" {live.dropped_packets}   reboots {live.reboots}",
                 style="bold red" if live.dropped_packets or live.reboots else ""),
            Text(f"height (centre of mass) {com:.3f} m" if com is not None else "height: waiting for data"),
            Text(f"jumps {len(live.jumps)} / {self.stream.expected_jumps}", style="bold"),
        ]
        table = Table(box=None, pad_edge=False, show_edge=False)
        for col in ("#", "release s", "apex m", "flags"):
            table.add_column(col, justify="left" if col == "flags" else "right")
        for j in live.jumps[-SHOWN_JUMPS:]:
            table.add_row(str(j.jump_index), f"{j.t_release_s:.1f}",
                          f"{j.apex_m:.3f}" if j.apex_m == j.apex_m else "-", ", ".join(j.flags) or "-",
                          style="red" if j.flags else "")
        parts = [*lines, table]
        parts += [Text(f"! {w}", style="bold red") for w in self.warnings[-3:]]
        self._draw(Group(*parts))


class ChargerView(_View):
    def __init__(self, console: Console, stream: ChargerStream, experiment_id: str, port: str, out: str,
                 max_s: float):
        super().__init__(console, f"hopstudy record charger · {experiment_id}")
        self.stream, self.port, self.out, self.max_s = stream, port, out, max_s
        self._damaged = 0
        self._charging = False

    def __call__(self, elapsed_s: float, analysed: bool) -> None:
        live = self.stream.live
        if analysed:
            if live.damaged > self._damaged and live.last_damage:
                self._warn(f"{live.damaged - self._damaged} damaged record(s), last {live.last_damage}")
            self._damaged = live.damaged
            if live.charge_seen and not self._charging:
                self._event("charging")
            self._charging = live.charge_seen
        if self.live is None:
            return
        mah = f"{live.charged_mah:.0f} mAh" if live.charged_mah is not None else "-"
        volts = f"{live.battery_v:.2f} V" if live.battery_v is not None else "-"
        body = Group(
            Text(f"{self.port} -> {self.out}"),
            Text(f"elapsed {_clock(elapsed_s)}   remaining {_clock(self.max_s - elapsed_s)}"),
            Text(f"records {live.records:,}   damaged (checksum or fields) {live.damaged}",
                 style="bold red" if live.damaged else ""),
            Text(f"mode {live.mode or '-'}   charged {mah}   battery {volts}", style="bold"),
            *[Text(f"! {w}", style="bold red") for w in self.warnings[-3:]],
        )
        self._draw(body)
