"""The C closed loop (generated plant + generated controller) against the Python reference loop."""

from __future__ import annotations

import numpy as np
import pytest
from codegen_support import GENERATED

from modelgen.analysis.study import Study
from modelgen.control import build_controller
from modelgen.description import load_gains
from modelgen.sim.closed_loop import CClosedLoop
from modelgen.sim.simulation import SimulationConfig, simulate
from modelgen.sim.trajectory import make_trajectory

IDEAL = SimulationConfig(quantise_encoder=False, quantise_command=False)


@pytest.fixture(scope="module")
def sprinta_loop(sprinta, tmp_path_factory):
    st = Study(sprinta)
    return st, tmp_path_factory.mktemp("cl")


def _pair(robot, st, build, controller, model, trajectory, config):
    ctl = build_controller(robot, controller, st.specs, st.family, load_gains(robot), model=model)
    loop = CClosedLoop(robot, GENERATED / robot.name, [ctl], build)
    traj = make_trajectory(robot, trajectory)
    return loop.simulate(ctl, traj, config), simulate(robot, st.specs, ctl, traj, config)


@pytest.mark.parametrize(
    "controller,model,trajectory", [("computed_torque", "full", "circle"), ("pid", "simplified", "straight_line")]
)
def test_continuous_controller_same_motion_to_1e9_rad(sprinta, sprinta_loop, controller, model, trajectory):
    st, build = sprinta_loop
    c, p = _pair(sprinta, st, build, controller, model, trajectory, IDEAL)
    assert c.q.shape == p.q.shape
    assert np.max(np.abs(c.q - p.q)) < 1e-9
    assert np.max(np.abs(c.tau - p.tau)) < 1e-6


@pytest.mark.parametrize(
    "controller,model,trajectory",
    [
        ("controller2", "simplified", "goalpost"),
        ("controller1", "full", "straight_line"),
        ("vsc_fixed", "simplified", "circle"),
    ],
)
def test_quantised_switching_controller_same_metrics_within_1_percent(
    sprinta, sprinta_loop, controller, model, trajectory
):
    st, build = sprinta_loop
    c, p = _pair(sprinta, st, build, controller, model, trajectory, SimulationConfig())
    for key in ("abs_error_max_counts", "abs_error_integral_counts_s", "peak_torque_Nm", "chattering_Nm_per_s"):
        np.testing.assert_allclose(c.metrics[key], p.metrics[key], rtol=0.01, err_msg=key)
    assert c.metrics["cartesian_deviation_max_mm"] == pytest.approx(p.metrics["cartesian_deviation_max_mm"], rel=0.01)


def test_c_loop_setting_changes_only_the_c_side(sprinta, sprinta_loop):
    """Guards the agreement tests: a different estimator in the C loop alone gives another motion."""
    st, build = sprinta_loop
    ctl = build_controller(sprinta, "pid", st.specs, st.family, load_gains(sprinta))
    traj = make_trajectory(sprinta, "circle")
    c = CClosedLoop(sprinta, GENERATED / "sprinta", [ctl], build).simulate(
        ctl, traj, SimulationConfig(velocity_filter=0.5)
    )
    p = simulate(sprinta, st.specs, ctl, traj, SimulationConfig())
    assert np.max(np.abs(c.q - p.q)) > 1e-4
