"""Frame chain of a robot description: symbolic frames, forward and inverse kinematics.

Frames are built as polynomials in sin/cos of the joint angles (link frames) or of the motor
angles (drive-shaft frames). Angular and linear velocities are propagated along the chain:

    R_child     = R_parent . R_fixed . Rot_axis(phi)
    p_child     = p_parent + R_parent t
    omega_child = omega_parent + R_parent R_fixed e_axis phi'
    v_child     = v_parent + omega_parent x (R_parent t)

all in base-frame coordinates (Z up, origin on the shoulder axis for the SPRINTA).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import sympy as sp
from numpy.typing import ArrayLike

from modelgen.description import Robot, rotation_matrix
from modelgen.description.robot import frame_axis
from modelgen.errors import OutOfRangeError
from modelgen.model.transmission import Transmissions
from modelgen.model.trigpoly import AngleSymbols, d_dangle, exact, sin_cos_combination

AXES = {"x": sp.Matrix([1, 0, 0]), "y": sp.Matrix([0, 1, 0]), "z": sp.Matrix([0, 0, 1])}


def exact_matrix(m: np.ndarray) -> sp.Matrix:
    return sp.Matrix(m.shape[0], m.shape[1], [exact(float(v)) for v in m.flat])


def axis_rotation(axis: str, s: sp.Expr, c: sp.Expr) -> sp.Matrix:
    i = "xyz".index(axis)
    j, k = (i + 1) % 3, (i + 2) % 3
    r = sp.eye(3)
    r[j, j], r[j, k], r[k, j], r[k, k] = c, -s, s, c
    return r


def vector_axis_rotation(u: sp.Matrix, s: sp.Expr, c: sp.Expr) -> sp.Matrix:
    """Rotation about the unit vector u by the angle whose sine and cosine are s, c (Rodrigues:
    I + s K + (1 - c) K^2, K the cross-product matrix of u)."""
    K = sp.Matrix([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
    return sp.eye(3) + s * K + (1 - c) * K * K


def frame_rotation(axis: str | np.ndarray, s: sp.Expr, c: sp.Expr) -> tuple[sp.Matrix, sp.Matrix]:
    """(rotation, unit axis) of a description frame's axis: a coordinate axis as before, a vector
    axis by Rodrigues' formula with its components as exact numbers."""
    if isinstance(axis, str):
        return axis_rotation(axis, s, c), AXES[axis]
    u = sp.Matrix([exact(float(x)) for x in axis])
    return vector_axis_rotation(u, s, c), u


@dataclass(frozen=True)
class FrameKinematics:
    name: str
    R: sp.Matrix  # orientation in the base frame
    p: sp.Matrix  # origin in the base frame (m)
    omega: sp.Matrix  # angular velocity in the base frame
    v: sp.Matrix  # origin velocity in the base frame
    moved_by: str  # "joints" or "motors"


class KinematicChain:
    def __init__(self, robot: Robot):
        self.robot = robot
        d = robot.data
        self.joints = {j: AngleSymbols.make(j, "th") for j in robot.joint_names}
        self.sliding = {j for j, p in zip(robot.joint_names, robot.prismatic) if p}
        self.motors = {m: AngleSymbols.make(m, "q") for m in robot.motor_names}
        zero = sp.zeros(3, 1)
        frames = {"base": FrameKinematics("base", sp.eye(3), zero, zero, zero, "fixed")}
        for fr in d.frames:
            parent = frames[fr.parent]
            coeffs = dict(fr.angle)
            moved_by = "joints" if all(k in self.joints for k in coeffs) else "motors"
            if moved_by == "motors" and fr.thesis_relative_to and d.variants.drive_velocity == "relative_to_waist":
                coeffs[fr.thesis_relative_to] = coeffs.get(fr.thesis_relative_to, 0) - 1
                coeffs = {k: v for k, v in coeffs.items() if v}
            angles = self.joints if moved_by == "joints" else self.motors
            s, c = sin_cos_combination(coeffs, angles)
            rate = sum(n * angles[k].rate for k, n in coeffs.items())
            r_fixed = exact_matrix(rotation_matrix(fr.fixed_rotation, str(robot.source), fr.name))
            t = sp.Matrix([exact(x) for x in fr.translation])
            rp_t = (parent.R * t).applyfunc(sp.expand)
            rot, unit = frame_rotation(fr.axis if isinstance(fr.axis, str) else frame_axis(fr), s, c)
            slide = [k for k in coeffs if k in self.sliding]
            if slide:  # a prismatic joint: its "s" symbol stands for the position (m); see _trig_args
                slider = self.joints[slide[0]]
                along = (parent.R * r_fixed * unit).applyfunc(sp.expand)
                R = (parent.R * r_fixed).applyfunc(sp.expand)
                p = (parent.p + rp_t + along * slider.s).applyfunc(sp.expand)
                omega = parent.omega
                v = (parent.v + parent.omega.cross(rp_t + along * slider.s) + along * slider.rate).applyfunc(sp.expand)
                frames[fr.name] = FrameKinematics(fr.name, R, p, omega, v, moved_by)
                continue
            R = (parent.R * r_fixed * rot).applyfunc(sp.expand)
            p = (parent.p + rp_t).applyfunc(sp.expand)
            omega = (parent.omega + parent.R * r_fixed * unit * rate).applyfunc(sp.expand)
            v = (parent.v + parent.omega.cross(rp_t)).applyfunc(sp.expand)
            frames[fr.name] = FrameKinematics(fr.name, R, p, omega, v, moved_by)
        self.frames = frames
        ep = robot.end_point
        f = frames[ep.frame]
        self.end_point = (f.p + f.R * sp.Matrix([exact(x) for x in ep.position])).applyfunc(sp.expand)
        self.end_rotation = f.R
        self.transmissions = Transmissions(robot)

    # numeric helpers ----------------------------------------------------------------------------
    def _trig_args(self):
        return [a.s for a in self.joints.values()] + [a.c for a in self.joints.values()]

    @cached_property
    def _end_point_fn(self):
        jac = sp.Matrix.hstack(*[self.end_point.applyfunc(lambda e, a=a: d_dangle(e, a)) for a in self.joints.values()])
        return sp.lambdify(self._trig_args(), [self.end_point, jac], modules="numpy", cse=True)

    def _trig_values(self, theta: np.ndarray) -> list:
        """The arguments of the lambdified functions: sin and cos of each joint angle, a prismatic
        joint's position in place of its sine and 1 for its cosine (so d_dangle is d/dposition)."""
        sliding = np.array(self.robot.prismatic)
        s, c = np.sin(theta), np.cos(theta)
        if sliding.any():
            s, c = np.where(sliding, theta, s), np.where(sliding, 1.0, c)
        if s.ndim == 1:
            # one state (inverse kinematics' Newton steps, thousands a demand): the same values as
            # Python floats, which the lambdified arithmetic takes at a tenth of NumPy scalars' cost
            return [*s.tolist(), *c.tolist()]
        return [*np.moveaxis(s, -1, 0), *np.moveaxis(c, -1, 0)]

    def _call_trig(self, fn, theta):
        return fn(*self._trig_values(np.asarray(theta, dtype=float)))

    def end_point_position(self, theta: ArrayLike) -> np.ndarray:
        """Forward kinematics (m) of the end point from joint angles (rad)."""
        p = self._call_trig(self._end_points_fn, theta)
        return np.array(p, dtype=float).reshape(3)

    def end_point_jacobian(self, theta: ArrayLike) -> np.ndarray:
        _, j = self._call_trig(self._end_point_fn, theta)
        return np.array(j, dtype=float).reshape(3, len(self.joints))

    def end_point_from_motors(self, q: ArrayLike) -> np.ndarray:
        return self.end_point_position(self.transmissions.joint_angles(q))

    def end_points_from_motors(self, q: ArrayLike) -> np.ndarray:
        """:meth:`end_point_from_motors` of many motor-angle rows at once, (m, 3); the same arithmetic
        element by element."""
        theta = np.asarray(self.transmissions.joint_angles(q), dtype=float)
        p = self._end_points_fn(*self._trig_values(theta))
        return np.stack([np.broadcast_to(np.asarray(c, dtype=float), len(theta)) for c in p], axis=1)

    @cached_property
    def _end_frame_fn(self):
        """The end frame's R, p, its Jacobian in joint rates (from the frames' velocity expressions,
        not from differentiating the pose) and the classical acceleration at zero joint acceleration
        (the time derivative of those velocities along the rates), lambdified."""
        ep = self.robot.end_point
        f = self.frames[ep.frame]
        arm = f.R * sp.Matrix([exact(x) for x in ep.position])
        twist = sp.Matrix.vstack((f.v + f.omega.cross(arm)).applyfunc(sp.expand), f.omega)
        rates = [a.rate for a in self.joints.values()]
        J = twist.jacobian(rates)
        bias = sum(
            (twist.applyfunc(lambda e, a=a: d_dangle(e, a)) * a.rate for a in self.joints.values()), sp.zeros(6, 1)
        )
        return sp.lambdify([*self._trig_args(), *rates], [f.R, self.end_point, J, bias], modules="numpy", cse=True)

    def end_frame(self, theta: ArrayLike, theta_rate: ArrayLike) -> tuple[np.ndarray, ...]:
        """(R, p, J (6 x n, [v; omega] per joint rate, base frame), J' theta_rate) at one state: the
        reference the generated end_pose, end_jacobian and end_jacobian_dot_qd are checked against
        (through the transmissions: J_motor = J dtheta/dq)."""
        out = self._end_frame_fn(*self._trig_values(np.asarray(theta, dtype=float)), *np.asarray(theta_rate, float))
        R, p, J, bias = (np.array(x, dtype=float) for x in out)
        return R, p.reshape(3), J.reshape(6, len(self.joints)), bias.reshape(6)

    @cached_property
    def _end_points_fn(self):
        return sp.lambdify(self._trig_args(), list(self.end_point), modules="numpy", cse=True)

    @cached_property
    def _frame_fns(self):
        out = {}
        for name, f in self.frames.items():
            if name == "base" or f.moved_by != "joints":
                continue
            out[name] = sp.lambdify(self._trig_args(), [f.R, f.p], modules="numpy")
        return out

    def frame_transforms(self, theta: ArrayLike) -> dict[str, np.ndarray]:
        """Homogeneous 4x4 transform of each link frame in the base frame (appendix A frames)."""
        out = {}
        for name, fn in self._frame_fns.items():
            R, p = self._call_trig(fn, theta)
            T = np.eye(4)
            T[:3, :3] = np.array(R, dtype=float)
            T[:3, 3] = np.array(p, dtype=float).reshape(3)
            out[name] = T
        return out

    # inverse kinematics ---------------------------------------------------------------------------
    def _in_range(self, theta, tol=1e-9):
        rng = self.robot.joint_ranges
        return bool(np.all(theta >= rng[:, 0] - tol) and np.all(theta <= rng[:, 1] + tol))

    def _wrap_into_range(self, theta):
        rng = self.robot.joint_ranges
        out = theta.copy()
        for i in range(len(out)):
            if not self.robot.prismatic[i] and rng[i, 1] - rng[i, 0] >= 2 * math.pi - 1e-12:
                lo = rng[i, 0]
                out[i] = lo + (out[i] - lo) % (2 * math.pi)
        return out

    def _newton(self, target, theta0, iterations=60):
        theta = np.array(theta0, dtype=float)
        for _ in range(iterations):
            p, j = self._call_trig(self._end_point_fn, theta)
            err = np.array(p, dtype=float).reshape(3) - target
            if np.linalg.norm(err) < 1e-13:
                return theta, np.linalg.norm(err)
            jm = np.array(j, dtype=float).reshape(3, len(theta))
            # damped least squares: robust near the workspace boundary and for planar arms
            lam = 1e-12 + 1e-3 * min(1.0, float(np.linalg.norm(err)))
            step = np.linalg.solve(jm.T @ jm + lam * np.eye(len(theta)), jm.T @ err)
            theta = theta - step
        p = self.end_point_position(theta)
        return theta, float(np.linalg.norm(p - target))

    def inverse_kinematics(self, point: ArrayLike, near: ArrayLike | None = None, tol: float = 1e-10) -> np.ndarray:
        """Joint angles (rad) placing the end point at ``point`` (m), inside the joint ranges.

        Tries ``near`` first (trajectory continuity), then a grid of seeds over the joint
        ranges; of the in-range solutions the one closest to ``near`` is returned.
        Raises OutOfRangeError when no solution exists or none is inside the limits.
        """
        target = np.asarray(point, dtype=float).reshape(3)
        if near is not None:
            th, res = self._newton(target, near)
            th = self._wrap_into_range(th)
            if res < tol and self._in_range(th) and np.linalg.norm(th - near) < 0.5:
                return th
        rng = self.robot.joint_ranges
        axes = [np.linspace(lo + 0.05 * (hi - lo), hi - 0.05 * (hi - lo), 5) for lo, hi in rng]
        seeds = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(rng))
        found, reached = [], []
        for seed in seeds:
            th, res = self._newton(target, seed)
            if res < tol:
                th = self._wrap_into_range(th)
                reached.append(th)
                if self._in_range(th):
                    found.append(np.clip(th, rng[:, 0], rng[:, 1]))
        mm = np.round(target * 1000, 3).tolist()
        if not found:
            if reached:
                deg = np.round(np.degrees(reached[0]), 3).tolist()
                raise OutOfRangeError(
                    f"point {mm} mm is reachable only outside the joint ranges (e.g. joint angles {deg} deg)"
                )
            raise OutOfRangeError(f"point {mm} mm is not reachable by the arm")
        ref = np.asarray(near, dtype=float) if near is not None else np.mean(rng, axis=1)
        return min(found, key=lambda t: float(np.linalg.norm(t - ref)))

    @cached_property
    def _end_point_entries_fn(self):
        """The end point and its Jacobian's entries as one flat list (each a scalar or an array)."""
        jac = sp.Matrix.hstack(*[self.end_point.applyfunc(lambda e, a=a: d_dangle(e, a)) for a in self.joints.values()])
        return sp.lambdify(self._trig_args(), [*self.end_point, *jac], modules="numpy", cse=True)

    def end_points_and_jacobians(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """End points (m, 3) and Jacobians (m, 3, n) of many joint-angle rows (m, n) at once."""
        theta = np.asarray(theta, dtype=float)
        m, n = theta.shape
        flat = self._end_point_entries_fn(*self._trig_values(theta))
        out = np.stack([np.broadcast_to(np.asarray(e, dtype=float), m) for e in flat], axis=1)
        return out[:, :3], out[:, 3:].reshape(m, 3, n)

    def _newton_rows(
        self, targets: np.ndarray, theta0: np.ndarray, iterations: int = 60
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`_newton` on many rows at once, each row stepping until its own error is below
        1e-13; the rows' final errors."""
        theta = np.array(theta0, dtype=float)
        n = theta.shape[1]
        active = np.arange(len(theta))
        for _ in range(iterations):
            if not len(active):
                break
            p, jm = self.end_points_and_jacobians(theta[active])
            err = p - targets[active]
            norm = np.linalg.norm(err, axis=1)
            go = norm >= 1e-13
            active, err, norm, jm = active[go], err[go], norm[go], jm[go]
            lam = 1e-12 + 1e-3 * np.minimum(1.0, norm)
            jt = np.swapaxes(jm, 1, 2)
            a = jt @ jm + lam[:, None, None] * np.eye(n)
            theta[active] -= np.linalg.solve(a, (jt @ err[..., None]))[..., 0]
        p, _ = self.end_points_and_jacobians(theta)
        return theta, np.linalg.norm(p - targets, axis=1)

    def inverse_kinematics_path(self, points: ArrayLike, every: int = 32, tol: float = 1e-10) -> np.ndarray | None:
        """Joint angles (m, n) along a path of end points (m, 3), as :meth:`inverse_kinematics` point
        after point from the previous solution would give them: every ``every``-th point so, the
        points between by Newton's method on all of them at once from the angles interpolated
        between those. None when any point is not reached, leaves the joint ranges or jumps by 0.5
        rad or more from the one before (the caller then solves point by point, whose errors name
        the point)."""
        points = np.asarray(points, dtype=float)
        m = len(points)
        anchors = sorted(set(range(0, m, every)) | {m - 1})
        solved, prev = [], None
        try:
            for k in anchors:
                prev = self.inverse_kinematics(points[k], near=prev, tol=tol)
                solved.append(prev)
        except OutOfRangeError:
            return None
        seeds = np.stack([np.interp(np.arange(m), anchors, col) for col in np.array(solved).T], axis=1)
        inner = np.setdiff1d(np.arange(m), anchors)
        theta = seeds.copy()
        if len(inner):
            theta[inner], residual = self._newton_rows(points[inner], seeds[inner])
            if not np.all(residual < tol):
                return None
            theta[inner] = self._wrap_rows_into_range(theta[inner])
        rng = self.robot.joint_ranges
        inside = np.all((theta >= rng[:, 0] - 1e-9) & (theta <= rng[:, 1] + 1e-9))
        if not inside or np.any(np.linalg.norm(np.diff(theta, axis=0), axis=1) >= 0.5):
            return None
        return theta

    def _wrap_rows_into_range(self, theta: np.ndarray) -> np.ndarray:
        rng = self.robot.joint_ranges
        out = theta.copy()
        for i in range(out.shape[1]):
            if not self.robot.prismatic[i] and rng[i, 1] - rng[i, 0] >= 2 * math.pi - 1e-12:
                lo = rng[i, 0]
                out[:, i] = lo + (out[:, i] - lo) % (2 * math.pi)
        return out

    def motor_angles_for_point(self, point: ArrayLike, near_motor: ArrayLike | None = None) -> np.ndarray:
        near = None if near_motor is None else self.transmissions.joint_angles(near_motor)
        theta = self.inverse_kinematics(point, near=near)
        return self.transmissions.motor_angles(theta)
