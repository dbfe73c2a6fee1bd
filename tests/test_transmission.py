"""Gimbal drive law (eq. 118-119): inverse, derivatives, closed form, encoder conversions."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp

from modelgen.errors import OutOfRangeError
from modelgen.model.transmission import GimbalDrive, Transmissions


def drives(robot):
    return [it for it in Transmissions(robot).items if isinstance(it.law, GimbalDrive)]


def test_laws_are_eq_118_119(sprinta):
    items = {it.joint: it for it in Transmissions(sprinta).items}
    q = np.array([0.3, 1.1, -0.7])
    th = Transmissions(sprinta).joint_angles(q)
    # eq. 119 and eq. 118 written out literally
    sh = math.pi / 4 + math.atan(-math.tan(math.pi / 4) * math.cos(2 * math.pi / 180 + q[1] - q[0]))
    el = -13 * math.pi / 36 + math.atan(-math.tan(11 * math.pi / 36) * math.cos(8 * math.pi / 180 + q[2] - q[0]))
    assert th[0] == q[0]
    assert th[1] == pytest.approx(sh, abs=1e-15)
    assert th[2] == pytest.approx(el, abs=1e-15)
    assert items["shoulder"].law.output_range == pytest.approx((0.0, math.pi / 2))
    assert items["elbow"].law.output_range == pytest.approx((math.radians(-120), math.radians(-10)))


def test_inverse_of_forward_on_branch(sprinta):
    for it in drives(sprinta):
        lo, hi = it.law.branch
        u = np.linspace(lo, hi, 2001)
        back = it.law.inverse(it.law.output(u))
        # conditioning: d u / d theta is unbounded at the dead points, so compare in theta there
        inner = (u > lo + 1e-3) & (u < hi - 1e-3)
        assert np.max(np.abs(back[inner] - u[inner])) < 1e-9
        assert np.max(np.abs(it.law.output(back) - it.law.output(u))) < 1e-14
        assert np.all((back >= lo - 1e-12) & (back <= hi + 1e-12))


def test_inverse_rejects_out_of_range(sprinta):
    shoulder = next(it for it in drives(sprinta) if it.joint == "shoulder")
    with pytest.raises(OutOfRangeError, match="outside the gimbal drive's output range"):
        shoulder.law.inverse(math.radians(91.0))
    with pytest.raises(OutOfRangeError):
        Transmissions(sprinta).motor_angles([0.0, math.radians(45), math.radians(-125)])


@pytest.mark.parametrize("joint", ["shoulder", "elbow"])
def test_derivatives_match_finite_differences(sprinta, joint):
    law = next(it for it in drives(sprinta) if it.joint == joint).law
    lo, hi = law.branch
    u = np.linspace(lo + 0.01, hi - 0.01, 301)
    h = 1e-6
    fd1 = (law.output(u + h) - law.output(u - h)) / (2 * h)
    fd2 = (law.ratio(u + h) - law.ratio(u - h)) / (2 * h)
    assert np.max(np.abs(fd1 - law.ratio(u))) < 1e-8
    assert np.max(np.abs(fd2 - law.ratio_derivative(u))) < 1e-7


@pytest.mark.parametrize("joint", ["shoulder", "elbow"])
def test_closed_form_without_atan_matches_law(sprinta, joint):
    law = next(it for it in drives(sprinta) if it.joint == joint).law
    su, cu = sp.symbols("su cu")
    forms = law.closed_form(su, cu)
    assert not any(f.has(sp.atan) or f.has(sp.tan) for f in forms)
    fns = [sp.lambdify((su, cu), f, "numpy") for f in forms]
    u = np.linspace(*law.branch, 101)
    s, c = np.sin(u), np.cos(u)
    th = law.output(u)
    np.testing.assert_allclose(fns[0](s, c), np.sin(th), atol=1e-15)
    np.testing.assert_allclose(fns[1](s, c), np.cos(th), atol=1e-15)
    np.testing.assert_allclose(fns[2](s, c), law.ratio(u), atol=1e-15)
    np.testing.assert_allclose(fns[3](s, c), law.ratio_derivative(u), atol=1e-14)


def test_ratio_vanishes_at_dead_points_and_peaks_mid_branch(sprinta):
    for it in drives(sprinta):
        lo, hi = it.law.branch
        assert abs(it.law.ratio(lo)) < 1e-15 and abs(it.law.ratio(hi)) < 1e-15
        assert abs(it.law.ratio(0.5 * (lo + hi))) == pytest.approx(math.tan(it.law.gradient), rel=1e-12)


def test_jacobian_matches_finite_differences(sprinta):
    tr = Transmissions(sprinta)
    q = tr.motor_angles(np.radians([20.0, 40.0, -60.0]))
    h = 1e-6
    fd = np.stack([(tr.joint_angles(q + h * e) - tr.joint_angles(q - h * e)) / (2 * h) for e in np.eye(3)], axis=1)
    np.testing.assert_allclose(tr.jacobian(q), fd, atol=1e-9)
    qd = np.array([0.4, -1.0, 2.0])
    jdot = (tr.jacobian(q + h * qd) - tr.jacobian(q - h * qd)) / (2 * h)
    np.testing.assert_allclose(tr.jacobian_dot_qd(q, qd), jdot @ qd, atol=1e-8)


def test_encoder_conversions(sprinta):
    tr = Transmissions(sprinta)
    assert tr.counts_from_radians(2 * math.pi) == pytest.approx(614400)
    q = np.array([0.1, -2.0, 3.0])
    np.testing.assert_allclose(tr.radians_from_counts(tr.counts_from_radians(q)), q, rtol=1e-15)
    # figure 35's circle centre (40 000; -100 000) counts lies on the configured branches
    q_centre = tr.radians_from_counts(np.array([0.0, 40000.0, -100000.0]))
    u = tr.inputs(q_centre)
    for i, it in enumerate(tr.items):
        if isinstance(it.law, GimbalDrive):
            assert it.law.branch[0] <= u[i] <= it.law.branch[1]


GEARED = {"theta1": (50.0, 0.0), "theta2": (-20.5, 10.0)}  # reduction, output offset (deg)


def geared_planar2():
    """planar2 with both joints behind constant-ratio gears (one reversed, one with an offset)."""
    import tomllib
    from importlib import resources

    import tomli_w

    from modelgen.description import parse_robot

    d = tomllib.loads((resources.files("modelgen.description") / "robots" / "planar2.toml").read_text())
    d["robot"]["name"] = "geared2"
    for t in d["transmissions"]:
        reduction, offset = GEARED[t["joint"]]
        t.update(type="linear", reduction=reduction, output_offset_deg=offset)
    return parse_robot(tomli_w.dumps(d).encode(), "geared2.toml")


def test_linear_law_inverse_ratio_and_closed_form():
    from modelgen.model.transmission import LinearDrive

    law = LinearDrive(-20.5, math.radians(10.0))
    u = np.linspace(-60.0, 60.0, 41)
    np.testing.assert_allclose(law.inverse(law.output(u)), u, rtol=0, atol=1e-12)
    h = 1e-6
    np.testing.assert_allclose(law.ratio(u), (law.output(u + h) - law.output(u - h)) / (2 * h), rtol=1e-8)
    np.testing.assert_array_equal(law.ratio_derivative(u), 0.0)
    x = sp.Symbol("u", real=True)
    v = law.trig_argument(x)
    s, c, r, dr = law.closed_form(sp.sin(v), sp.cos(v))
    f = sp.lambdify(x, [s, c, r, dr])
    for uk in u:
        sk, ck, rk, drk = f(uk)
        assert abs(sk - math.sin(law.output(uk))) < 1e-13 and abs(ck - math.cos(law.output(uk))) < 1e-13
        assert rk == pytest.approx(-1 / 20.5, rel=1e-15) and drk == 0


def test_geared_motor_model_is_the_joint_model_through_the_gears(planar2_ref):
    """Motor-space dynamics through linear transmissions: tau_m = J^T tau(theta) with theta = offset +
    q / N and J = diag(1/N), against the planar2 reference (itself checked against eq. 151-153),
    and the efficient route against the direct Lagrangian in motor coordinates."""
    from dynamics_direct import derive_direct

    from modelgen.model.lagrange import derive
    from modelgen.model.reference import ReferenceModel

    robot = geared_planar2()
    model = derive(robot)
    ref = ReferenceModel(model)
    direct = derive_direct(robot).lambdify()
    N = np.array([GEARED[j][0] for j in robot.joint_names])
    off = np.radians([GEARED[j][1] for j in robot.joint_names])
    rng = np.random.default_rng(3)
    for _ in range(50):
        q, qd, qdd = rng.uniform(-100, 100, 2), rng.uniform(-50, 50, 2), rng.uniform(-200, 200, 2)
        theta, thd, thdd = off + q / N, qd / N, qdd / N
        tau = planar2_ref.inverse_dynamics(theta, thd, thdd) / N
        np.testing.assert_allclose(ref.inverse_dynamics(q, qd, qdd), tau, rtol=1e-12, atol=1e-12 * np.max(np.abs(tau)))
        M, h, G, _, _ = direct(*q, *qd, *qdd)
        Mm = np.diag(1 / N) @ planar2_ref.mass_matrix(theta) @ np.diag(1 / N)
        np.testing.assert_allclose(np.array(M, dtype=float), Mm, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(ref.mass_matrix(q), Mm, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(np.ravel(np.array(G, dtype=float)), ref.gravity(q), rtol=1e-12, atol=1e-12)
