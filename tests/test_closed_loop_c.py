"""One sample loop, three engines: the Python loop with the CasADi step, the Python loop with the
generated C step, and the whole loop in C (templates/c/sample_loop.c.j2) on the same plant."""

from __future__ import annotations

import numpy as np
import pytest

from modelgen.analysis.c_engine import CStep, load_package, step_package
from modelgen.analysis.study import Study
from modelgen.sim.profile_loop import loop_library, run_profile_loop
from modelgen.sim.simulation import SimulationConfig, simulate
from modelgen.sim.trajectory import make_trajectory

IDEAL = SimulationConfig(quantise_encoder=False, quantise_command=False)


@pytest.fixture(scope="module")
def sprinta_loop(sprinta):
    return Study(sprinta)


@pytest.fixture(scope="module")
def planar2_loop(planar2):
    return Study(planar2)


def _c_loop(st, ctl, traj, config, plant):
    run = loop_library(step_package(st, ctl), st.robot.name, ctl, plant)
    return run_profile_loop(run, st.robot, ctl, traj, config, plant, None, 0, st.chain)


def _engines(st, controller, model, trajectory, config, profile=None):
    """(Python loop with the CasADi step, Python loop with the generated C step, the loop in C)."""
    ctl = st.controller(controller, model)
    traj = make_trajectory(st.robot, trajectory)
    plant = st.plant(profile, config.plant_dt)
    python = simulate(st.robot, st.specs, ctl, traj, config, st.chain, plant)
    stepper = CStep(load_package(step_package(st, ctl)), st.robot.name, ctl)
    python_c = simulate(st.robot, st.specs, ctl, traj, config, st.chain, plant, stepper=stepper)
    return python, python_c, _c_loop(st, ctl, traj, config, plant)


def _identical(a, b):
    for field in ("t", "q", "qd", "q_measured", "qd_measured", "tau"):
        assert np.array_equal(getattr(a, field), getattr(b, field)), field
    # the same numbers; the provenance names each run's own engine
    strip = lambda m: {k: v for k, v in m.items() if k != "provenance"}  # noqa: E731
    assert strip(a.metrics) == strip(b.metrics)


@pytest.mark.parametrize(
    "controller,model,trajectory",
    [
        ("pid", "simplified", "straight_line"),
        ("controller2", "simplified", "goalpost"),
        ("computed_torque", "full", "circle"),
    ],
)
def test_the_loop_in_c_is_the_python_loop_bit_for_bit(sprinta_loop, controller, model, trajectory):
    """Same step (the generated double C), same plant step: every sample and metric equal, with
    encoder and command quantisation (the rounding, the order of operations and the velocity
    estimate are the loop's specification, not each engine's)."""
    _, python_c, c = _engines(sprinta_loop, controller, model, trajectory, SimulationConfig())
    _identical(python_c, c)


def test_the_loop_in_c_is_the_python_loop_bit_for_bit_on_planar2_and_a_plant_profile(planar2_loop, sprinta_loop):
    _, python_c, c = _engines(planar2_loop, "vsc_indexed", "simplified", "chapter5", SimulationConfig())
    _identical(python_c, c)
    profile = sprinta_loop.plant_file.profile(None)  # the study's (calibrated) profile: friction, delay, noise
    assert not profile.is_ideal
    _, python_c, c = _engines(sprinta_loop, "pid", "simplified", "straight_line", SimulationConfig(), profile)
    _identical(python_c, c)


@pytest.mark.parametrize(
    "controller,model,trajectory", [("computed_torque", "full", "circle"), ("pid", "simplified", "straight_line")]
)
def test_continuous_controller_same_motion_to_1e9_rad(sprinta_loop, controller, model, trajectory):
    """The CasADi step against the generated step (which shares reciprocals where CasADi divides)."""
    python, _, c = _engines(sprinta_loop, controller, model, trajectory, IDEAL)
    assert c.q.shape == python.q.shape
    assert np.max(np.abs(c.q - python.q)) < 1e-9
    assert np.max(np.abs(c.tau - python.tau)) < 1e-6


@pytest.mark.parametrize(
    "controller,model,trajectory",
    [
        ("controller2", "simplified", "goalpost"),
        ("controller1", "full", "straight_line"),
        ("vsc_fixed", "simplified", "circle"),
    ],
)
def test_quantised_switching_controller_same_metrics_within_1_percent(sprinta_loop, controller, model, trajectory):
    python, _, c = _engines(sprinta_loop, controller, model, trajectory, SimulationConfig())
    for key in ("abs_error_max_counts", "abs_error_integral_counts_s", "peak_torque_Nm", "chattering_Nm_per_s"):
        np.testing.assert_allclose(c.metrics[key], python.metrics[key], rtol=0.01, err_msg=key)
    assert c.metrics["cartesian_deviation_max_mm"] == pytest.approx(python.metrics["cartesian_deviation_max_mm"],
                                                                    rel=0.01)  # fmt: skip


def test_c_loop_setting_changes_only_the_c_side(sprinta_loop):
    """Guards the agreement tests: a different estimator in the C loop alone gives another motion."""
    st = sprinta_loop
    ctl = st.controller("pid")
    traj = make_trajectory(st.robot, "circle")
    plant = st.plant(None)
    c = _c_loop(st, ctl, traj, SimulationConfig(velocity_filter=0.5), plant)
    stepper = CStep(load_package(step_package(st, ctl)), st.robot.name, ctl)
    p = simulate(st.robot, st.specs, ctl, traj, SimulationConfig(), st.chain, plant, stepper=stepper)
    assert np.max(np.abs(c.q - p.q)) > 1e-4
