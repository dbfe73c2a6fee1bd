"""A description for the model alone: joints, frames and bodies. Motors default to direct drives of
their joints (placeholder limits, reported), a joint without a transmission is driven directly,
the end point defaults to the last frame's origin, and without [simplified] or the drive interface
there are no simplified models and no controllers; the model is the same as the full description's."""

from __future__ import annotations

import json
import subprocess
import tomllib
from importlib import resources

import numpy as np
import pytest
import tomli_w
from cli_support import run_modelgen

from modelgen.description import parse_robot
from modelgen.errors import DescriptionError
from modelgen.model.lagrange import derive
from modelgen.model.reference import ReferenceModel


def planar2_dict() -> dict:
    return tomllib.loads((resources.files("modelgen.description") / "robots" / "planar2.toml").read_text())


def model_only(d: dict) -> dict:
    """planar2 with everything a model does not need taken out."""
    d = dict(d)
    for key in ("motors", "transmissions", "end_point", "simplified"):
        d.pop(key)
    d["robot"] = {"name": "pend", "gravity": d["robot"]["gravity"]}
    return d


def _cli(*args: str, cwd=None) -> subprocess.CompletedProcess:
    return run_modelgen(*args, timeout=600, cwd=cwd)


def test_the_model_only_description_derives_the_full_descriptions_model(planar2):
    d = model_only(planar2_dict())
    d["joints"][1]["torque_limit"] = 500.0
    robot = parse_robot(tomli_w.dumps(d).encode(), "pend.toml")
    assert robot.motor_names == ["theta1_motor", "theta2_motor"]
    assert [t.type for t in robot.data.transmissions] == ["direct", "direct"]
    np.testing.assert_array_equal(robot.torque_limits, [100.0, 500.0])  # placeholder, and the joint's own
    np.testing.assert_array_equal(robot.velocity_limits, [3.0, 3.0])
    assert robot.end_point.frame == "link2" and robot.end_point.position == [0.0, 0.0, 0.0]
    assert any("placeholder limits" in n and "theta1.torque_limit" in n for n in robot.notes)
    assert any("no [simplified]" in n for n in robot.notes)
    full, bare = ReferenceModel(derive(planar2)), ReferenceModel(derive(robot))
    rng = np.random.default_rng(0)
    q, qd, qdd = (rng.uniform(-3, 3, (100, 2)) for _ in range(3))
    np.testing.assert_array_equal(bare.inverse_dynamics(q, qd, qdd), full.inverse_dynamics(q, qd, qdd))
    np.testing.assert_array_equal(bare.mass_matrix(q), full.mass_matrix(q))
    # the end point is the last frame's origin, planar2's is 1 m beyond it
    from modelgen.model.kinematics import KinematicChain

    p_bare = KinematicChain(robot).end_point_position(np.array([0.3, -0.4]))
    p_full = KinematicChain(planar2).end_point_position(np.array([0.3, -0.4]))
    np.testing.assert_allclose(p_full - p_bare, [np.cos(-0.1), 0.0, np.sin(-0.1)], atol=1e-15)


def test_build_of_a_model_only_description_passes_with_notes_and_no_simplified_models(tmp_path):
    (tmp_path / "pend.toml").write_text(tomli_w.dumps(model_only(planar2_dict())))
    proc = _cli("build", "pend.toml", "--out", "out", cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr and "Warning" not in proc.stderr
    assert "note: pend.toml: no [[motors]]" in proc.stderr and "no [end_point]" in proc.stderr
    manifest = json.loads((tmp_path / "out" / "c" / "manifest.json").read_text())
    names = [f["name"] for f in manifest["functions"]]
    assert "pend_inverse_dynamics" in names and not [n for n in names if "simplified" in n]
    header = (tmp_path / "out" / "c" / "pend.h").read_text()
    assert "COUNTS_PER_REV" not in header and "COMMAND_FULL_SCALE" not in header
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert all(c["passed"] is not False for c in summary["checks"]), summary["checks"]


def test_controllers_on_a_model_only_description_fail_before_any_work(tmp_path):
    (tmp_path / "pend.toml").write_text(tomli_w.dumps(model_only(planar2_dict())))
    gains = (resources.files("modelgen.description") / "robots" / "planar2.controllers.toml").read_text()
    (tmp_path / "pend.controllers.toml").write_text(gains)
    proc = _cli("build", "pend.toml", "--out", "out", cwd=tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines()[-1] == (
        "modelgen: error: pend.toml: robot.encoder_counts_per_rev: missing; needed by the controllers and "
        "simulations (errors in counts)"
    )
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "mutate,field,problem",
    [
        (lambda d: d["joints"][0].update(torque_limit=50.0), "joints[0] (theta1).torque_limit", "goes there"),
        (lambda d: d.pop("end_point"), "end_point", None),
    ],
    ids=["joint-limit-beside-motors", "end-point-on-a-chain-with-motors"],
)
def test_defaults_apply_only_where_the_description_is_silent(mutate, field, problem):
    d = planar2_dict()
    mutate(d)
    if problem is None:  # a missing end point alone is filled in: still valid
        assert parse_robot(tomli_w.dumps(d).encode(), "p.toml").end_point.frame == "link2"
        return
    with pytest.raises(DescriptionError) as info:
        parse_robot(tomli_w.dumps(d).encode(), "p.toml")
    assert info.value.field == field and problem in info.value.problem


def test_no_end_point_default_where_the_frames_end_in_several_places():
    d = tomllib.loads((resources.files("modelgen.description") / "robots" / "sprinta.toml").read_text())
    d.pop("end_point")
    with pytest.raises(DescriptionError) as info:
        parse_robot(tomli_w.dumps(d).encode(), "s.toml")
    assert info.value.field == "end_point" and "no single last frame" in info.value.problem


def test_a_model_free_law_needs_no_simplified_section(tmp_path):
    """PID uses no model: a description without [simplified] generates and simulates it; a law with a
    feedforward model on the same description is a one-line error naming the section (issue 22)."""
    from click.testing import CliRunner

    from modelgen.cli import main

    d = planar2_dict()
    d.pop("simplified")
    (tmp_path / "arm.toml").write_text(tomli_w.dumps(d))
    robots = resources.files("modelgen.description") / "robots"
    gains = tomllib.loads((robots / "planar2.controllers.toml").read_text())
    (tmp_path / "arm.controllers.toml").write_text(tomli_w.dumps({"pid": gains["pid"]}))
    arm = str(tmp_path / "arm.toml")
    run = CliRunner().invoke(main, ["simulate", arm, "--controller", "pid", "--trajectory", "joint_sweep"])
    assert run.exit_code == 0, run.output
    assert "abs_error_max_counts" in run.stdout
    gen = CliRunner().invoke(main, ["generate", arm, "--out", str(tmp_path / "pkg")])
    assert gen.exit_code == 0 and (tmp_path / "pkg" / "planar2_controllers.h").is_file(), gen.output
    both = {"pid": gains["pid"], "computed_torque": gains["computed_torque"]}
    (tmp_path / "arm.controllers.toml").write_text(tomli_w.dumps(both))
    bad = CliRunner().invoke(main, ["generate", arm, "--out", str(tmp_path / "pkg2")])
    errors = [line for line in bad.stderr.splitlines() if ": error: " in line]
    assert bad.exit_code == 2 and len(errors) == 1 and "simplified: missing" in errors[0], bad.output
