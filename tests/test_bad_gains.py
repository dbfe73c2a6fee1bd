"""Controller data and command-line values that would give silent wrong results are one-line errors."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from modelgen import api
from modelgen.cli import main
from modelgen.description import Gains, load_gains
from modelgen.errors import DescriptionError


@pytest.fixture(scope="module")
def planar2():
    robot = api.load_robot("planar2")
    return robot, api.derive(robot), load_gains(robot)


@pytest.mark.parametrize(
    "controller,key,value,words",
    [
        ("pid", "kp", [True, 1.0], "valid number (got True)"),
        ("pid", "kp", [float("nan"), 1.0], "finite number"),
        ("pid", "kp", [1.0], "at least 2 items"),  # one per motor
        ("pid", "kp", [-1.0, 1.0], "must be >= 0 (got -1.0)"),
        ("pid", "kp", [1e300, 1.0], "must be <= 1e+30 (got 1e+300)"),  # beyond what the float build holds
        ("pid", "sample_period", "fast", "sample_period"),
        ("pid", "sample_period", 0, "sample_period"),
        ("pid", "sample_period", float("nan"), "sample_period"),
        ("pid", "sample_period", True, "sample_period"),
        ("pid", "doc", 3, "valid string"),
        ("pid", "kpp", [1.0, 1.0], "did you mean 'kp'"),
        ("adaptive", "gamma", float("inf"), "finite number"),
        ("adaptive", "gamma", True, "valid number"),
    ],
)
def test_bad_gain_values_are_one_line_errors(planar2, controller, key, value, words):
    robot, derived, gains = planar2
    table = dict(gains.table(controller), **{key: value})
    bad = Gains("bad.controllers.toml", {**gains.tables, controller: table})
    with pytest.raises(DescriptionError) as info:
        api.controllers(derived, bad)
    msg = str(info.value)
    assert msg.startswith("bad.controllers.toml: ") and f"{controller}.{key}" in msg and words in msg, msg
    assert "\n" not in msg


@pytest.mark.parametrize("scale", ["nan", "inf", "-1", "0"])
def test_model_scale_must_be_a_plausible_factor(scale):
    result = CliRunner().invoke(
        main, ["simulate", "planar2", "--controller", "pid", "--trajectory", "chapter5", "--model-scale", scale]
    )
    assert result.exit_code == 2
    assert result.stderr.strip().splitlines() == [
        f"modelgen: error: --model-scale: must be a finite number in (0, 10] (got {float(scale)})"
    ]


@pytest.mark.parametrize("args,words", [(["--budget", "0"], "--budget"), (["--controller", "lqr"], "lqr")])
def test_tune_arguments_are_one_line_errors(tmp_path, args, words):
    result = CliRunner().invoke(main, ["tune", "planar2", *args, "--out", str(tmp_path / "g.toml")])
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], lines
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "controller,key,value,words",
    [
        ("controller2", "psi_radius", -60000.0, "must be > 0"),
        ("controller2", "psi_inner", 80000.0, "psi_inner (80000.0) must be below psi_outer"),
        ("controller2", "psi_inner", 70000.0, "psi_radius (60000.0) must lie between"),
        ("controller2", "band", [1.5, 0.3, 0.3], "must be <= 1"),
        ("controller2", "band", [0.0, 0.3, 0.3], "must be > 0"),
        ("controller1", "k1_zone2", [1.2, 0.8, 0.8], "must be <= 1"),
        ("controller1", "gamma", [0.0, 0.0, 0.0], "must be > 0"),
        ("controller1", "delta", [0.0, 0.05, 0.05], "must be > 0"),
        ("controller1", "psi_k1_divisor", [0.5, 2.0, 2.0], "must be >= 1"),
        ("adaptive", "gamma", -0.5, "must be >= 0"),
    ],
)
def test_zone_and_adaptation_values_outside_their_meaning_are_one_line_errors(
    sprinta, sprinta_study, controller, key, value, words
):
    """Issue 24: values a zone law or the adaptive law would accept and then compute nonsense with
    (a negative Psi radius, circles out of order, a band above 1, a factor above 1, a zero zone)."""
    from modelgen.control.laws import check_gains

    gains = sprinta_study.default_gains
    bad = Gains("bad.controllers.toml", {**gains.tables, controller: dict(gains.table(controller), **{key: value})})
    with pytest.raises(DescriptionError) as info:
        check_gains(sprinta, bad)
    msg = str(info.value)
    assert msg.startswith("bad.controllers.toml: ") and controller in msg and words in msg, msg
    assert "\n" not in msg


def test_a_law_entry_that_is_not_a_table_is_refused(sprinta, sprinta_study):
    from modelgen.control.laws import check_gains

    bad = Gains("bad.controllers.toml", {**sprinta_study.default_gains.tables, "controller1": [1, 2, 3]})
    with pytest.raises(DescriptionError, match=r"bad.controllers.toml: controller1: must be a table"):
        check_gains(sprinta, bad)
