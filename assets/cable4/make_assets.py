"""Regenerate cable4.xml and routing.png for the default wearer.

Run from anywhere: ``python assets/cable4/make_assets.py``. tests/test_cable4_model.py checks
that the checked-in cable4.xml is what ``sim.devices.cable4_model.build_mjcf()`` produces.
"""

from __future__ import annotations

import itertools
import math
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sim.control.cable4_cables import (  # noqa: E402
    CABLE_NAMES,
    ForceClosureWorkspace,
    cable_points,
)
from sim.control.cable4_kinematics import TABLE_II, forward_kinematics  # noqa: E402
from sim.devices.cable4_model import build_mjcf, fit  # noqa: E402

COLOURS = ("tab:red", "tab:orange", "tab:green", "tab:blue", "tab:purple", "tab:brown")


def _to_plot(p: np.ndarray) -> np.ndarray:
    """Frame 0 (x down, y forward, z lateral) -> plot axes (forward, lateral, up)."""
    return np.stack([p[..., 1], p[..., 2], -p[..., 0]], axis=-1)


def _draw_pose(ax: plt.Axes, q_deg: tuple[float, float, float, float], title: str) -> None:
    fitted = fit()
    q = np.radians(q_deg)
    frames = forward_kinematics(q, fitted.dh)
    chain = _to_plot(np.array([[0, 0, 0], frames[3][:3, 3], frames[4][:3, 3]]))
    ax.plot(*chain.T, color="0.35", lw=6, solid_capstyle="round", alpha=0.6)
    exits, anchors = cable_points(q, fitted.routing)
    e, a = _to_plot(exits), _to_plot(anchors)
    for i, name in enumerate(CABLE_NAMES):
        ax.plot(
            [e[i, 0], a[i, 0]],
            [e[i, 1], a[i, 1]],
            [e[i, 2], a[i, 2]],
            color=COLOURS[i],
            lw=1.8,
            label=name,
        )
        ax.scatter(*e[i], color=COLOURS[i], marker="s", s=18)
        ax.scatter(*a[i], color=COLOURS[i], marker="o", s=18)
    ax.scatter(0, 0, 0, color="k", s=25)
    ax.set_xlabel("forward y0 [m]")
    ax.set_ylabel("lateral z0 [m]")
    ax.set_zlabel("up -x0 [m]")
    ax.set_xlim(-0.35, 0.35)
    ax.set_ylim(-0.35, 0.35)
    ax.set_zlim(-0.6, 0.3)
    ax.set_box_aspect((0.7, 0.7, 0.9))
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(plt.MaxNLocator(3))
    ax.tick_params(labelsize=7)
    ax.view_init(elev=18, azim=-60)
    ax.set_title(title, fontsize=9)


def _coverage(ax: plt.Axes) -> None:
    fitted = fit()
    workspace = ForceClosureWorkspace(fitted.routing, fitted.dynamics)
    lo, hi = np.degrees(TABLE_II.lower_rad), np.degrees(TABLE_II.upper_rad)
    q1s, q2s = np.linspace(lo[0], hi[0], 21), np.linspace(lo[1], hi[1], 19)
    q3s, q4s = np.linspace(lo[2], hi[2], 4), np.linspace(lo[3], hi[3], 3)
    share = np.zeros((q2s.size, q1s.size))
    for (i, q2), (j, q1) in itertools.product(enumerate(q2s), enumerate(q1s)):
        inside = [
            workspace.refusal(np.radians([q1, q2, q3, q4])) is None
            for q3, q4 in itertools.product(q3s, q4s)
        ]
        share[i, j] = np.mean(inside)
    im = ax.pcolormesh(q1s, q2s, share, vmin=0.0, vmax=1.0, cmap="viridis", shading="nearest")
    plt.colorbar(im, ax=ax, label="share of (q3, q4) samples inside")
    ax.set_xlabel("q1 flexion/extension [deg]")
    ax.set_ylabel("q2 adduction/abduction [deg]")
    ax.set_title(
        f"Force-closure workspace over Table II ({math.floor(100 * share.mean())} % overall)",
        fontsize=9,
    )


def main() -> None:
    """Write cable4.xml and routing.png next to this script."""
    (HERE / "cable4.xml").write_text(build_mjcf())
    fig = plt.figure(figsize=(13, 4.6))
    _draw_pose(fig.add_subplot(1, 3, 1, projection="3d"), (0, 0, 0, 0), "q = 0 (arm hanging)")
    _draw_pose(
        fig.add_subplot(1, 3, 2, projection="3d"),
        (40, -30, 20, 60),
        "q = (40, -30, 20, 60) deg",
    )
    fig.axes[0].legend(loc="upper left", fontsize=7, bbox_to_anchor=(-0.1, 1.0))
    _coverage(fig.add_subplot(1, 3, 3))
    fig.tight_layout()
    fig.savefig(HERE / "routing.png", dpi=130)


if __name__ == "__main__":
    main()
