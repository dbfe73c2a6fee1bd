"""Demand trajectories: on the path, exact derivatives, continuity, clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from modelgen.description import TIME_SCALINGS, TrajectoryOptions
from modelgen.errors import OutOfRangeError
from modelgen.model.kinematics import KinematicChain
from modelgen.sim.trajectory import CartesianToMotor, make_trajectory

COMBOS = [(t, s) for s in TIME_SCALINGS for t in ("straight_line", "goalpost", "circle")]


@pytest.fixture(scope="module", params=COMBOS, ids=[f"{t}-{s}" for t, s in COMBOS])
def sprinta_traj(request, sprinta):
    test, scaling = request.param
    return make_trajectory(sprinta, test, TrajectoryOptions(time_scaling=scaling))


def test_motor_demand_reproduces_the_cartesian_path(sprinta, sprinta_traj):
    chain = KinematicChain(sprinta)
    err = max(
        np.linalg.norm(chain.end_point_from_motors(sprinta_traj.q[k]) - sprinta_traj.point[k])
        for k in range(0, len(sprinta_traj.t), 20)
    )
    assert err < 1e-9


def _smooth(traj, margin=2):
    """Samples at least ``margin`` samples from a corner (where a velocity may jump) and the start."""
    dt = traj.t[1] - traj.t[0]
    events = list(traj.corners[:, 0]) + [0.0]
    if traj.cycle:
        events = [e + c * traj.cycle for e in events for c in range(int(traj.t[-1] / traj.cycle) + 1)]
    ok = np.ones(len(traj.t), dtype=bool)
    for e in events:
        ok &= np.abs(traj.t - e) > margin * dt + 1e-12
    return ok


def test_velocity_and_acceleration_are_the_derivatives(sprinta_traj):
    """Analytic qd, qdd agree with central differences of the sampled q, qd (O(dt^2)) wherever the
    demand is smooth (the trapezoid's acceleration steps are left out of the qdd check)."""
    t, q, qd, qdd = sprinta_traj.t, sprinta_traj.q, sprinta_traj.qd, sprinta_traj.qdd
    dt = t[1] - t[0]
    ok = _smooth(sprinta_traj)
    if sprinta_traj.time_scaling == "trapezoidal":
        # its acceleration steps at the ends of the ramps: leave out the samples beside each step
        step = np.any(np.abs(np.diff(qdd, axis=0)) > 100 * dt * max(1.0, np.max(np.abs(qdd))), axis=1)
        near = np.zeros(len(t), dtype=bool)
        for k in np.flatnonzero(step):
            near[max(0, k - 2) : k + 4] = True
        ok &= ~near
    ok = ok[1:-1]
    fd1 = (q[2:] - q[:-2]) / (2 * dt)
    fd2 = (qd[2:] - qd[:-2]) / (2 * dt)
    assert np.max(np.abs(fd1 - qd[1:-1])[ok]) < 1e-3 * max(1.0, np.max(np.abs(qd)))
    if sprinta_traj.time_scaling != "trapezoidal":
        assert np.max(np.abs(fd2 - qdd[1:-1])[ok]) < 0.05 * max(1.0, np.max(np.abs(qdd)))


def test_position_is_continuous_and_smooth_scalings_are_smooth(sprinta_traj):
    dt = sprinta_traj.t[1] - sprinta_traj.t[0]
    checks = [(sprinta_traj.q, 1.01 * 10.0)]  # no jump beyond the motors' 10 rad/s in one sample
    if sprinta_traj.time_scaling == "quintic" and sprinta_traj.name != "goalpost":
        checks += [(sprinta_traj.qd, 200.0), (sprinta_traj.qdd, 2e4)]
    for x, scale in checks:
        assert np.max(np.abs(np.diff(x, axis=0))) < scale * dt


def test_rectilinear_demand_is_the_thesis_path_at_constant_speed(sprinta):
    """Section 6.2 read literally: the points and durations of each test, constant speed within each
    segment (Cartesian path to 0.01 mm)."""
    tol = 1e-5  # m
    line = make_trajectory(sprinta, "straight_line")
    a, b = np.array([0.65, 0.0, -0.1]), np.array([0.0, 0.55, -0.1])
    moving = line.t <= 1.0 + 1e-12
    expected = a + np.clip(line.t, 0.0, 1.0)[:, None] * (b - a)
    assert np.max(np.abs(line.point - expected)) < tol
    assert np.max(np.abs(line.point[~moving] - b)) < tol  # then held
    np.testing.assert_allclose(line.corners, [[0.0, *a], [1.0, *b]], atol=1e-12)
    assert line.motion_end == 1.0
    dt = line.t[1] - line.t[0]
    v = np.diff(line.point[moving], axis=0) / dt
    np.testing.assert_allclose(v, np.tile(b - a, (len(v), 1)), atol=1e-9)

    post = make_trajectory(sprinta, "goalpost")
    mm = 1e-3
    stroke = np.array([[150, 600, -100], [150, 600, -75], [-150, 600, -75], [-150, 600, -100]]) * mm
    vertices = np.concatenate([stroke, stroke[::-1][1:]])
    # 350 mm per stroke in 0.35 s: 1 m/s on every segment, the lift and lowering 25 ms each
    times = [0.0, 0.025, 0.325, 0.35, 0.375, 0.675, 0.7]
    np.testing.assert_allclose(post.corners[:, 0], times, atol=1e-9)
    np.testing.assert_allclose(post.corners[:, 1:], vertices, atol=1e-12)
    dt = post.t[1] - post.t[0]
    for (t0, p0), (t1, p1) in zip(zip(times, vertices), zip(times[1:], vertices[1:])):
        for cycle in (0.0, 0.7):
            sel = (post.t >= cycle + t0 - 1e-12) & (post.t <= cycle + t1 + 1e-12)
            expected = p0 + (post.t[sel] - cycle - t0)[:, None] / (t1 - t0) * (p1 - p0)
            assert np.max(np.abs(post.point[sel] - expected)) < tol
            v = np.diff(post.point[sel], axis=0) / dt
            np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, atol=1e-9)  # m/s


def test_trapezoidal_speed_reaches_its_cruise_at_the_stated_acceleration(sprinta):
    tr = make_trajectory(sprinta, "straight_line", TrajectoryOptions(time_scaling="trapezoidal", acceleration=20.0))
    dt = tr.t[1] - tr.t[0]
    speed = np.linalg.norm(np.diff(tr.point, axis=0), axis=1) / dt
    cruise = 0.5 * (20.0 - np.sqrt(20.0**2 - 4 * 20.0 * np.linalg.norm([0.65, 0.55])))
    assert abs(speed.max() - cruise) < 1e-6
    accel = np.diff(speed) / dt
    assert np.max(np.abs(accel)) < 20.0 + 1e-6
    np.testing.assert_allclose(
        tr.point[tr.t >= 1.0 - 1e-12], np.tile([0.0, 0.55, -0.1], (int(np.sum(tr.t >= 1.0 - 1e-12)), 1)), atol=1e-12
    )


def test_trapezoidal_acceleration_too_low_is_a_clear_error(sprinta):
    with pytest.raises(
        OutOfRangeError, match=r"needs an acceleration of at least 3\.41 m/s\^2 \(trajectory\.acceleration"
    ):
        make_trajectory(sprinta, "straight_line", TrajectoryOptions(time_scaling="trapezoidal", acceleration=1.0))


def test_blended_goalpost_is_periodic_with_continuous_velocity(sprinta):
    tr = make_trajectory(sprinta, "goalpost", TrajectoryOptions(blend_corners=True, blend_time=0.05))
    k = int(round(0.7 / (tr.t[1] - tr.t[0])))
    np.testing.assert_allclose(tr.q[k : 2 * k], tr.q[:k], atol=1e-9)
    dt = tr.t[1] - tr.t[0]
    # the velocity changes by at most (1 m/s turned through 90 deg) / 50 ms per second: no step
    assert np.max(np.abs(np.diff(tr.point, n=2, axis=0))) / dt**2 < 1.5 * np.sqrt(2) / 0.05


def test_demands_stay_inside_limits(sprinta, sprinta_traj):
    r = sprinta.joint_ranges
    th = KinematicChain(sprinta).transmissions.joint_angles(sprinta_traj.q)
    assert np.all(th >= r[:, 0] - 1e-9) and np.all(th <= r[:, 1] + 1e-9)
    assert np.all(np.abs(sprinta_traj.qd) <= sprinta.velocity_limits)


def test_cyclic_tests_repeat(sprinta):
    for name, period in (("goalpost", 0.7), ("circle", 0.8)):
        tr = make_trajectory(sprinta, name)
        k = int(round(period / (tr.t[1] - tr.t[0])))
        np.testing.assert_allclose(tr.q[k : 2 * k], tr.q[:k], atol=1e-9)


def test_all_points_at_once_are_the_point_by_point_demand(sprinta, sprinta_traj):
    """The path's inverse kinematics (every 32nd point from the one before, the rest by Newton's
    method on all of them at once) against the point-by-point solution, each from the previous
    point's: the same branch everywhere, the same demand to the IK's own tolerance."""
    conv = CartesianToMotor(sprinta)
    t, p = sprinta_traj.t, sprinta_traj.point
    v, a = np.gradient(p, t, axis=0), np.zeros_like(p)  # any rates: the same linear maps both ways
    fast = conv.convert(t, p, v, a)
    slow = conv._convert_point_by_point(t, p, v, a)
    for x, y in zip(fast, slow):
        assert np.max(np.abs(x - y)) <= 1e-11 * max(1.0, np.max(np.abs(y)))


def test_a_path_the_batch_cannot_take_is_solved_point_by_point(sprinta):
    """A jump of the path (here: its second point far along) makes the batch give up, and the point-
    by-point solution, not a wrong branch, is the answer."""
    conv = CartesianToMotor(sprinta)
    p = np.array([[0.65, 0.0, -0.1], [0.0, 0.55, -0.1], [0.0, 0.55, -0.1]])
    assert conv.chain.inverse_kinematics_path(p) is None
    t = np.array([0.0, 0.1, 0.2])
    got = conv.convert(t, p, np.zeros_like(p), np.zeros_like(p))
    want = conv._convert_point_by_point(t, p, np.zeros_like(p), np.zeros_like(p))
    assert all(np.array_equal(x, y) for x, y in zip(got, want))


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
