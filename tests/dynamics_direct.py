"""Independent check of the efficient route: the Lagrangian written directly in motor coordinates.

Shares only the frames' positions and orientations with the efficient route. Everything else is
done another way:

* joint angles are the literal atan laws of eq. 118-119 as SymPy functions of q (no
  transmission primitives, no Jacobian mapping);
* velocities are time derivatives of positions and orientations (skew(omega) = Rdot R^T),
  not the propagated chain velocities;
* kinetic energy is written about each body's COG with its numeric mass and inertia (not with
  the ten frame-origin parameters);
* tau comes from d/dt(dL/dq') - dL/dq, not from Christoffel symbols.

It is far too slow and large to generate code from; it is for tests.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import sympy as sp

from modelgen.description import Robot, rotation_matrix
from modelgen.model.kinematics import KinematicChain, exact_matrix
from modelgen.model.transmission import Transmissions
from modelgen.model.trigpoly import exact


@dataclass
class DirectModel:
    q: list[sp.Symbol]
    qd: list[sp.Symbol]
    qdd: list[sp.Symbol]
    M: sp.Matrix
    coriolis: sp.Matrix
    G: sp.Matrix
    T: sp.Expr
    V: sp.Expr

    def lambdify(self) -> Any:
        args = self.q + self.qd + self.qdd
        return sp.lambdify(args, [self.M, self.coriolis, self.G, self.T, self.V], modules="numpy", cse=True)


def derive_direct(robot: Robot) -> DirectModel:
    chain = KinematicChain(robot)
    trans = Transmissions(robot)
    n = robot.n
    q = [sp.Symbol(f"q{i}", real=True) for i in range(n)]
    qd = [sp.Symbol(f"qd{i}", real=True) for i in range(n)]
    qdd = [sp.Symbol(f"qdd{i}", real=True) for i in range(n)]
    sub = {}
    for it, a in zip(trans.items, chain.joints.values()):
        u = sp.Float(it.input_offset, 17) + sum(int(b) * q[j] for j, b in enumerate(it.input_coefficients) if b)
        theta = it.law.sympy_law(u)
        sub[a.s], sub[a.c] = sp.sin(theta), sp.cos(theta)
    for j, a in enumerate(chain.motors.values()):
        sub[a.s], sub[a.c] = sp.sin(q[j]), sp.cos(q[j])
    g = sp.Matrix([exact(x) for x in robot.data.robot.gravity_vector])  # m/s^2 in the base frame

    def dt(expr):
        return sum(sp.diff(expr, q[j]) * qd[j] for j in range(n))

    T, V = sp.Integer(0), sp.Integer(0)
    for body in robot.data.bodies:
        fr = chain.frames[body.frame]
        Rb = exact_matrix(rotation_matrix(body.rotation, str(robot.source), body.name))
        cog = Rb * sp.Matrix([exact(x) for x in body.cog])
        if body.drive and robot.data.variants.drive_inertia == "cog_only":
            cog = sp.zeros(3, 1)
        I_frame = Rb * exact_matrix(np.array(body.inertia, dtype=float)) * Rb.T
        R = fr.R.xreplace(sub)
        p_cog = (fr.p + fr.R * cog).xreplace(sub)
        v = p_cog.applyfunc(dt)
        W = R.applyfunc(dt) * R.T  # skew(omega) in base coordinates
        omega = sp.Matrix([W[2, 1], W[0, 2], W[1, 0]])
        m = exact(body.mass)
        T += sp.Rational(1, 2) * m * (v.T * v)[0, 0] + sp.Rational(1, 2) * (omega.T * R * I_frame * R.T * omega)[0, 0]
        V -= m * (g.T * p_cog)[0, 0]
    p = sp.Matrix([sp.diff(T, qd[i]) for i in range(n)])
    # from p, not diff(T, qd_i, qd_j): SymPy's derivative in two variables at once runs factor_terms
    # over the whole expression (a third of this function's time); the derivative is the same
    M = sp.Matrix(n, n, lambda i, j: sp.diff(p[i], qd[j]))
    # d/dt dT/dq' = M q'' + sum_k d(dT/dq')/dq_k q'_k
    coriolis = sp.Matrix([dt(p[i]) - sp.diff(T, q[i]) for i in range(n)])
    G = sp.Matrix([sp.diff(V, q[i]) for i in range(n)])
    return DirectModel(q, qd, qdd, M, coriolis, G, T, V)
