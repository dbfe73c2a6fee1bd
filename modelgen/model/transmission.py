"""Transmission laws between motor shafts and joints (thesis eq. 21, 118-119).

Each joint angle is ``theta = law(u)`` of one input angle ``u = input_offset + sum_j b_j q_j``,
a fixed integer combination of motor angles (the SPRINTA's drives turn with q2 - q1 and
q3 - q1). A law gives, for an input angle, the output, the reduction ratio ``r = dtheta/du``
and its derivative ``r' = d2theta/du2``, in three forms:

* numeric (numpy, vectorised) for the reference simulation and the tests,
* closed form in sin(u), cos(u) and one square root, with no atan or tan, which is what the
  generated C evaluates, and
* the literal atan law as a SymPy expression, for the independent direct derivation.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import sympy as sp
from numpy.typing import ArrayLike

from modelgen.description import Robot, Transmission
from modelgen.description.robot import DirectTransmission, GimbalDriveTransmission, LinearTransmission
from modelgen.errors import OutOfRangeError


@dataclass(frozen=True)
class GimbalDrive:
    """theta = output_offset + atan(sign * tan(gradient) * cos(u)), u restricted to a branch."""

    output_offset: float  # rad
    gradient: float  # rad
    sign: int
    branch: tuple[float, float]  # rad, a half turn [k pi, (k+1) pi]

    constant_ratio = None  # the ratio varies with the input angle
    input_scale = 1.0  # the closed form takes sin and cos of input_scale * u

    @property
    def k(self) -> float:
        return math.tan(self.gradient)

    @property
    def output_range(self) -> tuple[float, float]:
        return (self.output_offset - self.gradient, self.output_offset + self.gradient)

    def output(self, u: ArrayLike) -> Any:
        return self.output_offset + np.arctan(self.sign * self.k * np.cos(u))

    def ratio(self, u: ArrayLike) -> Any:
        k, c = self.k, np.cos(u)
        return -self.sign * k * np.sin(u) / (1.0 + k * k * c * c)

    def ratio_derivative(self, u: ArrayLike) -> Any:
        k, s, c = self.k, np.sin(u), np.cos(u)
        d = 1.0 + k * k * c * c
        return -self.sign * k * c * (d + 2.0 * k * k * s * s) / (d * d)

    def inverse(self, theta: ArrayLike, what: str = "joint angle") -> Any:
        """Input angle on the configured branch giving output ``theta``; rejects angles outside the output range."""
        theta = np.asarray(theta, dtype=float)
        lo, hi = self.output_range
        bad = ~((theta >= lo - 1e-12) & (theta <= hi + 1e-12))
        if np.any(bad):
            t = float(np.atleast_1d(theta)[np.atleast_1d(bad)][0])
            raise OutOfRangeError(
                f"{what} {math.degrees(t):.6g} deg is outside the gimbal drive's output range "
                f"[{math.degrees(lo):.6g}, {math.degrees(hi):.6g}] deg"
            )
        cos_u = np.clip(np.tan(theta - self.output_offset) / (self.sign * self.k), -1.0, 1.0)
        base = np.arccos(cos_u)  # in [0, pi]
        k_turn = round(self.branch[0] / math.pi)
        # cos is even and 2 pi periodic: on [k pi, (k+1) pi] the solution is k pi + acos or its mirror
        if k_turn % 2 == 0:
            return k_turn * math.pi + base
        return (k_turn + 1) * math.pi - base

    # symbolic forms ---------------------------------------------------------------------------
    def auxiliaries(self, su: Any, cu: Any) -> list[Any]:
        """The one value the closed form is written in: 1/(1 + k^2 cos^2 u) (= cos^2 a below)."""
        return [1 / (1 + sp.Float(self.k, 17) ** 2 * cu**2)]

    def closed_form(self, su: Any, cu: Any, aux: list[Any] | None = None) -> Any:
        """(sin theta, cos theta, r, r') from sin(u), cos(u) with one sqrt and no atan/tan.

        With a = atan(sign k cos u): cos a = 1/sqrt(1 + k^2 cos^2 u) and sin a = sign k cos u cos a.
        Everything is written in e = 1/(1 + k^2 cos^2 u): cos a = sqrt(e), r and r' are polynomials
        in e. Given ``aux`` (a symbol standing for :meth:`auxiliaries`), the law costs one division
        and, where sin or cos theta is used, one square root; dividing by 1 + k^2 cos^2 u, its square
        and its root separately would cost three divisions (14 Cortex-M4F cycles each, a multiply 1).
        """
        k = sp.Float(self.k, 17)
        so, co = sp.Float(math.sin(self.output_offset), 17), sp.Float(math.cos(self.output_offset), 17)
        e = (aux or self.auxiliaries(su, cu))[0]
        ca = sp.sqrt(e)
        sa = self.sign * k * cu * ca
        s_theta = so * ca + co * sa
        c_theta = co * ca - so * sa
        r = -self.sign * k * su * e
        dr = -self.sign * k * cu * (e + 2 * k**2 * su**2 * e**2)
        return s_theta, c_theta, r, dr

    def trig_argument(self, u: Any) -> Any:
        return u

    def sympy_law(self, u: Any) -> Any:
        return sp.Float(self.output_offset, 17) + sp.atan(self.sign * sp.tan(sp.Float(self.gradient, 17)) * sp.cos(u))


@dataclass(frozen=True)
class DirectDrive:
    """theta = output_offset + u (waist, planar arm)."""

    output_offset: float = 0.0

    output_range = (-math.inf, math.inf)
    constant_ratio = sp.Integer(1)
    input_scale = 1.0

    def output(self, u: ArrayLike) -> Any:
        return self.output_offset + np.asarray(u, dtype=float)

    def ratio(self, u: ArrayLike) -> Any:
        return np.ones_like(np.asarray(u, dtype=float))

    def ratio_derivative(self, u: ArrayLike) -> Any:
        return np.zeros_like(np.asarray(u, dtype=float))

    def inverse(self, theta: ArrayLike, what: str = "joint angle") -> Any:
        return np.asarray(theta, dtype=float) - self.output_offset

    def auxiliaries(self, su: Any, cu: Any) -> list[Any]:
        return []

    def closed_form(self, su: Any, cu: Any, aux: list[Any] | None = None) -> Any:
        so, co = math.sin(self.output_offset), math.cos(self.output_offset)
        if self.output_offset == 0.0:
            return su, cu, sp.Integer(1), sp.Integer(0)
        return so * cu + co * su, co * cu - so * su, sp.Integer(1), sp.Integer(0)

    def trig_argument(self, u: Any) -> Any:
        return u

    def sympy_law(self, u: Any) -> Any:
        return sp.Float(self.output_offset, 17) + u if self.output_offset else u


@dataclass(frozen=True)
class LinearDrive:
    """theta = output_offset + u / reduction: a gear or belt of constant ratio (a URDF
    SimpleTransmission's mechanicalReduction, motor turns per joint turn; negative reverses)."""

    reduction: float
    output_offset: float = 0.0

    output_range = (-math.inf, math.inf)

    @property
    def constant_ratio(self) -> sp.Expr:
        return sp.Float(1.0 / self.reduction, 17)

    @property
    def input_scale(self) -> float:
        return 1.0 / self.reduction

    def trig_argument(self, u: Any) -> Any:
        return u * sp.Float(self.input_scale, 17)

    def output(self, u: ArrayLike) -> Any:
        return self.output_offset + np.asarray(u, dtype=float) / self.reduction

    def ratio(self, u: ArrayLike) -> Any:
        return np.full_like(np.asarray(u, dtype=float), 1.0 / self.reduction)

    def ratio_derivative(self, u: ArrayLike) -> Any:
        return np.zeros_like(np.asarray(u, dtype=float))

    def inverse(self, theta: ArrayLike, what: str = "joint angle") -> Any:
        return (np.asarray(theta, dtype=float) - self.output_offset) * self.reduction

    def auxiliaries(self, su: Any, cu: Any) -> list[Any]:
        return []

    def closed_form(self, su: Any, cu: Any, aux: list[Any] | None = None) -> Any:
        """(sin theta, cos theta, r, r') from the sin and cos of ``trig_argument(u)`` = u / reduction."""
        s, c, _, _ = DirectDrive(self.output_offset).closed_form(su, cu)
        return s, c, self.constant_ratio, sp.Integer(0)

    def sympy_law(self, u: Any) -> Any:
        return sp.Float(self.output_offset, 17) + u / sp.Float(self.reduction, 17)


Law = GimbalDrive | DirectDrive | LinearDrive


def _gimbal_drive(t: GimbalDriveTransmission) -> tuple[Law, float]:
    law = GimbalDrive(
        math.radians(t.output_offset_deg),
        math.radians(t.gradient_deg),
        t.sign,
        (math.radians(t.branch_deg[0]), math.radians(t.branch_deg[1])),
    )
    return law, math.radians(t.input_offset_deg)


# each transmission schema's law and input offset (rad): a new type adds its schema
# (description/robot.py) and one entry here
LAWS: dict[type, Callable[[Any], tuple[Law, float]]] = {
    DirectTransmission: lambda t: (DirectDrive(math.radians(t.output_offset_deg)), 0.0),
    LinearTransmission: lambda t: (LinearDrive(t.reduction, math.radians(t.output_offset_deg)), 0.0),
    GimbalDriveTransmission: _gimbal_drive,
}


def make_law(t: Transmission) -> tuple[Law, float]:
    """The law of a transmission and its input offset (rad)."""
    return LAWS[type(t)](t)


@dataclass(frozen=True)
class JointTransmission:
    joint: str
    law: Law
    input_coefficients: np.ndarray  # over motors
    input_offset: float  # rad


class Transmissions:
    """All of a robot's transmissions: motor angles <-> joint angles, Jacobian and its derivative."""

    def __init__(self, robot: Robot):
        self.robot = robot
        motors = robot.motor_names
        self.items: list[JointTransmission] = []
        for joint in robot.joint_names:
            t = robot.transmission_for(joint)
            b = np.array([float(t.input.get(m, 0)) for m in motors])
            law, input_offset = make_law(t)
            self.items.append(JointTransmission(joint, law, b, input_offset))
        self.B = np.array([it.input_coefficients for it in self.items])  # u = B q + offsets
        if abs(np.linalg.det(self.B)) < 1e-12:
            raise OutOfRangeError(f"{robot.source}: transmissions: the input combinations are not independent")
        self.offsets = np.array([it.input_offset for it in self.items])

    @property
    def n(self) -> int:
        return len(self.items)

    def inputs(self, q: ArrayLike) -> np.ndarray:
        """Input angles u (..., n) of the laws from motor angles q (..., n)."""
        return np.asarray(q, dtype=float) @ self.B.T + self.offsets

    def joint_angles(self, q: ArrayLike) -> np.ndarray:
        u = self.inputs(q)
        return np.stack([it.law.output(u[..., i]) for i, it in enumerate(self.items)], axis=-1)

    def ratios(self, q: ArrayLike) -> np.ndarray:
        u = self.inputs(q)
        return np.stack([it.law.ratio(u[..., i]) for i, it in enumerate(self.items)], axis=-1)

    def ratio_derivatives(self, q: ArrayLike) -> np.ndarray:
        u = self.inputs(q)
        return np.stack([it.law.ratio_derivative(u[..., i]) for i, it in enumerate(self.items)], axis=-1)

    def jacobian(self, q: ArrayLike) -> np.ndarray:
        """J = dtheta/dq, shape (..., n, n): row i is r_i(u_i) * b_i."""
        return self.ratios(q)[..., :, None] * self.B

    def jacobian_dot_qd(self, q: ArrayLike, qd: ArrayLike) -> np.ndarray:
        """J' q' = r'(u) * (u')^2 with u' = B q'."""
        ud = np.asarray(qd, dtype=float) @ self.B.T
        return self.ratio_derivatives(q) * ud * ud

    def motor_angles(self, theta: ArrayLike) -> np.ndarray:
        """Motor angles from joint angles on the configured branches (raises OutOfRangeError)."""
        theta = np.asarray(theta, dtype=float)
        u = np.stack([it.law.inverse(theta[..., i], f"{it.joint} angle") for i, it in enumerate(self.items)], axis=-1)
        return (u - self.offsets) @ np.linalg.inv(self.B).T

    # encoder conversions ------------------------------------------------------------------------
    def counts_from_radians(self, q: ArrayLike) -> np.ndarray:
        return np.asarray(q, dtype=float) * self.robot.counts_per_unit

    def radians_from_counts(self, counts: ArrayLike) -> np.ndarray:
        return np.asarray(counts, dtype=float) / self.robot.counts_per_unit
