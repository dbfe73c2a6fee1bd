"""Joint-space inverse dynamics of a serial chain by the recursive Newton-Euler algorithm, in CasADi SX.

The Lagrangian route (model/dynamics.py) expands the kinetic energy into polynomials, whose size
grows 5-12x per joint; this route never expands: each quantity is a few products of the previous
link's, and CasADi's SX graph shares every intermediate, so the cost grows about as n^2 (the mass
matrix's n columns) and the code stays small. Outputs, all from one recursion:

- ``inverse_dynamics(q, qd, qdd)``: tau = M qdd + C qd + G;
- ``mass_matrix(q)``: column j is the recursion with qdd = e_j, no velocity, no gravity, or the
  composite-rigid-body recursion, whichever has fewer operations after CSE on the chain;
- ``gravity(q)``: the recursion at rest;
- ``coriolis_matrix(q, qd)``: the Christoffel form C_ij = sum_k (dM_ij/dq_k + dM_ik/dq_j -
  dM_jk/dq_i) qd_k / 2, the one choice with C qd the velocity terms and Mdot - 2C skew-symmetric:
  from the symbolic derivative of M, or by the Echeandia-Wensing recursion (``composite_recursions``),
  whichever is smaller (the recursion halves the Panda's: 4264 operations instead of 8402).

Frames (URDF): joint i's frame is the previous one's times its origin (R_i, p_i), then the rotation
about (revolute) or the translation along (prismatic) its unit axis a_i. Gravity enters as the
base's upward acceleration.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from modelgen.description.urdf import Chain
from modelgen.model.catalogue import joint_space, model_functions
from modelgen.model.interfaces import ModelExpressions
from modelgen.model.ops import count_casadi_operations
from modelgen.model.spec import FunctionSpec

ROUTE = "recursive Newton-Euler (model/rnea.py)"


def axis_rotation(axis: np.ndarray, s: ca.SX, c: ca.SX) -> ca.SX:
    """Rodrigues' formula for the angle of sine s and cosine c; exact zeros for the coordinate axes
    (CasADi drops them)."""
    x, y, z = (float(v) for v in axis)
    K = ca.SX(np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]], dtype=float))
    K2 = ca.SX(np.outer(axis, axis) - np.eye(3))  # K K for a unit axis
    return ca.SX.eye(3) + s * K + (1 - c) * K2


def numeric_matrix(m: tuple) -> ca.SX:
    return ca.SX(np.array(m, dtype=float))


def _sin_cos(q: ca.SX, i: int, trig: list[tuple[ca.SX, ca.SX]] | None) -> tuple[ca.SX, ca.SX]:
    """Joint i's (sin, cos): given, or of q_i (cos built first, as the generated code always was)."""
    if trig is not None:
        return trig[i]
    c = ca.cos(q[i])
    return ca.sin(q[i]), c


def newton_euler(
    chain: Chain,
    q: ca.SX,
    qd: ca.SX,
    qdd: ca.SX,
    gravity: bool = True,
    trig: list[tuple[ca.SX, ca.SX]] | None = None,
    inertial: list[ca.SX] | None = None,
) -> ca.SX:
    """tau(q, qd, qdd) of ``chain`` as one SX expression (gravity optional). ``trig`` gives each
    revolute joint's (sin, cos) instead of sin(q_i), cos(q_i): the motor-space route computes them
    from the transmissions' closed forms, without the joint angle. ``inertial`` replaces the bodies'
    numbers by each body's ten standard parameters (m, m c, the inertia about the frame origin, in
    its frame: m, mx, my, mz, Ixx, Ixy, Ixz, Iyy, Iyz, Izz), in which tau is linear."""
    n = chain.n
    w = ca.SX.zeros(3)
    dw = ca.SX.zeros(3)
    g = np.array(chain.gravity, dtype=float)
    a = ca.SX(-g if gravity else np.zeros(3))  # the base accelerates upwards: gravity on every link
    rots, offsets, forces, moments = [], [], [], []
    for i, (joint, body) in enumerate(zip(chain.joints, chain.bodies)):
        axis = np.array(joint.axis, dtype=float)
        A = ca.SX(axis)
        R0 = numeric_matrix(joint.rotation)
        p = ca.SX(np.array(joint.translation, dtype=float))
        if joint.kind == "revolute":
            R = ca.mtimes(R0, axis_rotation(axis, *_sin_cos(q, i, trig)))
        else:
            R = R0
            p = p + ca.mtimes(R0, A) * q[i]
        Rt = R.T
        # acceleration of this frame's origin, from the previous frame's motion
        a = ca.mtimes(Rt, a + ca.cross(dw, p) + ca.cross(w, ca.cross(w, p)))
        w_prev = ca.mtimes(Rt, w)
        if joint.kind == "revolute":
            w = w_prev + A * qd[i]
            dw = ca.mtimes(Rt, dw) + ca.cross(w_prev, A * qd[i]) + A * qdd[i]
        else:
            w, dw = w_prev, ca.mtimes(Rt, dw)
            a = a + 2 * ca.cross(w, A * qd[i]) + A * qdd[i]
        if inertial is None:
            c = ca.SX(np.array(body.com, dtype=float))
            Ic = numeric_matrix(body.inertia)
            ac = a + ca.cross(dw, c) + ca.cross(w, ca.cross(w, c))
            F = body.mass * ac
            moment = ca.mtimes(Ic, dw) + ca.cross(w, ca.mtimes(Ic, w)) + ca.cross(c, F)
        else:  # about the frame origin: F = m a + dw x h + w x (w x h), N = I_O dw + w x I_O w + h x a
            d = inertial[i]
            h = d[1:4]
            I_O = ca.vertcat(ca.horzcat(d[4], d[5], d[6]), ca.horzcat(d[5], d[7], d[8]), ca.horzcat(d[6], d[8], d[9]))
            F = d[0] * a + ca.cross(dw, h) + ca.cross(w, ca.cross(w, h))
            moment = ca.mtimes(I_O, dw) + ca.cross(w, ca.mtimes(I_O, w)) + ca.cross(h, a)
        rots.append(R)
        offsets.append(p)
        forces.append(F)
        moments.append(moment)
    tau = [ca.SX(0)] * n
    f = ca.SX.zeros(3)
    m = ca.SX.zeros(3)
    for i in reversed(range(n)):
        if i + 1 < n:
            fc = ca.mtimes(rots[i + 1], f)  # the child's force in this frame
            m = moments[i] + ca.mtimes(rots[i + 1], m) + ca.cross(offsets[i + 1], fc)
            f = forces[i] + fc
        else:
            f, m = forces[i], moments[i]
        A = ca.SX(np.array(chain.joints[i].axis, dtype=float))
        tau[i] = ca.dot(A, m if chain.joints[i].kind == "revolute" else f)
    return ca.vertcat(*tau)


def _skew(v: ca.SX) -> ca.SX:
    return ca.vertcat(ca.horzcat(0, -v[2], v[1]), ca.horzcat(v[2], 0, -v[0]), ca.horzcat(-v[1], v[0], 0))


def _motion_cross(v: ca.SX) -> ca.SX:
    """v x (.) for spatial motion vectors (angular; linear)."""
    Z = ca.SX.zeros(3, 3)
    return ca.vertcat(ca.horzcat(_skew(v[:3]), Z), ca.horzcat(_skew(v[3:]), _skew(v[:3])))


def _force_bar(f: ca.SX) -> ca.SX:
    """The matrix F with F m = m x* f: a force f = (moment; force) crossed by a motion m."""
    Z = ca.SX.zeros(3, 3)
    return ca.vertcat(ca.horzcat(-_skew(f[:3]), -_skew(f[3:])), ca.horzcat(-_skew(f[3:]), Z))


def composite_recursions(
    chain: Chain, q: ca.SX, rates: ca.SX, trig: list[tuple[ca.SX, ca.SX]] | None = None
) -> tuple[ca.SX, ca.SX]:
    """(M, C) of the chain by recursions in the world frame: the composite-rigid-body algorithm
    (M_ij = J_i^T IC_i J_j, j <= i) and the Coriolis-matrix recursion of Echeandia and Wensing (2021,
    the algorithm of Pinocchio's computeCoriolisMatrix): with B_k = (v_k x* Y_k - Y_k v_k x + (Y_k
    v_k) x-bar) / 2 and composites IC, BC over each subtree,

        C_ik = J_i^T (IC_k dJ_k + BC_k J_k)  (k >= i),   C_ij = (IC_i J_i)^T dJ_j + J_i^T BC_i J_j  (j < i),

    J_i the joint's world motion subspace, dJ_i = v_i x J_i. It is the Christoffel C (so Mdot - 2C
    is skew) at O(n^2) cost instead of the derivative tensor of M."""
    n = chain.n
    R, p = ca.SX.eye(3), ca.SX.zeros(3)
    v = ca.SX.zeros(6)
    J, dJ, Y, B = [], [], [], []
    for i, (joint, body) in enumerate(zip(chain.joints, chain.bodies)):
        axis = np.array(joint.axis, dtype=float)
        A = ca.SX(axis)
        R0 = numeric_matrix(joint.rotation)
        t = ca.SX(np.array(joint.translation, dtype=float))
        if joint.kind == "revolute":
            p = p + ca.mtimes(R, t)
            R = ca.mtimes(ca.mtimes(R, R0), axis_rotation(axis, *_sin_cos(q, i, trig)))
            z = ca.mtimes(R, A)
            Ji = ca.vertcat(z, ca.cross(p, z))
        else:
            p = p + ca.mtimes(R, t + ca.mtimes(R0, A) * q[i])
            R = ca.mtimes(R, R0)
            Ji = ca.vertcat(ca.SX.zeros(3), ca.mtimes(R, A))
        v = v + Ji * rates[i]
        c_world = p + ca.mtimes(R, ca.SX(np.array(body.com, dtype=float)))
        I_world = ca.mtimes(ca.mtimes(R, numeric_matrix(body.inertia)), R.T)
        mc = body.mass * _skew(c_world)
        Yi = ca.vertcat(
            ca.horzcat(I_world + ca.mtimes(mc, _skew(c_world).T), mc), ca.horzcat(mc.T, body.mass * ca.SX.eye(3))
        )
        cross = _motion_cross(v)
        Bi = (ca.mtimes(-cross.T, Yi) - ca.mtimes(Yi, cross) + _force_bar(ca.mtimes(Yi, v))) / 2
        J.append(Ji)
        dJ.append(ca.mtimes(cross, Ji))
        Y.append(Yi)
        B.append(Bi)
    M, C = ca.SX.zeros(n, n), ca.SX.zeros(n, n)
    IC, BC = ca.SX.zeros(6, 6), ca.SX.zeros(6, 6)
    dF: list[ca.SX] = [ca.SX.zeros(6)] * n
    for i in reversed(range(n)):
        IC, BC = IC + Y[i], BC + B[i]
        dF[i] = ca.mtimes(IC, dJ[i]) + ca.mtimes(BC, J[i])
        for k in range(i, n):
            C[i, k] = ca.dot(J[i], dF[k])
        Ag = ca.mtimes(IC, J[i])
        JB = ca.mtimes(J[i].T, BC)
        for j in range(i):
            C[i, j] = ca.dot(Ag, dJ[j]) + ca.mtimes(JB, J[j])
        for j in range(i + 1):
            M[i, j] = M[j, i] = ca.dot(Ag, J[j])
    return M, C


def smallest(inputs: list[ca.SX], *candidates: ca.SX) -> tuple[ca.SX, int]:
    """The candidate expression (after CSE) with the fewest arithmetic operations, and its index:
    two algorithms for one quantity, keep the one whose code is smaller on this robot."""
    reduced = [ca.cse(c) for c in candidates]
    ops = [count_casadi_operations(ca.Function("candidate", inputs, [c])).arithmetic for c in reduced]
    best = int(np.argmin(ops))
    return reduced[best], best


def christoffel_matrix(M: ca.SX, q: ca.SX, qd: ca.SX) -> ca.SX:
    """C_ij = sum_k (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) qd_k / 2 from the symbolic derivative of M."""
    n = M.shape[0]
    dM = ca.jacobian(ca.vec(M), q)  # (n*n) x n, column-major vec: dM_ij/dq_k = dM[j*n + i, k]
    C = ca.SX.zeros(n, n)
    for i in range(n):
        for j in range(n):
            C[i, j] = sum((dM[j * n + i, k] + dM[k * n + i, j] - dM[k * n + j, i]) * qd[k] for k in range(n)) / 2
    return C


MASS_ALGORITHMS = ("Newton-Euler columns", "composite-rigid-body recursion")
CORIOLIS_ALGORITHMS = ("Christoffel symbols of dM/dq", "Echeandia-Wensing recursion")


def mass_and_coriolis(
    q: ca.SX, qd: ca.SX, M_columns: ca.SX, M_crb: ca.SX, C_recursion: ca.SX
) -> tuple[ca.SX, ca.SX, dict[str, str]]:
    """M and C, each the smaller after CSE of its two algorithms (the Christoffel C is derived from
    ``M_columns``), and which algorithm each is, for the functions' docs."""
    M, m_alg = smallest([q], M_columns, M_crb)
    C, c_alg = smallest([q, qd], christoffel_matrix(M_columns, q, qd), C_recursion)
    return M, C, {"mass_matrix": MASS_ALGORITHMS[m_alg], "coriolis_matrix": CORIOLIS_ALGORITHMS[c_alg]}


def chain_expressions(chain: Chain) -> ModelExpressions:
    """The joint-space model of ``chain`` (see the module doc) as an expression set for the
    catalogue; a joint-space chain has no transmission, Coriolis vector or end point function."""
    n = chain.n
    q, qd, qdd = ca.SX.sym("q", n), ca.SX.sym("qd", n), ca.SX.sym("qdd", n)
    zero = ca.SX.zeros(n)
    tau = newton_euler(chain, q, qd, qdd)
    G = newton_euler(chain, q, zero, zero)
    cols = [newton_euler(chain, q, zero, ca.SX(np.eye(n)[:, j]), gravity=False) for j in range(n)]
    M = ca.horzcat(*cols)
    M = (M + M.T) / 2 if n > 1 else M  # exactly symmetric in floating point
    M, C, algorithms = mass_and_coriolis(q, qd, M, *composite_recursions(chain, q, qd))

    def no_simplified(_: object) -> ca.SX:
        raise ValueError("a joint-space chain has no simplified models")

    return ModelExpressions(ROUTE, q, qd, qdd, tau, M, C, G, no_simplified,
                            notes={"inverse_dynamics": "recursive Newton-Euler", "gravity": "Newton-Euler at rest",
                                   **algorithms})  # fmt: skip


def chain_functions(chain: Chain) -> list[FunctionSpec]:
    """The joint-space functions of ``chain`` from the model catalogue, in joint-space units."""
    joints = ", ".join(f"{j.name} ({j.kind})" for j in chain.joints)
    return model_functions(chain_expressions(chain), None, joint_space(joints))


def snap_change(snapped: Chain, unsnapped: Chain, states: int = 200, seed: int = 0) -> float:
    """The largest change the quarter-turn snap made to the model, computed: over ``states`` random
    states within the joints' ranges, the largest difference of the inverse dynamics and of the mass
    matrix between the snapped and the unsnapped chain, relative to the unsnapped one's largest value."""
    n = snapped.n
    rng = np.random.default_rng(seed)
    lo = np.array([j.lower if j.lower is not None else -np.pi for j in snapped.joints])
    hi = np.array([j.upper if j.upper is not None else np.pi for j in snapped.joints])
    q = rng.uniform(lo, hi, (states, n)).T
    qd, qdd = rng.uniform(-2.0, 2.0, (n, states)), rng.uniform(-5.0, 5.0, (n, states))
    worst = 0.0
    for chain_of in (lambda e: (e.tau, [e.q, e.qd, e.qdd], [q, qd, qdd]), lambda e: (e.M, [e.q], [q])):
        values = []
        for chain in (snapped, unsnapped):
            out, symbols, args = chain_of(chain_expressions(chain))
            f = ca.Function("f", symbols, [ca.vec(out)]).map(states)
            values.append(np.array(f(*args)))
        scale = float(np.max(np.abs(values[1])))
        worst = max(worst, float(np.max(np.abs(values[0] - values[1]))) / max(scale, 1e-300))
    return worst


__all__ = [
    "ROUTE",
    "axis_rotation",
    "chain_expressions",
    "chain_functions",
    "christoffel_matrix",
    "composite_recursions",
    "mass_and_coriolis",
    "newton_euler",
    "numeric_matrix",
    "smallest",
    "snap_change",
]
