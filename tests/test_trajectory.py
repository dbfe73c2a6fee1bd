"""Demand trajectories: on the path, exact derivatives, continuity, clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from modelgen.errors import OutOfRangeError
from modelgen.model.kinematics import KinematicChain
from modelgen.sim.trajectory import CartesianToMotor, make_trajectory


@pytest.fixture(scope="module", params=["straight_line", "goalpost", "circle"])
def sprinta_traj(request, sprinta):
    return make_trajectory(sprinta, request.param)


def test_motor_demand_reproduces_the_cartesian_path(sprinta, sprinta_traj):
    chain = KinematicChain(sprinta)
    err = max(np.linalg.norm(chain.end_point_from_motors(sprinta_traj.q[k]) - sprinta_traj.point[k])
              for k in range(0, len(sprinta_traj.t), 20))
    assert err < 1e-9


def test_velocity_and_acceleration_are_the_derivatives(sprinta_traj):
    """Analytic qd, qdd agree with central differences of the sampled q, qd (O(dt^2))."""
    t, q, qd, qdd = sprinta_traj.t, sprinta_traj.q, sprinta_traj.qd, sprinta_traj.qdd
    dt = t[1] - t[0]
    fd1 = (q[2:] - q[:-2]) / (2 * dt)
    fd2 = (qd[2:] - qd[:-2]) / (2 * dt)
    assert np.max(np.abs(fd1 - qd[1:-1])) < 1e-3 * max(1.0, np.max(np.abs(qd)))
    assert np.max(np.abs(fd2 - qdd[1:-1])) < 0.05 * max(1.0, np.max(np.abs(qdd)))


def test_position_velocity_acceleration_are_continuous(sprinta_traj):
    dt = sprinta_traj.t[1] - sprinta_traj.t[0]
    for x, scale in ((sprinta_traj.q, 5.0), (sprinta_traj.qd, 200.0), (sprinta_traj.qdd, 2e4)):
        # no jump larger than a smooth signal with bounded next derivative would make in one sample
        assert np.max(np.abs(np.diff(x, axis=0))) < scale * dt


def test_demands_stay_inside_limits(sprinta, sprinta_traj):
    r = sprinta.joint_ranges
    th = KinematicChain(sprinta).transmissions.joint_angles(sprinta_traj.q)
    assert np.all(th >= r[:, 0] - 1e-9) and np.all(th <= r[:, 1] + 1e-9)
    assert np.all(np.abs(sprinta_traj.qd) <= sprinta.velocity_limits)


def test_cyclic_tests_repeat(sprinta):
    for name, period in (("goalpost", 0.7), ("circle", 0.8)):
        tr = make_trajectory(sprinta, name)
        k = int(round(period / (tr.t[1] - tr.t[0])))
        np.testing.assert_allclose(tr.q[k:2 * k], tr.q[:k], atol=1e-9)


def test_unreachable_demand_names_time_and_point(sprinta):
    conv = CartesianToMotor(sprinta)
    t = np.array([0.0, 0.1])
    p = np.array([[0.65, 0.0, -0.1], [0.9, 0.0, -0.1]])
    with pytest.raises(OutOfRangeError, match=r"t = 0\.1000 s, point \[900\.0, 0\.0, -100\.0\] mm"):
        conv.convert(t, p, np.zeros_like(p), np.zeros_like(p))


def test_too_fast_demand_is_rejected(sprinta):
    conv = CartesianToMotor(sprinta)
    t = np.array([0.0])
    p = np.array([[0.5, 0.2, -0.1]])
    with pytest.raises(OutOfRangeError, match="motor velocities"):
        conv.convert(t, p, np.array([[0.0, 20.0, 0.0]]), np.zeros_like(p))


def test_chapter5_demand(planar2):
    tr = make_trajectory(planar2, "chapter5")
    assert tr.q[0].tolist() == [0.0, 0.0] and np.allclose(tr.q[-1], 0.0)
    assert np.allclose(tr.q[np.searchsorted(tr.t, 1.5)], [1.0, -0.8])
