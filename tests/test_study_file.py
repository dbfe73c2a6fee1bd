"""The study file's trajectory options and time-scaling comparison: parsed into typed data, every bad
value a one-line error naming the field."""

import pytest

from modelgen.analysis.accuracy import pareto_front
from modelgen.description import TrajectoryOptions, load_robot, load_study, parse_study
from modelgen.errors import DescriptionError


def test_sprinta_study_defaults_are_the_literal_reading():
    plan = load_study(load_robot("sprinta"))
    assert plan.trajectory == TrajectoryOptions("constant_speed", 20.0, False, 0.05, 1.0)
    assert plan.scaling_comparison is not None
    assert plan.scaling_comparison.controller == "pid"
    assert plan.scaling_comparison.scalings == ("constant_speed", "trapezoidal", "quintic")


@pytest.mark.parametrize(
    "text, field",
    [
        ('[trajectory]\ntime_scaling = "linear"', "trajectory.time_scaling"),
        ("[trajectory]\nacceleration = -1.0", "trajectory.acceleration"),
        ("[trajectory]\nacceleration = true", "trajectory.acceleration"),
        ('[trajectory]\nblend_corners = "yes"', "trajectory.blend_corners"),
        ("[trajectory]\nblend_time = 5.0", "trajectory.blend_time"),
        ("[trajectory]\nhold = nan", "trajectory.hold"),
        ("[trajectory]\nspeed = 1.0", "trajectory.speed"),
        ("trajectory = 3", "trajectory"),
        ('[time_scaling_comparison]\ncontroller = "pid"\nscalings = ["cubic"]', "time_scaling_comparison.scalings"),
        ("[time_scaling_comparison]\ncontroller = 3", "time_scaling_comparison.controller"),
        ('[time_scaling_comparison]\ncontroller = "pid"\nmodel = "exact"', "time_scaling_comparison.model"),
    ],
)
def test_bad_trajectory_options_name_the_field(text, field):
    with pytest.raises(DescriptionError) as info:
        parse_study('tests = ["straight_line"]\n' + text, "my.study.toml")
    message = str(info.value)
    assert "my.study.toml" in message and field in message and "\n" not in message


def test_pareto_front():
    points = [(100, 5.0), (50, 10.0), (200, 1.0), (150, 6.0), (50, 12.0), (300, 1.0)]
    assert pareto_front(points) == [1, 0, 2]  # (150, 6) and (50, 12) are beaten; (300, 1) ties worse


def test_sensitivity_scales_the_psi_circles_together():
    from modelgen.analysis.sensitivity import PARAMETERS
    from modelgen.analysis.tuning import scaled_fields as _scaled

    table = {"psi_radius": 60000.0, "psi_inner": 48000.0, "psi_outer": 72000.0, "delta": [0.05, 0.05, 0.05]}
    out = _scaled(table, PARAMETERS["psi_radius"], 2.0)
    assert (out["psi_radius"], out["psi_inner"], out["psi_outer"]) == (120000.0, 96000.0, 144000.0)
    assert out["delta"] == table["delta"]
    assert _scaled(table, PARAMETERS["delta"], 0.5)["delta"] == [0.025, 0.025, 0.025]
