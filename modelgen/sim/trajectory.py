"""Demand trajectories: the thesis's SPRINTA tests (section 6.2) and the chapter 5 joint demand.

Cartesian tests are straight segments ("rectilinear interpolation") with a quintic
(minimum-jerk) time scaling per segment, s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5, so position,
velocity and acceleration are continuous (zero velocity and acceleration at every corner). The
circle is traversed at constant angular rate, which is smooth and periodic. Points are mapped
to motor coordinates by inverse kinematics and the inverse transmissions; velocities and
accelerations through the end-point and transmission Jacobians (exact, not differenced).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import sympy as sp
from numpy.typing import ArrayLike

from modelgen.description import Robot
from modelgen.errors import OutOfRangeError
from modelgen.model.kinematics import KinematicChain
from modelgen.model.transmission import Transmissions
from modelgen.model.trigpoly import d_dangle

SPRINTA_TESTS = ("straight_line", "goalpost", "circle")
PLANAR2_TESTS = ("chapter5",)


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
        """Demand (q, qd, qdd) at time t by linear interpolation of the sampled demand."""
        k = np.clip(np.searchsorted(self.t, t) - 1, 0, len(self.t) - 2)
        a = (t - self.t[k]) / (self.t[k + 1] - self.t[k])
        a = min(max(a, 0.0), 1.0)
        mix = lambda x: (1 - a) * x[k] + a * x[k + 1]  # noqa: E731
        return mix(self.q), mix(self.qd), mix(self.qdd)


def quintic(tau: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    tau = np.clip(tau, 0.0, 1.0)
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    ds = 30 * tau**2 * (1 - tau) ** 2
    dds = 60 * tau * (1 - tau) * (1 - 2 * tau)
    return s, ds, dds


def segments_path(
    points: np.ndarray, durations: list[float], t: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Piecewise straight path through ``points`` (any dimension) with a quintic scaling per segment."""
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
        return sp.lambdify(args, acc, "numpy")

    def convert(
        self, t: np.ndarray, p: np.ndarray, v: np.ndarray, a: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = self.robot.n
        q = np.zeros((len(t), n))
        qd = np.zeros_like(q)
        qdd = np.zeros_like(q)
        theta_prev = None
        B_inv = np.linalg.inv(self.trans.B)
        for k in range(len(t)):
            try:
                theta = self.chain.inverse_kinematics(p[k], near=theta_prev)
                qk = self.trans.motor_angles(theta)
            except OutOfRangeError as exc:
                mm = np.round(p[k] * 1000, 2).tolist()
                raise OutOfRangeError(f"demand at t = {t[k]:.4f} s, point {mm} mm: {exc}") from None
            J = self.chain.end_point_jacobian(theta)
            thd = np.linalg.lstsq(J, v[k], rcond=None)[0]
            quad = np.array(self._quadratic_term(*np.sin(theta), *np.cos(theta), *thd), dtype=float).ravel()
            thdd = np.linalg.lstsq(J, a[k] - quad, rcond=None)[0]
            r = self.trans.ratios(qk)
            dr = self.trans.ratio_derivatives(qk)
            if np.any(np.abs(r) < 1e-9):
                raise OutOfRangeError(f"demand at t = {t[k]:.4f} s passes a transmission dead point")
            ud = thd / r
            udd = (thdd - dr * ud**2) / r
            q[k], qd[k], qdd[k] = qk, B_inv @ ud, B_inv @ udd
            theta_prev = theta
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


def sprinta_test(robot: Robot, name: str, dt: float = 5e-4, cycles: int = 2) -> Trajectory:
    """One of the three SPRINTA tests of MODELLING.md section 3 (coordinates in mm there)."""
    mm = 1e-3
    if name == "straight_line":
        hold = 0.5
        t = _sample_times(1.0 + hold, dt)
        pts = np.array([[650, 0, -100], [0, 550, -100]]) * mm
        p, v, a = segments_path(pts, [1.0], t)
        cycle, settle, desc = None, 0.0, "[650 0 -100] -> [0 550 -100] mm in 1 s (quintic), then 0.5 s hold"
    elif name == "goalpost":
        period, lift, ramp = 0.7, 25 * mm, 0.25
        half = period / 2
        t = _sample_times(cycles * period, dt)
        tc = np.mod(t, period)
        forward = tc < half
        tau_h = np.where(forward, tc, tc - half) / half
        s, ds, dds = quintic(tau_h)
        x0 = np.where(forward, 150 * mm, -150 * mm)
        dx = np.where(forward, -300 * mm, 300 * mm)
        # lift over the first quarter of each stroke, lower over the last: the corners are blended
        # (rest-to-rest at every corner would ask 68 N m of the 39 N m waist motor in 0.7 s)
        up, dup, ddup = quintic(tau_h / ramp)
        dn, ddn, dddn = quintic((tau_h - (1 - ramp)) / ramp)
        z = -100 * mm + lift * (up - dn)
        vz = lift * (dup - ddn) / (ramp * half)
        az = lift * (ddup - dddn) / (ramp * half) ** 2
        p = np.stack([x0 + s * dx, np.full_like(t, 600 * mm), z], axis=1)
        v = np.stack([ds / half * dx, np.zeros_like(t), vz], axis=1)
        a = np.stack([dds / half**2 * dx, np.zeros_like(t), az], axis=1)
        cycle, settle = period, period
        desc = (
            f"goalpost between [150 600 -100] and [-150 600 -100] mm, 25 mm high, {period} s per "
            f"forward-and-return cycle, {cycles} cycles; quintic strokes, lift and lowering blended "
            f"over the first and last {int(ramp * 100)} % of each stroke"
        )
    elif name == "circle":
        period, radius = 0.8, 100 * mm
        centre = np.array([0, 550, -100]) * mm
        t = _sample_times(cycles * period, dt)
        w = 2 * math.pi / period
        ph = w * t
        # vertical plane X-Z at Y = 550 mm ("front view")
        p = centre + radius * np.stack([np.cos(ph), np.zeros_like(ph), np.sin(ph)], axis=1)
        v = radius * w * np.stack([-np.sin(ph), np.zeros_like(ph), np.cos(ph)], axis=1)
        a = -radius * w**2 * np.stack([np.cos(ph), np.zeros_like(ph), np.sin(ph)], axis=1)
        cycle, settle = period, period
        desc = f"circle, centre [0 550 -100] mm, radius 100 mm, X-Z plane, {period} s per turn, {cycles} turns"
    else:
        raise OutOfRangeError(f"unknown SPRINTA test {name!r} (known: {', '.join(SPRINTA_TESTS)})")
    q, qd, qdd = CartesianToMotor(robot).convert(t, p, v, a)
    return Trajectory(name, robot.name, t, q, qd, qdd, p, cycle, settle, desc)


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


def make_trajectory(robot: Robot, name: str) -> Trajectory:
    if name in PLANAR2_TESTS:
        if robot.n != 2:
            raise OutOfRangeError(f"trajectory {name!r} is for a 2-joint arm")
        return chapter5(robot)
    return sprinta_test(robot, name)
