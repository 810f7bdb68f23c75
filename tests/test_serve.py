"""Tests of ``rehab serve`` and the console's parts that need no browser.

A small fake device (one hinge, constant signals) keeps these tests independent of the
real devices' physics; the browser tests (tests/test_ui_browser.py) use the real Myoshirt.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import types
import weakref
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any, ClassVar, cast

import msgspec
import numpy as np
import pytest
import viser
import websockets
from viser.infra import ClientId
from viser.infra._async_message_buffer import AsyncMessageBuffer
from websockets.typing import Subprotocol

from console.cli import build_parser
from console.profiles import ProfileStore, SessionRecord
from console.serve import (
    ENGINE_RT_PRIORITY,
    SERVICE_RT_PRIORITY,
    Services,
    _is_loopback,
    device_factory,
    start_services,
)
from console.ui import panels
from console.ui.app import SCENE_HZ, ConsoleApp, _advance, banner_html
from console.ui.control import ControlArbiter
from console.ui.exercises import GridEditor, SegmentEditor, SineEditor
from console.ui.inputs import InputError, format_number, parse_number
from console.ui.labels import (
    metric_label,
    param_label,
    restored_settings_text,
    shown_unit,
    with_unit,
)
from console.ui.metrics import (
    RepetitionCounter,
    metric_specs,
    needed_signals,
    reference_pairs,
    session_metrics,
)
from console.ui.panels import (
    ClientPanel,
    element_id,
    history_table,
    slider_step,
    status_line,
)
from console.ui.plots import RollingWindow, charts_for
from console.ui.server import ConsoleServer
from console.ui.session import SessionManager
from protocols.recording import read_messages
from sim.devices import available_devices, make_device
from sim.devices.base import Device, DeviceError
from sim.engine import Engine, RunState, Snapshot
from sim.params import ParamSpec, ParamTable
from sim.patient import PATIENT_RANGES, PatientError, PatientProfile
from sim.safety import (
    ActuatorCommand,
    SafetyLimits,
    SafetyReading,
    SafetyStatus,
    SafetySupervisor,
)
from tests.bus_support import secure_config
from tests.support import free_port

ROOT = Path(__file__).resolve().parents[1]
VISER_SUBPROTOCOL = Subprotocol(f"viser-v{viser.__version__}")
"""What viser's browser client offers when it opens the websocket."""

FAKE_XML = """<mujoco><worldbody><body name="link" pos="0 0 1">
<joint name="hinge" type="hinge" axis="0 1 0"/>
<geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03"/></body></worldbody></mujoco>"""


class FakeDevice(Device):
    """One hinge; measured angle = reference + 0.1 rad, measured force = reference + 2 N."""

    name: ClassVar[str] = "myoshirt"  # a name the command schema knows
    modes: ClassVar[tuple[str, ...]] = ("passive", "active")

    def __init__(self) -> None:
        super().__init__()
        self.actuator_names = ("motor",)
        self.params = ParamTable([ParamSpec("gain", 1.0, 0.0, 2.0, "-", "a gain")])
        self.limits = SafetyLimits(effort_limits=(10.0,), velocity_limits=(1.0,))
        self.reset(0)

    def validate_exercise(self, exercise: Mapping[str, Any]) -> None:
        if exercise.get("kind") != "hold":
            raise DeviceError("exercise.kind must be 'hold'")

    def select_exercise(self, exercise: Mapping[str, Any]) -> None:
        self.validate_exercise(exercise)

    def validate_patient(self, patient: Mapping[str, Any]) -> None:
        PatientProfile.from_mapping(patient)

    def set_patient(self, patient: Mapping[str, Any]) -> None:
        self.validate_patient(patient)

    def reset(self, seed: int) -> None:
        self.t = 0.0
        self.effort = 0.0

    def sense(self, t_s: float) -> None:
        self.t = t_s

    def drive_wearer(self, t_s: float) -> None:
        pass

    def control(self, t_s: float, running: bool) -> ActuatorCommand:
        return ActuatorCommand((1.0,), ("effort",), enabled=running)

    def safety_readings(self) -> tuple[SafetyReading, ...]:
        return ()

    def actuate(self, command: ActuatorCommand) -> None:
        self.effort = command.values[0] if command.enabled else 0.0

    def advance(self) -> None:
        pass

    def applied_efforts(self) -> tuple[float, ...]:
        return (self.effort,)

    def signals(self) -> dict[str, float]:
        ref = math.sin(self.t)
        return {
            "hinge_ref_rad": ref,
            "hinge_meas_rad": ref + 0.1,
            "force_ref_n": 10.0,
            "force_meas_n": 12.0,
        }

    def qpos(self) -> np.ndarray:
        return np.array([math.sin(self.t)])

    @property
    def model_xml(self) -> str:
        return FAKE_XML


CAMERA_MESSAGE = {
    "type": "ViewerCameraMessage",
    "wxyz": (1.0, 0.0, 0.0, 0.0),
    "position": (1.0, -1.0, 1.0),
    "fov": 1.0,
    "near": 0.01,
    "far": 100.0,
    "image_height": 600,
    "image_width": 800,
    "look_at": (0.0, 0.0, 1.0),
    "up_direction": (0.0, 0.0, 1.0),
}
"""A viewer counts as connected once it reports its camera, as a browser does when the page
has loaded."""


def _port_is_free(port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
        return True


# -- command line ----------------------------------------------------------------------------


def test_serve_is_registered_with_loopback_defaults():
    args = build_parser().parse_args(["serve"])
    assert args.command == "serve"
    assert (args.device, args.host, args.port, args.state_rate) == (
        "myoshirt",
        "127.0.0.1",
        8080,
        200.0,
    )
    assert args.no_ui is False and args.bus_commands is False and args.zenoh_config is None
    assert callable(args.handler)


def test_serve_flags_parse():
    args = build_parser().parse_args(
        [
            "serve",
            "--device",
            "raupex",
            "--port",
            "0",
            "--station",
            "lab2",
            "--no-ui",
            "--bus-commands",
            "--state-rate",
            "50",
            "--data-dir",
            "/tmp/x",
            "--zenoh-config",
            "z.json5",
        ]
    )
    assert (
        args.device,
        args.port,
        args.station,
        args.no_ui,
        args.bus_commands,
        args.state_rate,
    ) == (
        "raupex",
        0,
        "lab2",
        True,
        True,
        50.0,
    )
    assert args.data_dir == Path("/tmp/x") and args.zenoh_config == Path("z.json5")


@pytest.mark.parametrize(
    "argv",
    [["--state-rate", "abc"], ["--state-rate", "0"], ["--port", "70000"], ["--device", "robot"]],
)
def test_serve_refuses_bad_flags(argv, capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["serve", *argv])


# -- share URL -------------------------------------------------------------------------------


def test_share_request_from_a_client_opens_no_tunnel(monkeypatch):
    opened = []

    class NoTunnel:
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            opened.append(args)
            raise AssertionError("a share tunnel was opened")

    monkeypatch.setattr("viser._viser.ViserTunnel", NoTunnel)
    server = ConsoleServer(host="127.0.0.1", port=0, verbose=False)
    try:
        port = server.get_port()

        async def request_share() -> None:
            uri = f"ws://127.0.0.1:{port}"
            async with websockets.connect(uri, subprotocols=[VISER_SUBPROTOCOL]) as ws:
                await ws.send(msgspec.msgpack.encode({"type": "ShareUrlRequest"}))
                for _ in range(200):
                    if server.share_requests_refused:
                        break
                    await asyncio.sleep(0.01)

        asyncio.run(request_share())
        assert server.share_requests_refused == 1
        assert server.request_share_url() is None
        assert server.share_requests_refused == 2
        assert opened == []
        assert server._share_tunnel is None
    finally:
        server.stop()


# -- pure helpers ----------------------------------------------------------------------------


def test_parse_number_accepts_numbers_and_refuses_garbage():
    assert parse_number("1,75", "height", 1.0, 2.0) == 1.75
    assert parse_number(" 80 ", "weight", 30, 200) == 80.0
    for bad in ("abc", "", "nan", "inf", "1e400", True, None, "1" * 40):
        with pytest.raises(InputError):
            parse_number(bad, "weight", 30, 200)
    with pytest.raises(InputError, match=r"weight must be within 30\.\.200 kg, got 250"):
        parse_number("250", "weight", 30, 200, "kg")
    assert format_number(0.5000) == "0.5" and format_number(-0.0) == "0"


@pytest.mark.parametrize(
    ("name", "unit", "label"),
    [
        ("k_shoulder_nm_rad", "N m/rad", "K shoulder [N m/rad]"),
        ("d_elbow_nm_s_rad", "N m s/rad", "D elbow [N m s/rad]"),
        ("j_shoulder_kgm2", "kg m^2", "J shoulder [kg m^2]"),
        ("tracking_error_limit_deg", "deg", "Tracking error limit [deg]"),
        ("joint_speed_limit_deg_s", "deg/s", "Joint speed limit [deg/s]"),
        ("df_kp", "N/N", "DF Kp [N/N]"),
        ("if_ks", "-", "IF Ks"),  # dimensionless: no "[-]" or "[1]" after it
        ("force_kp", "1", "Force Kp"),
        ("kd_ns_m", "N s/m", "Kd [N s/m]"),
        ("force_kd_s", "s", "Force Kd [s]"),
        ("support_pct", "%", "Support [%]"),
        ("n", "N", "N [N]"),  # a name that is all unit keeps it
    ],
)
def test_parameters_are_labelled_in_words_with_their_unit(name: str, unit: str, label: str):
    """The sliders say what a therapist reads, not the command key: the unit suffix of the
    declared name becomes the unit in brackets."""
    assert param_label(name, unit) == label


def test_every_shipped_parameter_gets_a_label_without_its_unit_suffix():
    for device_name in available_devices():
        for spec in make_device(device_name).params.specs.values():
            label = param_label(spec.name, spec.unit)
            assert "_" not in label, (spec.name, label)
            if shown_unit(spec.unit):
                assert label.endswith(f" [{spec.unit}]"), (spec.name, label)
            else:
                assert "[" not in label, (spec.name, label)


def test_a_dimensionless_value_is_shown_without_a_unit():
    assert with_unit("0.5", "1") == "0.5" and with_unit("4.3", "-") == "4.3"
    assert with_unit("30", "N m/rad") == "30 N m/rad"


@pytest.mark.parametrize(
    ("name", "label"),
    [
        ("force_rmse_n", "Force RMSE [N]"),
        ("theta_rmse_deg", "θ RMSE [deg]"),
        ("pos_sparc", "Position SPARC"),
        ("ae_shoulder", "AE shoulder"),
        ("if_elbow_n2_rad2", "IF elbow [N²/rad²]"),
        ("shoulder_tracking_rmse_deg", "Shoulder tracking RMSE [deg]"),
        ("tension_shoulder_1_rmse_n", "Tension shoulder 1 RMSE [N]"),
        ("q1_rmse_deg", "Shoulder flexion/extension (q1) RMSE [deg]"),
        ("repetitions", "Repetitions"),
    ],
)
def test_session_metrics_are_labelled_in_words_with_their_unit(name: str, label: str):
    assert metric_label(name) == label


def test_every_metric_a_session_can_get_has_a_label_without_underscores():
    names = {"repetitions"}
    for device_name in available_devices():
        snapshot = Engine(make_device(device_name), seed=0).tick()
        names |= {spec.name for spec in metric_specs(device_name, list(snapshot.signals))}
    assert len(names) > 10
    for name in names:
        assert "_" not in metric_label(name), name


def test_the_settings_a_device_takes_back_are_listed_in_words():
    restored = {
        "mode": "passive",
        "params": {"k_shoulder_nm_rad": 35.0, "d_elbow_nm_s_rad": 0.5},
        "exercise": {"kind": "Ex", "name": "Ex_53", "complexity": 5, "speed": 3},
    }
    units = {"k_shoulder_nm_rad": "N m/rad", "d_elbow_nm_s_rad": "N m s/rad"}
    assert restored_settings_text(restored, units, device="raupex") == (
        "mode passive (the patient leads); exercise Ex_53 (complexity 5, fast, 270 deg/s); "
        "K shoulder [N m/rad] 35; D elbow [N m s/rad] 0.5"
    )
    assert restored_settings_text({"exercise": {"segment": "q2"}}, {}) == (
        "exercise shoulder adduction/abduction (q2)"
    )
    # A slider with a label of its own is named as it is on screen.
    support = {"params": {"support_pct": 55.5}}
    assert restored_settings_text(
        support, {"support_pct": "%"}, {"support_pct": "Support [% of arm weight]"}
    ) == ("Support [% of arm weight] 55.5")


def test_history_and_the_session_notice_show_metric_labels_not_keys():
    record = SessionRecord(
        id=3,
        patient_id=1,
        device="myoshirt",
        mode="IF",
        station="bench",
        exercise={},
        started_s=0.0,
        stopped_s=10.0,
        duration_s=9.5,
        metrics={"force_rmse_n": 2.04, "repetitions": 4.0},
        end_reason="stop",
    )
    table = history_table([record])
    assert "- Force RMSE [N]: 2.04\n    - Repetitions: 4" in table and "force_rmse_n" not in table
    assert "· 10 s running" in table  # 9.5 s rounded
    assert "Force RMSE [N] = 2.04, Repetitions = 4" in panels.session_summary(record)


def test_arbiter_hands_control_on_and_never_leaves_it_empty_while_someone_is_connected():
    changes = []
    arbiter = ControlArbiter()
    arbiter.add_listener(lambda old, new: changes.append((old, new)))
    assert arbiter.connect(1) is True
    assert arbiter.connect(2) is False
    assert arbiter.connect(3) is False
    assert arbiter.take_control(3) == 1
    assert arbiter.is_operator(3) and not arbiter.is_operator(1)
    arbiter.disconnect(3)  # the operator's tab closes
    assert arbiter.operator == 1  # longest connected remaining
    arbiter.disconnect(1)
    arbiter.disconnect(2)
    assert arbiter.operator is None
    assert arbiter.connect(4) is True
    assert changes == [(None, 1), (1, 3), (3, 1), (1, 2), (2, None), (None, 4)]
    with pytest.raises(ValueError, match="not connected"):
        arbiter.take_control(99)


def test_charts_are_chosen_from_signal_names():
    myo = charts_for(
        "myoshirt", ["force_ref_n", "force_meas_n", "theta_ref_rad", "theta_meas_rad", "x_n"]
    )
    assert [c.signals for c in myo] == [
        ("force_ref_n", "force_meas_n"),
        ("theta_ref_rad", "theta_meas_rad"),
    ]
    assert myo[1].scale == pytest.approx(180 / math.pi)
    # Legends in words; the title carries the quantity and unit.
    assert myo[0].labels == ("reference", "measured")
    raupex = charts_for("raupex", ["setpoint_shoulder_rad", "interaction_upper_n"])
    assert [c.labels for c in raupex] == [("shoulder set point",), ("upper-arm cuff",)]
    cable = charts_for("cable4", ["q2_ref_rad", "q2_rad", "tension_elbow_flexor_n"])
    assert [c.labels for c in cable] == [("q2 reference", "q2"), ("elbow flexor",)]
    names = [f"tension_{i}_n" for i in range(1, 7)] + [
        "shoulder_rad",
        "elbow_torque_nm",
        "rate_rad_s",
    ]
    generic = charts_for("some_new_device", names)
    assert [c.title for c in generic] == ["Joint angles [deg]", "Forces [N]", "Torques [N m]"]
    assert generic[1].signals == tuple(f"tension_{i}_n" for i in range(1, 7))
    assert "rate_rad_s" not in [s for c in generic for s in c.signals]


def test_rolling_window_keeps_the_newest_samples_in_order():
    window = RollingWindow(["a"], capacity=3)
    for i in range(5):
        window.append(float(i), {"a": 10.0 * i})
    t, a = window.arrays()
    assert t.tolist() == [2.0, 3.0, 4.0] and a.tolist() == [20.0, 30.0, 40.0]
    window.append(5.0, {})
    assert math.isnan(window.arrays()[1][-1])


def test_session_metrics_pair_references_with_measurements():
    assert reference_pairs(["f_ref_n", "f_meas_n", "f_n", "q_ref_rad", "q_rad"]) == [
        ("f", "_n", "f_ref_n", "f_meas_n"),
        ("q", "_rad", "q_ref_rad", "q_rad"),
    ]
    t = np.linspace(0, 1, 101)
    samples = {
        "force_ref_n": np.full(101, 10.0),
        "force_meas_n": np.full(101, 13.0),
        "theta_ref_rad": t,
        "theta_meas_rad": t + math.radians(2.0),
    }
    metrics = session_metrics(metric_specs("myoshirt", list(samples)), samples)
    rmses = {k: v for k, v in metrics.items() if "rmse" in k}
    assert rmses == pytest.approx({"force_rmse_n": 3.0, "theta_rmse_deg": 2.0})


def test_myoshirt_sessions_rate_a_jerky_movement_less_smooth():
    """SPARC in the session summary: a tremor on the same elevation lowers it (more negative)."""
    t = np.arange(0, 20, 1 / 200)
    smooth = np.radians(50 + 40 * np.sin(2 * np.pi * 0.25 * t))
    jerky = smooth + np.radians(1.5) * np.sin(2 * np.pi * 6.0 * t)
    force = 50 + 20 * np.sin(2 * np.pi * 0.25 * t)

    def summary(theta: np.ndarray) -> dict[str, float]:
        samples = {
            "theta_ref_rad": smooth,
            "theta_meas_rad": theta,
            "force_ref_n": force,
            "force_meas_n": force,
        }
        return session_metrics(metric_specs("myoshirt", list(samples)), samples)

    calm, shaky = summary(smooth), summary(jerky)
    assert calm["pos_sparc"] < 0 and calm["force_sparc"] < 0
    assert shaky["pos_sparc"] < calm["pos_sparc"] - 1.0
    assert shaky["force_sparc"] == pytest.approx(calm["force_sparc"])


def test_raupex_sessions_get_ae_and_if_of_eq7():
    theta_o = np.full(100, 0.5)
    samples = {
        "theta_wearer_shoulder_rad": theta_o,
        "theta_robot_shoulder_rad": theta_o - 0.05,  # e = 0.05 rad: AE = 0.05^2 / 0.5^2 = 0.01
        "interaction_upper_n": np.full(100, 2.0),  # IF = 2^2 / 0.5^2 = 16 N^2/rad^2
    }
    metrics = session_metrics(metric_specs("raupex", list(samples)), samples)
    assert metrics == pytest.approx({"ae_shoulder": 0.01, "if_shoulder_n2_rad2": 16.0})


def _snapshot(
    run_state: RunState,
    safety: SafetyStatus | None = None,
    signals: Mapping[str, float] | None = None,
    device: str = "fake",
    mode: str = "passive",
    t_s: float = 0.0,
) -> Snapshot:
    """A real snapshot with the fields given; the rest neutral (no tick, drive or parameter)."""
    return Snapshot(
        seq=0,
        t_s=t_s,
        wall_ns=0,
        device=device,
        mode=mode,
        controller="fake",
        run_state=run_state,
        safety=SafetyStatus() if safety is None else safety,
        actuators={},
        signals={} if signals is None else signals,
        params={},
        qpos=np.zeros(0),
    )


def test_banner_says_ok_or_stopped_with_the_reason():
    assert 'data-state="waiting"' in banner_html(None)
    snap = _snapshot(run_state="running", safety=SafetyStatus())
    assert "SAFETY OK · running" in banner_html(snap)
    snap = _snapshot(
        run_state="paused", safety=SafetyStatus("estop", "pressed <here>", "torque_off")
    )
    text = banner_html(snap)
    assert 'data-state="estop"' in text and "STOPPED" in text and "pressed &lt;here&gt;" in text
    snap = _snapshot(
        run_state="paused", safety=SafetyStatus("tripped", "tendon force 310 N", "torque_off")
    )
    assert "STOPPED: tendon force 310 N" in banner_html(snap)
    assert "Drives off" in banner_html(snap)
    # A hold trip (RAUPEX) keeps the arm supported: the banner must not say the drives are off.
    snap = _snapshot(
        run_state="paused", safety=SafetyStatus("tripped", "shoulder flexion 132.6 deg", "hold")
    )
    text = banner_html(snap)
    assert "Drives hold the posture" in text and "Drives off" not in text
    assert "took longer than the deadline" not in text
    # A deadline trip is the controller's own computation (a busy host only slows the loop):
    # the banner says so.
    supervisor = SafetySupervisor(("a",), SafetyLimits((1.0,), (1.0,), deadline_s=0.005))
    _, late = supervisor.filter(ActuatorCommand((0.0,), ("effort",)), (), 0.0074, None)
    text = banner_html(_snapshot(run_state="paused", safety=late))
    assert "STOPPED: control tick 7.4 ms late (deadline 5.0 ms)" in text
    assert "own computation for one tick took longer than the deadline" in text


def test_slider_steps_are_round_and_fine():
    assert slider_step(ParamSpec("a", 1, 0, 100, "%", "")) == 0.5
    assert slider_step(ParamSpec("b", 1, 0, 5, "-", "")) == 0.05
    assert slider_step(ParamSpec("c", 1, 0, 445, "N", "")) == 5.0


def test_grid_labels_map_to_exercises():
    assert GridEditor.exercise_of("Ex_32") == {"kind": "Ex", "complexity": 3, "speed": 2}


def test_segment_editor_offers_only_what_the_exoskeleton_plays():
    """Every segment button the therapist sees plays; the refused q3 is listed with its reason."""
    device = make_device("cable4")

    def refusal(exercise: dict[str, Any]) -> str | None:
        try:
            device.validate_exercise(exercise)
        except DeviceError as exc:
            return str(exc)
        return None

    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        editor = SegmentEditor(server.gui, {}, lambda _e: None, lambda *_a: None, refusal)
        assert editor.offered == ("q1", "q2", "q4")
        assert list(editor.buttons) == ["q1", "q2", "q4", "all"]
        for label in editor.buttons:
            assert refusal(editor.exercise_of(label)) is None, label
        assert editor.exercise_of("all")["segments"] == ["q1", "q2", "q4"]
        assert editor.withheld is not None
        text = editor.withheld.content
        # Said as a therapist reads it: which joint, its range and when the movement would
        # leave it; no sample index, no table of the paper.
        assert "Shoulder lateral/medial rotation (q3)" in text and "range of motion" in text
        assert "0..45 deg" in text and "5.0 s in" in text
        assert "sample" not in text and "Table II" not in text
    finally:
        server.stop()


def test_history_table_lists_metrics():
    assert "No finished sessions" in history_table([])


# -- sessions (fake device, engine ticked by hand) -------------------------------------------


def test_a_session_a_killed_server_left_open_is_closed_at_the_next_start(tmp_path):
    """After kill -9 the session's row stays open; the station's next start closes it, ended
    when its recording was last written, and leaves another station's open session alone."""
    store = ProfileStore(tmp_path)
    recording = tmp_path / "killed.mcap"
    recording.write_bytes(b"\x89MCAP0\r\n")
    os.utime(recording, (1_000_050.0, 1_000_050.0))
    common: dict[str, Any] = {
        "patient_id": None,
        "device": "fake",
        "mode": "passive",
        "exercise": {},
    }
    killed = store.open_session(
        **common, station="bench", mcap_path=str(recording), started_s=1_000_000.0
    )
    elsewhere = store.open_session(**common, station="lab", mcap_path=None)
    sessions = SessionManager(Engine(FakeDevice()), store, tmp_path, "bench")
    sessions.start()
    try:
        record = store.session(killed)
        assert record.stopped_s == pytest.approx(1_000_050.0)
        assert record.end_reason is not None and "killed or crashed" in record.end_reason
        assert record.duration_s is None, "how long it ran is not known"
        assert store.session(elsewhere).stopped_s is None
        assert "killed or crashed" in history_table(store.sessions())
    finally:
        sessions.close()
        store.close()


def test_session_is_stored_with_metrics_and_a_readable_recording(tmp_path):
    engine = Engine(FakeDevice())
    store = ProfileStore(tmp_path)
    sessions = SessionManager(engine, store, tmp_path, "bench")
    sessions.start()
    try:
        assert engine.submit({"op": "set_patient", "patient": {"pseudonym": "p-7"}}).ok
        engine.tick()
        assert engine.submit({"op": "start"}).ok
        for _ in range(1000):
            engine.tick()
        assert engine.submit({"op": "stop"}).ok
        engine.tick()
        assert sessions.flush()
        record = sessions.last_closed
        assert record is not None
        assert record.end_reason == "stop"
        assert record.duration_s == pytest.approx(1.0, abs=0.01)
        assert record.metrics["force_rmse_n"] == pytest.approx(2.0)
        assert record.metrics["hinge_rmse_deg"] == pytest.approx(math.degrees(0.1))
        patient = store.find_patient("p-7")
        assert patient is not None
        assert record.patient_id == patient.id
        assert record.mcap_path is not None
        messages = list(read_messages(record.mcap_path))
        states = [m for topic, m in messages if topic == "/state"]
        events = [m["kind"] for topic, m in messages if topic == "/event"]
        assert len(states) == pytest.approx(200, abs=2)  # 200 Hz over 1 s
        assert "session_started" in events and "session_stopped" in events
    finally:
        sessions.close()
        store.close()


@contextlib.contextmanager
def _sessions_of(engine: Engine, tmp_path: Path) -> Iterator[SessionManager]:
    """A running session manager (no recordings) on ``engine``, closed afterwards."""
    store = ProfileStore(tmp_path)
    sessions = SessionManager(engine, store, tmp_path, "bench", record=False)
    sessions.start()
    try:
        yield sessions
    finally:
        sessions.close()
        store.close()


def test_session_summary_counts_the_repetitions_done(tmp_path):
    """A 1 Hz arm movement for 3.5 s, paused, resumed for 1.2 s more: 4 whole periods."""
    engine = Engine(make_device("myoshirt"))
    with _sessions_of(engine, tmp_path) as sessions:
        exercise = {"kind": "sine", "frequency_hz": 1.0, "amplitude_deg": 20.0}
        assert engine.submit({"op": "select_exercise", "exercise": exercise}).ok
        engine.tick()
        assert engine.submit({"op": "start"}).ok
        engine.run(3.5)
        assert engine.submit({"op": "pause"}).ok
        engine.run(0.5)
        assert engine.submit({"op": "start"}).ok  # the Myoshirt's exercise goes on
        engine.run(1.2)
        assert engine.submit({"op": "stop"}).ok
        engine.tick()
        assert sessions.flush()
        record = sessions.last_closed
        assert record is not None and record.end_reason == "stop"
        assert record.metrics["repetitions"] == 4


def test_repetitions_add_up_when_a_start_replays_the_exercise(tmp_path):
    """The cable exoskeleton replays a finished path when Start follows a pause."""
    engine = Engine(make_device("cable4"))
    with _sessions_of(engine, tmp_path) as sessions:
        exercise = {"kind": "cubic", "segment": "q1", "repetitions": 2, "stroke_s": 1.5}
        assert engine.submit({"op": "select_exercise", "exercise": exercise}).ok
        engine.tick()
        counts: list[float] = []
        for _ in range(2):
            assert engine.submit({"op": "start"}).ok
            engine.run(0.1)
            snapshot = engine.tick()
            while not snapshot.signals["exercise_finished"]:
                snapshot = engine.tick()
            engine.run(0.2)
            assert engine.last_snapshot is not None
            counts.append(engine.last_snapshot.signals["repetitions"])
            assert engine.submit({"op": "pause"}).ok
            engine.run(0.2)
        assert engine.submit({"op": "stop"}).ok
        engine.tick()
        assert sessions.flush()
        assert counts == [2.0, 2.0]
        assert sessions.last_closed is not None
        assert sessions.last_closed.metrics["repetitions"] == counts[0] + counts[1]


def test_every_device_counts_repetitions_of_its_exercise():
    for name in available_devices():
        engine = Engine(make_device(name))
        assert engine.tick().signals["repetitions"] == 0.0, name


def test_reset_after_estop_closes_the_session_with_the_trip(tmp_path):
    engine = Engine(FakeDevice())
    store = ProfileStore(tmp_path)
    sessions = SessionManager(engine, store, tmp_path, "bench", record=False)
    sessions.start()
    try:
        engine.submit({"op": "start"})
        for _ in range(50):
            engine.tick()
        engine.submit({"op": "estop", "reason": "pressed"})
        engine.tick()
        engine.submit({"op": "reset", "confirm": True})
        engine.tick()
        assert sessions.flush()
        record = sessions.last_closed
        assert record is not None
        assert record.end_reason == "reset after emergency stop: pressed"
        assert record.mcap_path is None
        assert engine.run_state == "idle"
    finally:
        sessions.close()
        store.close()


# -- services --------------------------------------------------------------------------------


def test_no_ui_runs_engine_and_passes_flags_to_the_bus(tmp_path, monkeypatch):
    made = []

    class FakeBus:
        def __init__(
            self, engine, station, *, zenoh_config=None, state_rate_hz=200.0, commands_enabled=False
        ):
            made.append(self)
            self.args = (station, zenoh_config, state_rate_hz, commands_enabled)
            self.started = self.closed = False

        def start(self) -> None:
            self.started = True

        def close(self) -> None:
            self.closed = True

    module = types.ModuleType("console.bus.station")
    monkeypatch.setattr(module, "BusStation", FakeBus, raising=False)  # a new attribute
    monkeypatch.setitem(sys.modules, "console.bus.station", module)
    monkeypatch.setattr("console.serve.make_device", lambda name: FakeDevice())
    services = start_services(
        data_dir=tmp_path,
        ui=False,
        station="lab",
        zenoh_config=Path("z.json5"),
        bus_commands=True,
        state_rate_hz=50.0,
        realtime=False,
    )
    try:
        assert services.app is None and services.url is None
        time.sleep(0.05)
        assert services.engine.seq > 0
        assert made[0].args == ("lab", "z.json5", 50.0, True) and made[0].started
    finally:
        services.close()
    assert made[0].closed


def test_a_bus_that_cannot_open_is_fatal_only_without_the_console(tmp_path, monkeypatch, caplog):
    """Its endpoint taken (another station on the port): with the console the server runs on
    and warns; with --no-ui the bus is its only interface, and start-up fails saying why."""
    monkeypatch.setattr("console.serve.make_device", lambda name: FakeDevice())
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        config = secure_config(tmp_path, taken.getsockname()[1])
        with pytest.raises(OSError, match=r"Zenoh bus not started: .*only interface"):
            start_services(data_dir=tmp_path, ui=False, zenoh_config=config, realtime=False)
        services: Services = start_services(
            data_dir=tmp_path, port=free_port(), zenoh_config=config, realtime=False
        )
        try:
            assert services.bus is None and services.url is not None
            assert "Zenoh bus not started" in caplog.text
        finally:
            services.close()


def test_a_step_of_shutdown_that_fails_does_not_skip_the_rest(tmp_path, monkeypatch, caplog):
    """Flushing the session's samples failing still leaves the loop stopped, the session and
    its recording closed, the bus closed and the port free, and the log says what failed."""
    closed = []

    class FakeBus:
        def __init__(self, engine, station, **_kwargs):
            pass

        def start(self) -> None:
            pass

        def close(self) -> None:
            closed.append("bus")

    module = types.ModuleType("console.bus.station")
    monkeypatch.setattr(module, "BusStation", FakeBus, raising=False)  # a new attribute
    monkeypatch.setitem(sys.modules, "console.bus.station", module)
    monkeypatch.setattr("console.serve.make_device", lambda name: FakeDevice())
    port = free_port()
    services: Services = start_services(data_dir=tmp_path, port=port, realtime=False)
    assert services.engine.submit({"op": "start"}).ok
    deadline = time.monotonic() + 5.0
    while services.sessions.open_session_id is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert services.sessions.open_session_id is not None

    def fail(**_kwargs: object) -> bool:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(services.sessions, "flush", fail)
    services.close()
    assert "writing the session's last samples failed" in caplog.text
    assert services.engine.loop_thread_id is None
    record = services.sessions.last_closed
    assert record is not None and record.end_reason == "shutdown"
    assert record.mcap_path is not None and list(read_messages(record.mcap_path))
    assert closed == ["bus"] and _port_is_free(port)


def test_a_console_beyond_loopback_is_served_with_a_warning(tmp_path, monkeypatch, caplog):
    """Binding to a network address is allowed (deliberately, --host), but the console has no
    login: the log says so; on loopback it says nothing."""
    monkeypatch.setattr("console.serve.make_device", lambda name: FakeDevice())
    for host, warned in (("127.0.0.1", False), ("0.0.0.0", True)):
        caplog.clear()
        services: Services = start_services(
            data_dir=tmp_path, host=host, port=free_port(), bus=False, realtime=False
        )
        try:
            assert services.url is not None and host in services.url
        finally:
            services.close()
        assert ("no login" in caplog.text) is warned, (host, caplog.text)


@pytest.mark.parametrize(
    ("host", "loopback"),
    [
        ("127.0.0.1", True),
        ("127.0.0.5", True),
        ("::1", True),
        ("localhost", True),
        ("0.0.0.0", False),
        ("::", False),
        ("10.0.0.2", False),
        ("station.lan", False),  # a name may resolve to any interface
    ],
)
def test_only_loopback_addresses_count_as_loopback(host, loopback):
    assert _is_loopback(host) is loopback


def test_console_serves_and_frees_its_port_on_close(tmp_path, monkeypatch):
    monkeypatch.setattr("console.serve.make_device", lambda name: FakeDevice())
    port = free_port()
    services: Services = start_services(data_dir=tmp_path, port=port, bus=False, realtime=False)
    try:
        assert services.url == f"http://127.0.0.1:{port}"
        assert not _port_is_free(port)
    finally:
        services.close()
    assert _port_is_free(port)
    assert services.engine.run_state == "idle"


def test_the_loop_and_the_services_run_at_real_time_priority_where_allowed(tmp_path, monkeypatch):
    """Engine at SCHED_FIFO above the services' SCHED_RR threads; the caller keeps its own.

    The services share the interpreter lock with the engine: one preempted while holding it
    would stall the loop whatever the engine's own priority (docs/console.md, Performance).
    """
    caller = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(SERVICE_RT_PRIORITY))
    except PermissionError:
        pytest.skip("this process may not use real-time priority")
    os.sched_setscheduler(0, *caller)
    monkeypatch.setattr("console.serve.make_device", lambda name: FakeDevice())
    services: Services = start_services(data_dir=tmp_path, port=free_port(), bus=False)
    try:
        engine = services.engine.loop_thread_id
        assert engine is not None
        assert os.sched_getscheduler(engine) == os.SCHED_FIFO
        assert os.sched_getparam(engine).sched_priority == ENGINE_RT_PRIORITY
        threads = {t.name: t.native_id for t in threading.enumerate()}
        for name in ("console", "sessions"):
            native_id = threads[name]
            assert native_id is not None, name
            assert os.sched_getscheduler(native_id) == os.SCHED_RR, name
            assert os.sched_getparam(native_id).sched_priority == SERVICE_RT_PRIORITY
        assert os.sched_getscheduler(0) == caller[0]
        assert os.sched_getparam(0).sched_priority == caller[1].sched_priority
    finally:
        services.close()


def test_services_start_without_the_right_to_real_time_priority(tmp_path, monkeypatch):
    """A user without CAP_SYS_NICE still gets a running console, at normal priority."""

    def refuse(*_args: object) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr("console.serve.os.sched_setscheduler", refuse)
    monkeypatch.setattr("console.serve.make_device", lambda name: FakeDevice())
    services: Services = start_services(data_dir=tmp_path, port=free_port(), bus=False)
    try:
        time.sleep(0.05)
        assert services.engine.seq > 0 and services.url is not None
        engine = services.engine.loop_thread_id
        assert engine is not None and os.sched_getscheduler(engine) == os.SCHED_OTHER
    finally:
        services.close()


def test_a_full_garbage_collection_leaves_what_start_up_built_alone(tmp_path):
    """A full collection holds the interpreter lock, and so the loop, while it walks every
    object it tracks: walking the 140 000 start-up built made a browser joining a running
    session 60-91 ms late, a deadline trip (benchmarks/console_load.py --join-after). Frozen,
    they are not walked; closing gives the process its collector back."""
    services: Services = start_services(data_dir=tmp_path, port=free_port(), bus=False)
    try:
        walked = gc.get_objects()
        assert gc.get_freeze_count() > 10 * len(walked)
        for built in (services.engine, services.engine.device, services.app, services.sessions):
            assert not any(o is built for o in walked), type(built).__name__
    finally:
        services.close()
    assert gc.get_freeze_count() == 0


def test_a_replaced_device_is_freed_although_start_up_is_frozen(tmp_path):
    """Frozen objects are never collected; a device the therapist switches away from must not
    be among what that keeps alive (reference counting frees it, with its model)."""
    services: Services = start_services(data_dir=tmp_path, port=free_port(), bus=False)
    try:
        first = weakref.ref(services.engine.device)
        assert services.engine.submit({"op": "select_device", "device": "raupex"}).ok
        deadline = time.monotonic() + 10.0
        while services.app._device != "raupex" and time.monotonic() < deadline:
            time.sleep(0.02)  # the console rebuilds its scene and plots for the new device
        assert services.app._device == "raupex"
        gc.collect()
        assert first() is None
    finally:
        services.close()


def test_view_is_drawn_only_while_a_browser_watches(tmp_path):
    """No CPU on the 3D view for nobody; a browser that connects gets it updated."""
    port = free_port()
    services: Services = start_services(data_dir=tmp_path, port=port, bus=False)
    try:
        assert services.engine.submit({"op": "start"}).ok
        time.sleep(1.0)
        view = services.app.scene_view
        assert view is not None and view.frames == 0

        async def watch(updates: int, timeout_s: float = 30.0) -> int:
            """Connect as a viewer and read until the view has been updated ``updates`` times."""
            uri = f"ws://127.0.0.1:{port}"
            async with websockets.connect(uri, subprotocols=[VISER_SUBPROTOCOL]) as ws:
                await ws.send(msgspec.msgpack.encode(CAMERA_MESSAGE))
                start = services.app.scene_view.frames
                end = time.monotonic() + timeout_s
                # Read what the server sends, as a browser does, until the view has moved.
                while services.app.scene_view.frames - start < updates:
                    if time.monotonic() > end:
                        break
                    with contextlib.suppress(TimeoutError):
                        await asyncio.wait_for(ws.recv(), 0.05)
                return services.app.scene_view.frames - start

        assert asyncio.run(watch(10)) >= 10  # the Myoshirt's arm moves, the view follows
        wait_until = time.monotonic() + 30.0
        while services.app.server.get_clients() and time.monotonic() < wait_until:
            time.sleep(0.05)  # the server notices the viewer has gone
        assert not services.app.server.get_clients()
        time.sleep(0.2)  # an update already under way when the viewer left
        idle = services.app.scene_view.frames
        time.sleep(1.0)
        assert services.app.scene_view.frames == idle
    finally:
        services.close()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_rehab_serve_stops_cleanly_on_a_signal(tmp_path, sig):
    port = free_port()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "console.cli",
            "serve",
            "--port",
            str(port),
            "--data-dir",
            str(tmp_path),
        ],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        lines = []
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)
            if line.startswith("console: "):
                break
        assert f"console: http://127.0.0.1:{port}\n" in lines, "".join(lines)
        proc.send_signal(sig)
        rest, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, "".join(lines) + rest
    assert "stopping..." in rest
    assert _port_is_free(port)


def test_rehab_serve_stops_cleanly_when_its_reader_has_gone(tmp_path):
    """``rehab serve | head -1``: once the pipe is closed, a signal still stops it cleanly.

    Printing "stopping..." into the closed pipe raised BrokenPipeError, which skipped the
    shutdown: the process hung with the loop running and the port taken.
    """
    port = free_port()
    argv = [sys.executable, "-m", "console.cli", "serve", "--port", str(port)]
    proc = subprocess.Popen(
        [*argv, "--data-dir", str(tmp_path)],
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None and proc.stderr is not None
        for line in proc.stdout:
            if line.startswith("console: "):
                break
        proc.stdout.close()  # as head does after its line
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
        errors = proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, errors
    assert "Traceback" not in errors and "BrokenPipeError" not in errors, errors
    assert _port_is_free(port)


def test_scene_schedule_keeps_its_rate_under_polling_jitter() -> None:
    """A therapist's 3D view gets the nominal update rate, not the rate rounded down to polls."""
    rng = np.random.default_rng(3)
    due = {"scene": 0.0}
    now, updates = 100.0, 0
    while now < 160.0:  # one minute of an 80 Hz poll with up to 5 ms of jitter
        updates += _advance(due, "scene", now, SCENE_HZ)
        now += 1 / 80 + rng.uniform(0.0, 0.005)
    assert updates / 60.0 == pytest.approx(SCENE_HZ, rel=0.01)


def test_scene_schedule_skips_a_stall_instead_of_bursting() -> None:
    due = {"scene": 0.0}
    assert _advance(due, "scene", 10.0, SCENE_HZ)
    assert not _advance(due, "scene", 10.01, SCENE_HZ)
    assert _advance(due, "scene", 12.0, SCENE_HZ)  # two seconds stalled
    assert not _advance(due, "scene", 12.01, SCENE_HZ)  # no catch-up burst


def test_viewer_updates_pushed_from_another_thread_always_wake_the_sender():
    """viser's message event, set from the console's thread, is set by the loop itself.

    A plain asyncio.Event set from a foreign thread can race the loop adding a waiter: the
    event ends up set with that waiter asleep for good, and the browser it serves receives no
    more updates (seen as an e-stop banner that stayed "ok"). The console's buffers hand such
    a set() to the loop, so setting and waiting never interleave.
    """
    server = ConsoleServer(host="127.0.0.1", port=0, verbose=False)
    try:
        loop = asyncio.new_event_loop()
        buffer = AsyncMessageBuffer(loop, persistent_messages=False)  # as viser makes them
        event = buffer.message_event
        loop_busy, release = threading.Event(), threading.Event()
        woken = threading.Event()

        def hold_the_loop() -> None:
            loop_busy.set()
            release.wait(10.0)

        async def consumer() -> None:
            loop.call_soon(hold_the_loop)
            await event.wait()
            woken.set()

        runner = threading.Thread(target=loop.run_until_complete, args=(consumer(),))
        runner.start()
        assert loop_busy.wait(10.0)  # the loop is inside a callback, its waiter registered
        event.set()  # from this thread, as the console's updates are
        assert not event.is_set()  # handed to the loop, not done here
        release.set()
        assert woken.wait(10.0)  # the loop set it and woke its waiter
        runner.join(10.0)
        loop.close()
    finally:
        server.stop()


# -- repetitions and the end of an exercise ----------------------------------------------------


def test_repetitions_add_up_across_replays_of_the_exercise():
    counter = RepetitionCounter()
    for count in (0, 1, 2, 0, 1):  # a start replayed the exercise after two repetitions
        counter.add({"repetitions": float(count)})
    assert counter.total == 3 and counter.counted
    quiet = RepetitionCounter()
    quiet.add({"force_n": 1.0})
    assert not quiet.counted, "a device without the signal gets no count"


def test_raupex_counts_every_repetition_it_completes():
    # Ex_13 plays its state machine three times; a sequence adds its entries up; the random
    # intention counts its movements.
    for exercise, mode, run_s, expected in (
        ({"name": "Ex_13"}, "active", 12.0, [1, 2, 3]),
        ({"sequence": ["Ex_11", "Ex_12"], "repetitions": 2}, "active", 30.0, [1, 2, 3, 4]),
        ({"kind": "random", "repetitions": 2}, "passive", 12.0, [1, 2]),
    ):
        engine = Engine(make_device("raupex"))
        assert engine.submit({"op": "set_mode", "mode": mode}).ok
        assert engine.submit({"op": "select_exercise", "exercise": exercise}).ok
        engine.tick()
        assert engine.submit({"op": "start"}).ok
        counts: list[float] = []
        for _ in range(round(run_s / engine.dt_s)):
            count = engine.tick().signals["repetitions"]
            if not counts or count != counts[-1]:
                counts.append(count)
        assert counts == [0.0, *map(float, expected)], exercise
        assert engine.last_snapshot is not None
        assert engine.last_snapshot.signals["exercise_finished"] == 1.0
        # The next start plays a finished exercise again from its beginning.
        assert engine.submit({"op": "stop"}).ok
        engine.tick()
        assert engine.submit({"op": "start"}).ok
        engine.run(0.5)
        assert engine.last_snapshot.signals["exercise_finished"] == 0.0
        assert engine.last_snapshot.signals["repetitions"] == 0.0


def _raupex_session(tmp_path: Path, mode: str, exercise: dict[str, Any], run_s: float):
    engine = Engine(make_device("raupex"))
    with _sessions_of(engine, tmp_path) as sessions:
        assert engine.submit({"op": "set_mode", "mode": mode}).ok
        assert engine.submit({"op": "select_exercise", "exercise": exercise}).ok
        engine.tick()
        assert engine.submit({"op": "start"}).ok
        engine.run(run_s)
        snap = engine.last_snapshot
        assert snap is not None
        finished_at = snap.signals["exercise_time_s"]
        signals = dict(snap.signals)
        assert engine.submit({"op": "stop"}).ok
        engine.tick()
        assert sessions.flush()
        return sessions.last_closed, signals, finished_at


def test_raupex_session_counts_its_repetitions_and_ends_with_the_exercise(tmp_path):
    """Active Ex_13 plays its state machine 3 times; after it the run goes on with nothing
    moving, which is not part of the summary."""
    record, signals, _ = _raupex_session(tmp_path, "active", {"name": "Ex_13"}, 12.0)
    assert signals["exercise_finished"] == 1.0 and signals["repetition"] == 3.0
    assert record.metrics["repetitions"] == 3
    played_s = 7.0 < record.duration_s < 9.0  # Ex_13's three repetitions, not the 12 s run
    assert played_s, record.duration_s


def test_raupex_session_counts_the_patients_own_movements(tmp_path):
    exercise = {"kind": "random", "repetitions": 2}
    record, signals, _ = _raupex_session(tmp_path, "passive", exercise, 12.0)
    assert signals["exercise_finished"] == 1.0
    assert record.metrics["repetitions"] == 2
    # The set point waits in passive mode: its tracking error says nothing of the session.
    assert "shoulder_tracking_rmse_deg" not in record.metrics
    assert "ae_shoulder" in record.metrics


def test_tracking_metrics_use_only_the_samples_where_the_set_point_leads():
    specs = metric_specs(
        "raupex", ["setpoint_shoulder_rad", "theta_robot_shoulder_rad", "mode_active"]
    )
    assert needed_signals(specs) == (
        "setpoint_shoulder_rad",
        "theta_robot_shoulder_rad",
        "mode_active",
    )
    active = np.array([1.0] * 50 + [0.0] * 50)
    samples = {
        "setpoint_shoulder_rad": np.zeros(100),
        "theta_robot_shoulder_rad": np.where(active > 0.5, math.radians(1.0), 1.0),
        "mode_active": active,
    }
    assert session_metrics(specs, samples) == pytest.approx({"shoulder_tracking_rmse_deg": 1.0})
    samples["mode_active"] = np.zeros(100)
    assert session_metrics(specs, samples) == {}


def test_the_console_says_once_that_the_exercise_finished():
    notices: list[tuple[Any, ...]] = []
    # A real ConsoleApp serves a viser server; _watch_exercise reads only these two attributes.
    app = cast(
        ConsoleApp,
        types.SimpleNamespace(
            _exercise_finished=False, _notify_all=lambda *args: notices.append(args)
        ),
    )

    def sample(finished: float, state: RunState = "running") -> Snapshot:
        return _snapshot(run_state=state, signals={"exercise_finished": finished})

    for finished in (0.0, 0.0, 1.0, 1.0, 1.0):
        ConsoleApp._watch_exercise(app, sample(finished))
    assert [n[0] for n in notices] == ["Exercise finished"]
    assert "Stop" in notices[0][1]
    ConsoleApp._watch_exercise(app, sample(0.0))  # played again
    ConsoleApp._watch_exercise(app, sample(1.0))
    assert len(notices) == 2
    snap = _snapshot(
        run_state="running",
        signals={"exercise_finished": 1.0},
        device="raupex",
        mode="active",
        t_s=9.0,
    )
    assert "running · exercise finished" in status_line(snap, {}, 3)
    # A loop that cannot keep real time says so, and that the simulation is still exact.
    assert "real time" not in status_line(snap, {}, 3, 1.0)
    slow = status_line(snap, {}, 3, 0.62)
    assert "**simulation at 0.62x real time**" in slow and "only slower" in slow
    # A latched trip pauses the session; the status line names the stop, not the pause.
    tripped = SafetyStatus("tripped", "shoulder flexion 132.6 deg", "hold")
    line = status_line(_snapshot(run_state="paused", safety=tripped), {}, 3)
    assert line.startswith("**stopped by safety**") and "paused" not in line
    pressed = SafetyStatus("estop", "pressed", "torque_off")
    assert status_line(_snapshot(run_state="idle", safety=pressed), {}, 3).startswith(
        "**emergency stop**"
    )
    assert status_line(_snapshot(run_state="paused"), {}, 3).startswith("**paused**")


# -- how a session ended -------------------------------------------------------------------------


def _trip_then(engine: Engine, command: dict[str, Any] | None) -> None:
    engine.submit({"op": "start"})
    for _ in range(50):
        engine.tick()
    engine.submit({"op": "estop", "reason": "pressed"})
    engine.tick()
    if command is not None:
        assert engine.submit(command).ok
        engine.tick()


def test_stop_after_a_trip_records_the_trip(tmp_path):
    engine = Engine(FakeDevice())
    with _sessions_of(engine, tmp_path) as sessions:
        _trip_then(engine, {"op": "stop"})
        assert sessions.flush()
        record = sessions.last_closed
        assert record is not None
        assert record.end_reason == "stop after emergency stop: pressed"
        assert "Ended: Emergency stop: pressed; then stopped" in history_table([record])


def test_shutdown_after_a_trip_records_the_trip(tmp_path):
    engine = Engine(FakeDevice())
    store = ProfileStore(tmp_path)
    sessions = SessionManager(engine, store, tmp_path, "bench", record=False)
    sessions.start()
    try:
        _trip_then(engine, None)
        assert sessions.flush()
    finally:
        sessions.close()
    assert sessions.last_closed is not None
    assert sessions.last_closed.end_reason == "shutdown after emergency stop: pressed"
    store.close()


# -- RAUPEX exercise choices -------------------------------------------------------------------


def test_grid_editor_offers_the_patients_own_movement():
    device = make_device("raupex")
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        submitted: list[dict[str, Any]] = []
        editor = GridEditor(server.gui, {}, submitted.append, lambda *_a: None)
        assert editor.own.label == "Own movement (passive mode)"
        assert editor.movements.value == "6"
        exercise = editor.own_movement("4")
        assert exercise == {"kind": "random", "repetitions": 4}
        device.validate_exercise(exercise)
        for bad in ("0", "101", "2.5", "abc"):
            with pytest.raises(InputError, match=r"^Movements must be .*within 1\.\.100"):
                editor.own_movement(bad)
        editor.show({"kind": "random", "repetitions": 4})
        assert "own movement" in editor.selected.content
    finally:
        server.stop()


def test_grid_editor_explains_what_the_mode_does_with_the_exercise():
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        editor = GridEditor(server.gui, {}, lambda _e: None, lambda *_a: None)
        ex13 = {"kind": "Ex", "name": "Ex_13", "complexity": 1, "speed": 3}
        own = {"kind": "random", "repetitions": 6}
        passive_ex = editor.hint({"mode": "passive", "exercise": ex13})
        assert passive_ex is not None
        assert "patient leads" in passive_ex and "Ex_13" in passive_ex
        assert "Own movement" in passive_ex
        assert editor.hint({"mode": "active", "exercise": ex13}) is None
        assert editor.hint({"mode": "passive", "exercise": own}) is None
        assert editor.hint({"mode": "automatic", "exercise": own}) is None
        active_own = editor.hint({"mode": "active", "exercise": own, "fsm_exercise": "Ex_11"})
        assert active_own is not None and "Ex_11" in active_own
        # A set point waiting at a limit point: who leads decides what the note says.
        waiting = {
            "mode": "automatic",
            "selected_mode": "passive",
            "run_state": "running",
            "exercise": ex13,
            "fsm_state": "both_up",
            "tolerance_deg": 3.0,
            "setpoint_waiting_s": 11.0,
        }
        kept_passive = editor.hint(waiting)
        assert kept_passive is not None and "automatic selection keeps the device in passive" in (
            kept_passive
        )
        carried = editor.hint({**waiting, "selected_mode": "active"})
        assert carried is not None and "The robot has not brought the arm there" in carried
        assert editor.hint({**waiting, "setpoint_waiting_s": 9.9}) is None
        assert editor.hint({**waiting, "run_state": "paused"}) is None
        # A patient whose upper arm the slider cannot reach (RAUPEX's operator D).
        misfit = [
            {"segment": "upper arm", "length_m": 0.308, "link_m": 0.29, "range_m": [0.25, 0.29]}
        ]
        unfit = editor.hint(
            {
                "mode": "active",
                "exercise": ex13,
                "link_misfit": misfit,
                "params": {"tracking_error_limit_deg": 10.0},
            }
        )
        assert unfit is not None and "links do not match this patient's arm" in unfit
        assert "upper arm 308 mm, its link 290 mm (slider 250-290 mm)" in unfit
        assert "interrupt (10 deg)" in unfit
        assert editor.hint({"mode": "active", "exercise": ex13, "link_misfit": []}) is None
        # Passive mode in force for a patient without voluntary torque.
        relaxed = {"exercise": own, "patient_profile": {"impairment": 1.0}}
        fixed = editor.hint({**relaxed, "mode": "passive", "selected_mode": "passive"})
        assert fixed is not None and "neither holds their arm up nor brakes it" in fixed
        assert "coast on upwards" in fixed  # momentum after a switch mid-movement
        assert "Mode **active** carries such patients" in fixed
        # Before Start (no selection yet) the fixed passive mode already gets the note.
        idle = editor.hint({**relaxed, "mode": "passive", "selected_mode": None})
        assert idle is not None and "neither holds their arm up" in idle
        switched = editor.hint({**relaxed, "mode": "automatic", "selected_mode": "passive"})
        assert switched is not None and "raise the **Mode threshold**" in switched
        assert editor.hint({**relaxed, "mode": "automatic", "selected_mode": "active"}) is None
        some_effort = {"exercise": own, "patient_profile": {"impairment": 0.5}}
        assert editor.hint({**some_effort, "mode": "passive", "selected_mode": "passive"}) is None
    finally:
        server.stop()


@contextlib.contextmanager
def _relaxed_raupex_running(
    mode: str, exercise: str, seed: int
) -> Iterator[tuple[Engine, GridEditor]]:
    """A relaxed patient (impairment 1) started on ``exercise`` in ``mode``, and the editor."""
    relaxed = PatientProfile("relaxed", "male", 1.70, 72.0, impairment=1.0)
    engine = Engine(make_device("raupex", patient=relaxed, mode=mode), seed=seed)
    assert engine.submit({"op": "select_exercise", "exercise": {"name": exercise}}).ok
    assert engine.submit({"op": "start"}).ok
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        yield engine, GridEditor(server.gui, {}, lambda _e: None, lambda *_a: None)
    finally:
        server.stop()


def test_grid_editor_says_when_automatic_selection_takes_a_relaxed_arm_into_passive():
    # Ex_53's fast transitions load the cuffs with a relaxed arm's own inertia beyond the 3 N
    # default threshold (a signal of 4.5 N measured): the selection switches into passive
    # mode, where nothing holds the arm up, and the therapist must be told why.
    with _relaxed_raupex_running("automatic", "Ex_53", seed=1) as (engine, editor):
        engine.run(2.0)
        assert engine.status()["selected_mode"] == "active"
        assert "neither holds their arm up" not in (editor.hint(engine.status()) or "")
        for _ in range(80):
            engine.run(0.1)
            if engine.status()["selected_mode"] == "passive":
                break
        status = engine.status()
        assert status["selected_mode"] == "passive"
        note = editor.hint(status)
        assert note is not None and "switched on the arm's own load" in note


def test_grid_editor_says_when_the_exercise_waits_for_a_patient_who_falls_short():
    # A relaxed arm in passive mode: the patient leads but does nothing, so Ex_11's set point
    # stands at its first limit point (30 deg) and waits, with no trip: a therapist must be
    # told, or the exercise simply never ends.
    with _relaxed_raupex_running("passive", "Ex_11", seed=4) as (engine, editor):
        engine.run(2.0)
        early = engine.status()
        assert 0.0 < early["setpoint_waiting_s"] < GridEditor.WAITING_NOTE_S
        assert "waits for the patient" not in (editor.hint(early) or "")
        engine.run(GridEditor.WAITING_NOTE_S)
        status = engine.status()
        assert status["setpoint_waiting_s"] > GridEditor.WAITING_NOTE_S
        assert status["safety"]["state"] == "ok" and status["fsm_state"] == "upper_arm_up"
        snapshot = engine.last_snapshot
        assert snapshot is not None
        assert snapshot.signals["setpoint_waiting_s"] == pytest.approx(
            status["setpoint_waiting_s"], abs=2e-3
        )
        note = editor.hint(status)
        assert note is not None
        assert "waits for the patient** at “upper arm up”" in note and "within 3 deg" in note
        assert "In passive mode: the patient leads" in note and "**active**" in note
        # Stopped, nothing waits any more.
        assert engine.submit({"op": "stop"}).ok
        engine.tick()
        assert engine.status()["setpoint_waiting_s"] == 0.0
        assert engine.last_snapshot is not None
        assert engine.last_snapshot.signals["setpoint_waiting_s"] == 0.0
        assert "waits for the patient" not in (editor.hint(engine.status()) or "")


def test_each_exercise_note_is_notified_once_when_it_appears():
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        sent: list[str] = []
        panel = types.SimpleNamespace(
            editor=GridEditor(server.gui, {}, lambda _e: None, lambda *_a: None),
            exercise_hint=types.SimpleNamespace(content=""),
            _hint=None,
            notify=lambda _title, body, *_a: sent.append(body),
        )
        ex13 = {"kind": "Ex", "name": "Ex_13", "complexity": 1, "speed": 3}
        running = {"mode": "passive", "selected_mode": "passive", "run_state": "running"}
        status = {**running, "exercise": ex13, "fsm_state": "both_up", "tolerance_deg": 3.0}
        show = ClientPanel.show_hint
        for waited in (0.0, 0.0, 11.0, 11.5, 12.0, 0.0, 0.0, 11.0):
            # A real ClientPanel needs a connected client; show_hint reads only the fake's parts.
            show(cast(ClientPanel, panel), {**status, "setpoint_waiting_s": waited})
        # The passive-mode note once; the waiting note each time it appears, alone; nothing
        # when it goes.
        assert len(sent) == 3, sent
        assert "patient leads" in sent[0] and "waits for the patient" not in sent[0]
        for body in sent[1:]:
            assert body.startswith("The exercise waits for the patient at “both up”")
        assert "waits for the patient" in panel.exercise_hint.content
    finally:
        server.stop()


# -- the patient form's ranges -----------------------------------------------------------------


def test_the_profile_accepts_exactly_the_ranges_the_form_names():
    for key, (lo, hi) in PATIENT_RANGES.items():
        for ok in (lo, hi):
            PatientProfile.from_mapping({key: ok})
        for bad in (lo - 1e-6, hi + 1e-6):
            with pytest.raises(PatientError, match=key):
                PatientProfile.from_mapping({key: bad})


# -- one browser's panel, driven as its page would drive it (no browser) -----------------------


@contextlib.contextmanager
def _console_page(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, device: str | None = None
) -> Iterator[tuple[Services, ClientPanel, list[tuple[str, str]]]]:
    """A console with one viewer connected over the websocket (as a page is); yields the
    services, the viewer's panel and the notifications it is sent (title, body)."""
    if device is None:
        monkeypatch.setattr("console.serve.make_device", lambda name: FakeDevice())
    port = free_port()
    services = start_services(data_dir=tmp_path, port=port, bus=False, device=device or "myoshirt")
    closing = threading.Event()

    async def view() -> None:
        uri = f"ws://127.0.0.1:{port}"
        async with websockets.connect(uri, subprotocols=[VISER_SUBPROTOCOL]) as ws:
            await ws.send(msgspec.msgpack.encode(CAMERA_MESSAGE))
            while not closing.is_set():
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(ws.recv(), 0.05)

    viewer = threading.Thread(target=asyncio.run, args=(view(),), daemon=True)
    viewer.start()
    try:
        deadline = time.monotonic() + 30.0
        while not services.app.panels and time.monotonic() < deadline:
            time.sleep(0.02)
        panel = next(iter(services.app.panels.values()))
        notes: list[tuple[str, str]] = []
        panel.notify = lambda title, body, *_args: notes.append((title, body))
        yield services, panel, notes
    finally:
        closing.set()
        viewer.join(timeout=10)
        services.close()


def _send_as_page(services: Services, panel: ClientPanel, handle: Any, value: Any) -> None:
    """Deliver a widget update exactly as viser receives one from the panel's page."""
    from viser._messages import GuiUpdateMessage

    future = asyncio.run_coroutine_threadsafe(
        panel.gui._handle_gui_updates(
            ClientId(panel.client.client_id), GuiUpdateMessage(element_id(handle), {"value": value})
        ),
        services.app.server._event_loop,
    )
    future.result(timeout=5)


def _wait_for(condition: Any, timeout_s: float = 10.0) -> Any:
    deadline = time.monotonic() + timeout_s
    while not (value := condition()):
        if time.monotonic() > deadline:
            raise AssertionError("timed out")
        time.sleep(0.02)
    return value


def test_a_typed_parameter_out_of_range_or_garbage_is_refused_by_name(tmp_path, monkeypatch):
    with _console_page(tmp_path, monkeypatch) as (services, panel, notes):
        box = panel.typed["gain"]
        assert box.value == "1"
        for text, refusal in (
            ("5", "Gain must be within 0..2, got 5"),
            ("-1", "Gain must be within 0..2, got -1"),
            ("1e9", "Gain must be within 0..2, got 1e+09"),
            ("abc", "Gain must be a number within 0..2, got 'abc'"),
        ):
            notes.clear()
            _send_as_page(services, panel, box, text)
            _wait_for(lambda: notes)
            assert notes == [("Refused", refusal)]
            assert box.value == "1"  # the box shows the value set before
            assert services.engine.device.params.targets()["gain"] == 1.0
        # Typing goes through out-of-range prefixes ("3" on the way to "35"): only what the
        # box holds when the typing settles is read. The settle time is stretched so that a
        # loaded machine, slow between the two messages, still sends them as one typing.
        monkeypatch.setattr(panels, "TYPED_SETTLE_S", 5.0)
        notes.clear()
        _send_as_page(services, panel, box, "3")
        _send_as_page(services, panel, box, "1.5")
        _wait_for(lambda: services.engine.device.params.targets()["gain"] == 1.5)
        time.sleep(0.5)  # a refusal of "3", had it settled, would have come by now
        assert notes == []
        assert panel.sliders["gain"][0].value == 1.5 and box.value == "1.5"


def test_reset_while_running_is_refused_before_asking(tmp_path, monkeypatch):
    with _console_page(tmp_path, monkeypatch) as (services, panel, notes):
        assert services.engine.submit({"op": "start"}).ok
        _wait_for(lambda: services.engine.run_state == "running")
        _send_as_page(services, panel, panel.reset_button, True)
        refused = _wait_for(lambda: [body for _, body in notes if "reset refused" in body])
        assert refused[0].startswith("reset refused: running; stop first")
        assert not panel.reset_confirm.visible
        assert services.engine.submit({"op": "stop"}).ok
        _wait_for(lambda: services.engine.run_state == "idle")
        _send_as_page(services, panel, panel.reset_button, True)  # idle: asked as before
        _wait_for(lambda: panel.reset_confirm.visible)
        assert panel.reset_question.visible and panel.reset_cancel.visible
        # Asked in place, below the run buttons: nothing covers the emergency stop meanwhile.
        assert panel.estop_button.order < panel.reset_question.order
        _send_as_page(services, panel, panel.reset_cancel, True)
        _wait_for(lambda: not panel.reset_confirm.visible)


def test_the_myoshirt_form_keeps_what_is_in_force(tmp_path, monkeypatch):
    """After an exercise is applied, a refused one puts the form back to it (not to the values
    the form started with), and a refusal names the field's label and range."""
    with _console_page(tmp_path, monkeypatch, device="myoshirt") as (services, panel, notes):
        editor = panel.editor
        assert isinstance(editor, SineEditor)
        texts = editor.texts
        for key, typed in (("frequency_hz", "0.3"), ("amplitude_deg", "30"), ("offset_deg", "60")):
            _send_as_page(services, panel, texts[key], typed)
        _send_as_page(services, panel, editor.apply, True)
        _wait_for(lambda: services.engine.status()["exercise"].get("amplitude_deg") == 30.0)
        _send_as_page(services, panel, texts["amplitude_deg"], "95")
        _send_as_page(services, panel, editor.apply, True)
        _wait_for(lambda: notes)
        assert notes[-1] == ("Refused", "Amplitude [deg] must be within 0..80 deg, got 95")
        assert [texts[k].value for k in ("frequency_hz", "amplitude_deg", "offset_deg")] == [
            "0.3",
            "30",
            "60",
        ]


def test_history_follows_the_patient_on_the_device(tmp_path, monkeypatch):
    """History opened on the first stored profile, not on the patient being treated."""
    with _console_page(tmp_path, monkeypatch) as (services, panel, _notes):
        for name in ("A-001", "P-007"):
            services.store.save_patient({"pseudonym": name})
        services.app.profiles_changed()
        assert panel.history_patient_dd.value == "A-001"
        assert services.engine.submit({"op": "set_patient", "patient": {"pseudonym": "P-007"}}).ok
        _wait_for(lambda: panel.history_patient_dd.value == "P-007")


def test_patient_field_garbage_names_the_fields_range(tmp_path, monkeypatch):
    with _console_page(tmp_path, monkeypatch) as (services, panel, notes):
        height = panel.form_handles["height_m"]
        before = height.value
        _send_as_page(services, panel, height, "abc")
        _send_as_page(services, panel, panel.save_button, True)
        _wait_for(lambda: notes)
        assert notes == [("Refused", "Height [m] must be a number within 1.2..2.2, got 'abc'")]
        assert height.value == before
        _send_as_page(services, panel, height, "9")
        _send_as_page(services, panel, panel.save_button, True)
        _wait_for(lambda: len(notes) == 2)
        assert notes[-1] == ("Refused", "Height [m] must be within 1.2..2.2, got 9")


def test_raupex_passive_mode_with_an_ex_exercise_says_the_patient_leads(tmp_path, monkeypatch):
    with _console_page(tmp_path, monkeypatch, device="raupex") as (services, panel, notes):
        assert panel.exercise_hint is not None and panel.exercise_hint.content == ""
        assert panel.mode_dd is not None
        _send_as_page(services, panel, panel.mode_dd, "passive (the patient leads)")
        _wait_for(lambda: "patient leads" in panel.exercise_hint.content)
        assert any(title == "Mode and exercise" for title, _ in notes)
        # The patient's own movement is what the passive mode follows: no more hint.
        assert isinstance(panel.editor, GridEditor)
        _send_as_page(services, panel, panel.editor.movements, "3")
        _send_as_page(services, panel, panel.editor.own, True)
        _wait_for(lambda: services.engine.status()["exercise"].get("kind") == "random")
        assert services.engine.status()["exercise"]["repetitions"] == 3
        _wait_for(lambda: panel.exercise_hint.content == "")
        assert "own movement" in panel.editor.selected.content


def test_the_target_ghost_shows_only_a_target_the_robot_has():
    # After a reset (idle) the state machine's set point stands where it was left, and in
    # passive mode the robot follows the patient: a ghost there would read as where the robot
    # is about to take the arm.
    from console.ui.scene import SceneView

    engine = Engine(make_device("raupex"), seed=1)
    snap = engine.tick()
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        view = SceneView(server, engine.device.model_xml, "raupex", list(snap.signals))
        assert view._ghosts
        signals = {**snap.signals, "setpoint_shoulder_rad": 1.2, "passive_weight": 0.0}

        def shown() -> set[bool]:
            return {handle.visible for _, handle in view._ghosts}

        view.update(snap.qpos, signals, running=True)
        assert shown() == {True}
        moved = [handle.position.copy() for _, handle in view._ghosts]
        view.update(snap.qpos, signals, running=False)  # idle, e.g. after a reset
        assert shown() == {False}
        view.update(snap.qpos, {**signals, "passive_weight": 1.0}, running=True)  # passive
        assert shown() == {False}
        view.update(snap.qpos, {**signals, "passive_weight": 0.4}, running=True)  # blending
        assert shown() == {True}
        assert all(
            np.allclose(h.position, p) for (_, h), p in zip(view._ghosts, moved, strict=True)
        )
    finally:
        server.stop()


def test_the_console_plays_a_labs_own_exercise_library(tmp_path):
    """``rehab serve --exercise-library FILE``: RAUPEX plays it when selected; a file that does
    not load stops the start-up with its own error, before anything runs."""
    from sim.control.raupex_exercises import DEFAULT_EXERCISE_FILE, ExerciseFileError
    from sim.devices.raupex import Raupex

    shipped = DEFAULT_EXERCISE_FILE.read_text(encoding="utf-8")
    old = 'name = "forearm_up"\nshoulder_deg = 75.0\nelbow_deg = 90.0'
    ours = tmp_path / "ours.toml"
    ours.write_text(shipped.replace(old, old.replace("90.0", "110.0"), 1))
    build = device_factory(ours)
    device = build("raupex")
    assert isinstance(device, Raupex)
    targets = [tuple(round(v, 6) for v in s.target_deg) for s in device.library.get(2, 1).states]
    assert (75.0, 110.0) in targets
    assert build("myoshirt").name == "myoshirt"
    bad = tmp_path / "bad.toml"
    bad.write_text(shipped.replace(old, old.replace("90.0", "134.0"), 1))
    with pytest.raises(ExerciseFileError, match=r"bad.toml.*elbow_deg.*0\.\.130 deg"):
        start_services(data_dir=tmp_path, port=free_port(), bus=False, exercise_library=bad)
    result = subprocess.run(
        [sys.executable, "-m", "console.cli", "serve", "--no-ui", "--exercise-library", str(bad)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    # One line naming the library's file and the line of the bad limit point.
    line = bad.read_text()[: bad.read_text().index("elbow_deg = 134.0")].count("\n") + 1
    assert result.returncode == 2, result.stderr
    assert result.stderr.strip().splitlines() == [
        f"error: {bad}:{line}: exercise Ex_2j (complexity 2), state 3 ('forearm_up'): "
        "field 'elbow_deg': expected a number within 0..130 deg (Table 2's range, 5 deg clear "
        "of the stops: the soft limits and overshoot lie between), got 134.0"
    ]


def test_a_reset_question_left_open_goes_when_control_passes_on(tmp_path, monkeypatch):
    """An operator who had opened Reset kept 'Confirm reset' on screen after another browser
    took control, as if it could still be confirmed there."""
    with _console_page(tmp_path, monkeypatch) as (_services, panel, _notes):
        panel._show_reset_question(True)
        assert panel.reset_confirm.visible
        panel.set_role(False)
        assert not panel.reset_confirm.visible and not panel.reset_question.visible


def test_the_history_chart_gets_numbers_only(tmp_path, monkeypatch):
    """The chart was padded with NaN either side, which left uPlot without a range: it drew no
    axis and no line. A session without the metric gives no point."""
    with _console_page(tmp_path, monkeypatch) as (services, panel, _notes):
        patient = services.store.save_patient({"pseudonym": "H-1"})
        for n, metrics in enumerate(({"force_rmse_n": 14.5}, {}, {"force_rmse_n": 12.0})):
            sid = services.store.open_session(
                patient_id=patient.id,
                device="myoshirt",
                mode="IF",
                station="s",
                exercise={},
                mcap_path=None,
                started_s=1000.0 + n,
            )
            services.store.close_session(
                sid, duration_s=10.0, metrics=metrics, end_reason="stop", stopped_s=1010.0 + n
            )
        services.app.profiles_changed()
        panel.history_patient_dd.value = "H-1"  # type: ignore[misc]
        panel.refresh_history()
        x, y = panel.history_plot.data
        assert panel.history_plot.visible
        assert list(x) == [1.0, 3.0] and list(y) == [14.5, 12.0]
        assert np.isfinite(np.asarray(y, dtype=float)).all()
        services.store.save_patient({"pseudonym": "H-2"})
        services.app.profiles_changed()
        panel.history_patient_dd.value = "H-2"  # type: ignore[misc]
        panel.refresh_history()
        assert not panel.history_plot.visible


def test_the_operators_controls_take_a_setting_changed_over_the_bus(tmp_path, monkeypatch):
    """They kept their values: Mode read IF after a bus client set DF, the support box 30 with
    90 % in force, and the operator could send the stale values again without knowing."""
    with _console_page(tmp_path, monkeypatch, device="myoshirt") as (services, panel, notes):
        _wait_for(lambda: services.app.arbiter.is_operator(panel.id))
        assert services.engine.submit({"op": "set_mode", "mode": "DF"}, source="bus").ok
        assert services.engine.submit(
            {"op": "set_params", "params": {"support_pct": 90.0}}, source="bus"
        ).ok
        _wait_for(lambda: len([n for n in notes if n[0] == "Changed outside this console"]) == 2)
        assert panel.mode_dd is not None and panel.mode_dd.value.startswith("DF")
        slider, _ = panel.sliders["support_pct"]
        assert slider.value == 90.0 and panel.typed["support_pct"].value == "90"
        bodies = [body for title, body in notes if title == "Changed outside this console"]
        assert bodies[0].startswith("Mode is now DF") and "by a client on the bus" in bodies[0]
        assert "Support" in bodies[1]
        # The operator's own changes are not reported back to them.
        _send_as_page(services, panel, panel.mode_dd, panel.mode_dd.options[-1])
        time.sleep(0.5)
        assert len([n for n in notes if n[0] == "Changed outside this console"]) == 2
