"""The live 3D view: the device's own MJCF drawn by mjviser, plus a ghost of the target pose.

The console builds its own ``MjModel``/``MjData`` from ``engine.device.model_xml`` and sets
``qpos`` from snapshots on that copy; the engine's ``MjData`` is never touched. The target is
drawn as translucent copies of the bodies its joints move (a "ghost arm"), posed by forward
kinematics of a second ``MjData`` whose target joints take their reference angles.

Which signal is a joint's reference: ``TARGET_SIGNALS`` names it for a device; otherwise any
signal ``<joint name>_ref_rad`` is taken as that joint's target, so a new device whose signals
follow that naming shows its ghost without UI changes.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence

import mujoco
import numpy as np
import viser
from mjviser import ViserMujocoScene
from mjviser.conversions import merge_geoms
from numpy.typing import ArrayLike

TARGET_SIGNALS: dict[str, dict[str, str]] = {
    "myoshirt": {"theta_ref_rad": "shoulder_elevation"},
    "raupex": {
        "setpoint_shoulder_rad": "raupex/shoulder_flexion",
        "setpoint_elbow_rad": "raupex/elbow_flexion",
    },
    "cable4": {
        "q1_ref_rad": "q1_shoulder_flexion",
        "q2_ref_rad": "q2_shoulder_adduction",
        "q3_ref_rad": "q3_shoulder_rotation",
        "q4_ref_rad": "q4_elbow_flexion",
    },
}
"""device -> {reference signal [rad] -> joint name}."""

TARGET_ACTIVE: dict[str, Callable[[Mapping[str, float]], bool]] = {
    "raupex": lambda signals: signals.get("passive_weight", 0.0) < 1.0,
}
"""device -> whether its references are the robot's target now, from the snapshot's signals.
RAUPEX in passive mode follows the patient: the state machine's set point stands still (at 0
with the patient's own movement), and a ghost there would show a target the robot does not
have."""

GHOST_COLOR = (80, 200, 255)
GHOST_OPACITY = 0.35
VISIBLE_GEOM_GROUPS = 3  # mjviser shows groups 0-2 by default; the ghost copies those


def target_joints(
    device: str, model: mujoco.MjModel, signal_names: Sequence[str]
) -> dict[str, int]:
    """Reference signal -> qpos address of its joint, for the joints with a target."""
    mapping = dict(TARGET_SIGNALS.get(device, {}))
    for i in range(model.njnt):
        name = model.joint(i).name
        if f"{name}_ref_rad" in signal_names:
            mapping.setdefault(f"{name}_ref_rad", name)
    out = {}
    for signal, joint in mapping.items():
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint)
        if jid >= 0 and signal in signal_names:
            out[signal] = int(model.jnt_qposadr[jid])
    return out


def _moved_bodies(model: mujoco.MjModel, qpos_addresses: Sequence[int]) -> list[int]:
    """Bodies whose pose depends on any of the given joints (their bodies and descendants)."""
    roots = set()
    for jid in range(model.njnt):
        if int(model.jnt_qposadr[jid]) in qpos_addresses:
            roots.add(int(model.jnt_bodyid[jid]))
    moved = []
    for b in range(model.nbody):
        a = b
        while a > 0:
            if a in roots:
                moved.append(b)
                break
            a = int(model.body_parentid[a])
    return moved


class SceneView:
    """mjviser scene of one device model, plus the ghost.

    Args:
        server: the viser server (scene is shared by every browser).
        model_xml: MJCF of the device, from ``engine.device.model_xml``.
        device: device name (selects ``TARGET_SIGNALS``).
        signal_names: names in the device's snapshots.
    """

    def __init__(
        self, server: viser.ViserServer, model_xml: str, device: str, signal_names: Sequence[str]
    ) -> None:
        self.server = server
        self.model = mujoco.MjModel.from_xml_string(model_xml)
        self.data = mujoco.MjData(self.model)
        self.ghost_data = mujoco.MjData(self.model)
        self.scene = ViserMujocoScene(server, self.model, num_envs=1)
        self.scene.camera_tracking_enabled = False
        self.scene.show_tendons = True
        self.targets = target_joints(device, self.model, signal_names)
        self._target_active = TARGET_ACTIVE.get(device, lambda _signals: True)
        self._ghost_shown = True
        self._ghosts: list[tuple[int, viser.MeshHandle]] = []
        for body in _moved_bodies(self.model, list(self.targets.values())):
            geoms = [
                g
                for g in range(self.model.ngeom)
                if self.model.geom_bodyid[g] == body
                and self.model.geom_rgba[g, 3] > 0
                and self.model.geom_group[g] < VISIBLE_GEOM_GROUPS
            ]
            if not geoms:
                continue
            mesh = merge_geoms(self.model, geoms)
            handle = server.scene.add_mesh_simple(
                f"/target_ghost/{self.model.body(body).name or body}",
                np.asarray(mesh.vertices, dtype=np.float32),
                np.asarray(mesh.faces, dtype=np.uint32),
                color=GHOST_COLOR,
                opacity=GHOST_OPACITY,
                cast_shadow=False,
                receive_shadow=False,
            )
            self._ghosts.append((body, handle))
        self.frames = 0
        self._last: tuple[np.ndarray, tuple[float | None, ...]] | None = None

    def camera_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(camera position, look-at point) [m] for this model (:func:`camera_pose`)."""
        return camera_pose(self.model)

    def update(self, qpos: ArrayLike, signals: Mapping[str, float], running: bool = True) -> None:
        """Pose the model from a snapshot's qpos and the ghost from its references.

        The ghost shows only while a session runs and the references are the robot's target
        (``TARGET_ACTIVE``): idle after a reset, or in a mode that follows the patient, a ghost
        at a stale reference would read as where the robot is about to go.
        """
        q = np.asarray(qpos, dtype=float)
        if q.shape != (self.model.nq,):
            return  # a snapshot of another model (device switch in flight)
        shown = running and self._target_active(signals)
        targets = tuple(signals.get(name) for name in self.targets) if shown else ()
        if (
            self._last is not None
            and np.allclose(q, self._last[0], atol=1e-5)
            and targets == self._last[1]
            and shown == self._ghost_shown
        ):
            return  # nothing moved: sending the same pose would only make every browser redraw
        self._last = (q.copy(), targets)
        self.data.qpos[:] = q
        mujoco.mj_kinematics(self.model, self.data)
        self.scene.update_from_mjdata(self.data)
        if shown != self._ghost_shown:
            self._ghost_shown = shown
            with self.server.atomic():
                for _, handle in self._ghosts:
                    handle.visible = shown
        if self._ghosts and shown:
            self.ghost_data.qpos[:] = q
            for signal, address in self.targets.items():
                value = signals.get(signal)
                if value is not None and np.isfinite(value):
                    self.ghost_data.qpos[address] = value
            mujoco.mj_kinematics(self.model, self.ghost_data)
            with self.server.atomic():
                for body, handle in self._ghosts:
                    handle.position = self.ghost_data.xpos[body].copy()
                    handle.wxyz = self.ghost_data.xquat[body].copy()
        self.frames += 1


def moving_bodies(model: mujoco.MjModel) -> list[int]:
    """The bodies not welded to the world: the limb and the device's moving links."""
    return [b for b in range(1, model.nbody) if model.body_weldid[b] != 0]


def range_of_motion_points(model: mujoco.MjModel, bodies: Sequence[int]) -> np.ndarray:
    """Positions [m] of ``bodies`` and of their geoms over the model's range of motion.

    Poses: the model's reference pose, every limited hinge alone at either end of its range,
    and all of them together at their lower ends, their upper ends and mid-range. The limbs
    turn about hinges; the slides of these models are drive internals (the Myoshirt's spool
    carriage travels over a metre of tendon). Corners of the joint space are left out: n
    joints would need 2^n poses, and the extremes of each joint already mark out where the
    limb goes.

    Returns:
        (k, 3) array, world frame.
    """
    data = mujoco.MjData(model)
    hinge = int(mujoco.mjtJoint.mjJNT_HINGE)
    joints = [j for j in range(model.njnt) if model.jnt_limited[j] and model.jnt_type[j] == hinge]
    addresses = [int(model.jnt_qposadr[j]) for j in joints]
    low = np.array([model.jnt_range[j][0] for j in joints])
    high = np.array([model.jnt_range[j][1] for j in joints])
    poses = [model.qpos0.copy()]
    for k, address in enumerate(addresses):
        for end in (low[k], high[k]):
            q = model.qpos0.copy()
            q[address] = end
            poses.append(q)
    for together in (low, high, (low + high) / 2.0):
        q = model.qpos0.copy()
        q[addresses] = together
        poses.append(q)
    wanted = set(bodies)
    geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] in wanted]
    points = []
    for q in poses:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        points.append(data.xpos[list(bodies)].copy())
        points.append(data.geom_xpos[geoms].copy())
    return np.concatenate(points)


VIEW_FOV_RAD = math.radians(75.0)
"""The vertical field of view of viser's camera (its default)."""
VIEW_ASPECT = 0.65
"""Width over height of the 3D view the framing is made for: between the docked panels of a
1280 x 820 window it is 532 x 820 px; a wider window shows more around the limb."""
VIEW_DIRECTION = np.array([0.75, -0.6, 0.3]) / np.linalg.norm([0.75, -0.6, 0.3])
"""From the look-at point towards the camera: front-right and a little above the limb."""
FRAMING_MARGIN_M = 0.15
"""Added to the distance at which the limb's body and geom centres just fit [m]: it widens the
view by 7.5 cm at either side (0.15 m x tan(half width)) at the limb, for the parts of geoms
beyond the points taken (a hand reaches 7 cm past its centre, its geom_rbound)."""
MIN_DISTANCE_M = 0.9


def camera_pose(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """(camera position, look-at point) [m] framing the moving bodies from the front-right.

    The model's own extent includes floors and frames; the therapist wants the limb, so the
    view centres on the bodies that move, at the nearest distance from which every place they
    can reach (:func:`range_of_motion_points`) is in view: a raised arm stays in view as well
    as a hanging one, without the camera moving. A point p (relative to the look-at point) is
    in view from distance d if |p . right| <= tan(half width) (d + p . forward), and the same
    with up and the half height, so d follows in closed form.
    """
    moving = moving_bodies(model)
    if not moving:
        center = np.asarray(model.stat.center, dtype=float)
        return center + float(model.stat.extent) * np.array([1.6, -1.6, 0.6]), center
    points = range_of_motion_points(model, moving)
    center = (points.min(axis=0) + points.max(axis=0)) / 2.0
    forward = -VIEW_DIRECTION
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    half_height = math.tan(VIEW_FOV_RAD / 2.0)
    half_width = half_height * VIEW_ASPECT
    relative = points - center
    needed = np.maximum(
        np.abs(relative @ right) / half_width, np.abs(relative @ up) / half_height
    ) - (relative @ forward)
    distance = max(MIN_DISTANCE_M, float(needed.max()) + FRAMING_MARGIN_M)
    return center + distance * VIEW_DIRECTION, center
