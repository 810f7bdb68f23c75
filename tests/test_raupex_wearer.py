"""The simulated RAUPEX wearer: the weight share the passive mode leaves them."""

from __future__ import annotations

import numpy as np
import pytest

from sim.devices.raupex_wearer import impedance_weight_share


@pytest.mark.parametrize("force_kp", [0.2, 0.5, 0.8])
def test_the_weight_share_is_what_holding_a_posture_in_passive_mode_takes(force_kp: float) -> None:
    # Statics of the impedance law (raupex_impedance.py): the robot settles at
    # Delta theta = -(r K + K_c)^-1 G_O, r = k_p / (1 - k_p), and the wearer's arm then needs
    # tau_w = G_O + K_c Delta theta of their own. The share must give exactly that.
    cuff = np.array([[420.0, 115.0], [115.0, 40.0]])
    stiffness = np.array([30.0, 25.0])
    r = force_kp / (1.0 - force_kp)
    s11, s12, s21, s22 = impedance_weight_share(
        (cuff[0, 0], cuff[0, 1], cuff[1, 1]), (stiffness[0], stiffness[1]), force_kp
    )
    share = np.array([[s11, s12], [s21, s22]])
    for gravity in (np.array([8.0, 2.5]), np.array([-3.0, 1.0]), np.array([0.5, -2.0])):
        deviation = -np.linalg.solve(r * np.diag(stiffness) + cuff, gravity)
        assert share @ gravity == pytest.approx(gravity + cuff @ deviation, rel=1e-12)
    # The soft elbow cuff leaves the wearer far more of the forearm than the stiff shoulder.
    assert s22 > 3.0 * s11


def test_the_weight_share_ends_in_full_support_and_in_none() -> None:
    cuff, stiffness = (420.0, 115.0, 40.0), (30.0, 30.0)
    assert impedance_weight_share(cuff, stiffness, 0.0) == pytest.approx((0.0, 0.0, 0.0, 0.0))
    assert impedance_weight_share(cuff, stiffness, 1.0) == pytest.approx((1.0, 0.0, 0.0, 1.0))
