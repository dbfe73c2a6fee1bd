"""The model's CasADi functions: the step between the symbolic model and the C generator.

Every function takes and returns motor coordinates in SI units (rad, rad/s, rad/s^2, N m).
Matrices are returned flat in row-major order. The transmission primitives are computed in
closed form from sin/cos of the drive input angles, so no atan or tan is evaluated where the
dynamics are concerned.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
import sympy as sp

from modelgen.model.casadi_export import Translator
from modelgen.model.dynamics import ROUTE, Model, primitive_definitions
from modelgen.model.simplified import SimplifiedModel

# the simplified models' constants are fitted to the full model's numeric reference
SIMPLIFIED_ROUTE = "constants fitted to the full model (model/simplified.py)"


@dataclass(frozen=True)
class Port:
    name: str
    size: int
    unit: str
    doc: str


@dataclass
class FunctionSpec:
    """One generated function: CasADi graph plus what the firmware header says about it."""

    name: str  # without the robot prefix
    function: ca.Function
    inputs: list[Port]
    outputs: list[Port]
    doc: str
    route: str = ""  # the derivation that produced it (the package manifest states it per function)

    def __post_init__(self) -> None:
        # The printed C writes every element of an output; an output with structural zeros (an
        # entry no path reaches, e.g. a Coriolis term two prismatic joints cancel) is made dense
        # with explicit zeros, or its nonzeros would land on the wrong elements.
        f = self.function
        if all(f.sparsity_out(j).is_dense() for j in range(f.n_out())):
            return
        ins = [ca.SX.sym(f.name_in(j), f.sparsity_in(j)) for j in range(f.n_in())]
        outs = f.call(ins)
        self.function = ca.Function(f.name(), ins, [ca.densify(o) for o in outs], f.name_in(), f.name_out())


def ldlt_solve(M: Any, b: Any) -> Any:
    """Solve M x = b for a symmetric positive definite M by an unrolled LDL^T factorisation."""
    n = M.shape[0]
    L: list[list[Any]] = [[None] * n for _ in range(n)]
    D: list[Any] = [None] * n
    for j in range(n):
        d = M[j, j]
        for k in range(j):
            d = d - L[j][k] * L[j][k] * D[k]
        D[j] = d
        inv = 1.0 / d
        for i in range(j + 1, n):
            v = M[i, j]
            for k in range(j):
                v = v - L[i][k] * L[j][k] * D[k]
            L[i][j] = v * inv
    y: list[Any] = [None] * n
    for i in range(n):
        v = b[i]
        for k in range(i):
            v = v - L[i][k] * y[k]
        y[i] = v
    x: list[Any] = [None] * n
    for i in reversed(range(n)):
        v = y[i] / D[i]
        for k in range(i + 1, n):
            v = v - L[k][i] * x[k]
        x[i] = v
    return ca.vertcat(*x)


def _row_major(m) -> ca.SX:
    return ca.vertcat(*[m[i, j] for i in range(m.shape[0]) for j in range(m.shape[1])])


def build_model_functions(model: Model, simplified: dict[str, SimplifiedModel]) -> list[FunctionSpec]:
    n = model.n
    mm = model.motor
    q = ca.SX.sym("q", n)
    qd = ca.SX.sym("qd", n)
    qdd = ca.SX.sym("qdd", n)
    tau_in = ca.SX.sym("tau", n)
    q_syms = [sp.Symbol(a.name, real=True) for a in mm.motor_angles]
    inputs = {s: q[i] for i, s in enumerate(q_syms)}
    inputs.update({s: qd[i] for i, s in enumerate(mm.qd)})
    inputs.update({s: qdd[i] for i, s in enumerate(mm.qdd)})
    # unused assignments cost nothing: the translator only builds what an output reaches
    prims = [(k, model.numeric(v)) for k, v in primitive_definitions(model, include_all=True)]

    def translator(defs=None):
        return Translator(inputs, prims + (mm.definitions if defs is None else defs))

    def vec(exprs, defs=None):
        t = translator(defs)
        return ca.vertcat(*[t(e) for e in exprs])

    def square(exprs, t):
        return ca.vertcat(*[t(e) for e in exprs]).reshape((n, n)).T  # row-major list -> matrix

    P_q = Port("q", n, "rad", "motor shaft angles")
    P_qd = Port("qd", n, "rad/s", "motor shaft velocities")
    P_qdd = Port("qdd", n, "rad/s^2", "motor shaft accelerations")
    P_tau_in = Port("tau", n, "N m", "motor torques")
    P_tau = Port("tau", n, "N m", "motor torques")
    nn = n * n
    specs = []

    def add(name, args, outs, in_ports, out_ports, doc):
        f = ca.Function(name, args, outs, [p.name for p in in_ports], [p.name for p in out_ports])
        route = SIMPLIFIED_ROUTE if name.startswith("simplified_") else ROUTE
        specs.append(FunctionSpec(name, f, in_ports, out_ports, doc, route))

    add(
        "inverse_dynamics",
        [q, qd, qdd],
        [vec(list(mm.tau))],
        [P_q, P_qd, P_qdd],
        [P_tau],
        "full inverse dynamics tau = M(q) qdd + C(q, qd) qd + G(q)",
    )
    add(
        "mass_matrix",
        [q],
        [vec(list(mm.M))],
        [P_q],
        [Port("M", nn, "kg m^2", "mass matrix, row-major")],
        "mass matrix M(q), symmetric positive definite",
    )
    add(
        "coriolis",
        [q, qd],
        [vec(list(mm.coriolis))],
        [P_q, P_qd],
        [Port("c", n, "N m", "Coriolis and centripetal torques C(q, qd) qd")],
        "Coriolis/centripetal vector C(q, qd) qd",
    )
    add(
        "coriolis_matrix",
        [q, qd],
        [vec(list(mm.C))],
        [P_q, P_qd],
        [Port("C", nn, "N m s", "Christoffel-symbol C matrix, row-major")],
        "C(q, qd) from Christoffel symbols, so that dM/dt - 2C is skew-symmetric",
    )
    add("gravity", [q], [vec(list(mm.G))], [P_q], [Port("g", n, "N m", "gravity torques G(q)")], "gravity torques G(q)")
    t = translator()
    Mf = square(list(mm.M), t)
    rhs = tau_in - ca.vertcat(*[t(e) for e in mm.coriolis]) - ca.vertcat(*[t(e) for e in mm.G])
    add(
        "forward_dynamics",
        [q, qd, tau_in],
        [ldlt_solve(Mf, rhs)],
        [P_q, P_qd, P_tau_in],
        [Port("qdd", n, "rad/s^2", "motor shaft accelerations")],
        "forward dynamics qdd = M(q)^-1 (tau - C(q, qd) qd - G(q)), by an unrolled LDL^T solve",
    )
    theta = ca.atan2(vec(mm.prim.s), vec(mm.prim.c))
    B = model.chain.transmissions.B
    r = vec([x for x in mm.prim.r])
    J = ca.SX.zeros(n, n)
    for i in range(n):
        for j in range(n):
            if B[i, j]:
                J[i, j] = r[i] * float(B[i, j])
    add(
        "transmission",
        [q],
        [theta, _row_major(J)],
        [P_q],
        [Port("theta", n, "rad", "joint angles"), Port("J", nn, "1", "Jacobian dtheta/dq, row-major")],
        "joint angles (one atan2 each, for reporting; the dynamics never need them) and the transmission Jacobian",
    )
    add(
        "forward_kinematics",
        [q],
        [vec(list(model.chain.end_point), defs=[])],
        [P_q],
        [Port("p", 3, "m", "end point in the base frame")],
        "end point position (eq. 24-26 for the SPRINTA)",
    )
    for name, s in simplified.items():
        if s.mass is None:
            zero_g = model.motor_symbolic.substituted({**model.values, model.g: sp.Integer(0)})
            out = vec(list(zero_g.tau), defs=zero_g.definitions)
        else:
            out = vec(list(s.sympy_tau(mm.qd, mm.qdd)), defs=[])
        if s.gravity == "exact":
            out = out + vec(list(mm.G))
        elif s.gravity == "fit":
            assert s.gravity_fit is not None
            out = out + s.gravity_fit.casadi(q)
        add(
            f"simplified_{name}_inverse_dynamics",
            [q, qd, qdd],
            [out],
            [P_q, P_qd, P_qdd],
            [P_tau],
            f"simplified inverse dynamics '{name}': {s.summary}",
        )
    return specs


def lagrangian_regressor(model: Model) -> tuple[ca.Function, np.ndarray, list[str]]:
    """Y(q, qd, v, a) with Y delta = M(q) a + C(q, qd) v + G(q) (eq. 20 with two velocities), from the
    parameter-symbolic motor model (the Lagrangian route's); only the parameters that act on the
    motors are kept."""
    from modelgen.model.dynamics import linear_jacobian
    from modelgen.model.trigpoly import exact

    m = model
    mm = m.motor_symbolic
    n = m.n
    v = [sp.Symbol(f"v{i}", real=True) for i in range(n)]
    expr = mm.flatten(mm.M) * sp.Matrix(mm.qdd) + mm.flatten(mm.C) * sp.Matrix(v) + mm.flatten(mm.G)
    expr = expr.xreplace({m.g: exact(m.robot.data.robot.gravity)}).applyfunc(sp.expand)
    delta = m.parameter_vector
    Y = linear_jacobian(expr, delta)
    keep = [j for j in range(len(delta)) if any(Y[i, j] != 0 for i in range(n))]
    q_sx, qd_sx, v_sx, a_sx = (ca.SX.sym(x, n) for x in ("q", "qd", "v", "a"))
    inputs = {sp.Symbol(a.name, real=True): q_sx[i] for i, a in enumerate(mm.motor_angles)}
    inputs.update({s_: qd_sx[i] for i, s_ in enumerate(mm.qd)})
    inputs.update({s_: a_sx[i] for i, s_ in enumerate(mm.qdd)})
    inputs.update({s_: v_sx[i] for i, s_ in enumerate(v)})
    prims = [(k, m.numeric(val)) for k, val in primitive_definitions(m, include_all=True)]
    tr = Translator(inputs, prims)
    Ysx = ca.SX.zeros(n, len(keep))
    for i in range(n):
        for c, j in enumerate(keep):
            if Y[i, j] != 0:
                Ysx[i, c] = tr(Y[i, j])
    f = ca.Function("regressor", [q_sx, qd_sx, v_sx, a_sx], [Ysx])
    delta0 = np.array([float(m.param_values[delta[j]]) for j in keep])
    return f, delta0, [delta[j].name for j in keep]
