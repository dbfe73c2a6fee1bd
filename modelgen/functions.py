"""The model's CasADi functions: the step between the symbolic model and the C generator.

Every function takes and returns motor coordinates in SI units. The transmission primitives
are computed in closed form from sin/cos of the drive input angles, so no atan or tan is
evaluated at run time.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import sympy as sp

from .casadi_export import Translator
from .dynamics import Model, primitive_definitions
from .simplified import SimplifiedModel


def ldlt_solve(M: ca.SX, b: ca.SX) -> ca.SX:
    """Solve M x = b for a symmetric positive definite M by an unrolled LDL^T factorisation."""
    n = M.shape[0]
    L = [[None] * n for _ in range(n)]
    D = [None] * n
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
    y = [None] * n
    for i in range(n):
        v = b[i]
        for k in range(i):
            v = v - L[i][k] * y[k]
        y[i] = v
    x = [None] * n
    for i in reversed(range(n)):
        v = y[i] / D[i]
        for k in range(i + 1, n):
            v = v - L[k][i] * x[k]
        x[i] = v
    return ca.vertcat(*x)


@dataclass
class ModelFunctions:
    """CasADi functions of one robot, keyed by their firmware names (without the robot prefix)."""

    functions: dict[str, ca.Function]
    docs: dict[str, str]


def build_model_functions(model: Model, simplified: dict[str, SimplifiedModel]) -> ModelFunctions:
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

    def tr(exprs, defs=None, extra=None):
        t = Translator({**inputs, **(extra or {})}, prims + (mm.definitions if defs is None else defs))
        return ca.vertcat(*[t(e) for e in exprs])

    def square(v):
        return ca.reshape(v, n, n).T  # row-major list -> matrix

    tau = tr(list(mm.tau))
    M = square(tr(list(mm.M)))
    c = tr(list(mm.coriolis))
    G = tr(list(mm.G))
    Cm = square(tr(list(mm.C)))
    # forward dynamics shares M, C q' and G in one graph
    t = Translator(inputs, prims + mm.definitions)
    Mf = square(ca.vertcat(*[t(e) for e in mm.M]))
    rhs = tau_in - ca.vertcat(*[t(e) for e in mm.coriolis]) - ca.vertcat(*[t(e) for e in mm.G])
    qdd_fd = ldlt_solve(Mf, rhs)
    # transmission: joint angles need atan2 of the closed-form sin/cos (reporting only, not in the dynamics)
    s_theta = tr(mm.prim.s)
    c_theta = tr(mm.prim.c)
    theta = ca.atan2(s_theta, c_theta)
    B = model.chain.transmissions.B
    J = ca.SX.zeros(n, n)
    r = tr(mm.prim.r)
    for i in range(n):
        for j in range(n):
            if B[i, j]:
                J[i, j] = r[i] * float(B[i, j])
    # forward kinematics of the end point in the primitives
    ep = model.chain.end_point
    p = tr(list(ep), defs=[])
    fns = {
        "inverse_dynamics": ca.Function("inverse_dynamics", [q, qd, qdd], [tau], ["q", "qd", "qdd"], ["tau"]),
        "mass_matrix": ca.Function("mass_matrix", [q], [M], ["q"], ["M"]),
        "coriolis": ca.Function("coriolis", [q, qd], [c], ["q", "qd"], ["c"]),
        "coriolis_matrix": ca.Function("coriolis_matrix", [q, qd], [Cm], ["q", "qd"], ["C"]),
        "gravity": ca.Function("gravity", [q], [G], ["q"], ["g"]),
        "forward_dynamics": ca.Function("forward_dynamics", [q, qd, tau_in], [qdd_fd], ["q", "qd", "tau"], ["qdd"]),
        "transmission": ca.Function("transmission", [q], [theta, J], ["q"], ["theta", "J"]),
        "forward_kinematics": ca.Function("forward_kinematics", [q], [p], ["q"], ["p"]),
    }
    for name, s in simplified.items():
        if s.mass is None:
            zero_g = model.motor_symbolic.substituted({**model.values, model.g: sp.Integer(0)})
            out = tr(list(zero_g.tau), defs=zero_g.definitions)
        else:
            out = tr(list(s.sympy_tau(mm.qd, mm.qdd)), defs=[])
        fname = f"simplified_{name}_inverse_dynamics"
        fns[fname] = ca.Function(fname, [q, qd, qdd], [out], ["q", "qd", "qdd"], ["tau"])
    return ModelFunctions(fns, {})
