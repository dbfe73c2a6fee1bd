"""Euler-Lagrange dynamics (thesis eq. 1-5, 11-20) of a robot description, with SymPy.

Route used for everything that is generated (the "efficient route"):

1. Link bodies: Lagrangian in joint coordinates theta, each body's kinetic energy written with
   its ten standard inertial parameters (mass, first moments m*c, inertia at the frame origin,
   all in the frame the body moves with), so T and V are linear in the parameters and the
   regressor Y of eq. 20 comes for free. M_j = d2T/dtheta'2, C_j from the Christoffel symbols
   (eq. 11-15), G_j = dV/dtheta.
2. Drive bodies (turning with a motor shaft): the same, directly in motor coordinates: M_d, C_d, G_d.
3. Map through the transmissions theta = f(q), theta' = J q', theta'' = J q'' + J' q':

       M = J^T M_j J + M_d
       C = J^T C_j J + J^T M_j Jdot + C_d      (so Mdot - 2C stays skew-symmetric)
       G = J^T G_j + G_d
       tau = J^T (M_j theta'' + C_j theta' + G_j) + M_d q'' + C_d q' + G_d

The motor-space expressions are in terms of "transmission primitives" per joint: s_j, c_j
(sin/cos of the joint angle), r_j = dtheta_j/du_j and dr_j = d2theta_j/du_j2. The C generator
evaluates those in closed form (no atan); the numeric reference evaluates them with numpy.
The direct Lagrangian in motor coordinates (tests/dynamics_direct.py) checks this route.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
import sympy as sp

from modelgen.description import Body, Robot, rotation_matrix
from modelgen.model.kinematics import KinematicChain, exact_matrix
from modelgen.model.trigpoly import AngleSymbols, d_dangle, exact, reduce_matrix, reduce_pythagoras

PARAMETER_NAMES = ("m", "mx", "my", "mz", "Ixx", "Ixy", "Ixz", "Iyy", "Iyz", "Izz")


def body_parameters(body: Body, robot: Robot) -> list[sp.Expr]:
    """The ten standard inertial parameters of a body in the frame it moves with (exact numbers).

    I_O = R I_cog R^T + m (|c|^2 E - c c^T), c = R cog (parallel axes). With the "cog_only"
    variant a drive body keeps only its inertia at the COG (the thesis's choice, decision 4).
    """
    R = exact_matrix(rotation_matrix(body.rotation, str(robot.source), body.name))
    I_cog = exact_matrix(np.array(body.inertia, dtype=float))
    m = exact(body.mass)
    c = R * sp.Matrix([exact(x) for x in body.cog])
    if body.drive and robot.data.variants.drive_inertia == "cog_only":
        c = sp.zeros(3, 1)
    I_o = R * I_cog * R.T + m * ((c.T * c)[0, 0] * sp.eye(3) - c * c.T)
    return [m, m * c[0], m * c[1], m * c[2], I_o[0, 0], I_o[0, 1], I_o[0, 2], I_o[1, 1], I_o[1, 2], I_o[2, 2]]


@dataclass
class LagrangianPart:
    """M, C, G of a set of bodies in one set of coordinates (joint or motor)."""

    angles: list[AngleSymbols]
    params: list[sp.Symbol]
    M: sp.Matrix
    C: sp.Matrix
    G: sp.Matrix
    T: sp.Expr
    V: sp.Expr


def _body_energy(frame, params, g, direction):
    m, mx, my, mz, ixx, ixy, ixz, iyy, iyz, izz = params
    mc = sp.Matrix([mx, my, mz])
    I_o = sp.Matrix([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    w = (frame.R.T * frame.omega).applyfunc(sp.expand)  # body-frame angular velocity
    v = (frame.R.T * frame.v).applyfunc(sp.expand)  # body-frame origin velocity
    T = sp.Rational(1, 2) * m * (v.T * v)[0, 0] + (v.T * w.cross(mc))[0, 0] + sp.Rational(1, 2) * (w.T * I_o * w)[0, 0]
    # V = -m g.(p + R c) with gravity g d: only d's nonzero components, so that gravity along -Z
    # gives g (m p_z + (R m c)_z) as written before a direction was allowed
    Rmc = frame.R * mc
    V = g * sp.Add(*(-d * (m * frame.p[k] + Rmc[k]) for k, d in enumerate(direction) if d != 0))
    return sp.expand(T), sp.expand(V)


def lagrangian_part(
    frames: Any,
    bodies: Any,
    angles: list[AngleSymbols],
    g: Any,
    param_symbols: Any,
    direction: tuple[sp.Expr, ...] = (sp.Integer(0), sp.Integer(0), sp.Integer(-1)),
) -> LagrangianPart:
    """The Lagrangian of ``bodies`` in the joint (or motor) angles, with gravity ``g`` along ``direction``."""
    T, V = sp.Integer(0), sp.Integer(0)
    for body in bodies:
        t, v = _body_energy(frames[body.frame], param_symbols[body.name], g, direction)
        T, V = T + t, V + v
    T, V = reduce_pythagoras(T, angles), reduce_pythagoras(V, angles)
    rates = [a.rate for a in angles]
    n = len(angles)
    M = sp.Matrix(n, n, lambda i, j: sp.expand(sp.diff(T, rates[i], rates[j])))
    M = reduce_matrix(M, angles)
    dM = [M.applyfunc(lambda e, a=a: d_dangle(e, a)) for a in angles]  # dM/dx_k
    C = sp.zeros(n, n)
    for i in range(n):
        for j in range(n):
            C[i, j] = sp.expand(
                sum(sp.Rational(1, 2) * (dM[k][i, j] + dM[j][i, k] - dM[i][j, k]) * rates[k] for k in range(n))
            )
    C = reduce_matrix(C, angles)
    G = reduce_matrix(sp.Matrix([d_dangle(V, a) for a in angles]), angles)
    params = sorted({s for b in bodies for s in param_symbols[b.name]}, key=lambda s: s.name)
    return LagrangianPart(angles, params, M, C, G, T, V)


@dataclass
class Primitives:
    """Per-joint transmission primitives the motor-space model is written in."""

    s: list[sp.Symbol]
    c: list[sp.Symbol]
    r: list[sp.Expr]  # a Symbol, or 1 for a direct drive
    dr: list[sp.Expr]  # a Symbol, or 0 for a direct drive

    @property
    def symbols(self) -> list[sp.Symbol]:
        return [x for x in self.s + self.c + self.r + self.dr if isinstance(x, sp.Symbol)]


@dataclass
class MotorModel:
    """Motor-coordinate model as a staged program.

    ``definitions`` are ordered assignments of intermediate symbols (input rates u', joint rates
    theta', joint accelerations theta'', joint-space torques x); the outputs are written in
    them, the motor rates/accelerations, the transmission primitives and the parameters. The
    stages are what keeps the generated code small; :meth:`flatten` gives plain expressions.
    """

    qd: list[sp.Symbol]
    qdd: list[sp.Symbol]
    motor_angles: list[AngleSymbols]
    prim: Primitives
    definitions: list[tuple[sp.Symbol, sp.Expr]]
    M: sp.Matrix
    C: sp.Matrix
    G: sp.Matrix
    coriolis: sp.Matrix  # C(q, q') q'
    tau: sp.Matrix  # inverse dynamics
    joint_mass: sp.Matrix  # M_j(theta) in the joint primitives

    def flatten(self, expr: Any) -> Any:
        """Substitute the definitions (last first) so only inputs and primitives remain."""
        for sym, value in reversed(self.definitions):
            expr = expr.xreplace({sym: value})
        return expr

    def substituted(self, values: dict) -> MotorModel:
        def num(e):
            return e.xreplace(values)

        return MotorModel(
            self.qd,
            self.qdd,
            self.motor_angles,
            self.prim,
            [(k, num(v)) for k, v in self.definitions],
            num(self.M),
            num(self.C),
            num(self.G),
            num(self.coriolis),
            num(self.tau),
            num(self.joint_mass),
        )


def collect_rates(expr: sp.Expr, rates: Any) -> sp.Expr:
    """sum_{j<=k} coeff_jk(s, c) rate_j rate_k, each coefficient a polynomial in the trig symbols."""
    poly = sp.Poly(sp.expand(expr), *rates)
    out = sp.Integer(0)
    for monom, coeff in poly.terms():
        term = sp.Integer(1)
        for r, e in zip(rates, monom):
            term *= r**e
        out += coeff * term
    return out


def _motor_model(chain: KinematicChain, jp: LagrangianPart, dp: LagrangianPart | None) -> MotorModel:
    robot = chain.robot
    n = robot.n
    B = chain.transmissions.B
    joints = list(chain.joints.values())
    motors = list(chain.motors.values())
    qd = sp.Matrix([a.rate for a in motors])
    qdd = sp.Matrix([a.accel for a in motors])
    # a law of constant ratio (direct, linear) has r a number and r' = 0; only the unit ratio
    # lets the joint rates be the input rates themselves
    constant = [it.law.constant_ratio for it in chain.transmissions.items]
    direct = [r is not None and r == 1 for r in constant]
    prim = Primitives(
        s=[a.s for a in joints],
        c=[a.c for a in joints],
        r=[sp.Symbol(f"r_{a.name}", real=True) if r is None else r for a, r in zip(joints, constant)],
        dr=[sp.Symbol(f"dr_{a.name}", real=True) if r is None else sp.Integer(0) for a, r in zip(joints, constant)],
    )
    Bm = sp.Matrix(n, n, lambda i, j: sp.Integer(int(B[i, j])))
    definitions = []
    ud, udd, thd, thdd = [], [], [], []
    for i, a in enumerate(joints):
        u1, u2 = (Bm * qd)[i], (Bm * qdd)[i]
        if not u1.is_Symbol:
            s1, s2 = sp.Symbol(f"ud_{a.name}", real=True), sp.Symbol(f"udd_{a.name}", real=True)
            definitions += [(s1, u1), (s2, u2)]
            u1, u2 = s1, s2
        ud.append(u1)
        udd.append(u2)
    for i, a in enumerate(joints):
        if direct[i]:
            thd.append(ud[i])
            thdd.append(udd[i])
        else:
            definitions += [(a.rate, prim.r[i] * ud[i]), (a.accel, prim.r[i] * udd[i] + prim.dr[i] * ud[i] ** 2)]
            thd.append(a.rate)
            thdd.append(a.accel)
    rates = [a.rate for a in joints]
    rate_sub = {a.rate: thd[i] for i, a in enumerate(joints) if thd[i] is not a.rate}
    Mj = jp.M
    h = sp.Matrix([collect_rates(e, rates) for e in (jp.C * sp.Matrix(rates))]).xreplace(rate_sub)
    Cj = jp.C.xreplace(rate_sub)
    J = sp.diag(*prim.r) * Bm
    Jdot_qd = sp.Matrix([prim.dr[i] * ud[i] ** 2 for i in range(n)])
    Jdot = sp.diag(*[prim.dr[i] * ud[i] for i in range(n)]) * Bm
    x_syms = [sp.Symbol(f"x_{a.name}", real=True) for a in joints]
    x_vals = Mj * sp.Matrix(thdd) + h + jp.G
    definitions += list(zip(x_syms, x_vals))
    tau = J.T * sp.Matrix(x_syms)
    coriolis = J.T * (h + Mj * Jdot_qd)
    M = J.T * Mj * J
    C = J.T * Cj * J + J.T * Mj * Jdot
    G = J.T * jp.G
    if dp is not None:
        hd = sp.Matrix([collect_rates(e, list(qd)) for e in (dp.C * qd)])
        M, C, G = M + dp.M, C + dp.C, G + dp.G
        coriolis = coriolis + hd
        tau = tau + dp.M * qdd + hd + dp.G
    return MotorModel(list(qd), list(qdd), motors, prim, definitions, M, C, G, coriolis, tau, Mj)


ROUTE = "Lagrange in SymPy, motor coordinates through the transmissions (model/dynamics.py)"


@dataclass
class Model:
    """The Lagrangian route's symbolic model (model/lagrange.py makes it a derived model, with the
    CasADi expressions, reference and regressor every route offers)."""

    robot: Robot
    chain: KinematicChain
    g: sp.Symbol
    param_symbols: dict[str, list[sp.Symbol]]
    param_values: dict[sp.Symbol, sp.Expr]
    joint_part: LagrangianPart
    drive_part: LagrangianPart | None
    motor_symbolic: MotorModel  # parameters as symbols
    timings: dict[str, float] = field(default_factory=dict)
    route = ROUTE

    @property
    def n(self) -> int:
        return self.robot.n

    @cached_property
    def values(self) -> dict[sp.Symbol, sp.Expr]:
        v = dict(self.param_values)
        v[self.g] = exact(self.robot.data.robot.gravity_scaled[0])
        return v

    def numeric(self, expr: Any) -> Any:
        """Substitute the description's parameter values and gravity."""
        if isinstance(expr, sp.MatrixBase):
            return expr.xreplace(self.values).applyfunc(sp.expand)
        return sp.expand(expr.xreplace(self.values))

    @cached_property
    def motor(self) -> MotorModel:
        """The motor-coordinate model with the description's numbers substituted."""
        return self.motor_symbolic.substituted(self.values)

    @cached_property
    def parameter_vector(self) -> list[sp.Symbol]:
        """delta of eq. 20: the standard parameters of every body, in description order."""
        out = [s for b in self.robot.data.bodies for s in self.param_symbols[b.name]]
        return out

    @cached_property
    def regressor(self) -> sp.Matrix:
        """Y(q, q', q'') with tau = Y delta (eq. 20); gravity substituted, parameters free."""
        m = self.motor_symbolic
        tau = m.flatten(m.tau).xreplace({self.g: exact(self.robot.data.robot.gravity_scaled[0])})
        return linear_jacobian(tau.applyfunc(sp.expand), self.parameter_vector)


def linear_jacobian(expr: sp.Matrix, params: list[sp.Symbol]) -> sp.Matrix:
    """d expr / d params of an expanded expression linear in ``params`` (a regressor): each term's
    one parameter factor dropped, in one pass over the terms instead of a derivative per
    parameter (the same expressions as ``expr.jacobian(params)``, 25x faster on the SPRINTA)."""
    index = {s: j for j, s in enumerate(params)}
    cols: list[list[list[sp.Expr]]] = [[[] for _ in params] for _ in range(expr.rows)]
    for i in range(expr.rows):
        for term in sp.Add.make_args(expr[i]):
            hit = [f for f in sp.Mul.make_args(term) if f in index]
            if len(hit) != 1:  # not of the form (parameter-free) * parameter
                return expr.jacobian(params)
            cols[i][index[hit[0]]].append(term.xreplace({hit[0]: 1}))
    return sp.Matrix(expr.rows, len(params), lambda i, j: sp.Add(*cols[i][j]))


def derive_symbolic(robot: Robot) -> Model:
    """The full symbolic model of a robot description (efficient route); model/lagrange.py's
    ``derive`` makes it a derived model."""
    timings = {}
    t0 = time.perf_counter()
    chain = KinematicChain(robot)
    timings["kinematics"] = time.perf_counter() - t0
    g = sp.Symbol("g", positive=True)
    direction = tuple(exact(d) for d in robot.data.robot.gravity_scaled[1])
    param_symbols, param_values = {}, {}
    for body in robot.data.bodies:
        syms = [sp.Symbol(f"{p}_{body.name}", real=True) for p in PARAMETER_NAMES]
        param_symbols[body.name] = syms
        param_values.update(dict(zip(syms, body_parameters(body, robot))))
    link_bodies = [b for b in robot.data.bodies if chain.frames[b.frame].moved_by == "joints"]
    drive_bodies = [b for b in robot.data.bodies if chain.frames[b.frame].moved_by == "motors"]
    t0 = time.perf_counter()
    jp = lagrangian_part(chain.frames, link_bodies, list(chain.joints.values()), g, param_symbols, direction)
    dp = (
        lagrangian_part(chain.frames, drive_bodies, list(chain.motors.values()), g, param_symbols, direction)
        if drive_bodies
        else None
    )
    timings["lagrangian"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    mm = _motor_model(chain, jp, dp)
    timings["motor_mapping"] = time.perf_counter() - t0
    return Model(robot, chain, g, param_symbols, param_values, jp, dp, mm, timings)


def primitive_definitions(model: Model, include_all: bool = False) -> list[tuple[sp.Symbol, sp.Expr]]:
    """Closed forms of the transmission primitives from the motor angles (no atan, no tan).

    Per joint: u = B q + offset, sin(u), cos(u), then s, c, r, dr of the law. Only the
    primitives that the motor model uses are defined. Motor-angle sin/cos (drive shafts) too.
    """
    mm = model.motor_symbolic
    used = set()
    for e in [v for _, v in mm.definitions] + list(mm.tau) + list(mm.M) + list(mm.C) + list(mm.G):
        used |= e.free_symbols
    if include_all:
        used |= set(mm.prim.symbols)
    q = [sp.Symbol(a.name, real=True) for a in mm.motor_angles]
    out = []
    for i, it in enumerate(model.chain.transmissions.items):
        a = list(model.chain.joints.values())[i]
        need = [x for x in (mm.prim.s[i], mm.prim.c[i], mm.prim.r[i], mm.prim.dr[i]) if x in used]
        if not need:
            continue
        combo = sum(int(b) * q[j] for j, b in enumerate(it.input_coefficients) if b)
        if it.input_offset:
            # Motor angles are combined first and the offset added last: near a dead point
            # sin(u) is tiny and one rounding of u at |q| magnitude would cost ~1e-11 relative.
            du = sp.Symbol(f"du_{a.name}", real=True)
            out.append((du, combo))
            u = du + sp.Float(it.input_offset, 17)
        else:
            u = combo
        su, cu = sp.Symbol(f"su_{a.name}", real=True), sp.Symbol(f"cu_{a.name}", real=True)
        v = it.law.trig_argument(u)
        out += [(su, sp.sin(v)), (cu, sp.cos(v))]
        # the law's auxiliary values (a gimbal drive's 1/(1 + k^2 cos^2 u)) are assignments of their
        # own, so that their powers are products of one value, not divisions the expansion rebuilds
        aux = []
        for j, value in enumerate(it.law.auxiliaries(su, cu)):
            aux.append(sp.Symbol(f"aux{j}_{a.name}", real=True))
            out.append((aux[-1], value))
        forms = it.law.closed_form(su, cu, aux)
        for sym, val in zip((mm.prim.s[i], mm.prim.c[i], mm.prim.r[i], mm.prim.dr[i]), forms):
            if isinstance(sym, sp.Symbol) and sym in used:
                out.append((sym, val))
    for j, a in enumerate(mm.motor_angles):
        if a.s in used:
            out.append((a.s, sp.sin(q[j])))
        if a.c in used:
            out.append((a.c, sp.cos(q[j])))
    return out
