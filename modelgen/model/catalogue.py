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
    return ldlt_solve(e.M, sym["tau"] - e.coriolis - e.G)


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
)  # fmt: skip


def _size(size: str, n: int) -> int:
    return {"n": n, "nn": n * n}.get(size) or int(size)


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
        add(f"simplified_{name}_inverse_dynamics", ("q", "qd", "qdd"), [out], [ports["tau"]],
            f"simplified inverse dynamics '{name}': {sm.summary}", SIMPLIFIED_ROUTE)  # fmt: skip
    return specs


__all__ = ["CATALOGUE", "MOTOR", "SIMPLIFIED_ROUTE", "Coordinates", "Entry", "joint_space", "model_functions"]
