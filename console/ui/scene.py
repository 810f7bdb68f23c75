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

from collections.abc import Mapping, Sequence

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
        """(camera position, look-at point) [m] framing the moving bodies from the front-right.

        The model's own extent includes floors and frames; the therapist wants the limb, so
        the view centres on the bodies that move, at a distance that shows their spread.
        """
        data = mujoco.MjData(self.model)
        mujoco.mj_kinematics(self.model, data)
        moving = [b for b in range(1, self.model.nbody) if self.model.body_weldid[b] != 0]
        if not moving:
            center = np.asarray(self.model.stat.center, dtype=float)
            return center + float(self.model.stat.extent) * np.array([1.6, -1.6, 0.6]), center
        points = data.xpos[moving]
        center = points.mean(axis=0)
        spread = float(np.max(np.linalg.norm(points - center, axis=1)))
        distance = max(0.9, 3.0 * spread + 0.5)
        direction = np.array([0.75, -0.6, 0.3])
        return center + distance * direction / np.linalg.norm(direction), center

    def update(self, qpos: ArrayLike, signals: Mapping[str, float]) -> None:
        """Pose the model from a snapshot's qpos and the ghost from its references."""
        q = np.asarray(qpos, dtype=float)
        if q.shape != (self.model.nq,):
            return  # a snapshot of another model (device switch in flight)
        targets = tuple(signals.get(name) for name in self.targets)
        if (
            self._last is not None
            and np.allclose(q, self._last[0], atol=1e-5)
            and targets == self._last[1]
        ):
            return  # nothing moved: sending the same pose would only make every browser redraw
        self._last = (q.copy(), targets)
        self.data.qpos[:] = q
        mujoco.mj_kinematics(self.model, self.data)
        self.scene.update_from_mjdata(self.data)
        if self._ghosts:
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
