"""Derived dynamics checked against a closed form, a second derivation route and physical identities."""

from __future__ import annotations

import casadi as ca
import numpy as np
import sympy as sp

from modelgen.model.catalogue import model_functions
from modelgen.model.lagrange import derive
from modelgen.model.reference import ReferenceModel
from modelgen.model.sampling import random_motor_states


# ---------------------------------------------------------------------------------------------
# planar2 against eq. 151-153 (Asada), symbolically
# ---------------------------------------------------------------------------------------------
def test_planar2_matches_eq_151_153_symbolically(planar2_model):
    m = planar2_model
    M1, M2, I1, I2, Lc1, Lc2, g = sp.symbols("M1 M2 I1 I2 Lc1 Lc2 g", positive=True)
    L1 = 1  # the description's link length
    # the ten standard parameters of each link in terms of the textbook's mass, COG and inertia
    link1, link2 = m.param_symbols["link1"], m.param_symbols["link2"]
    sub = {}
    for syms, mass, lc, inertia in ((link1, M1, Lc1, I1), (link2, M2, Lc2, I2)):
        values = [mass, mass * lc, 0, 0, 0, 0, 0, 0, 0, inertia + mass * lc**2]
        sub.update(dict(zip(syms, values)))
    sub[m.g] = g
    jp = m.joint_part
    M = jp.M.xreplace(sub)
    th = list(m.chain.joints.values())
    s1, c1, s2, c2 = th[0].s, th[0].c, th[1].s, th[1].c
    M_ref = sp.Matrix(
        [
            [M1 * Lc1**2 + I1 + M2 * (L1**2 + Lc2**2 + 2 * L1 * Lc2 * c2) + I2, M2 * L1 * Lc2 * c2 + M2 * Lc2**2 + I2],
            [M2 * L1 * Lc2 * c2 + M2 * Lc2**2 + I2, M2 * Lc2**2 + I2],
        ]
    )
    d1, d2 = th[0].rate, th[1].rate
    h = M2 * L1 * Lc2 * s2
    c_ref = sp.Matrix([-h * d2**2 - 2 * h * d1 * d2, h * d1**2])  # eq. 152
    c12 = c1 * c2 - s1 * s2  # cos(theta1 + theta2)
    G_ref = sp.Matrix([M1 * g * Lc1 * c1 + M2 * g * (Lc2 * c12 + L1 * c1), M2 * g * Lc2 * c12])  # eq. 153
    assert sp.expand(M - M_ref) == sp.zeros(2, 2)
    assert sp.expand(jp.C.xreplace(sub) * sp.Matrix([d1, d2]) - c_ref) == sp.zeros(2, 1)
    assert sp.expand(jp.G.xreplace(sub) - G_ref) == sp.zeros(2, 1)


def test_planar2_matches_closed_form_numerically(planar2, planar2_ref):
    q, qd, qdd = random_motor_states(planar2, 500, seed=4)
    m1, m2, i1, i2, l1, lc1, lc2, g = 20.0, 10.0, 0.8, 0.2, 1.0, 0.5, 0.5, 9.81
    c2, s2 = np.cos(q[:, 1]), np.sin(q[:, 1])
    M11 = m1 * lc1**2 + i1 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * c2) + i2
    M12 = m2 * l1 * lc2 * c2 + m2 * lc2**2 + i2
    M22 = np.full_like(c2, m2 * lc2**2 + i2)
    h = m2 * l1 * lc2 * s2
    c = np.stack([-h * qd[:, 1] ** 2 - 2 * h * qd[:, 0] * qd[:, 1], h * qd[:, 0] ** 2], axis=1)
    G = np.stack(
        [
            m1 * g * lc1 * np.cos(q[:, 0]) + m2 * g * (lc2 * np.cos(q[:, 0] + q[:, 1]) + l1 * np.cos(q[:, 0])),
            m2 * g * lc2 * np.cos(q[:, 0] + q[:, 1]),
        ],
        axis=1,
    )
    Mq = np.stack([np.stack([M11, M12], -1), np.stack([M12, M22], -1)], -2)
    tau = np.einsum("nij,nj->ni", Mq, qdd) + c + G
    np.testing.assert_allclose(planar2_ref.mass_matrix(q), Mq, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(planar2_ref.inverse_dynamics(q, qd, qdd), tau, rtol=1e-12, atol=1e-10)


# ---------------------------------------------------------------------------------------------
# SPRINTA: efficient route against the direct motor-coordinate Lagrangian
# ---------------------------------------------------------------------------------------------
def _rel(a, b):
    return np.abs(a - b).max() / max(np.abs(b).max(), 1e-300)


def test_efficient_route_matches_direct_lagrangian(sprinta, sprinta_ref, sprinta_direct_model):
    # 1,000 states; 25 % of them within 0.01 rad of a transmission dead point
    q, qd, qdd = random_motor_states(sprinta, 1000, seed=11, near_dead_points=0.25)
    M = sprinta_ref.mass_matrix(q)
    c = sprinta_ref.coriolis(q, qd)
    G = sprinta_ref.gravity(q)
    tau = sprinta_ref.inverse_dynamics(q, qd, qdd)
    worst = {"M": 0.0, "c": 0.0, "G": 0.0, "tau": 0.0}
    for i, (Md, cd, Gd, _, _) in enumerate(zip(*sprinta_direct_model.evaluate(q, qd, qdd))):
        worst["M"] = max(worst["M"], _rel(M[i], Md))
        worst["c"] = max(worst["c"], _rel(c[i], cd))
        worst["G"] = max(worst["G"], _rel(G[i], Gd))
        worst["tau"] = max(worst["tau"], _rel(tau[i], Md @ qdd[i] + cd + Gd))
    assert max(worst.values()) < 1e-10, worst


def test_mass_matrix_symmetric_positive_definite(sprinta, planar2, sprinta_ref, planar2_ref):
    for robot, ref in ((sprinta, sprinta_ref), (planar2, planar2_ref)):
        q, _, _ = random_motor_states(robot, 2000, seed=5, near_dead_points=0.25)
        M = ref.mass_matrix(q)
        assert np.max(np.abs(M - np.swapaxes(M, -1, -2))) < 1e-14
        assert np.min(np.linalg.eigvalsh(M)) > 0.0


def test_mdot_minus_2c_is_skew_symmetric(sprinta, sprinta_ref, sprinta_model, sprinta_direct_model):
    q, qd, _ = random_motor_states(sprinta, 500, seed=6, near_dead_points=0.2)
    C = sprinta_ref.coriolis_matrix(q, qd)
    # Mdot by differentiating the direct route's M along q' (not finite differences)
    mm = sprinta_model.motor
    Mdot = sprinta_direct_model.mass_matrix_rate(q, qd)
    W = Mdot - 2 * C
    x = np.random.default_rng(7).normal(size=q.shape)
    quad = np.einsum("ni,nij,nj->n", x, W, x)
    scale = np.einsum("ni,nij,nj->n", np.abs(x), np.abs(Mdot) + 2 * np.abs(C), np.abs(x))
    assert np.max(np.abs(quad) / scale) < 1e-9
    assert np.max(np.abs(W + np.swapaxes(W, -1, -2))) < 1e-9 * np.max(np.abs(W))
    # C q' from the matrix equals the Coriolis vector
    np.testing.assert_allclose(np.einsum("nij,nj->ni", C, qd), sprinta_ref.coriolis(q, qd), rtol=1e-10, atol=1e-10)
    assert mm.C.shape == (3, 3)


def test_energy_is_conserved_along_zero_torque_motion(sprinta, sprinta_model):
    """dH/dt = q'^T tau = 0: RK4 at 1e-5 s for 1 s, H conserved to 1e-8 relative."""
    F = {spec.name: spec.function for spec in model_functions(sprinta_model.expressions, {})}
    ref = ReferenceModel(sprinta_model)
    n = sprinta.n
    x = ca.SX.sym("x", 2 * n)
    h = 1e-5
    fd = F["forward_dynamics"]

    def f(s):
        return ca.vertcat(s[n:], fd(s[:n], s[n:], ca.DM.zeros(n)))

    k1 = f(x)
    k2 = f(x + h / 2 * k1)
    k3 = f(x + h / 2 * k2)
    k4 = f(x + h * k3)
    step = ca.Function("rk4", [x], [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
    steps = 100_000
    sim = step.mapaccum("sim", steps)
    q0 = sprinta_model.chain.transmissions.motor_angles(np.radians([10.0, 60.0, -70.0]))
    x0 = np.concatenate([q0, [0.5, 0.3, -0.4]])
    traj = np.array(sim(x0)).T  # (steps, 2n)
    pick = traj[::1000]
    H = ref.energy(pick[:, :n], pick[:, n:])
    H0 = ref.energy(x0[:n], x0[n:])
    T = ref.kinetic_energy(pick[:, :n], pick[:, n:])
    assert np.max(T) > 1.0  # the arm really moved (it falls under gravity)
    assert np.max(np.abs(H - H0)) / np.max(np.abs(T)) < 1e-8


def test_regressor_times_parameters_is_inverse_dynamics(sprinta, sprinta_model, sprinta_ref):
    Y = sprinta_model.regressor
    mm = sprinta_model.motor
    delta = np.array([float(sprinta_model.param_values[s]) for s in sprinta_model.parameter_vector])
    args = mm.prim.symbols + [a.s for a in mm.motor_angles] + [a.c for a in mm.motor_angles] + mm.qd + mm.qdd
    assert Y.free_symbols <= set(args)
    fn = sp.lambdify(args, Y, "numpy", cse=True)
    q, qd, qdd = random_motor_states(sprinta, 200, seed=8, near_dead_points=0.1)
    tr = sprinta_model.chain.transmissions
    tau = sprinta_ref.inverse_dynamics(q, qd, qdd)
    for i in range(len(q)):
        th = tr.joint_angles(q[i])
        vals = {"s": np.sin(th), "c": np.cos(th), "r": tr.ratios(q[i]), "dr": tr.ratio_derivatives(q[i])}
        prim = []
        for kind in ("s", "c", "r", "dr"):
            for j, sym in enumerate(getattr(mm.prim, kind)):
                if isinstance(sym, sp.Symbol):
                    prim.append(vals[kind][j])
        Yi = np.array(fn(*prim, *np.sin(q[i]), *np.cos(q[i]), *qd[i], *qdd[i]), float)
        np.testing.assert_allclose(Yi @ delta, tau[i], rtol=1e-11, atol=1e-11)
    assert Y.shape == (3, 10 * len(sprinta.data.bodies))


def test_inverse_and_forward_dynamics_are_inverse(sprinta, sprinta_ref):
    q, qd, qdd = random_motor_states(sprinta, 300, seed=9, near_dead_points=0.2)
    tau = sprinta_ref.inverse_dynamics(q, qd, qdd)
    np.testing.assert_allclose(sprinta_ref.forward_dynamics(q, qd, tau), qdd, rtol=1e-8, atol=1e-8)


def test_model_does_not_depend_on_waist_angle(sprinta, sprinta_ref):
    """Rotating the whole arm and its drives about the vertical axis changes nothing."""
    q, qd, qdd = random_motor_states(sprinta, 100, seed=10)
    shifted = q + 0.7  # all three motor shafts turned together: same gimbal inputs, new waist angle
    np.testing.assert_allclose(
        sprinta_ref.inverse_dynamics(shifted, qd, qdd), sprinta_ref.inverse_dynamics(q, qd, qdd), rtol=1e-12, atol=1e-12
    )


def test_derivation_is_deterministic(sprinta, sprinta_model):
    again = derive(sprinta)
    assert sp.srepr(again.motor.tau) == sp.srepr(sprinta_model.motor.tau)
