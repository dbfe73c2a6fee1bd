"""Gravity in the simplified family (eq. 96 has none) and where a law needs it (eq. 34)."""

import numpy as np
import pytest

from modelgen.control import build_controller
from modelgen.model.reference import ReferenceModel
from modelgen.model.sampling import random_motor_states
from modelgen.sim.simulation import SimulationConfig, simulate
from modelgen.sim.trajectory import Trajectory


def test_gravity_members_add_their_gravity_to_eq96(sprinta, sprinta_model, sprinta_study):
    family = sprinta_study.family
    ref = ReferenceModel(sprinta_model)
    q, qd, qdd = random_motor_states(sprinta, 50, seed=4)
    base = family["eq96"].inverse_dynamics(q, qd, qdd)
    np.testing.assert_allclose(family["eq96_gravity"].inverse_dynamics(q, qd, qdd), base + ref.gravity(q), atol=1e-12)
    fit = family["eq96_gravity_fit"]
    np.testing.assert_allclose(fit.inverse_dynamics(q, qd, qdd), base + fit.gravity_fit.torque(q), atol=1e-12)
    np.testing.assert_allclose(family["gravity_fit"].inverse_dynamics(q, qd, qdd), fit.gravity_fit.torque(q))


def test_sprinta_gravity_fit_on_held_out_states(sprinta, sprinta_model, sprinta_study):
    family = sprinta_study.family
    """Fitted on the description's sample, judged on other random states (a different seed)."""
    ref = ReferenceModel(sprinta_model)
    q, _, _ = random_motor_states(sprinta, 3000, seed=1234)
    err = family["gravity_fit"].gravity_torque(q) - ref.gravity(q)
    rms_pct = 100 * np.sqrt(np.mean(err**2, axis=0)) / sprinta.torque_limits
    assert np.all(rms_pct < 0.5), rms_pct  # measured 0.25 / 0.25 / 0.11 % of the limits
    # the waist is vertical: no term depends on its input alone
    assert all(0 not in t[1:] for t in family["gravity_fit"].gravity_fit.terms)


def test_planar2_gravity_fit_is_the_closed_form(planar2):
    """Eq. 153: G1 = (m1 lc1 + m2 l1) g cos q1 + m2 lc2 g cos(q1 + q2), G2 = m2 lc2 g cos(q1 + q2)."""
    from modelgen.model.bundle import DerivedModel

    fam = DerivedModel(planar2).family
    q = np.random.default_rng(3).uniform(-3, 3, size=(200, 2))
    g, m1, m2, l1, lc1, lc2 = 9.81, 20.0, 10.0, 1.0, 0.5, 0.5
    c1, c12 = np.cos(q[:, 0]), np.cos(q[:, 0] + q[:, 1])
    expected = np.stack([(m1 * lc1 + m2 * l1) * g * c1 + m2 * lc2 * g * c12, m2 * lc2 * g * c12], axis=1)
    np.testing.assert_allclose(fam["gravity_fit"].gravity_torque(q), expected, atol=1e-9)
    assert len(fam["gravity_fit"].gravity_fit.terms) == 3  # cos q1, cos q1 cos q2, sin q1 sin q2


def _hold(robot, pose, seconds):
    t = np.round(np.arange(0.0, seconds + 2.5e-4, 5e-4), 12)
    q = np.tile(pose, (len(t), 1))
    zeros = np.zeros_like(q)
    return Trajectory("hold", robot.name, t, q, zeros, zeros, np.zeros((len(t), 3)), None, 0.0, "hold a pose")


@pytest.mark.parametrize("model", ["simplified", "full"])
def test_pd_gravity_holds_the_arm_against_gravity(sprinta, sprinta_study, model):
    """Eq. 34 with the simplified model now has a G^: at a pose where gravity loads the shoulder and
    elbow, its steady-state error is at least ten times smaller than plain PD's with the same kp, kd."""
    from modelgen.description import Gains

    pose = sprinta_study.trajectory("straight_line").q[0]
    traj = _hold(sprinta, pose, 1.0)
    gains = sprinta_study.default_gains
    pd = gains.with_table("pid", {**gains.table("pid"), "ki": [0.0] * 3})
    assert isinstance(pd, Gains)
    cfg = SimulationConfig()
    runs = {}
    for name, g in (("pd_gravity", gains), ("pid", pd)):
        ctl = build_controller(sprinta, name, sprinta_study.specs, sprinta_study.family, g, model=model)
        res = simulate(sprinta, sprinta_study.specs, ctl, traj, cfg, sprinta_study.chain)
        last = res.t >= 0.8
        runs[name] = np.max(np.abs(res.q[last] - pose), axis=0) * sprinta.counts_per_unit
    ref = ReferenceModel(sprinta_study.model)
    loaded = np.abs(ref.gravity(pose)) > 0.1  # N m: the shoulder and elbow motors
    assert loaded.sum() >= 2
    assert np.all(runs["pd_gravity"][loaded] * 10 <= runs["pid"][loaded]), runs
