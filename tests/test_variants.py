"""The selectable modelling variants of modelling notes, section 2 change the model as described."""

from __future__ import annotations

import numpy as np
import pytest

from modelgen.model.lagrange import derive
from modelgen.model.reference import ReferenceModel
from modelgen.model.sampling import random_motor_states

HUMERUS_DRIVE = {"mass": 2.31, "axis_moment": 0.06, "offset": 0.035}  # Y-up moment, COG distance from axis
FOREARM_DRIVE = {"mass": 0.204, "axis_moment": 0.00006, "offset": 0.03}


@pytest.fixture(scope="module")
def states(sprinta):
    return random_motor_states(sprinta, 200, seed=21)


def _mass(robot, q):
    return ReferenceModel(derive(robot)).mass_matrix(q)


def test_drive_velocity_relative_to_waist(sprinta, sprinta_ref, states):
    """Decision 3: eq. 144-145 turn the drives with q2' - q1' and q3' - q1' instead of q2', q3'."""
    q = states[0]
    base = sprinta_ref.mass_matrix(q)
    thesis = _mass(sprinta.with_variants(drive_velocity="relative_to_waist"), q)
    diff = thesis - base
    i2 = HUMERUS_DRIVE["axis_moment"] + HUMERUS_DRIVE["mass"] * HUMERUS_DRIVE["offset"] ** 2
    i3 = FOREARM_DRIVE["axis_moment"] + FOREARM_DRIVE["mass"] * FOREARM_DRIVE["offset"] ** 2
    # 1/2 I (q2' - q1')^2 instead of 1/2 I q2'^2 adds I to M11 and -I to M12 = M21
    expected = np.array([[i2 + i3, -i2, -i3], [-i2, 0.0, 0.0], [-i3, 0.0, 0.0]])
    np.testing.assert_allclose(diff, np.broadcast_to(expected, diff.shape), atol=1e-14)


def test_drive_inertia_cog_only(sprinta, sprinta_ref, states):
    """Decision 4: the thesis keeps only each drive's inertia at its COG (drops m d^2)."""
    q = states[0]
    diff = sprinta_ref.mass_matrix(q) - _mass(sprinta.with_variants(drive_inertia="cog_only"), q)
    md2_h = HUMERUS_DRIVE["mass"] * HUMERUS_DRIVE["offset"] ** 2
    md2_f = FOREARM_DRIVE["mass"] * FOREARM_DRIVE["offset"] ** 2
    assert md2_f == pytest.approx(0.0001836)  # 3 x the drive's own 0.00006 (modelling notes, decision 4)
    expected = np.diag([0.0, md2_h, md2_f])
    np.testing.assert_allclose(diff, np.broadcast_to(expected, diff.shape), atol=1e-14)


def test_vertical_axis_moments_come_from_the_up_axis(sprinta_model):
    """Decision 4 default: torso 0.1835, humerus drive 0.06, forearm drive 0.00006 about the vertical."""
    values = sprinta_model.param_values
    p = sprinta_model.param_symbols
    assert float(values[p["torso"][9]]) == pytest.approx(0.1835 + 3.67 * 0.0)  # COG on the axis
    izz_h = float(values[p["humerus_gimbal_drive"][9]])
    assert izz_h == pytest.approx(0.06 + 2.31 * 0.035**2, abs=1e-15)
    izz_f = float(values[p["forearm_gimbal_drive"][9]])
    assert izz_f == pytest.approx(0.00006 + 0.204 * 0.03**2, abs=1e-15)


def test_branch_choice_is_selectable(sprinta, tmp_path):
    """Decision 8: the other branch of the shoulder drive gives the mirrored input angle."""
    from importlib import resources

    from modelgen.description import load_robot
    from modelgen.model.transmission import Transmissions

    text = (resources.files("modelgen.description") / "robots" / "sprinta.toml").read_text()
    path = tmp_path / "other_branch.toml"
    path.write_text(text.replace("branch_deg = [0.0, 180.0]", "branch_deg = [-180.0, 0.0]"))
    other = load_robot(path)
    theta = np.radians([0.0, 30.0, -60.0])
    u_default = Transmissions(sprinta).inputs(Transmissions(sprinta).motor_angles(theta))
    u_other = Transmissions(other).inputs(Transmissions(other).motor_angles(theta))
    assert u_other[1] == pytest.approx(-u_default[1], abs=1e-12)
    assert u_other[2] == pytest.approx(u_default[2], abs=1e-12)
    # same joint-space configuration, so the same end point
    np.testing.assert_allclose(
        Transmissions(other).joint_angles(Transmissions(other).motor_angles(theta)), theta, atol=1e-12
    )


def test_translational_energy_is_included(sprinta_ref, sprinta):
    """Decision 2: with translational kinetic energy the humerus adds m * 0.12^2 to M22 at least."""
    q = random_motor_states(sprinta, 1, seed=3)[0]
    from modelgen.model.transmission import Transmissions

    tr = Transmissions(sprinta)
    J = tr.jacobian(q)[0]
    M = sprinta_ref.mass_matrix(q)[0]
    # joint-space M22 (shoulder) = J-mapped back: Mj = J^-T (M - Md) J^-1
    Md = np.diag([0.0, 0.06 + 2.31 * 0.035**2, 0.00006 + 0.204 * 0.03**2])
    Jinv = np.linalg.inv(J)
    Mj = Jinv.T @ (M - Md) @ Jinv
    humerus_about_axis = 0.66 + 4.77 * 0.12**2 + 0.595 * 0.4**2  # Izz + m c^2 + forearm mass at the tip
    assert Mj[1, 1] == pytest.approx(humerus_about_axis, rel=1e-12)
