"""Demand trajectories: the thesis's SPRINTA tests (section 6.2) and the chapter 5 joint demand.

The thesis moves the end point by "rectilinear interpolation" at the controller's sample rate
and prints no time scaling. A Cartesian test is a sequence of moves (the straight line; each
goalpost stroke), each a polyline travelled from rest to rest in its stated duration; the time
scaling (``TrajectoryOptions``, from the study file) is the speed profile along the move's arc
length:

* ``constant_speed`` (the literal reading, the default): the same speed on every segment of a
  move, starting and stopping with a step in velocity; each corner turns the velocity at once.
* ``trapezoidal``: constant acceleration (stated, m/s^2 along the path) to a cruise speed and back.
* ``quintic``: s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 along the path, zero velocity and
  acceleration at both ends of the move (the corners inside a move still turn at once).

``blend_corners`` rounds every corner of a cyclic polyline (the goalpost) by a moving average of
the periodic path over ``blend_time``: the velocity then changes linearly through a corner (a
parabolic blend) and the path cuts it. The circle runs at a constant angular rate under every
scaling (it starts at full speed, as the thesis's continuous circle does). Points are mapped to
motor coordinates by inverse kinematics and the inverse transmissions; velocities and
accelerations through the end-point and transmission Jacobians (exact, not differenced). The
demand is sampled every 0.5 ms, a divisor of both controller periods (1 ms, 1.5 ms), so every
controller tick reads a sample computed at its own time.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import sympy as sp
from numpy.typing import ArrayLike

from modelgen.description import Robot, TrajectoryOptions
from modelgen.errors import DescriptionError, ModelgenError, OutOfRangeError, did_you_mean
from modelgen.fileio import code_fingerprint, store_value, stored_value
from modelgen.model.kinematics import KinematicChain
from modelgen.model.transmission import Transmissions
from modelgen.model.trigpoly import d_dangle

SPRINTA_TESTS = ("straight_line", "goalpost", "circle")
DEMAND_PERIOD = 5e-4  # s


@dataclass
class Trajectory:
    name: str
    robot: str
    t: np.ndarray
    q: np.ndarray  # motor positions (rad)
    qd: np.ndarray
    qdd: np.ndarray
    point: np.ndarray  # Cartesian demand (m)
    cycle: float | None  # period of a cyclic test (s), None for a point-to-point one
    settle: float  # time after which the test is judged (one settling cycle for cyclic tests)
    description: str
    motion_end: float | None = None  # end of a point-to-point move (s): the end-of-motion error is taken there
    corners: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))  # (time s, x, y, z m) of every vertex
    time_scaling: str = ""

    def csv(self) -> str:
        n = self.q.shape[1]
        head = (
            ["t"]
            + [f"q{i + 1}" for i in range(n)]
            + [f"qd{i + 1}" for i in range(n)]
            + [f"qdd{i + 1}" for i in range(n)]
            + ["x_mm", "y_mm", "z_mm"]
        )
        rows = [",".join(head)]
        for k in range(len(self.t)):
            vals = [self.t[k], *self.q[k], *self.qd[k], *self.qdd[k], *(self.point[k] * 1000.0)]
            rows.append(",".join(f"{v:.12g}" for v in vals))
        return "\n".join(rows) + "\n"

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Demand (q, qd, qdd) at time t by linear interpolation of the sampled demand (exact at a sample)."""
        k = np.clip(np.searchsorted(self.t, t) - 1, 0, len(self.t) - 2)
        a = (t - self.t[k]) / (self.t[k + 1] - self.t[k])
        a = min(max(a, 0.0), 1.0)
        mix = lambda x: (1 - a) * x[k] + a * x[k + 1]  # noqa: E731
        return mix(self.q), mix(self.qd), mix(self.qdd)

    def at_times(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`at` at many times at once (rows), with the same arithmetic element by element."""
        t = np.asarray(t, dtype=float)
        k = np.clip(np.searchsorted(self.t, t) - 1, 0, len(self.t) - 2)
        a = np.clip((t - self.t[k]) / (self.t[k + 1] - self.t[k]), 0.0, 1.0)[:, None]
        mix = lambda x: (1 - a) * x[k] + a * x[k + 1]  # noqa: E731
        return mix(self.q), mix(self.qd), mix(self.qdd)


def quintic(tau: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    tau = np.clip(tau, 0.0, 1.0)
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    ds = 30 * tau**2 * (1 - tau) ** 2
    dds = 60 * tau * (1 - tau) * (1 - 2 * tau)
    return s, ds, dds


def speed_profile(
    length: float, duration: float, t: np.ndarray, options: TrajectoryOptions, where: str = "move"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distance along a move, its rate and acceleration at times ``t`` (0 <= t <= duration)."""
    tau = np.clip(t / duration, 0.0, 1.0)
    if options.time_scaling == "constant_speed":
        inside = (t >= 0.0) & (t < duration)
        return length * tau, np.where(inside, length / duration, 0.0), np.zeros_like(t)
    if options.time_scaling == "quintic":
        s, ds, dds = quintic(tau)
        return length * s, length * ds / duration, length * dds / duration**2
    acc = options.acceleration
    disc = (acc * duration) ** 2 - 4.0 * acc * length
    if disc < 0.0:
        raise OutOfRangeError(
            f"trapezoidal {where}: {length * 1000:.1f} mm in {duration} s needs an acceleration of at least "
            f"{4 * length / duration**2:.2f} m/s^2 (trajectory.acceleration is {acc})"
        )
    v = 0.5 * (acc * duration - math.sqrt(disc))
    ta = v / acc
    tc = np.clip(t, 0.0, duration)
    rise, fall = tc < ta, tc > duration - ta
    tf = duration - tc
    s = np.where(rise, 0.5 * acc * tc**2, np.where(fall, length - 0.5 * acc * tf**2, 0.5 * acc * ta**2 + v * (tc - ta)))
    ds = np.where(rise, acc * tc, np.where(fall, acc * tf, v))
    dds = np.where(rise, acc, np.where(fall, -acc, 0.0))
    return s, ds, dds


def _arc_lengths(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The polyline's points (float), its unit directions and the arc length at each vertex."""
    points = np.asarray(points, dtype=float)
    d = np.diff(points, axis=0)
    lengths = np.linalg.norm(d, axis=1)
    return points, d / lengths[:, None], np.concatenate([[0.0], np.cumsum(lengths)])


def polyline_path(
    points: np.ndarray, duration: float, t: np.ndarray, options: TrajectoryOptions, where: str = "move"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One move along the polyline ``points`` in ``duration``: (p, v, a) at ``t``."""
    points, direction, ends = _arc_lengths(points)
    s, ds, dds = speed_profile(float(ends[-1]), duration, t, options, where)
    i = np.clip(np.searchsorted(ends, s, side="right") - 1, 0, len(direction) - 1)
    p = points[i] + (s - ends[i])[:, None] * direction[i]
    v = ds[:, None] * direction[i]
    a = dds[:, None] * direction[i]
    return p, v, a


def vertex_times(points: np.ndarray, duration: float, options: TrajectoryOptions, where: str = "move") -> np.ndarray:
    """When the move of :func:`polyline_path` passes each vertex (the speed profile inverted on a fine grid)."""
    _, _, ends = _arc_lengths(points)
    fine = np.linspace(0.0, duration, 20001)
    s_fine = speed_profile(float(ends[-1]), duration, fine, options, where)[0]
    times = np.interp(ends, s_fine, fine)
    times[0], times[-1] = 0.0, duration
    return times


def segments_path(
    points: np.ndarray, durations: list[float], t: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rest-to-rest quintic moves between consecutive ``points`` (any dimension), one per duration."""
    points = np.asarray(points, dtype=float)
    ends = np.concatenate([[0.0], np.cumsum(durations)])
    p = np.zeros((len(t), points.shape[1]))
    v = np.zeros_like(p)
    a = np.zeros_like(p)
    for k, tk in enumerate(t):
        i = int(np.clip(np.searchsorted(ends, tk, side="right") - 1, 0, len(durations) - 1))
        T = durations[i]
        s, ds, dds = quintic((tk - ends[i]) / T)
        d = points[i + 1] - points[i]
        p[k] = points[i] + s * d
        v[k] = ds / T * d
        a[k] = dds / T**2 * d
    return p, v, a


def blended(
    path: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]], period: float, window: float, t: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The periodic path ``path(t) -> (p, v)`` averaged over a moving ``window``: p_b(t) is the mean of
    p over [t - w/2, t + w/2], so v_b(t) = (p(t + w/2) - p(t - w/2)) / w and a_b = the same of v."""
    h = 0.5 * window
    plus, minus = path(np.mod(t + h, period)), path(np.mod(t - h, period))
    v = (plus[0] - minus[0]) / window
    a = (plus[1] - minus[1]) / window
    # the mean position by quadrature on a fine grid over one window (Simpson, 64 panels)
    nodes = np.linspace(-h, h, 129)
    weights = np.ones(129)
    weights[1:-1:2], weights[2:-1:2] = 4.0, 2.0
    weights *= (nodes[1] - nodes[0]) / 3.0 / window
    p = np.zeros_like(v)
    for x, w in zip(nodes, weights):
        p += w * path(np.mod(t + x, period))[0]
    return p, v, a


class CartesianToMotor:
    """Maps a Cartesian position/velocity/acceleration demand to motor coordinates."""

    def __init__(self, robot: Robot):
        self.robot = robot
        self.chain = KinematicChain(robot)
        self.trans = Transmissions(robot)

    @cached_property
    def _quadratic_term(self):
        """a(theta, thd) = sum_jk d2p/dtheta_j dtheta_k thd_j thd_k (the Jdot thd of the end point)."""
        joints = list(self.chain.joints.values())
        p = self.chain.end_point
        thd = [a.rate for a in joints]
        jac = [p.applyfunc(lambda e, a=a: d_dangle(e, a)) for a in joints]
        acc = sp.zeros(3, 1)
        for j in range(len(joints)):
            for k, b in enumerate(joints):
                acc += jac[j].applyfunc(lambda e, b=b: d_dangle(e, b)) * thd[j] * thd[k]
        args = [a.s for a in joints] + [a.c for a in joints] + thd
        return sp.lambdify(args, list(acc), "numpy")  # entries: scalars, or arrays over many points

    def convert(
        self, t: np.ndarray, p: np.ndarray, v: np.ndarray, a: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Motor positions, rates and accelerations along the demand: the joint angles of all points
        at once (the inverse kinematics of :meth:`KinematicChain.inverse_kinematics_path`), or point
        by point when that path has a problem, so that the error names the first point that has it."""
        theta = self.chain.inverse_kinematics_path(p)
        try:
            q = None if theta is None else self.trans.motor_angles(theta)
        except OutOfRangeError:
            q = None
        if theta is None or q is None:
            return self._convert_point_by_point(t, p, v, a)
        return self._rates(t, theta, q, v, a)

    def _convert_point_by_point(
        self, t: np.ndarray, p: np.ndarray, v: np.ndarray, a: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`convert` with each point's joint angles from the previous point's: an unreachable
        point or a transmission dead point is an error naming its time (and point)."""
        theta = np.zeros((len(t), self.robot.n))
        q = np.zeros_like(theta)
        theta_prev = None
        for k in range(len(t)):
            try:
                theta[k] = self.chain.inverse_kinematics(p[k], near=theta_prev)
                q[k] = self.trans.motor_angles(theta[k])
            except OutOfRangeError as exc:
                mm = np.round(p[k] * 1000, 2).tolist()
                raise OutOfRangeError(f"demand at t = {t[k]:.4f} s, point {mm} mm: {exc}") from None
            self._dead_point(t[k : k + 1], q[k : k + 1])
            theta_prev = theta[k]
        return self._rates(t, theta, q, v, a)

    def _dead_point(self, t: np.ndarray, q: np.ndarray) -> np.ndarray:
        """The transmission ratios at ``q``; an error at the first time one of them vanishes."""
        r = self.trans.ratios(q)
        dead = np.flatnonzero(np.any(np.abs(r) < 1e-9, axis=1))
        if len(dead):
            raise OutOfRangeError(f"demand at t = {t[dead[0]]:.4f} s passes a transmission dead point")
        return r

    def _rates(
        self, t: np.ndarray, theta: np.ndarray, q: np.ndarray, v: np.ndarray, a: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Motor rates and accelerations along joint angles ``theta`` (motor angles ``q``) from the
        end point's velocity ``v`` and acceleration ``a``: least squares through the end point's
        Jacobian, then through the transmissions."""
        _, J = self.chain.end_points_and_jacobians(theta)
        pinv = np.linalg.pinv(J)  # the least-squares solutions, row by row
        thd = (pinv @ v[..., None])[..., 0]
        entries = self._quadratic_term(*np.sin(theta).T, *np.cos(theta).T, *thd.T)
        quad = np.stack([np.broadcast_to(np.asarray(x, dtype=float), len(t)) for x in entries], axis=1)
        thdd = (pinv @ (a - quad)[..., None])[..., 0]
        r = self._dead_point(t, q)
        dr = self.trans.ratio_derivatives(q)
        ud = thd / r
        udd = (thdd - dr * ud**2) / r
        B_inv = np.linalg.inv(self.trans.B)
        qd, qdd = ud @ B_inv.T, udd @ B_inv.T
        limits = self.robot.velocity_limits
        over = np.flatnonzero(np.any(np.abs(qd) > limits, axis=1))
        if len(over):
            k = over[0]
            raise OutOfRangeError(
                f"demand at t = {t[k]:.4f} s needs motor velocities {np.round(qd[k], 2).tolist()} "
                f"rad/s, beyond the motors' {limits.tolist()}"
            )
        return q, qd, qdd


def _sample_times(duration: float, dt: float) -> np.ndarray:
    return np.round(np.arange(0.0, duration + 0.5 * dt, dt), 12)


MM = 1e-3
STRAIGHT_LINE = np.array([[650, 0, -100], [0, 550, -100]]) * MM  # section 6.2, in 1 s
GOALPOST_STROKE = np.array([[150, 600, -100], [150, 600, -75], [-150, 600, -75], [-150, 600, -100]]) * MM
GOALPOST_PERIOD = 0.7  # s per forward-and-return cycle (two strokes)
CIRCLE_CENTRE, CIRCLE_RADIUS, CIRCLE_PERIOD = np.array([0, 550, -100]) * MM, 100 * MM, 0.8


def _goalpost(options: TrajectoryOptions, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    half = GOALPOST_PERIOD / 2
    strokes = (GOALPOST_STROKE, GOALPOST_STROKE[::-1])

    def cycle(tc: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        p, v, a = (np.zeros((len(tc), 3)) for _ in range(3))
        for i, stroke in enumerate(strokes):
            sel = (tc >= i * half) & (tc < (i + 1) * half) if i == 0 else tc >= half
            if np.any(sel):
                p[sel], v[sel], a[sel] = polyline_path(stroke, half, tc[sel] - i * half, options, "goalpost stroke")
        return p, v, a

    stroke_times = vertex_times(strokes[0], half, options, "goalpost stroke")
    times = np.concatenate([stroke_times, half + stroke_times[1:]])
    vertices = np.concatenate([strokes[0], strokes[1][1:]])
    corners = np.column_stack([times, vertices])
    if options.blend_corners:
        p, v, a = blended(lambda x: cycle(x)[:2], GOALPOST_PERIOD, options.blend_time, t)
    else:
        p, v, a = cycle(np.mod(t, GOALPOST_PERIOD))
    return p, v, a, corners


def _scaling_text(options: TrajectoryOptions) -> str:
    if options.time_scaling == "trapezoidal":
        return f"trapezoidal speed at {options.acceleration:g} m/s^2"
    return options.time_scaling.replace("_", " ")


def sprinta_test(
    robot: Robot, name: str, options: TrajectoryOptions | None = None, dt: float = DEMAND_PERIOD, cycles: int = 2
) -> Trajectory:
    """One of the three SPRINTA tests of modelling notes, section 3 (coordinates in mm there)."""
    options = options or TrajectoryOptions()
    scaling = _scaling_text(options)
    motion_end = None
    if name == "straight_line":
        t = _sample_times(1.0 + options.hold, dt)
        p, v, a = polyline_path(STRAIGHT_LINE, 1.0, t, options, "straight line")
        times = vertex_times(STRAIGHT_LINE, 1.0, options, "straight line")
        corners = np.column_stack([times, STRAIGHT_LINE])
        cycle, settle, motion_end = None, 0.0, 1.0
        desc = f"[650 0 -100] -> [0 550 -100] mm in 1 s ({scaling}), then {options.hold:g} s hold"
    elif name == "goalpost":
        t = _sample_times(cycles * GOALPOST_PERIOD, dt)
        p, v, a, corners = _goalpost(options, t)
        cycle, settle = GOALPOST_PERIOD, GOALPOST_PERIOD
        blend = (
            f", corners blended over {options.blend_time * 1000:g} ms" if options.blend_corners else ", sharp corners"
        )
        desc = (
            f"goalpost between [150 600 -100] and [-150 600 -100] mm, 25 mm high, {GOALPOST_PERIOD} s per "
            f"forward-and-return cycle ({scaling} along each stroke{blend}), {cycles} cycles"
        )
    elif name == "circle":
        t = _sample_times(cycles * CIRCLE_PERIOD, dt)
        w = 2 * math.pi / CIRCLE_PERIOD
        ph = w * t
        r = CIRCLE_RADIUS
        # vertical plane X-Z at Y = 550 mm ("front view")
        p = CIRCLE_CENTRE + r * np.stack([np.cos(ph), np.zeros_like(ph), np.sin(ph)], axis=1)
        v = r * w * np.stack([-np.sin(ph), np.zeros_like(ph), np.cos(ph)], axis=1)
        a = -r * w**2 * np.stack([np.cos(ph), np.zeros_like(ph), np.sin(ph)], axis=1)
        corners = np.zeros((0, 4))
        cycle, settle = CIRCLE_PERIOD, CIRCLE_PERIOD
        desc = (
            f"circle, centre [0 550 -100] mm, radius 100 mm, X-Z plane, {CIRCLE_PERIOD} s per turn at a constant "
            f"rate from the start, {cycles} turns"
        )
    else:
        raise ModelgenError(f"unknown SPRINTA test {name!r}" + did_you_mean(name, SPRINTA_TESTS))
    q, qd, qdd = CartesianToMotor(robot).convert(t, p, v, a)
    return Trajectory(
        name, robot.name, t, q, qd, qdd, p, cycle, settle, desc, motion_end, corners, options.time_scaling
    )


def chapter5(robot: Robot, dt: float = 2e-4) -> Trajectory:
    """Piecewise-differentiable joint demand for the 2-DOF arm, like figures 15-17.

    Both joints move with a quintic from rest to rest (joint 1: 0 -> 1 rad, joint 2: 0 -> -0.8
    rad in 1 s), hold for 1 s, and return in 1 s; then hold 1 s (regulation, where the offset
    of the error-indexed bounds shows).
    """
    t = _sample_times(4.0, dt)
    start, goal = np.array([0.0, 0.0]), np.array([1.0, -0.8])
    pts = np.array([start, goal, goal, start, start])
    q, qd, qdd = segments_path(pts, [1.0, 1.0, 1.0, 1.0], t)  # straight segments in joint space
    chain = KinematicChain(robot)
    point = np.array([chain.end_point_from_motors(x) for x in q])
    return Trajectory(
        "chapter5",
        robot.name,
        t,
        q,
        qd,
        qdd,
        point,
        None,
        0.0,
        "joint 1: 0 -> 1 rad, joint 2: 0 -> -0.8 rad (quintic, 1 s), hold 1 s, back in 1 s, hold 1 s",
    )


SWEEP_FRACTION = 0.25  # of each joint's range, at most SWEEP_MAX_RAD
SWEEP_MAX_RAD = 0.6


def joint_sweep(robot: Robot, dt: float = 1e-4) -> Trajectory:
    """A test for any arm: from the middle of every joint's range, all joints move together by a
    quarter of their range (at most 0.6 rad) with a quintic from rest to rest in 1.5 s, hold 0.5 s,
    return in 1.5 s and hold 0.5 s. Planned in joint space and mapped to the motors through the
    transmissions (q = f^-1(theta), qd = J^-1 theta', qdd = J^-1 (theta'' - Jdot qd))."""
    trans = Transmissions(robot)
    lo, hi = robot.joint_ranges[:, 0], robot.joint_ranges[:, 1]
    home = 0.5 * (lo + hi)
    goal = home + np.minimum(SWEEP_FRACTION * (hi - lo), SWEEP_MAX_RAD)
    t = _sample_times(4.0, dt)
    th, thd, thdd = segments_path(np.array([home, goal, goal, home, home]), [1.5, 0.5, 1.5, 0.5], t)
    q = trans.motor_angles(th)
    J = trans.jacobian(q)
    qd = np.linalg.solve(J, thd[..., None])[..., 0]
    qdd = np.linalg.solve(J, (thdd - trans.jacobian_dot_qd(q, qd))[..., None])[..., 0]
    point = KinematicChain(robot).end_points_from_motors(q)
    moved = ", ".join(f"{j} {d:+.3g}" for j, d in zip(robot.joint_names, goal - home))
    return Trajectory(
        "joint_sweep",
        robot.name,
        t,
        q,
        qd,
        qdd,
        point,
        None,
        0.0,
        f"from mid-range, every joint by ({moved}) rad with a quintic in 1.5 s, hold 0.5 s, back in 1.5 s, hold 0.5 s",
        motion_end=3.5,
    )


@dataclass(frozen=True)
class DemandSpec:
    """A named test: its demand, and why a robot cannot run it (None: it can)."""

    build: Callable[[Robot, TrajectoryOptions | None], Trajectory]
    problem: Callable[[Robot], str | None]


def _needs_joints(n: int, what: str) -> Callable[[Robot], str | None]:
    return lambda robot: None if robot.n == n else f"is {what} (this robot has {robot.n} joints)"


def _sprinta_builder(name: str) -> Callable[[Robot, TrajectoryOptions | None], Trajectory]:
    return lambda robot, options: sprinta_test(robot, name, options)


TESTS: dict[str, DemandSpec] = {
    **{name: DemandSpec(_sprinta_builder(name), _needs_joints(3, "a SPRINTA test")) for name in SPRINTA_TESTS},
    "chapter5": DemandSpec(lambda r, o: chapter5(r), _needs_joints(2, "for a 2-joint arm")),
    "joint_sweep": DemandSpec(lambda r, o: joint_sweep(r), lambda r: None),
}


def check_tests(robot: Robot, names: tuple[str, ...], source: str) -> None:
    """Every test of a study file can run on ``robot`` (a CSV is read and checked): a one-line
    error naming the study file and the test otherwise, before any work."""
    from modelgen.sim.user_trajectory import is_file_test

    for name in names:
        if is_file_test(name):
            make_trajectory(robot, name)
            continue
        spec = TESTS.get(name)
        problem = "is not a built-in test" + did_you_mean(name, TESTS) if spec is None else spec.problem(robot)
        if problem is not None:
            raise DescriptionError(source, "tests", f"{name!r} {problem}; a test may also be a CSV file, NAME.csv")


def make_trajectory(robot: Robot, name: str, options: TrajectoryOptions | None = None) -> Trajectory:
    """The test ``name`` with the time scaling of ``options`` (the study file's; default: constant speed);
    a name ending in .csv is a user's trajectory file (:mod:`modelgen.sim.user_trajectory`)."""
    from modelgen.sim.user_trajectory import is_file_test, read_csv_trajectory, resolve

    if is_file_test(name):
        return read_csv_trajectory(robot, resolve(robot, name), name)
    spec = TESTS.get(name)
    if spec is None:
        raise ModelgenError(
            f"unknown test {name!r}{did_you_mean(name, TESTS)} (built in: {', '.join(TESTS)}; or a CSV file, NAME.csv)"
        )
    problem = spec.problem(robot)
    if problem is not None:
        raise ModelgenError(f"trajectory {name!r} {problem}")
    # a demand is a pure function of the description, the test, its options and modelgen's code; its
    # inverse kinematics takes seconds point by point, and every process of a study, a build or a
    # test run needs the same few: kept in the cache root by the hash of what determines it
    key = _demand_key(robot, name, options)
    stored = stored_value("trajectories", key)
    if isinstance(stored, Trajectory) and stored.robot == robot.name:
        return stored
    traj = spec.build(robot, options)
    store_value("trajectories", key, traj, kept=TRAJECTORIES_KEPT)
    return traj


TRAJECTORIES_KEPT = 200  # demands in the cache root, the newest kept (a few hundred kB each)


def _demand_key(robot: Robot, name: str, options: TrajectoryOptions | None) -> str:
    import hashlib

    parts = [robot.data.model_dump_json(), name, repr(options), code_fingerprint(), np.__version__, sp.__version__]
    return hashlib.sha256("\0".join(parts).encode()).hexdigest()
