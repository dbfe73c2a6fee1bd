"""The catalogue of generated model functions, declared once: names, ports, units and docs, and
which expression of a route's ``ModelExpressions`` each output is. Every derivation route goes
through it, so both routes' packages offer the same API (the Lagrangian route's packages, the
Newton-Euler route's and the joint-space packages of ``modelgen urdf``).

Every function takes and returns the coordinates' SI units; matrices are returned flat in
row-major order.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import casadi as ca

from modelgen.model.interfaces import ModelExpressions
from modelgen.model.spec import FunctionSpec, Port, ldlt_solve, row_major

# the simplified models' constants are fitted to the full model's numeric reference
SIMPLIFIED_ROUTE = "constants fitted to the full model (model/simplified.py)"


@dataclass(frozen=True)
class Coordinates:
    """The coordinates a package's functions are in: the units and words of their ports."""

    q: tuple[str, str]  # (unit, doc) of positions
    qd: tuple[str, str]
    qdd: tuple[str, str]
    tau: tuple[str, str]
    mass_unit: str
    coriolis_unit: str
    prefix: str  # how the docs name the space ("" for motor coordinates, the package's default)


MOTOR = Coordinates(
    q=("rad", "motor shaft angles"),
    qd=("rad/s", "motor shaft velocities"),
    qdd=("rad/s^2", "motor shaft accelerations"),
    tau=("N m", "motor torques"),
    mass_unit="kg m^2",
    coriolis_unit="N m s",
    prefix="",
)


def motor_space(linear: list[str]) -> Coordinates:
    """Motor coordinates; with linear motors (named), their positions in m and forces in N."""
    if not linear:
        return MOTOR
    which = ", ".join(linear)
    return Coordinates(
        q=(f"rad or m ({which})", "motor positions"),
        qd=("rad/s or m/s", "motor velocities"),
        qdd=("rad/s^2 or m/s^2", "motor accelerations"),
        tau=("N m or N", f"motor torques (forces for {which})"),
        mass_unit="kg m^2, kg m or kg",
        coriolis_unit="kg m^2/s (per motor unit)",
        prefix="",
    )


def joint_space(joints: str) -> Coordinates:
    """A joint-space chain (``modelgen urdf``): revolute and prismatic joints mixed."""
    return Coordinates(
        q=("rad or m (prismatic)", f"joint positions: {joints}"),
        qd=("rad/s or m/s", "joint velocities"),
        qdd=("rad/s^2 or m/s^2", "joint accelerations"),
        tau=("N m or N", "joint torques (forces for prismatic joints)"),
        mass_unit="kg m^2, kg m or kg",
        coriolis_unit="kg m^2/s (per joint unit)",
        prefix="joint-space ",
    )


@dataclass(frozen=True)
class Output:
    port: str
    size: str  # "n", "nn" or "3"
    unit: str  # "{tau}", "{mass}", "{coriolis}" are the coordinates' units
    doc: str  # "{tau}", "{qdd}" alone: the coordinates' own words for them
    expression: Callable[[ModelExpressions, dict[str, ca.SX]], Any]


@dataclass(frozen=True)
class Entry:
    name: str
    inputs: tuple[str, ...]  # of "q", "qd", "qdd", "tau"
    outputs: tuple[Output, ...]
    doc: str
    needs: tuple[str, ...] = ()  # the ModelExpressions fields it reads that a route may leave out


def _forward_dynamics(e: ModelExpressions, sym: dict[str, ca.SX]) -> Any:
    assert e.coriolis is not None  # the entry needs it
    rhs = sym["tau"] - e.coriolis - e.G
    return ldlt_solve(e.M, rhs if e.friction is None else rhs - e.friction)


def end_jacobian(e: ModelExpressions) -> Any:
    """The end frame's geometric Jacobian in the base frame, 6 x n: rows 0-2 the end point's linear
    velocity, rows 3-5 the frame's angular velocity (omega = vee(dR/dt R^T)), per motor velocity."""
    assert e.end_point is not None and e.end_rotation is not None
    R = e.end_rotation
    dR = ca.jacobian(ca.vec(R), e.q)  # column-major vec, as reshape reads it back
    omega = []
    for i in range(e.n):
        W = ca.mtimes(ca.reshape(dR[:, i], 3, 3), R.T)
        omega.append(ca.vertcat(W[2, 1], W[0, 2], W[1, 0]))
    return ca.vertcat(ca.jacobian(e.end_point, e.q), ca.horzcat(*omega))


def _jacobian_dot_qd(e: ModelExpressions, sym: dict[str, ca.SX]) -> Any:
    """J'(q, qd) qd = d(J qd)/dq qd: the end frame's classical acceleration at zero motor acceleration."""
    return ca.jtimes(ca.mtimes(end_jacobian(e), e.qd), e.q, e.qd)


CATALOGUE: tuple[Entry, ...] = (
    Entry("inverse_dynamics", ("q", "qd", "qdd"), (Output("tau", "n", "{tau}", "{tau}", lambda e, s: e.tau),),
          "{full}inverse dynamics tau = M(q) qdd + C(q, qd) qd + G(q)"),
    Entry("mass_matrix", ("q",), (Output("M", "nn", "{mass}", "mass matrix, row-major", lambda e, s: row_major(e.M)),),
          "{space}mass matrix M(q), symmetric positive definite"),
    Entry("coriolis", ("q", "qd"),
          (Output("c", "n", "{tau}", "Coriolis and centripetal torques C(q, qd) qd", lambda e, s: e.coriolis),),
          "Coriolis/centripetal vector C(q, qd) qd", needs=("coriolis",)),
    Entry("coriolis_matrix", ("q", "qd"),
          (Output("C", "nn", "{coriolis}", "Christoffel-symbol C matrix, row-major", lambda e, s: row_major(e.C)),),
          "{space}C(q, qd) from Christoffel symbols, so that dM/dt - 2C is skew-symmetric"),
    Entry("gravity", ("q",), (Output("g", "n", "{tau}", "gravity torques G(q)", lambda e, s: e.G),),
          "{space}gravity torques G(q)"),
    Entry("friction", ("qd",), (Output("f", "n", "{tau}", "motor friction torques F(qd)", lambda e, s: e.friction),),
          "the motors' friction F(qd) = b qd + f_c tanh(qd / s), part of the inverse dynamics", needs=("friction",)),
    Entry("forward_dynamics", ("q", "qd", "tau"),
          (Output("qdd", "n", "{qdd}", "{qdd}", _forward_dynamics),),
          "forward dynamics qdd = M(q)^-1 (tau - C(q, qd) qd - G(q)), by an unrolled LDL^T solve",
          needs=("coriolis",)),
    Entry("transmission", ("q",),
          (Output("theta", "n", "rad", "joint angles", lambda e, s: e.theta),
           Output("J", "nn", "1", "Jacobian dtheta/dq, row-major", lambda e, s: row_major(e.J))),
          "joint angles (one atan2 each, for reporting; the dynamics never need them) and the transmission Jacobian",
          needs=("theta", "J")),
    Entry("forward_kinematics", ("q",),
          (Output("p", "3", "m", "end point in the base frame", lambda e, s: e.end_point),),
          "end point position", needs=("end_point",)),
    Entry("end_pose", ("q",),
          (Output("R", "9", "1", "the end frame's rotation in the base frame, row-major",
                  lambda e, s: row_major(e.end_rotation)),
           Output("p", "3", "m", "end point in the base frame", lambda e, s: e.end_point)),
          "the end frame's pose: rotation R and end point p in the base frame", needs=("end_point", "end_rotation")),
    Entry("end_jacobian", ("q",),
          (Output("J", "6n", "m or rad per motor unit", "geometric Jacobian [v; omega] = J qd in the base frame, "
                  "row-major (rows: vx, vy, vz, wx, wy, wz)", lambda e, s: row_major(end_jacobian(e))),),
          "the end frame's geometric Jacobian in the base frame (linear velocity of the end point, angular "
          "velocity of the frame)", needs=("end_point", "end_rotation")),
    Entry("end_jacobian_dot_qd", ("q", "qd"),
          (Output("a", "6", "m/s^2, rad/s^2", "J'(q, qd) qd: [a; alpha] of the end frame at qdd = 0",
                  _jacobian_dot_qd),),
          "the end frame's classical acceleration at zero motor acceleration, J'(q, qd) qd (the bias of "
          "[a; alpha] = J qdd + J' qd)", needs=("end_point", "end_rotation")),
)  # fmt: skip


def _size(size: str, n: int) -> int:
    return {"n": n, "nn": n * n, "6n": 6 * n}.get(size) or int(size)


def _port_text(text: str, coords: Coordinates, which: int) -> str:
    """A port's unit (which = 0) or doc (1): the coordinates' own for "{tau}" or "{qdd}" alone."""
    if text in ("{tau}", "{qdd}"):
        return getattr(coords, text[1:-1])[which]
    return text.format(tau=coords.tau[0], mass=coords.mass_unit, coriolis=coords.coriolis_unit)


def _doc(template: str, coords: Coordinates, note: str) -> str:
    full = "full " if coords.prefix == "" else coords.prefix
    doc = template.format(full=full, space=coords.prefix)
    return f"{doc} ({note})" if note else doc


def model_functions(
    expressions: ModelExpressions,
    simplified: dict[str, Any] | None = None,
    coordinates: Coordinates = MOTOR,
) -> list[FunctionSpec]:
    """The catalogue's functions of one route's expressions, in catalogue order, then one
    ``simplified_NAME_inverse_dynamics`` per simplified model (its velocity terms from the route,
    then its gravity variant: none, the exact G(q) or the fitted trig polynomial)."""
    e, n = expressions, expressions.n
    sym = {"q": e.q, "qd": e.qd, "qdd": e.qdd, "tau": ca.SX.sym("tau", n)}
    ports = {k: Port(k, n, *getattr(coordinates, k)) for k in sym}
    specs: list[FunctionSpec] = []

    def add(name: str, inputs: tuple[str, ...], outs: list[Any], out_ports: list[Port], doc: str, route: str) -> None:
        f = ca.Function(name, [sym[k] for k in inputs], outs, list(inputs), [p.name for p in out_ports])
        specs.append(FunctionSpec(name, f, [ports[k] for k in inputs], out_ports, doc, route))

    for entry in CATALOGUE:
        if any(getattr(e, field) is None for field in entry.needs):
            continue
        out_ports = [
            Port(o.port, _size(o.size, n), _port_text(o.unit, coordinates, 0), _port_text(o.doc, coordinates, 1))
            for o in entry.outputs
        ]
        outs = [o.expression(e, sym) for o in entry.outputs]
        add(entry.name, entry.inputs, outs, out_ports, _doc(entry.doc, coordinates, e.notes.get(entry.name, "")),
            e.route)  # fmt: skip
    for name, sm in (simplified or {}).items():
        out = e.velocity_terms(sm)
        if sm.gravity == "exact":
            out = out + e.G
        elif sm.gravity == "fit":
            out = out + sm.gravity_fit.casadi(e.q)
        if e.friction is not None:  # known exactly: every member keeps it
            out = out + e.friction
        add(f"simplified_{name}_inverse_dynamics", ("q", "qd", "qdd"), [out], [ports["tau"]],
            f"simplified inverse dynamics '{name}': {sm.summary}", SIMPLIFIED_ROUTE)  # fmt: skip
    return specs


__all__ = [
    "CATALOGUE",
    "MOTOR",
    "motor_space",
    "SIMPLIFIED_ROUTE",
    "Coordinates",
    "Entry",
    "joint_space",
    "model_functions",
]
