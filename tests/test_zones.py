"""The zone logic of Controllers 1 and 2 (eq. 98, figures 33-37 and 57-58) on hand-made states, and
the zones the SPRINTA's tests visit with the defaults."""

import math

import numpy as np
import pytest

from modelgen.analysis.study import RunRequest
from modelgen.control import build_controller
from modelgen.errors import DescriptionError


def _controller(study, name, **changes):
    gains = study.default_gains
    table = {**gains.table(name), **changes}
    return build_controller(study.robot, name, study.specs, study.family, gains.with_table(name, table))


def _state(robot, ctl, th, thd, psi_offset):
    """Motor angles whose Psi coordinates sit ``psi_offset`` counts (along the first axis) from the
    controller's centre, and a demand giving the tracking error theta~ = q - q_d = th, theta~' = thd."""
    cpr = robot.counts_per_unit[0]  # one resolution for every motor here
    a, b = ctl.zone_options.centre
    q = np.array([0.0, (a + psi_offset) / cpr, b / cpr])
    qd = np.zeros(3)
    return q, qd, q - th, qd - thd


def _gains_at(ctl, robot, th, thd, psi_offset=0.0):
    zone, region, k1, k2 = ctl.zone_map(*_state(robot, ctl, th, thd, psi_offset), ctl.parameters)
    return np.array(zone).ravel(), float(region), np.array(k1).ravel(), np.array(k2).ravel()


@pytest.mark.parametrize("measure", ["sliding_variable", "phase_plane_distance"])
def test_controller1_gains_follow_the_zone_rule(sprinta, sprinta_study, measure):
    ctl = _controller(sprinta_study, "controller1", zone_measure=measure)
    P = {
        k: np.array(v)
        for k, v in sprinta_study.default_gains.table("controller1").items()
        if isinstance(v, list) and all(isinstance(x, (int, float)) for x in v)
    }
    lam, gamma, delta = P["lam"], P["gamma"], P["delta"]
    k1, k2 = P["k1"], P["k2"]
    scale = np.sqrt(1 + lam**2) if measure == "phase_plane_distance" else np.ones(3)

    def error(th, S):  # theta~ and the theta~' that gives the sliding variable S = theta~' + lam theta~
        return th, S - lam * th

    # zone 3: |theta~| > Gamma -> K1 at its maximum, K2 reduced by the zone-3 factor
    zone, region, K1, K2 = _gains_at(ctl, sprinta, *error(2 * gamma, 0.0))
    assert zone.tolist() == [3, 3, 3] and region == 0
    np.testing.assert_allclose(K1, k1)
    np.testing.assert_allclose(K2, k2 * P["k2_zone3"])
    # zone 2: |theta~| < Gamma and the measure of S > Delta -> K1 slightly reduced, K2 at its maximum
    zone, _, K1, K2 = _gains_at(ctl, sprinta, *error(0.5 * gamma, 2 * delta * scale))
    assert zone.tolist() == [2, 2, 2]
    np.testing.assert_allclose(K1, k1 * P["k1_zone2"])
    np.testing.assert_allclose(K2, k2)
    # zone 1: both small -> K1 further reduced, K2 zero
    zone, _, K1, K2 = _gains_at(ctl, sprinta, *error(0.5 * gamma, 0.5 * delta * scale))
    assert zone.tolist() == [1, 1, 1]
    np.testing.assert_allclose(K1, k1 * P["k1_zone1"])
    np.testing.assert_allclose(K2, 0.0, atol=0)
    # outside Psi: every coefficient divided by its joint's amount
    R = sprinta_study.default_gains.table("controller1")["psi_radius"]
    zone, region, K1, K2 = _gains_at(ctl, sprinta, *error(2 * gamma, 0.0), psi_offset=1.2 * R)
    assert zone.tolist() == [3, 3, 3] and region == 2
    np.testing.assert_allclose(K1, k1 / P["psi_k1_divisor"])
    np.testing.assert_allclose(K2, k2 * P["k2_zone3"] / P["psi_k2_divisor"])


def test_the_two_zone_measures_differ_where_the_thesis_and_figure_33_differ(sprinta, sprinta_study):
    """|S| = 2 Delta: zone 2 by the thesis's |S_i| > Delta_i, zone 1 by the phase-plane distance
    (|S| / sqrt(1 + lambda^2) = 2 Delta / 77)."""
    gamma, delta = 0.002, 0.05
    by_s = _controller(sprinta_study, "controller1", zone_measure="sliding_variable")
    by_d = _controller(sprinta_study, "controller1", zone_measure="phase_plane_distance")
    lam = np.array(sprinta_study.default_gains.table("controller1")["lam"])
    th = 0.5 * gamma
    thd = 2 * delta - lam * th
    assert _gains_at(by_s, sprinta, th, thd)[0].tolist() == [2, 2, 2]
    assert _gains_at(by_d, sprinta, th, thd)[0].tolist() == [1, 1, 1]


def test_controller2_transitions_are_gradual(sprinta, sprinta_study):
    ctl = _controller(sprinta_study, "controller2")
    t = sprinta_study.default_gains.table("controller2")
    k1, k2, gamma, lam = (np.array(t[k]) for k in ("k1", "k2", "gamma", "lam"))
    # far inside zone 3 and inside Circle 1: Controller 1's values
    _, region, K1, K2 = _gains_at(ctl, sprinta, 3 * gamma, -lam * 3 * gamma)
    assert region == 0
    np.testing.assert_allclose(K1, k1)
    np.testing.assert_allclose(K2, k2 * np.array(t["k2_zone3"]))
    # exactly on Gamma (zone 2 side has |S| = 0 -> zone 1 values): halfway between zone 1 and zone 3
    _, _, K1, K2 = _gains_at(ctl, sprinta, gamma, -lam * gamma)
    np.testing.assert_allclose(K1, k1 * 0.5 * (1 + np.array(t["k1_zone1"])))
    np.testing.assert_allclose(K2, k2 * 0.5 * np.array(t["k2_zone3"]))
    # halfway between Circle 1 and Circle 2: the divisors act by half
    mid = 0.5 * (t["psi_inner"] + t["psi_outer"])
    _, region, K1, _ = _gains_at(ctl, sprinta, 3 * gamma, -lam * 3 * gamma, psi_offset=mid)
    assert region == 1
    np.testing.assert_allclose(K1, k1 / (1 + 0.5 * (np.array(t["psi_k1_divisor"]) - 1)))


def test_psi_placements(sprinta, sprinta_study):
    """drive_mid_travel: the gimbal inputs at 90 and -90 deg (input offsets 2 and 8 deg); literal:
    figure 35's (40 000; -100 000) counts."""
    mid = _controller(sprinta_study, "controller1")
    lit = _controller(sprinta_study, "controller1", psi_placement="literal")
    cpr = sprinta.counts_per_unit[0]  # one resolution for every SPRINTA motor
    np.testing.assert_allclose(mid.zone_options.centre, [math.radians(88) * cpr, math.radians(-98) * cpr])
    assert lit.zone_options.centre == (40000.0, -100000.0)
    p = dict(zip(mid.parameter_names, mid.parameters))
    assert (p["psi_centre_a"], p["psi_centre_b"]) == pytest.approx(mid.zone_options.centre)


def test_bad_zone_options_name_the_field(sprinta_study):
    with pytest.raises(DescriptionError, match=r"controller1\.zone_measure.*sliding_variable, phase_plane_distance"):
        _controller(sprinta_study, "controller1", zone_measure="distance")
    with pytest.raises(DescriptionError, match=r"controller2\.psi_placement"):
        _controller(sprinta_study, "controller2", psi_placement="centre")
    with pytest.raises(DescriptionError, match=r"drive_mid_travel needs each psi coordinate"):
        _controller(sprinta_study, "controller1", psi_coordinates=[{"q2": 1}, {"q3": 1, "q1": -1}])


@pytest.mark.parametrize("test", ["straight_line", "goalpost", "circle"])
@pytest.mark.parametrize("controller", ["controller1", "controller2"])
def test_defaults_visit_every_zone_and_both_sides_of_psi(sprinta_study, test, controller):
    """With the data file's defaults every test puts every motor in zones 1, 2 and 3 and the end
    point inside and outside Psi (simplified feedforward, as the thesis ran them)."""
    occ = sprinta_study.run(RunRequest(controller, test, "simplified")).metrics["zone_occupancy"]
    assert occ["zone_measure"] == "sliding_variable" and occ["psi_placement"] == "drive_mid_travel"
    for motor in occ["zone_pct"]:
        assert all(share > 0 for share in motor), occ["zone_pct"]
        assert sum(motor) == pytest.approx(100, abs=0.2)
    assert 0 < occ["inside_psi_pct"] < 100, occ


@pytest.mark.parametrize("controller", ["controller1", "controller2"])
def test_eq97_adds_no_gravity_unless_the_table_asks(sprinta, sprinta_study, controller):
    """Issue 23: eq. 97 has no G^. By default (model_gravity = "as_printed") the full-model zone law's
    torque is the same with and without the model's gravity; "full_model" adds exactly G(q) (the
    generated gravity function, an independent evaluation) at random states, before saturation."""
    rng = np.random.default_rng(3)
    build = lambda gravity: build_controller(  # noqa: E731
        sprinta,
        controller,
        sprinta_study.specs,
        sprinta_study.family,
        sprinta_study.default_gains.with_table(
            controller, {**sprinta_study.default_gains.table(controller), "model_gravity": gravity}
        ),
        model="full",
    )
    default = build_controller(
        sprinta, controller, sprinta_study.specs, sprinta_study.family, sprinta_study.default_gains, model="full"
    )
    printed, with_g = build("as_printed"), build("full_model")
    G = next(s for s in sprinta_study.specs if s.name == "gravity").function
    for _ in range(20):
        q, qd, q_d, qd_d, qdd_d = (rng.uniform(-0.5, 0.5, 3) for _ in range(5))
        z = rng.uniform(-1e-3, 1e-3, 3)
        raw = [
            np.array(c.step(q, qd, q_d, qd_d, qdd_d, z, c.parameters)[2]).ravel() for c in (default, printed, with_g)
        ]
        np.testing.assert_array_equal(raw[0], raw[1])
        np.testing.assert_allclose(raw[2] - raw[1], np.array(G(q)).ravel(), rtol=1e-9, atol=1e-9)
    with pytest.raises(DescriptionError, match=rf"{controller}\.model_gravity.*as_printed, full_model"):
        build("exact")


def test_a_study_steps_each_tables_own_c_package(sprinta):
    """The C engine keeps one generated package per law's step function: a table whose options
    change the step (here the zone measure) gets its own, so a study that ran the defaults first
    runs the other table's code on it, as a study that never saw the defaults does (it once reused
    the first package it made for the law: other code, on a parameter struct that may differ in size)."""
    from modelgen.analysis.study import Study
    from modelgen.sim.engines import Engine

    shared, fresh = Study(sprinta, engine=Engine.C), Study(sprinta, engine=Engine.C)
    gains = shared.default_gains
    other = gains.with_table("controller1", {**gains.table("controller1"), "zone_measure": "phase_plane_distance"})
    request = RunRequest("controller1", "straight_line", "simplified")
    default = shared.run(request).metrics
    on_shared = shared.run(RunRequest("controller1", "straight_line", "simplified", gains=other)).metrics
    alone = fresh.run(RunRequest("controller1", "straight_line", "simplified", gains=other)).metrics
    assert on_shared == alone
    assert on_shared["zone_occupancy"]["zone_measure"] == "phase_plane_distance"
    assert default["zone_occupancy"] != on_shared["zone_occupancy"]  # the tables' code differs in effect
