"""The 3D view's camera: where it looks from, and what it keeps in view."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from console.ui.scene import (
    VIEW_ASPECT,
    VIEW_FOV_RAD,
    camera_pose,
    moving_bodies,
    range_of_motion_points,
)
from sim.devices import available_devices, make_device


def _view_coordinates(points: np.ndarray, position: np.ndarray, look_at: np.ndarray) -> np.ndarray:
    """(right, up) of each point on the image plane at unit depth, z up (MuJoCo's)."""
    forward = (look_at - position) / np.linalg.norm(look_at - position)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    relative = points - position
    depth = relative @ forward
    assert np.all(depth > 0.0), "a point is behind the camera"
    return np.column_stack((relative @ right / depth, relative @ up / depth))


@pytest.mark.parametrize("device", available_devices())
def test_the_limb_stays_in_view_over_its_whole_range_of_motion(device: str) -> None:
    """Every pose the limb can take, raised as well as hanging, is inside the view the console
    opens with, and spans more than half of it."""
    model = mujoco.MjModel.from_xml_string(make_device(device).model_xml)
    position, look_at = camera_pose(model)
    points = range_of_motion_points(model, moving_bodies(model))
    half_height = math.tan(VIEW_FOV_RAD / 2.0)
    half_width = half_height * VIEW_ASPECT
    view = _view_coordinates(points, position, look_at)
    assert np.all(np.abs(view[:, 0]) <= half_width)
    assert np.all(np.abs(view[:, 1]) <= half_height)
    fill = max(np.ptp(view[:, 0]) / (2.0 * half_width), np.ptp(view[:, 1]) / (2.0 * half_height))
    assert fill > 0.5, "the limb is lost in a view much wider than where it goes"


def test_the_framed_poses_reach_the_ends_of_a_joints_range() -> None:
    """The framing's poses include each hinge at either end of its range: the Myoshirt's hand
    rises from below the shoulder to above the head over its 0..175 deg elevation."""
    model = mujoco.MjModel.from_xml_string(make_device("myoshirt").model_xml)
    hand = model.body("hand").id
    points = range_of_motion_points(model, [hand])
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    shoulder_z = float(data.xpos[model.body("upper_arm").id][2])
    assert points[:, 2].min() < shoulder_z - 0.4
    assert points[:, 2].max() > shoulder_z + 0.4
