"""Independent check of the efficient route: the Lagrangian written directly in motor coordinates.

Shares only the frames' positions and orientations with the efficient route. Everything else is
done another way:

* joint angles are the literal atan laws of eq. 118-119 as functions of q (no transmission
  primitives, no Jacobian mapping);
* velocities are time derivatives of positions and orientations (skew(omega) = Rdot R^T),
  not the propagated chain velocities;
* kinetic energy is written about each body's COG with its numeric mass and inertia (not with
  the ten frame-origin parameters);
* tau comes from d/dt(dL/dq') - dL/dq, not from Christoffel symbols;
* the derivatives are CasADi's algorithmic differentiation of that Lagrangian (the efficient route
  differentiates with SymPy): SymPy's own derivatives of this unsimplified Lagrangian took about 15 s
  and half a million operations per Coriolis term, and evaluating them a second per 100 states.

The SymPy expressions the frames and the laws are written in are translated node by node here
(not by modelgen's printers or translators).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
import sympy as sp

from modelgen.description import Robot, rotation_matrix
from modelgen.model.kinematics import KinematicChain
from modelgen.model.transmission import Transmissions

_FUNCTIONS = {sp.sin: ca.sin, sp.cos: ca.cos, sp.tan: ca.tan, sp.atan: ca.atan, sp.atan2: ca.atan2}


def to_casadi(expr: sp.Expr, env: dict[sp.Symbol, Any], memo: dict) -> Any:
    """``expr`` as a CasADi SX expression, its symbols replaced by ``env``'s expressions."""
    hit = memo.get(expr)
    if hit is not None:
        return hit
    if expr.is_Symbol:
        out = env[expr]
    elif expr.is_Number or expr.is_NumberSymbol:
        out = ca.SX(float(expr))
    elif isinstance(expr, sp.Add):
        out = ca.SX(0)
        for a in expr.args:
            out = out + to_casadi(a, env, memo)
    elif isinstance(expr, sp.Mul):
        out = ca.SX(1)
        for a in expr.args:
            out = out * to_casadi(a, env, memo)
    elif isinstance(expr, sp.Pow):
        base, exponent = expr.args
        b = to_casadi(base, env, memo)
        if exponent == sp.Rational(1, 2):
            out = ca.sqrt(b)
        elif exponent.is_Integer:
            k = int(exponent)
            out = b ** abs(k) if k > 0 else 1 / b ** abs(k)
        else:
            out = b ** to_casadi(exponent, env, memo)
    elif expr.func in _FUNCTIONS:
        out = _FUNCTIONS[expr.func](*(to_casadi(a, env, memo) for a in expr.args))
    else:
        raise NotImplementedError(f"no CasADi translation of {expr.func}")
    memo[expr] = out
    return out


def _matrix(m: sp.Matrix, env: dict, memo: dict) -> Any:
    return ca.vertcat(*[ca.horzcat(*[to_casadi(m[i, j], env, memo) for j in range(m.cols)]) for i in range(m.rows)])


def _rates(x: Any, q: Any, qd: Any) -> Any:
    """dx/dt = (dx/dq) q' of a matrix x."""
    return ca.reshape(ca.jtimes(ca.vec(x), q, qd), x.shape[0], x.shape[1])


@dataclass
class DirectModel:
    n: int
    function: ca.Function  # (q, qd, qdd) -> M, C q', G, T, V
    mdot: ca.Function  # (q, qd) -> dM/dt

    def evaluate(self, q: Any, qd: Any, qdd: Any) -> tuple[np.ndarray, ...]:
        """M (N, n, n), C q' (N, n), G (N, n), T (N,) and V (N,) at every row of (q, qd, qdd)."""
        q, qd, qdd = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (q, qd, qdd))
        count = len(q)
        out = self.function.map(count)(q.T, qd.T, qdd.T)
        M = np.asarray(out[0]).reshape(self.n, count, self.n).transpose(1, 0, 2)
        return (M, *(np.asarray(x).T for x in out[1:3]), *(np.asarray(x).ravel() for x in out[3:]))

    def mass_matrix_rate(self, q: Any, qd: Any) -> np.ndarray:
        """dM/dt (N, n, n) at every row of (q, qd)."""
        q, qd = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (q, qd))
        count = len(q)
        out = np.asarray(self.mdot.map(count)(q.T, qd.T))
        return out.reshape(self.n, count, self.n).transpose(1, 0, 2)

    def lambdify(self) -> Any:
        """One state at a time: (*q, *qd, *qdd) -> (M, C q', G, T, V) as NumPy arrays."""
        n = self.n

        def call(*x: float) -> tuple[np.ndarray, ...]:
            x = np.asarray(x, dtype=float)
            M, c, G, T, V = self.evaluate(x[:n], x[n : 2 * n], x[2 * n :])
            return M[0], c[0], G[0], T[0], V[0]

        return call


def derive_direct(robot: Robot) -> DirectModel:
    chain = KinematicChain(robot)
    trans = Transmissions(robot)
    n = robot.n
    q, qd, qdd = (ca.SX.sym(x, n) for x in ("q", "qd", "qdd"))
    u_symbol = sp.Symbol("u", real=True)
    env: dict[sp.Symbol, Any] = {}
    for it, a in zip(trans.items, chain.joints.values()):
        u = it.input_offset + sum(int(b) * q[j] for j, b in enumerate(it.input_coefficients) if b)
        theta = to_casadi(it.law.sympy_law(u_symbol), {u_symbol: u}, {})
        env[a.s], env[a.c] = ca.sin(theta), ca.cos(theta)
    for j, a in enumerate(chain.motors.values()):
        env[a.s], env[a.c] = ca.sin(q[j]), ca.cos(q[j])
    memo: dict = {}
    g = ca.DM(np.asarray(robot.data.robot.gravity_vector, dtype=float))  # m/s^2 in the base frame

    T, V = ca.SX(0), ca.SX(0)
    for body in robot.data.bodies:
        fr = chain.frames[body.frame]
        Rb = np.asarray(rotation_matrix(body.rotation, str(robot.source), body.name), dtype=float)
        cog = Rb @ np.asarray(body.cog, dtype=float)
        if body.drive and robot.data.variants.drive_inertia == "cog_only":
            cog = np.zeros(3)
        I_frame = ca.DM(Rb @ np.asarray(body.inertia, dtype=float) @ Rb.T)
        R = _matrix(fr.R, env, memo)
        p_cog = _matrix(fr.p, env, memo) + R @ ca.DM(cog)
        v = _rates(p_cog, q, qd)
        W = _rates(R, q, qd) @ R.T  # skew(omega) in base coordinates
        omega = ca.vertcat(W[2, 1], W[0, 2], W[1, 0])
        m = float(body.mass)
        T += 0.5 * m * ca.dot(v, v) + 0.5 * ca.dot(omega, R @ I_frame @ R.T @ omega)
        V -= m * ca.dot(g, p_cog)
    p = ca.gradient(T, qd)
    M = ca.jacobian(p, qd)
    # d/dt dT/dq' = M q'' + sum_k d(dT/dq')/dq_k q'_k
    coriolis = ca.jtimes(p, q, qd) - ca.gradient(T, q)
    G = ca.gradient(V, q)
    function = ca.Function("direct", [q, qd, qdd], [M, coriolis, G, T, V])
    mdot = ca.Function("direct_mdot", [q, qd], [_rates(M, q, qd)])
    return DirectModel(n, function, mdot)
