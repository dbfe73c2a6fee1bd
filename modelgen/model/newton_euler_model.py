"""The motor-coordinate model of a description by the recursive Newton-Euler route, in CasADi SX.

The Lagrangian route (model/dynamics.py) expands the kinetic energy into trig polynomials, whose
size grows 5-12x per joint; past a few joints it does not finish. This route runs the chain's
recursion (model/rnea.py) on the description's link chain (description/link_chain.py) and maps it
through the transmissions as the Lagrangian route does, so nothing is ever expanded:

    u = B q + offsets                          the transmissions' input angles
    s, c, r, r' of each joint angle            closed forms in sin u, cos u (no atan, as there)
    theta' = r u',  theta'' = r u'' + r' u'^2   joint rates (J = diag(r) B, Jdot q' = r' u'^2)
    chain coordinates = A theta                (a description frame may turn by a combination)
    tau_m = B^T (r * A^T tau_chain)            = J^T tau_joint

- inverse dynamics: one recursion with gravity at the mapped accelerations;
- gravity: the recursion at rest; Coriolis vector: with velocity, Jdot q' as the acceleration and
  no gravity;
- mass matrix: column j is the recursion at q'' = e_j, no velocity, no gravity (J^T M_j J), or the
  composite-rigid-body recursion on the chain carried to the motors, whichever is smaller;
- Coriolis matrix: the Christoffel form, so that C q' is the velocity terms and Mdot - 2C is
  skew-symmetric: from the symbolic derivative of the motor-space M, or the Echeandia-Wensing
  recursion carried as C = Jt^T C_x Jt + Jt^T M_x Jtdot, whichever is smaller;
- the regressor from the recursion's parameter-linear form.

Drive bodies (turning with a motor shaft, the SPRINTA's gimbal drives) are not a serial chain of
one-axis joints: a description with them stays on the Lagrangian route.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np
import sympy as sp

from modelgen.description import Robot
from modelgen.description.link_chain import LinkChain, link_chain
from modelgen.errors import ModelgenError
from modelgen.model.casadi_export import Translator
from modelgen.model.chain_reference import ChainReference
from modelgen.model.dynamics import PARAMETER_NAMES, body_parameters
from modelgen.model.interfaces import ModelExpressions
from modelgen.model.rnea import axis_rotation, composite_recursions, mass_and_coriolis, newton_euler, numeric_matrix
from modelgen.model.transmission import Transmissions

ROUTE = "recursive Newton-Euler in motor coordinates through the transmissions (model/newton_euler_model.py)"


def newton_euler_problem(robot: Robot) -> str | None:
    """Why ``robot`` cannot take this route, or None."""
    moved = {f.name for f in robot.data.frames if set(f.angle) <= set(robot.joint_names)}
    drive = [b.name for b in robot.data.bodies if b.frame not in moved]
    if drive:
        return f"bodies {', '.join(drive)} turn with motor shafts (drive bodies), not with the link chain"
    try:
        link_chain(robot)
    except ModelgenError as exc:
        return str(exc)
    return None


def _sin_cos_sum(terms: list[tuple[int, tuple[ca.SX, ca.SX]]]) -> tuple[ca.SX, ca.SX]:
    """sin and cos of sum_i k_i x_i from each (sin x_i, cos x_i), k_i integers (angle addition)."""
    s: Any = None
    c: Any = None
    for k, (si, ci) in terms:
        si = si if k > 0 else -si
        for _ in range(abs(k)):
            s, c = (si, ci) if s is None else (s * ci + c * si, c * ci - s * si)
    return (ca.SX(0.0), ca.SX(1.0)) if s is None else (s, c)


@dataclass
class NewtonEulerModel:
    """The full motor-coordinate model of ``robot`` as CasADi functions (see the module doc)."""

    robot: Robot
    timings: dict[str, float] = field(default_factory=dict)
    route = ROUTE
    reference_label = "spatial-algebra reference"

    @property
    def n(self) -> int:
        return self.robot.n

    @cached_property
    def links(self) -> LinkChain:
        return link_chain(self.robot)

    @cached_property
    def transmissions(self) -> Transmissions:
        return Transmissions(self.robot)

    @cached_property
    def mapping(self) -> dict[str, Any]:
        """The motor-side inputs and the transmissions' primitives: per joint s, c, r, r' from the
        closed forms, the input rates u', u'', and the chain angles' (sin, cos)."""
        n, trans, A = self.n, self.transmissions, self.links.coordinates
        q, qd, qdd = ca.SX.sym("q", n), ca.SX.sym("qd", n), ca.SX.sym("qdd", n)
        B = trans.B

        def combine(v: ca.SX, i: int) -> ca.SX:
            terms = [float(b) * v[j] for j, b in enumerate(B[i]) if b]
            out = terms[0]
            for t in terms[1:]:
                out = out + t
            return out

        s, c, r, dr, ud, udd, slide = [], [], [], [], [], [], []
        for i, it in enumerate(trans.items):
            law = it.law
            u = combine(q, i)
            if it.input_offset:  # offset added last, as on the Lagrangian route (rounding near dead points)
                u = u + it.input_offset
            if law.input_scale != 1.0:
                u = u * law.input_scale
            su_sym, cu_sym = sp.Symbol("su", real=True), sp.Symbol("cu", real=True)
            aux_values = law.auxiliaries(su_sym, cu_sym)
            aux = [sp.Symbol(f"aux{j}", real=True) for j in range(len(aux_values))]
            tr = Translator({su_sym: ca.sin(u), cu_sym: ca.cos(u)}, list(zip(aux, aux_values)))
            si, ci, ri, dri = (tr(sp.sympify(e)) for e in law.closed_form(su_sym, cu_sym, aux))
            slide.append(u if self.robot.prismatic[i] else ca.SX(0.0))  # a prismatic joint's position (m)
            s.append(si)
            c.append(ci)
            r.append(ri)
            dr.append(dri)
            ud.append(combine(qd, i))
            udd.append(combine(qdd, i))
        chain_trig = [_sin_cos_sum([(int(a), (s[j], c[j])) for j, a in enumerate(row) if a]) for row in A]
        positions = self._to_chain(slide)  # prismatic chain joints' positions (revolute ones: unused)
        return dict(
            q=q, qd=qd, qdd=qdd, s=s, c=c, r=r, dr=dr, ud=ud, udd=udd, chain_trig=chain_trig, positions=positions
        )

    def _to_chain(self, v: list[Any]) -> ca.SX:
        return ca.vertcat(*[sum(float(a) * v[j] for j, a in enumerate(row) if a) for row in self.links.coordinates])

    def _to_motors(self, tau_chain: ca.SX) -> ca.SX:
        """J^T A^T tau_chain: chain torques to motor torques."""
        n, A, B, r = self.n, self.links.coordinates, self.transmissions.B, self.mapping["r"]
        tau_joint = [sum(float(A[k, i]) * tau_chain[k] for k in range(n) if A[k, i]) for i in range(n)]
        x = [r[i] * tau_joint[i] for i in range(n)]
        return ca.vertcat(*[sum(float(B[i, j]) * x[i] for i in range(n) if B[i, j]) for j in range(n)])

    def _recursion(self, rates: list[Any], accel: list[Any], gravity: bool, inertial: list[ca.SX] | None) -> ca.SX:
        """Motor torques of the chain moving with joint rates and accelerations ``rates``, ``accel``."""
        zero = ca.SX.zeros(self.n)
        chain_rates = self._to_chain(rates) if rates else zero
        chain_accel = self._to_chain(accel) if accel else zero
        m = self.mapping
        tau = newton_euler(
            self.links.chain, m["positions"], chain_rates, chain_accel, gravity, m["chain_trig"], inertial
        )
        return self._to_motors(tau)

    def _mass_matrix(self, inertial: list[ca.SX] | None = None) -> ca.SX:
        """Column j: the recursion at q'' = e_j without velocity or gravity (J^T M_j J)."""
        n, B, r = self.n, self.transmissions.B, self.mapping["r"]
        cols = []
        for j in range(n):
            acc = [r[i] * float(B[i, j]) if B[i, j] else ca.SX(0.0) for i in range(n)]
            cols.append(self._recursion([], acc, False, inertial))
        M = ca.horzcat(*cols)
        return (M + M.T) / 2 if n > 1 else M

    @cached_property
    def expressions(self) -> ModelExpressions:
        """The shared SX graph: inputs, the primitives and every output expression."""
        m = self.mapping
        n, q, qd, qdd = self.n, m["q"], m["qd"], m["qdd"]
        ud, udd, r, dr, B = m["ud"], m["udd"], m["r"], m["dr"], self.transmissions.B
        theta_d = [r[i] * ud[i] for i in range(n)]
        theta_dd = [r[i] * udd[i] + dr[i] * ud[i] * ud[i] for i in range(n)]
        jdot_qd = [dr[i] * ud[i] * ud[i] for i in range(n)]
        tau = self._recursion(theta_d, theta_dd, True, None)
        tau_no_gravity = self._recursion(theta_d, theta_dd, False, None)
        G = self._recursion([], [], True, None)
        coriolis = self._recursion(theta_d, jdot_qd, False, None)
        J = ca.SX.zeros(n, n)
        Jdot = ca.SX.zeros(n, n)
        for i in range(n):
            for j in range(n):
                if B[i, j]:
                    J[i, j] = r[i] * float(B[i, j])
                    Jdot[i, j] = dr[i] * ud[i] * float(B[i, j])
        # the world-frame recursions on the chain, carried to the motors as the Lagrangian route
        # carries its joint-space terms: M = Jt^T M_x Jt, C = Jt^T C_x Jt + Jt^T M_x Jtdot (Jt = A J)
        A = ca.SX(self.links.coordinates)
        Jt, Jtdot = ca.mtimes(A, J), ca.mtimes(A, Jdot)
        M_x, C_x = composite_recursions(self.links.chain, m["positions"], self._to_chain(theta_d), m["chain_trig"])
        M_crb = ca.mtimes(ca.mtimes(Jt.T, M_x), Jt)
        C_rec = ca.mtimes(ca.mtimes(Jt.T, C_x), Jt) + ca.mtimes(ca.mtimes(Jt.T, M_x), Jtdot)
        M, C, algorithms = mass_and_coriolis(q, qd, self._mass_matrix(), M_crb, C_rec)
        theta = ca.vertcat(*[ca.atan2(m["s"][i], m["c"][i]) for i in range(n)])
        qd_syms = [sp.Symbol(f"qd_{i}", real=True) for i in range(n)]
        qdd_syms = [sp.Symbol(f"qdd_{i}", real=True) for i in range(n)]
        tr = Translator({**{x: qd[i] for i, x in enumerate(qd_syms)}, **{x: qdd[i] for i, x in enumerate(qdd_syms)}})

        def velocity_terms(sm: Any) -> ca.SX:
            if sm.mass is None:  # the full model without gravity
                return tau_no_gravity
            return ca.vertcat(*[tr(e) for e in sm.sympy_tau(qd_syms, qdd_syms)])

        return ModelExpressions(
            route=ROUTE,
            q=q,
            qd=qd,
            qdd=qdd,
            tau=tau,
            M=M,
            C=C,
            G=G,
            velocity_terms=velocity_terms,
            coriolis=coriolis,
            theta=theta,
            J=J,
            end_point=self._end_frame(m["chain_trig"], m["positions"])[1],
            end_rotation=self._end_frame(m["chain_trig"], m["positions"])[0],
            notes=algorithms,
        )

    def parameter_regressor(self) -> tuple[ca.Function, np.ndarray, list[str]]:
        """Y(q, qd, v, a) with Y delta = M(q) a + C(q, qd) v + G(q), delta each description body's
        ten standard parameters (model/dynamics.py's order and names), from the recursion in its
        parameter-linear form; C v by the Christoffel identity C v = (Mdot v + d/dt along v of M qd
        - grad_q(v^T M qd)) / 2 with directional derivatives, so no tensor dM/dq is formed. Columns
        that vanish at every one of 32 random states are dropped (they do not act on the motors)."""
        n, q, qd = self.n, self.mapping["q"], self.mapping["qd"]
        v, a = ca.SX.sym("v", n), ca.SX.sym("a", n)
        deltas = [ca.SX.sym(f"delta{k}", 10) for k in range(n)]
        M = self._mass_matrix(deltas)
        G = self._recursion([], [], True, deltas)
        Mv, Mqd = ca.mtimes(M, v), ca.mtimes(M, qd)
        Cv = (ca.jtimes(Mv, q, qd) + ca.jtimes(Mqd, q, v) - ca.gradient(ca.dot(v, Mqd), q)) / 2
        expr = ca.mtimes(M, a) + Cv + G
        frame_index = {j.name: k for k, j in enumerate(self.links.chain.joints)}
        cols, names, delta0 = [], [], []
        blocks = [ca.jacobian(expr, d) for d in deltas]
        for body in self.robot.data.bodies:
            k = frame_index[body.frame]
            values = [float(x) for x in body_parameters(body, self.robot)]
            for p, (name, value) in enumerate(zip(PARAMETER_NAMES, values)):
                cols.append(blocks[k][:, p])
                names.append(f"{name}_{body.name}")
                delta0.append(value)
        Y = ca.horzcat(*cols)
        probe = ca.Function("probe", [q, qd, v, a], [Y])
        rng = np.random.default_rng(0)
        size = np.zeros(Y.shape[1])
        for _ in range(32):
            x = [rng.uniform(-2, 2, n) for _ in range(4)]
            size = np.maximum(size, np.max(np.abs(np.array(probe(*x))), axis=0))
        keep = [j for j in range(Y.shape[1]) if size[j] > 1e-12 * max(float(size.max()), 1.0)]
        f = ca.Function("regressor", [q, qd, v, a], [ca.horzcat(*[cols[j] for j in keep])])
        return f, np.array([delta0[j] for j in keep]), [names[j] for j in keep]

    def _end_frame(self, chain_trig: list[tuple[ca.SX, ca.SX]], positions: ca.SX) -> tuple[ca.SX, ca.SX]:
        """The end point frame's rotation and the description's end point in the base frame, along
        the chain's frames."""
        ep = self.robot.end_point
        R, p = ca.SX.eye(3), ca.SX.zeros(3)
        for k, (joint, (s, c)) in enumerate(zip(self.links.chain.joints, chain_trig)):
            R0, axis = numeric_matrix(joint.rotation), np.array(joint.axis, dtype=float)
            t = ca.SX(np.array(joint.translation, dtype=float))
            if joint.kind == "prismatic":
                p = p + ca.mtimes(R, t + ca.mtimes(R0, ca.SX(axis)) * positions[k])
                R = ca.mtimes(R, R0)
            else:
                p = p + ca.mtimes(R, t)
                R = ca.mtimes(ca.mtimes(R, R0), axis_rotation(axis, s, c))
            if joint.name == ep.frame:
                return R, p + ca.mtimes(R, ca.SX(np.array(ep.position, dtype=float)))
        raise ModelgenError(f"{self.robot.source}: field 'end_point.frame': {ep.frame!r} is not a link frame")

    @cached_property
    def reference(self) -> ChainReference:
        """The numeric reference: spatial-vector recursions in numpy (model/chain_reference.py)."""
        return ChainReference(self.robot, self.links)


__all__ = ["NewtonEulerModel", "ROUTE", "newton_euler_problem"]
