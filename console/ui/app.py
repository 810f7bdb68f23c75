"""The console: one viser server showing one engine to every connected browser.

Threads:
- the engine thread calls ``_on_snapshot`` / ``_on_event``, which only append references to
  bounded deques (never block a control tick);
- the console thread (``_run``) drains them and updates the shared views: the 3D scene at
  ``SCENE_HZ``, the plots at ``PLOT_HZ``, the banner and each browser's readouts at
  ``PANEL_HZ``, and rebuilds everything device-specific when the device or patient changes;
- viser's callback threads run the widgets' callbacks (``console.ui.panels``), which check
  values and submit commands through ``submit``.

Shared by every browser (server scope): the safety banner, the plots, the scene. Per browser
(client scope): every control, so observers' controls can be locked (``console.ui.control``).
"""

from __future__ import annotations

import contextlib
import html
import logging
import threading
import time
from collections import deque
from typing import Any

import viser

from console.profiles import ProfileStore, SessionRecord
from console.ui.control import ControlArbiter
from console.ui.exercises import grid_speeds
from console.ui.labels import device_label, plain_text, restored_settings_text, screen_name
from console.ui.panels import (
    SUPPORT_LABEL,
    SUPPORT_PARAM,
    ClientPanel,
    NoticeColor,
    session_summary,
    status_line,
)
from console.ui.plots import SAMPLE_PERIOD_S, PlotBoard, charts_for
from console.ui.scene import SceneView
from console.ui.server import ConsoleServer
from console.ui.session import SessionManager, exercise_finished
from sim.engine import CommandResult, Engine, Event, Snapshot
from sim.safety import DEADLINE_REASON

log = logging.getLogger(__name__)

SCENE_HZ = 33.0
"""3D view update rate [Hz] while something moves (each update makes every browser redraw
its WebGL view, in software on machines without a GPU); the snapshot rate is 1 kHz. The view
must get at least 30 updates/s; a schedule aimed exactly at 30 delivers fewer whenever the
console thread stalls for more than a period on a loaded machine (measured: 28-29/s with three
local browsers), so it aims a tenth above."""
PLOT_HZ = 10.0
PANEL_HZ = 5.0
LOOP_HZ = 80.0
"""The console thread's polling rate [Hz]; the update rates above are kept on average by
advancing each schedule by its own period, so polling granularity does not lower them."""
OUTSIDE_CHANGES_FOLLOWED = ("set_mode", "set_params", "select_exercise")
"""Settings whose change from outside the console the operator's controls take over."""


def _advance(due: dict[str, float], key: str, now: float, rate_hz: float) -> bool:
    """True when ``key`` is due at ``now``; then moves its due time on by one period.

    Adding the period to the due time (not to ``now``) keeps the average rate at ``rate_hz``
    whatever the polling jitter; a schedule that fell more than a period behind (a stall)
    restarts from ``now`` instead of bursting to catch up.
    """
    if now < due[key]:
        return False
    period = 1.0 / rate_hz
    due[key] = now + period if now - due[key] > period else due[key] + period
    return True


DEADLINE_HINT = (
    "The controller's own computation for one tick took longer than the deadline (CPU time of "
    "sensing and control; a busy computer slows the simulation down instead, the status line "
    "says so)."
)
"""Added to a deadline trip's banner: the trip is the device's response timeout, and in the
simulation only the controller's computation makes a tick late (sim/engine.py)."""


def banner_html(snapshot: Snapshot | None) -> str:
    """The safety banner: green while ok, red with the reason once anything tripped."""
    if snapshot is None:
        state, color, text = "waiting", "#616161", "Waiting for the engine"
    else:
        safety = snapshot.safety
        if safety.ok:
            state, color = "ok", "#2e7d32"
            text = f"SAFETY OK · {snapshot.run_state}"
            if safety.clamped:
                text += f" · at drive limit: {', '.join(safety.clamped)}"
        elif safety.state == "estop":
            state, color = "estop", "#c62828"
            reason = plain_text(safety.reason or "")
            text = f"STOPPED: EMERGENCY STOP — {reason}. Drives off; Reset to clear."
        else:
            state, color = "tripped", "#c62828"
            reaction = "Drives hold the posture" if safety.category == "hold" else "Drives off"
            text = f"STOPPED: {plain_text(safety.reason or '')}. {reaction}; Reset to clear."
            if (safety.reason or "").startswith(DEADLINE_REASON):
                text += f" {DEADLINE_HINT}"
    return (
        f'<div id="safety-banner" data-state="{state}" style="background:{color};color:white;'
        f'padding:8px 10px;font-weight:700;border-radius:4px">{html.escape(text)}</div>'
    )


class ConsoleApp:
    """The therapist console of one engine.

    Args:
        engine: the engine (its loop is started and stopped by the caller).
        store: patient profiles and sessions.
        sessions: the session manager of ``engine`` (started by the caller).
        host, port: where to serve; port 0 picks a free one.
        station: shown in the title.
    """

    def __init__(
        self,
        engine: Engine,
        store: ProfileStore,
        sessions: SessionManager,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        station: str = "station1",
    ) -> None:
        self.engine = engine
        self.store = store
        self.sessions = sessions
        self.station = station
        self.server = ConsoleServer(
            host=host, port=port, label=f"Rehab console · {station}", verbose=False
        )
        self.arbiter = ControlArbiter()
        self.arbiter.add_listener(self._roles_changed)
        self.panels: dict[int, ClientPanel] = {}
        self._lock = threading.RLock()
        self._samples: deque[Snapshot] = deque(maxlen=4000)
        self._events: deque[tuple[str, Any, bool]] = deque(maxlen=4000)
        self._every = max(1, round(SAMPLE_PERIOD_S / engine.dt_s))
        self.last_estop: tuple[int, int] | None = None
        """(engine.seq just before, just after) the last console emergency stop was submitted."""
        self.banner = self.server.gui.add_html(banner_html(None), order=0.0)
        self._banner_text = ""
        self._panels_due = False  # refresh banner and status at the loop's next turn
        self._plot_panel = self.server.gui.add_panel()
        self._plot_tab = self._plot_panel.add_tab("Live plots", viser.Icon.CHART_LINE)
        self._plot_panel.dock_left()
        self._plot_panel.set_width(420)
        self.board: PlotBoard | None = None
        self.scene_view: SceneView | None = None
        self._device: str | None = None
        self._device_stale = True
        self._scene_stale = True
        self._exercise_finished = False
        """The device reported its exercise finished in the last sample (``_watch_exercise``)."""
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.server.on_client_connect(self._client_connected)
        self.server.on_client_disconnect(self._client_disconnected)
        engine.add_observer(self._on_snapshot)
        engine.add_listener(self._on_event)
        sessions.add_listener(lambda record: self._events.append(("session_closed", record, False)))
        sessions.add_open_listener(lambda sid: self._events.append(("session_opened", sid, False)))

    @property
    def url(self) -> str:
        return f"http://{self.server.get_host()}:{self.server.get_port()}"

    # -- engine side (engine thread) -----------------------------------------------------------
    def _on_snapshot(self, snapshot: Snapshot) -> None:
        if snapshot.seq % self._every == 0:
            self._samples.append(snapshot)

    def _on_event(self, event: Event) -> None:
        self._events.append(("engine", event, threading.current_thread().name == "engine"))

    # -- lifecycle -----------------------------------------------------------------------------
    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="console", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop updating, detach from the engine and free the port."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None
        self.engine.remove_observer(self._on_snapshot)
        self.engine.remove_listener(self._on_event)
        self.server.stop()

    # -- clients and roles ---------------------------------------------------------------------
    def _client_connected(self, client: viser.ClientHandle) -> None:
        self.arbiter.connect(int(client.client_id))
        with self._lock:
            panel = ClientPanel(self, client)
            self.panels[panel.id] = panel
            panel.set_role(self.arbiter.is_operator(panel.id))
        if self.scene_view is not None:
            position, look_at = self.scene_view.camera_pose()
            with contextlib.suppress(Exception):
                client.camera.position = position
                client.camera.look_at = look_at

    def _client_disconnected(self, client: viser.ClientHandle) -> None:
        with self._lock:
            self.panels.pop(int(client.client_id), None)
        self.arbiter.disconnect(int(client.client_id))

    def _roles_changed(self, previous: int | None, new: int | None) -> None:
        with self._lock:
            old_panel = self.panels.get(previous) if previous is not None else None
            new_panel = self.panels.get(new) if new is not None else None
            if old_panel is not None:
                old_panel.set_role(False)
                who = "Another browser" if new is None else f"The browser on {screen_name(new)}"
                old_panel.notify("Control handed over", f"{who} is now the operator.", "yellow")
            if new_panel is not None:
                new_panel.set_role(True)
                if previous is not None:
                    new_panel.notify(
                        "You are the operator",
                        f"This browser ({new_panel.screen}) now controls the device.",
                        "green",
                        4.0,
                    )

    def take_control(self, panel: ClientPanel) -> None:
        self.arbiter.take_control(panel.id)

    # -- commands ------------------------------------------------------------------------------
    def submit(self, panel: ClientPanel, command: dict[str, Any]) -> CommandResult:
        """Submit a command already checked by the panel; only the operator's, but an e-stop."""
        if command.get("op") != "estop" and not self.arbiter.is_operator(panel.id):
            return CommandResult(False, "this browser observes; press 'Take control' first")
        return self.engine.submit(command, source=f"ui:{panel.id}")

    def estop_reason(self, panel: ClientPanel) -> str:
        """Who pressed the emergency stop, as the people at the screens know them: the
        operator or an observer, and the page's screen name (shown in its role line), which
        tells several browsers apart in the banner, the history and the session's log."""
        who = "the operator" if self.arbiter.is_operator(panel.id) else "an observer"
        return f"emergency stop pressed in the console by {who} ({panel.screen})"

    def emergency_stop(self, panel: ClientPanel) -> None:
        before = self.engine.seq
        result = self.engine.submit(
            {"op": "estop", "reason": self.estop_reason(panel)}, source=f"ui:{panel.id}"
        )
        self.last_estop = (before, self.engine.seq)
        # The banner and status say so at the console loop's next turn (the stop is latched
        # already), not at the panels' next 5 Hz refresh.
        self._panels_due = True
        if not result.ok:
            panel.notify("Emergency stop refused", result.error or "", "red")

    def profiles_changed(self) -> None:
        with self._lock:
            panels = list(self.panels.values())
        for panel in panels:
            with contextlib.suppress(Exception):
                panel.refresh_profiles()

    # -- console thread ------------------------------------------------------------------------
    def _run(self) -> None:
        due = {"scene": 0.0, "plot": 0.0, "panel": 0.0}
        while not self._stop.is_set():
            try:
                self._step(time.monotonic(), due)
            except Exception:
                log.exception("console update failed")
            self._stop.wait(1.0 / LOOP_HZ)

    def _step(self, now: float, due: dict[str, float]) -> None:
        self._handle_events()
        snapshot = self.engine.last_snapshot
        if snapshot is None:
            return
        if self._device_stale or snapshot.device != self._device:
            if snapshot.device != self.engine.device.name:
                return  # the first snapshot of the new device is not out yet
            self._rebuild(snapshot, device=True)
        elif self._scene_stale:
            self._rebuild(snapshot, device=False)
        board, scene_view = self.board, self.scene_view
        while self._samples:
            sample = self._samples.popleft()
            if sample.device != self._device:
                continue
            if board is not None:
                board.add_sample(sample.t_s, sample.signals)
            self._watch_exercise(sample)
        # Nobody watching: the scene (1-2 ms of Python per update) and the plots wait. The
        # samples above still fill the window, so a browser that connects sees the last 10 s.
        watched = bool(self.server.get_clients())
        if watched and scene_view is not None and _advance(due, "scene", now, SCENE_HZ):
            scene_view.update(
                snapshot.qpos, snapshot.signals, running=snapshot.run_state == "running"
            )
        if watched and board is not None and _advance(due, "plot", now, PLOT_HZ):
            board.redraw()
        if self._panels_due or _advance(due, "panel", now, PANEL_HZ):
            # Due again next turn while the supervisor has latched a stop that the last
            # snapshot (made before the tick that applies it) does not show yet.
            self._panels_due = (
                self._panels_due and snapshot.safety.ok and not self.engine.supervisor.status.ok
            )
            text = banner_html(snapshot)
            if text != self._banner_text:
                self._banner_text = text
                self.banner.content = text
            status = status_line(
                snapshot,
                self.engine.patient,
                self.sessions.open_session_id,
                self.engine.real_time_factor,
            )
            with self._lock:
                panels = list(self.panels.values())
            for panel in panels:
                with contextlib.suppress(Exception):
                    panel.refresh(snapshot, status)

    def _watch_exercise(self, sample: Snapshot) -> None:
        """Tell every browser once when the running device reports its exercise finished.

        The run goes on (nothing moves, the drives hold the last posture) until Stop, so
        without the notice a finished exercise looks like a stalled one.
        """
        finished = exercise_finished(sample.signals)
        if finished and not self._exercise_finished and sample.run_state == "running":
            self._notify_all(
                "Exercise finished",
                "The exercise is over; the device holds its last posture. "
                "Press Stop to end and store the session.",
                "blue",
                15.0,
            )
        self._exercise_finished = finished

    def _rebuild(self, snapshot: Snapshot, device: bool) -> None:
        """New scene (model may have changed); with ``device`` also new plots and panels."""
        self._scene_stale = False
        self.server.scene.reset()
        self.scene_view = SceneView(
            self.server, self.engine.device.model_xml, snapshot.device, list(snapshot.signals)
        )
        position, look_at = self.scene_view.camera_pose()
        self.server.initial_camera.position = position
        self.server.initial_camera.look_at = look_at
        if not device:
            return
        first = self._device is None
        self._device_stale = False
        self._device = snapshot.device
        if self.board is not None:
            self.board.remove()
        with self._plot_tab:
            self.board = PlotBoard(
                self.server.gui, charts_for(snapshot.device, list(snapshot.signals))
            )
        self._samples.clear()
        with self._lock:
            panels = list(self.panels.values())
        for panel in panels:
            with contextlib.suppress(Exception):
                if not first:
                    panel.build_device()
                with contextlib.suppress(Exception):
                    panel.client.camera.position = position
                    panel.client.camera.look_at = look_at

    def _handle_events(self) -> None:
        while self._events:
            kind, item, from_engine_thread = self._events.popleft()
            if kind == "session_closed":
                self._session_closed(item)
            elif kind == "session_opened":
                self._notify_all(
                    "Session started", f"Session #{item} is being recorded.", "blue", 4.0
                )
            elif kind == "engine":
                self._engine_event(item, from_engine_thread)

    def _engine_event(self, event: Event, from_engine_thread: bool) -> None:
        if event.kind == "device_changed":
            self._device_stale = True
            restored = event.data.get("restored")
            if isinstance(restored, dict):
                device = self.engine.device
                units = {n: spec.unit for n, spec in device.params.specs.items()}
                name = str(event.data.get("device"))
                text = restored_settings_text(
                    restored, units, {SUPPORT_PARAM: SUPPORT_LABEL}, name, grid_speeds(device)
                )
                self._notify_all(
                    "Settings as you left them",
                    f"{device_label(name)} is back as you left it: {text}.",
                    "blue",
                    10.0,
                )
        elif event.kind == "patient_changed":
            self._scene_stale = True
            who = (event.data.get("patient") or {}).get("pseudonym") or "the default profile"
            with self._lock:
                panels = list(self.panels.values())
            for panel in panels:
                with contextlib.suppress(Exception):
                    panel.refresh_patient()
                    panel.show_history_of_patient()
            reason = event.data.get("reason")
            if reason:
                self._notify_all(
                    "Patient not carried over",
                    f"This device cannot take the patient profile: {plain_text(str(reason))}.",
                    "yellow",
                    10.0,
                )
            else:
                self._notify_all(
                    "Patient applied",
                    f"The patient profile on the device is now {who}.",
                    "green",
                    4.0,
                )
        elif event.kind == "safety_trip":
            self._panels_due = True
            title = "EMERGENCY STOP" if event.data.get("state") == "estop" else "Safety trip"
            reaction = (
                "Drives hold the posture"
                if event.data.get("category") == "hold" and event.data.get("state") != "estop"
                else "Drives off"
            )
            reason = plain_text(str(event.data.get("reason")))
            self._notify_all(title, f"{reason}. {reaction}; Reset to clear.", "red", 10.0)
        elif event.kind == "command_accepted" and from_engine_thread:
            self._follow_outside_change(event)
        elif event.kind == "command_rejected" and from_engine_thread:
            # Refused when applied (the state changed since it was queued): tell its sender.
            source = str(event.data.get("source", ""))
            if source.startswith("ui:"):
                sender = self.panels.get(int(source[3:]))
                if sender is not None:
                    sender.notify("Refused", str(event.data.get("reason")))

    def _follow_outside_change(self, event: Event) -> None:
        """The operator's controls take a setting changed from outside this console (a bus
        client), and the operator is told; observers' controls follow the engine anyway.

        The operator's widgets otherwise kept the values they had: a Mode still reading IF
        after a bus client set DF, a support box reading 30 with 90 % in force, which the
        operator could send again without knowing.
        """
        op = str(event.data.get("op"))
        if op not in OUTSIDE_CHANGES_FOLLOWED:
            return
        operator = self.arbiter.operator
        source = str(event.data.get("source", ""))
        if operator is None or source == f"ui:{operator}":
            return
        panel = self.panels.get(operator)
        if panel is not None:
            args = event.data.get("args")
            panel.follow_outside_change(op, args if isinstance(args, dict) else {}, source)

    def _session_closed(self, record: SessionRecord) -> None:
        self._notify_all("Session stored", session_summary(record), "green", 10.0)
        with self._lock:
            panels = list(self.panels.values())
        for panel in panels:
            with contextlib.suppress(Exception):
                # The session may have stored its patient's profile (one set over the bus):
                # the lists then offer it, and the history shows that patient's sessions.
                panel.refresh_profiles(keep_metric=True)
                panel.show_history_of_patient()

    def _notify_all(self, title: str, body: str, color: NoticeColor, seconds: float) -> None:
        with self._lock:
            panels = list(self.panels.values())
        for panel in panels:
            panel.notify(title, body, color, seconds)
