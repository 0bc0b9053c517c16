"""``hil monitor``: a terminal UI (Textual) on the telemetry stream, with keys that send
control commands. Works over SSH (a terminal is all it needs).

Left: the signals of both nodes, value, unit and age (time since the node last saw the
value change or arrive, plus the time since the snapshot came). Right: node status (ECU mode,
fault word, safe state, inverter watchdog), lateness p99, reject counters, message periods
against the DBC cycle times, and a live plot of the highlighted signal.
"""

from __future__ import annotations

import time
from collections import deque
from typing import Any, ClassVar

from textual.app import App, ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.screen import ModalScreen
from textual.widgets import DataTable, Footer, Header, Input, Label, OptionList, Sparkline, Static

from hil.live.address import Address
from hil.live.client import ControlClient, TelemetryReceiver

__all__ = ["FAULT_PRESETS", "MonitorApp"]

#: the faults the ``f`` key offers (fault spec text, times from now)
FAULT_PRESETS: tuple[str, ...] = (
    "crc:MCU_TorqueCmd@0-0.5",
    "counter-frozen:MCU_TorqueCmd@0-0.5",
    "drop:MCU_TorqueCmd@0-0.3,p=1",
    "silent:ecu@0-0.3",
    "crc:plant@0-0.2",
    "dlc:INV_Motor@0-0.2",
    "delay:VCU_Vehicle@0-1",
    "babble:plant@0-0.1",
)

HELP = """\
[b]hil monitor[/b]: live view of a bench (telemetry) and its control channel

  [b]f[/b]      inject a fault from the list (starts now)
  [b]s[/b]      set an input:        NAME VALUE       (accel_pedal_pct 40)
  [b]r[/b]      ramp an input:       NAME TO OVER_S   (road_grade_pct 8 2)
  [b]o[/b]      override on the wire: NAME VALUE      (vehicle_speed_kmh 120)
  [b]l[/b]      release an override: NAME
  [b]space[/b]  pause / resume (virtual clock only)
  [b]x[/b]      stop the bench
  [b]p[/b]      plot the highlighted signal (arrows move the highlight)
  [b]?[/b]      this help         [b]q[/b]  quit (a bench started with --run is stopped)

Names are the bench's (hil.bench.known_names()); an invalid command is refused
with the reason, shown at the bottom.  Escape closes a dialog.
"""


class HelpScreen(ModalScreen[None]):
    BINDINGS: ClassVar[list[Binding | tuple[str, str] | tuple[str, str, str]]] = [
        Binding("escape,q,question_mark", "dismiss", "close")
    ]

    def compose(self) -> ComposeResult:
        yield Static(HELP, id="help")


class FaultScreen(ModalScreen[str | None]):
    BINDINGS: ClassVar[list[Binding | tuple[str, str] | tuple[str, str, str]]] = [
        Binding("escape", "dismiss_none", "cancel")
    ]

    def compose(self) -> ComposeResult:
        yield Label("Inject a fault now (enter), escape to cancel")
        yield OptionList(*FAULT_PRESETS, id="faults")

    def on_option_list_option_selected(self, event: OptionList.OptionSelected) -> None:
        self.dismiss(FAULT_PRESETS[event.option_index])

    def action_dismiss_none(self) -> None:
        self.dismiss(None)


class AskScreen(ModalScreen[str | None]):
    BINDINGS: ClassVar[list[Binding | tuple[str, str] | tuple[str, str, str]]] = [
        Binding("escape", "dismiss_none", "cancel")
    ]

    def __init__(self, prompt: str) -> None:
        super().__init__()
        self.prompt = prompt

    def compose(self) -> ComposeResult:
        yield Label(self.prompt)
        yield Input(id="ask")

    def on_input_submitted(self, event: Input.Submitted) -> None:
        self.dismiss(event.value)

    def action_dismiss_none(self) -> None:
        self.dismiss(None)


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}" if abs(v) < 1e5 else f"{v:.0f}"
    return "-" if v is None else str(v)


class MonitorApp(App[None]):
    """The monitor. ``telemetry``: the address to listen on; ``control``: the bench's."""

    TITLE = "hil monitor"
    CSS = """
    #signals { width: 1fr; }
    #right { width: 1fr; }
    #status { height: auto; border: round $accent; padding: 0 1; }
    #messages { height: 1fr; }
    #plot_title { height: 1; }
    #plot { height: 6; }
    #last { height: 2; color: $warning; }
    HelpScreen, FaultScreen, AskScreen { align: center middle; }
    #help { width: 80; height: auto; border: round $accent; background: $panel; padding: 1; }
    OptionList { width: 60; height: auto; }
    Input { width: 60; }
    """
    BINDINGS: ClassVar[list[Binding | tuple[str, str] | tuple[str, str, str]]] = [
        Binding("f", "fault", "fault"),
        Binding("s", "ask('set')", "set"),
        Binding("r", "ask('ramp')", "ramp"),
        Binding("o", "ask('override')", "override"),
        Binding("l", "ask('release')", "release"),
        Binding("space", "pause", "pause/resume"),
        Binding("x", "stop", "stop bench"),
        Binding("p", "plot", "plot"),
        Binding("question_mark", "help", "help"),
        Binding("q", "quit", "quit"),
    ]

    def __init__(
        self,
        telemetry: Address,
        control: Address | None = None,
        *,
        plot: str = "plant/state/vehicle_speed_kmh",
        refresh_s: float = 0.2,
    ) -> None:
        super().__init__()
        self.receiver = TelemetryReceiver(telemetry)
        self.control = ControlClient(control) if control is not None else None
        self.plot_key = plot
        self.plot_data: deque[float] = deque(maxlen=240)
        self.refresh_s = refresh_s
        self._rows: dict[str, tuple[str, ...]] = {}  # the cells shown, to update only changes
        self._msg_rows: dict[str, tuple[str, ...]] = {}
        self._paused = False
        self.last_reply: dict[str, Any] | None = None

    # ------------------------------------------------------------------ layout
    def compose(self) -> ComposeResult:
        yield Header(show_clock=True)
        with Horizontal():
            yield DataTable(id="signals", cursor_type="row", zebra_stripes=True)
            with Vertical(id="right"):
                yield Static("waiting for telemetry ...", id="status")
                yield DataTable(id="messages", zebra_stripes=True)
                yield Static("", id="plot_title")
                yield Sparkline([], id="plot")
        yield Static("", id="last")
        yield Footer()

    def on_mount(self) -> None:
        # kept: while a dialog is open, query_one looks in the dialog's screen
        self._sig = sig = self.query_one("#signals", DataTable)
        self._msg = self.query_one("#messages", DataTable)
        self._status = self.query_one("#status", Static)
        self._plot = self.query_one("#plot", Sparkline)
        self._plot_title = self.query_one("#plot_title", Static)
        self._last = self.query_one("#last", Static)
        for c in ("node", "signal", "value", "unit", "age s"):
            sig.add_column(c, key=c)
        msg = self._msg
        for c in ("node", "message", "dir", "period ms", "DBC ms", "count"):
            msg.add_column(c, key=c)
        self.set_interval(self.refresh_s, self.poll)
        self.sub_title = f"telemetry {self.receiver.address}" + (
            f" | control {self.control.address}" if self.control else " | no control"
        )

    # ------------------------------------------------------------------ data
    def _signal_rows(self, now: float) -> list[tuple[str, str, str, Any, str, float]]:
        view = self.receiver.view
        rows = []
        for node, part in sorted(view.nodes.items()):
            since = now - view.arrived[node]
            ages = part.get("age_s", {})
            for msg, sigs in sorted(part.get("signals", {}).items()):
                units = part.get("units", {}).get(msg, {})
                a = ages.get(msg, -1.0)
                age = (a if a >= 0 else float("nan")) + since
                for name, v in sigs.items():
                    key = f"{node}/signals/{msg}/{name}"
                    rows.append((key, node, f"{msg}.{name}", v, units.get(name, "-"), age))
            su = part.get("state_units", {})
            for name, v in part.get("state", {}).items():
                key = f"{node}/state/{name}"
                rows.append((key, node, name, v, su.get(name, "-"), since))
        return rows

    def value(self, key: str) -> Any:
        """A value of the view by its key (``plant/state/vehicle_speed_kmh``)."""
        node, _, rest = key.partition("/")
        part: Any = self.receiver.view.nodes.get(node, {})
        for k in rest.split("/"):
            part = part.get(k) if isinstance(part, dict) else None
        return part

    def poll(self) -> None:
        n = self.receiver.drain()
        if self.control is not None:
            for r in self.control.drain():
                self.last_reply = r
                self._show_reply(r)
        if n == 0 and not self.receiver.view.nodes:
            return
        try:
            self._render(n)
        except (AttributeError, TypeError, KeyError, ValueError) as err:
            # a snapshot that is JSON but not ours (another sender on the port): counted
            self.receiver.view.malformed += 1
            self.receiver.view.nodes.clear()
            self._say(f"malformed snapshot ignored ({type(err).__name__}: {err})")

    def _render(self, n: int) -> None:
        """Show the view (``n``: snapshots that came since the last call)."""
        now = time.monotonic()
        sig = self._sig
        for key, node, name, v, unit, age in self._signal_rows(now):
            cells = (node, name, _fmt(v), unit, f"{age:.2f}")
            old = self._rows.get(key)
            if old is None:
                sig.add_row(*cells, key=key)
            elif old != cells:
                for col, i in (("value", 2), ("unit", 3), ("age s", 4)):
                    if old[i] != cells[i]:
                        sig.update_cell(key, col, cells[i])
            self._rows[key] = cells
        self._update_messages()
        self._update_status(now)
        if n:
            v = self.value(self.plot_key)
            if isinstance(v, int | float):
                self.plot_data.append(float(v))
                self._plot.data = list(self.plot_data)
        lo = min(self.plot_data, default=0.0)
        hi = max(self.plot_data, default=0.0)
        self._plot_title.update(f"plot: {self.plot_key}  [{_fmt(lo)} .. {_fmt(hi)}]")

    def _update_messages(self) -> None:
        tab = self._msg
        for node, part in sorted(self.receiver.view.nodes.items()):
            for m, info in sorted(part.get("messages", {}).items()):
                key = f"{node}/{m}"
                cells = (
                    node,
                    m,
                    info.get("dir", "?"),
                    _fmt(info.get("period_ms")),
                    _fmt(info.get("cycle_ms")),
                    str(info.get("count", 0)),
                )
                old = self._msg_rows.get(key)
                if old is None:
                    tab.add_row(*cells, key=key)
                elif old != cells:
                    for col, i in (("dir", 2), ("period ms", 3), ("count", 5)):
                        if old[i] != cells[i]:
                            tab.update_cell(key, col, cells[i])
                self._msg_rows[key] = cells

    def status_text(self, now: float | None = None) -> str:
        """The status panel's text (also what a test reads)."""
        view = self.receiver.view
        c = view.common
        now = time.monotonic() if now is None else now
        lines = []
        t = c.get("timestamp")
        self._paused = bool(c.get("paused"))
        lines.append(
            f"t = {_fmt(t)} s  tick {c.get('tick', '-')}  clock {c.get('clock', '-')}"
            + ("  [b]PAUSED[/b]" if self._paused else "")
            + f"  snapshot age {now - c.get('arrived', now):.2f} s"
        )
        ecu = view.nodes.get("ecu", {}).get("node")
        if ecu:
            lines.append(
                f"ECU mode {ecu['mode_name']}  fault word 0x{ecu['fault_word']:04X} "
                f"({ecu['active_fault_name']})  safe state "
                + ("[b red]YES[/b red]" if ecu["safe_state"] else "no")
            )
        plant = view.nodes.get("plant", {})
        if plant:
            pn, w = plant.get("node", {}), plant.get("watchdog", {})
            lines.append(
                f"inverter {pn.get('inverter_state_name', '?')}  watchdog "
                + ("[b red]TRIPPED[/b red]" if w.get("tripped") else "ok")
                + f" (trips {w.get('trips', 0)}, rejects {w.get('rejects', 0)}, implausible "
                f"{w.get('implausible', 0)})"
                + (f"  overrides {', '.join(pn['overrides'])}" if pn.get("overrides") else "")
            )
        for node, part in sorted(view.nodes.items()):
            rj = {k: v for k, v in part.get("rejects", {}).items() if v}
            lines.append(
                f"{node} rejects: "
                + (", ".join(f"{k} {v}" for k, v in sorted(rj.items())) if rj else "none")
            )
        lat = c.get("lateness_ms") or {}
        tel = c.get("telemetry") or {}
        lines.append(
            f"lateness p99 {_fmt(lat.get('p99', 0.0))} ms (max {_fmt(lat.get('max', 0.0))}, "
            f"missed {lat.get('missed', 0)})  telemetry dropped {tel.get('dropped', 0)}"
        )
        ctl = c.get("control")
        if ctl:
            lines.append(
                f"control: accepted {ctl['accepted']}, refused {ctl['refused']}, malformed "
                f"{ctl['malformed']}, rate-limited {ctl['rate_limited']}"
            )
        return "\n".join(lines)

    def _update_status(self, now: float) -> None:
        self._status.update(self.status_text(now))

    def _show_reply(self, r: dict[str, Any]) -> None:
        if r.get("ok"):
            text = f"ok: {r.get('text', r.get('cmd'))} at tick {r.get('tick')}"
        else:
            text = f"refused: {r.get('error')}"
        self._last.update(text)

    def _say(self, text: str) -> None:
        self._last.update(text)

    # ------------------------------------------------------------------ actions
    def _send(self, cmd: str, **fields: Any) -> None:
        if self.control is None:
            self._say("no control channel (start with --control ADDRESS or --run)")
            return
        self.control.send(cmd, **fields)
        self._say(f"sent {cmd} {fields or ''}")

    def action_help(self) -> None:
        self.push_screen(HelpScreen())

    def action_fault(self) -> None:
        def chosen(spec: str | None) -> None:
            if spec:
                self._send("inject", fault=spec)

        self.push_screen(FaultScreen(), chosen)

    def action_ask(self, cmd: str) -> None:
        prompts = {
            "set": "set NAME VALUE (e.g. accel_pedal_pct 40)",
            "ramp": "ramp NAME TO OVER_S (e.g. road_grade_pct 8 2)",
            "override": "override NAME VALUE (e.g. vehicle_speed_kmh 120)",
            "release": "release NAME",
        }

        def answered(text: str | None) -> None:
            if text:
                self.command_from_text(cmd, text)

        self.push_screen(AskScreen(prompts[cmd]), answered)

    def command_from_text(self, cmd: str, text: str) -> None:
        """Turn ``NAME VALUE...`` typed in a dialog into a command (numbers parsed, no eval)."""
        parts = text.split()
        want = {"set": 2, "override": 2, "ramp": 3, "release": 1}[cmd]
        if len(parts) != want:
            self._say(f"{cmd}: expected {want} words, got {len(parts)}")
            return
        try:
            nums = [float(p) for p in parts[1:]]
        except ValueError:
            self._say(f"{cmd}: {' '.join(parts[1:])} is not a number")
            return
        name = parts[0]
        if cmd == "release":
            self._send(cmd, name=name)
        elif cmd == "ramp":
            self._send(cmd, name=name, to=nums[0], over_s=nums[1])
        else:
            self._send(cmd, name=name, value=nums[0])

    def action_pause(self) -> None:
        self._send("resume" if self._paused else "pause")

    def action_stop(self) -> None:
        self._send("stop")

    def action_plot(self) -> None:
        tab = self._sig
        if tab.row_count == 0:
            return
        key = tab.coordinate_to_cell_key(tab.cursor_coordinate).row_key.value
        if key:
            self.plot_key = str(key)
            self.plot_data.clear()

    def on_unmount(self) -> None:
        self.receiver.close()
        if self.control is not None:
            self.control.close()
