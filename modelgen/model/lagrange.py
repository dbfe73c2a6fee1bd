"""The Lagrangian route as a derived model: the SymPy motor model of model/dynamics.py translated
into CasADi SX (the expression set the catalogue turns into functions), its numeric reference
(model/reference.py) and its parameter regressor.

The transmission primitives are computed in closed form from sin/cos of the drive input angles,
so no atan or tan is evaluated where the dynamics are concerned.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np
import sympy as sp

from modelgen.description import Robot
from modelgen.model.casadi_export import Translator
from modelgen.model.dynamics import Model, derive_symbolic, linear_jacobian, primitive_definitions
from modelgen.model.interfaces import ModelExpressions
from modelgen.model.reference import ReferenceModel
from modelgen.model.trigpoly import exact


@dataclass
class LagrangeModel(Model):
    """The Lagrangian route's model with what every route offers (model/interfaces.DynamicsModel)."""

    reference_label = "SymPy reference"

    @cached_property
    def reference(self) -> ReferenceModel:
        """The numeric reference (the motor model lambdified, model/reference.py), built once."""
        return ReferenceModel(self)

    @cached_property
    def expressions(self) -> ModelExpressions:
        return lagrangian_expressions(self)

    def parameter_regressor(self) -> tuple[ca.Function, np.ndarray, list[str]]:
        """Y(q, qd, v, a) with Y delta = M a + C(q, qd) v + G from the parameter-symbolic motor model."""
        return lagrangian_regressor(self)


def derive(robot: Robot) -> LagrangeModel:
    """The full model of ``robot`` by the Lagrangian route (model/dynamics.py)."""
    m = derive_symbolic(robot)
    return LagrangeModel(**{f.name: getattr(m, f.name) for f in fields(m)})


def lagrangian_expressions(model: Model) -> ModelExpressions:
    n = model.n
    mm = model.motor
    q = ca.SX.sym("q", n)
    qd = ca.SX.sym("qd", n)
    qdd = ca.SX.sym("qdd", n)
    q_syms = [sp.Symbol(a.name, real=True) for a in mm.motor_angles]
    inputs = {s: q[i] for i, s in enumerate(q_syms)}
    inputs.update({s: qd[i] for i, s in enumerate(mm.qd)})
    inputs.update({s: qdd[i] for i, s in enumerate(mm.qdd)})
    # unused assignments cost nothing: the translator only builds what an output reaches
    prims = [(k, model.numeric(v)) for k, v in primitive_definitions(model, include_all=True)]

    def translator(defs: list[Any] | None = None) -> Translator:
        return Translator(inputs, prims + (mm.definitions if defs is None else defs))

    def vec(exprs: list[Any], defs: list[Any] | None = None) -> ca.SX:
        t = translator(defs)
        return ca.vertcat(*[t(e) for e in exprs])

    # one translator for the dynamics terms: a function of several (forward dynamics) shares their
    # common subexpressions
    shared = translator()

    def terms(exprs: list[Any]) -> ca.SX:
        return ca.vertcat(*[shared(e) for e in exprs])

    def square(exprs: list[Any]) -> ca.SX:
        return terms(exprs).reshape((n, n)).T  # row-major list -> matrix

    theta = ca.atan2(vec(mm.prim.s), vec(mm.prim.c))
    B = model.chain.transmissions.B
    r = vec(list(mm.prim.r))
    J = ca.SX.zeros(n, n)
    for i in range(n):
        for j in range(n):
            if B[i, j]:
                J[i, j] = r[i] * float(B[i, j])

    def velocity_terms(s: Any) -> ca.SX:
        if s.mass is None:  # the full model without gravity
            zero_g = model.motor_symbolic.substituted({**model.values, model.g: sp.Integer(0)})
            return vec(list(zero_g.tau), defs=zero_g.definitions)
        return vec(list(s.sympy_tau(mm.qd, mm.qdd)), defs=[])

    return ModelExpressions(
        route=model.route,
        q=q,
        qd=qd,
        qdd=qdd,
        tau=terms(list(mm.tau)),
        M=square(list(mm.M)),
        C=square(list(mm.C)),
        G=terms(list(mm.G)),
        velocity_terms=velocity_terms,
        coriolis=terms(list(mm.coriolis)),
        theta=theta,
        J=J,
        end_point=vec(list(model.chain.end_point), defs=[]),
        end_rotation=ca.reshape(vec(list(model.chain.end_rotation), defs=[]), 3, 3).T,  # sympy lists row-major
    )


def lagrangian_regressor(model: Model) -> tuple[ca.Function, np.ndarray, list[str]]:
    """Y(q, qd, v, a) with Y delta = M(q) a + C(q, qd) v + G(q) (eq. 20 with two velocities), from the
    parameter-symbolic motor model (the Lagrangian route's); only the parameters that act on the
    motors are kept."""
    m = model
    mm = m.motor_symbolic
    n = m.n
    v = [sp.Symbol(f"v{i}", real=True) for i in range(n)]
    expr = mm.flatten(mm.M) * sp.Matrix(mm.qdd) + mm.flatten(mm.C) * sp.Matrix(v) + mm.flatten(mm.G)
    expr = expr.xreplace({m.g: exact(m.robot.data.robot.gravity_scaled[0])}).applyfunc(sp.expand)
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


__all__ = ["LagrangeModel", "derive", "lagrangian_expressions", "lagrangian_regressor"]
