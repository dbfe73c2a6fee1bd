"""Controller step functions: the zone logic of eq. 97-98 and figures 33-37, 57-58; saturation; anti-windup."""

from __future__ import annotations

import numpy as np
import pytest

from modelgen.control import build_controller, registry
from modelgen.description import load_gains
from modelgen.model.catalogue import model_functions
from modelgen.model.simplified import fit_family


@pytest.fixture(scope="module")
def parts(sprinta, sprinta_model, sprinta_ref):
    family = fit_family(sprinta_model, ref=sprinta_ref)
    return family, model_functions(sprinta_model.expressions, family)


@pytest.fixture(scope="module")
def centre_q(sprinta):
    """Motor angles on the Psi circle's centre in differential coordinates: the default placement,
    the gimbal inputs' mid-travel (q2 - q1 = 90 - 2 deg, q3 - q1 = -90 - 8 deg)."""
    return np.radians([0.0, 88.0, -98.0])


UNIT_GAINS = {"k1": [1015.0, 428.0, 7.25], "k2": [67.7, 28.6, 0.483], "ki": [7610.0, 3210.0, 54.3]}


def with_gains(ctl, **arrays):
    """The controller with some per-motor gains replaced: these unit tests check the zone logic,
    so they use moderate gains of their own that keep the motors out of saturation."""
    ctl.parameters = ctl.parameters.copy()
    for key, values in {**UNIT_GAINS, **arrays}.items():
        for i, v in enumerate(values):
            ctl.parameters[ctl.parameter_names.index(f"{key}[{i}]")] = v
    return ctl


def test_every_controller_builds_and_saturates(sprinta, sprinta_model, parts):
    family, specs = parts
    for name in registry():
        for model in ("simplified", "full"):
            ctl = build_controller(
                sprinta, name, specs, family, load_gains(sprinta), model=model, symbolic_model=sprinta_model
            )
            q = np.array([0.1, 0.9, -1.2])
            tau, _ = ctl.evaluate(q, np.zeros(3), q + 50.0, np.zeros(3), np.zeros(3), np.zeros(max(ctl.n_state, 1)))
            assert np.all(np.abs(tau) <= sprinta.torque_limits + 1e-12), name
            # a fixed-bound switching term (eq. 86 and its boundary layers) is bounded by k; with zero
            # velocities the model terms do not grow with the position error, so these need not saturate
            fixed_bound = name in ("vsc_fixed", "slotine_boundary", "slotine_yeung")
            assert np.all(np.abs(tau) == sprinta.torque_limits) or fixed_bound, (name, tau)


def test_controller1_zones_switch_as_figures_33_36_37(sprinta, parts, centre_q):
    """Inside the Psi circle, with simplified model and no integral: tau = -M^ e' - C^ e - K sign(S)."""
    family, specs = parts
    # a narrow Delta strip so that zone 2 is reached without saturating the motor
    ctl = with_gains(
        build_controller(sprinta, "controller1", specs, family, load_gains(sprinta), model="simplified"),
        delta=[0.05, 0.002, 0.05],
    )
    P = dict(zip(ctl.parameter_names, ctl.parameters))
    M = family["eq96"].mass
    lam = P["lam[1]"]
    g = P["gamma[1]"]
    d = P["delta[1]"]
    k1, k2 = P["k1[1]"], P["k2[1]"]
    cases = {  # (theta~, theta~') for motor 2, chosen well inside each zone
        "zone3": (3 * g, 0.0),
        "zone2": (0.5 * g, 3 * d * np.sqrt(1 + lam**2)),
        "zone1": (0.2 * g, -lam * 0.2 * g + 0.5 * d),  # S = Delta / 2: inside the strip, sgn(S) = 1
    }
    expect = {"zone3": (1.0, P["k2_zone3[1]"]), "zone2": (P["k1_zone2[1]"], 1.0), "zone1": (P["k1_zone1[1]"], 0.0)}
    for zone, (th, thd) in cases.items():
        q = centre_q.copy()
        q_meas = q + np.array([0.0, th, 0.0])
        qd_meas = np.array([0.0, thd, 0.0])
        z = np.zeros(3)
        tau, _ = ctl.evaluate(q_meas, qd_meas, q, np.zeros(3), np.zeros(3), z)
        # model part: -M^ e' - C^ e with e = lam th~, e' = lam th~'
        e = np.array([0.0, lam * th, 0.0])
        edot = np.array([0.0, lam * thd, 0.0])
        C = np.zeros((3, 3))
        for (row, j, _k), c in zip(family["eq96"].monomials, family["eq96"].coefficients):
            C[row, j] += c * qd_meas[j]
        model_part = -M @ edot - C @ e
        integral = P["ki[1]"] * ctl.sample_period * (-th)
        f1, f2 = expect[zone]
        K = f1 * k1 * th + f2 * k2 * thd
        assert tau[1] == pytest.approx(model_part[1] - K + integral, rel=1e-9, abs=1e-9), zone


def test_controller1_psi_circle_divides_the_bounds(sprinta, parts, centre_q):
    family, specs = parts
    gains = load_gains(sprinta)
    ctl = with_gains(build_controller(sprinta, "controller1", specs, family, gains, model="simplified"))
    no_k1 = with_gains(
        build_controller(sprinta, "controller1", specs, family, gains, model="simplified"),
        k1=[0.0] + UNIT_GAINS["k1"][1:],
    )
    P = dict(zip(ctl.parameter_names, ctl.parameters))
    cpr = sprinta.counts_per_unit[0]  # one resolution for every SPRINTA motor
    th = 3 * P["gamma[0]"]

    def k_term(q):
        """Motor 1's torque from its K1 bound alone: the same step with k1[0] = 0 subtracted (the model,
        K2 and integral parts are the same in both)."""
        qm = q + np.array([th, 0.0, 0.0])
        args = (qm, np.zeros(3), q, np.zeros(3), np.zeros(3), np.zeros(3))
        return ctl.evaluate(*args)[0][0] - no_k1.evaluate(*args)[0][0]

    inside = k_term(centre_q)
    # move 1.5 radii away along the shoulder differential coordinate (the waist turns with it)
    outside = k_term(centre_q + np.array([0.0, 1.5 * P["psi_radius"] / cpr, 0.0]))
    # zone 3 on motor 1: K = k1 |th~| inside Psi, divided by the divisor outside it
    assert abs(inside) == pytest.approx(P["k1[0]"] * th, rel=1e-9)
    assert abs(outside) == pytest.approx(P["k1[0]"] * th / P["psi_k1_divisor[0]"], rel=1e-9)
    assert P["psi_k1_divisor[0]"] != 1.0  # or the two places would not be told apart


def test_controller2_transitions_are_gradual(sprinta, parts, centre_q):
    """Across the Gamma limit Controller 1 jumps; Controller 2 moves in steps no larger than the band allows."""
    family, specs = parts
    c1 = with_gains(build_controller(sprinta, "controller1", specs, family, load_gains(sprinta)))
    c2 = with_gains(build_controller(sprinta, "controller2", specs, family, load_gains(sprinta)))
    P = dict(zip(c2.parameter_names, c2.parameters))
    g = P["gamma[1]"]
    ths = np.linspace(0.5 * g, 1.5 * g, 201)

    def k_over_th(ctl):
        out = []
        for th in ths:
            qm = centre_q + np.array([0.0, th, 0.0])
            qdm = np.array([0.0, 0.0, 0.0])
            tau, _ = ctl.evaluate(qm, qdm, centre_q, np.zeros(3), np.zeros(3), np.zeros(3))
            out.append(tau[1])
        return np.array(out)

    j1 = np.max(np.abs(np.diff(k_over_th(c1))))
    j2 = np.max(np.abs(np.diff(k_over_th(c2))))
    assert j1 > 10 * j2  # the switched controller has a jump, the gradual one a ramp
    # Controller 2 equals Controller 1 well inside each zone
    for th in (0.2 * g, 3 * g):
        qm = centre_q + np.array([0.0, th, 0.0])
        t1, _ = c1.evaluate(qm, np.zeros(3), centre_q, np.zeros(3), np.zeros(3), np.zeros(3))
        t2, _ = c2.evaluate(qm, np.zeros(3), centre_q, np.zeros(3), np.zeros(3), np.zeros(3))
        np.testing.assert_allclose(t2, t1, rtol=1e-12, atol=1e-12)


def test_integrator_anti_windup(sprinta, parts):
    family, specs = parts
    ctl = build_controller(sprinta, "pid", specs, family, load_gains(sprinta))
    P = dict(zip(ctl.parameter_names, ctl.parameters))
    z = np.zeros(3)
    q = np.array([0.0, 1.0, -1.0])
    for _ in range(10_000):
        _, z = ctl.evaluate(q, np.zeros(3), q + 0.1, np.zeros(3), np.zeros(3), z)
    assert np.all(
        np.abs(np.array([P[f"ki[{i}]"] for i in range(3)]) * z)
        <= np.array([P[f"windup[{i}]"] for i in range(3)]) + 1e-9
    )
