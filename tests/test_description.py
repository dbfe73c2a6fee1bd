"""Robot description validation: every bad input names the file, the field and the problem."""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from importlib import resources

import pytest
import tomli_w

from modelgen.description import load_robot, parse_robot
from modelgen.errors import DescriptionError


def sprinta_dict():
    return tomllib.loads((resources.files("modelgen.description") / "robots" / "sprinta.toml").read_text())


def body(d, name):
    return next(b for b in d["bodies"] if b["name"] == name)


def trans(d, joint):
    return next(t for t in d["transmissions"] if t["joint"] == joint)


def joint(d, name):
    return next(j for j in d["joints"] if j["name"] == name)


def _set(path, value):
    def mutate(d):
        node = d
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value

    return mutate


# (case id, mutation of the SPRINTA description, expected field text, expected problem text)
CASES = [
    ("missing-field", lambda d: body(d, "humerus").pop("mass"), "bodies[1] (humerus).mass", "missing required field"),
    ("unknown-field", lambda d: body(d, "torso").update(colour="red"), "bodies[2] (torso).colour", "unknown field"),
    ("unknown-top-level", lambda d: d.update(extras={"a": 1}), "extras", "unknown field"),
    ("wrong-type-mass", lambda d: body(d, "torso").update(mass="heavy"), "bodies[2] (torso).mass", "valid number"),
    (
        "wrong-type-range",
        lambda d: joint(d, "shoulder").update(range_deg="0..90"),
        "joints[1] (shoulder).range_deg",
        "valid list",
    ),
    (
        "mm-instead-of-m",
        lambda d: d["frames"][2].update(translation=[400.0, 0.0, 0.0]),
        "frames[2] (forearm).translation",
        "millimetres",
    ),
    ("cog-in-mm", lambda d: body(d, "humerus").update(cog=[120.0, 0.0, 0.0]), "bodies[1] (humerus).cog", "millimetres"),
    ("negative-gravity", _set(["robot", "gravity"], -9.81), "robot.gravity", "[0, 100]"),
    ("gravity-of-two", _set(["robot", "gravity"], [0.0, -9.81]), "robot.gravity", "[gx, gy, gz]"),
    ("gravity-too-large", _set(["robot", "gravity"], [0.0, 300.0, 0.0]), "robot.gravity", "at most 100"),
    ("gravity-not-finite", _set(["robot", "gravity"], [0.0, float("nan"), 0.0]), "robot.gravity", "finite"),
    ("zero-mass", lambda d: body(d, "forearm").update(mass=0.0), "bodies[0] (forearm).mass", "must be positive"),
    ("negative-mass", lambda d: body(d, "forearm").update(mass=-1.0), "bodies[0] (forearm).mass", "must be positive"),
    (
        "inertia-not-symmetric",
        lambda d: body(d, "humerus").update(inertia=[[0.23, -0.061, 0.0], [0.061, 0.7, 0.0], [0.0, 0.0, 0.66]]),
        "bodies[1] (humerus).inertia",
        "not symmetric",
    ),
    (
        "inertia-not-pd",
        lambda d: body(d, "torso").update(inertia=[[0.306, 0.0, 0.0], [0.0, -0.1835, 0.0], [0.0, 0.0, 0.21]]),
        "bodies[2] (torso).inertia",
        "not positive definite",
    ),
    (
        "inertia-triangle",
        lambda d: body(d, "forearm").update(inertia=[[0.0007, 0.0, 0.0], [0.0, 0.0074, 0.0], [0.0, 0.0, 0.0200]]),
        "bodies[0] (forearm).inertia",
        "triangle inequality",
    ),
    (
        "inertia-not-3x3",
        lambda d: body(d, "forearm").update(inertia=[[0.1, 0.0], [0.0, 0.1]]),
        "bodies[0] (forearm).inertia",
        "3x3",
    ),
    (
        "cog-not-finite",
        lambda d: body(d, "humerus").update(cog=[float("nan"), 0.0, 0.0]),
        "bodies[1] (humerus).cog",
        "finite",
    ),
    (
        "length-not-finite",
        lambda d: d["frames"][2].update(translation=[float("inf"), 0.0, 0.0]),
        "frames[2] (forearm).translation",
        "finite",
    ),
    (
        "end-point-not-finite",
        lambda d: d["end_point"].update(position=[float("nan"), 0.0, 0.0]),
        "end_point.position",
        "finite",
    ),
    (
        "unknown-transmission",
        lambda d: trans(d, "shoulder").update(type="harmonic_drive"),
        "transmissions[1] (shoulder).type",
        "unknown transmission type 'harmonic_drive'",
    ),
    (
        "output-range-vs-joint-range",
        lambda d: trans(d, "shoulder").update(gradient_deg=40.0),
        "transmissions[1] (shoulder)",
        "does not cover the joint range",
    ),
    (
        "joint-range-beyond-law",
        lambda d: joint(d, "elbow").update(range_deg=[-130.0, -10.0]),
        "transmissions[2] (elbow)",
        "does not cover the joint range",
    ),
    (
        "empty-range",
        lambda d: joint(d, "shoulder").update(range_deg=[30.0, 30.0]),
        "joints[1] (shoulder).range_deg",
        "empty or inverted",
    ),
    (
        "inverted-range",
        lambda d: joint(d, "elbow").update(range_deg=[-10.0, -120.0]),
        "joints[2] (elbow).range_deg",
        "empty or inverted",
    ),
    (
        "zero-torque-limit",
        lambda d: d["motors"][2].update(torque_limit=0.0),
        "motors[2] (q3).torque_limit",
        "must be positive",
    ),
    (
        "negative-torque-limit",
        lambda d: d["motors"][0].update(torque_limit=-39.0),
        "motors[0] (q1).torque_limit",
        "must be positive",
    ),
    (  # issue 24: physically meaningless, and bounded work
        "microscopic-mass",
        lambda d: body(d, "forearm").update(mass=1e-300),
        "bodies[0] (forearm).mass",
        "from 1e-09 to 1e6",
    ),
    (
        "absurd-fixed-rotation",
        lambda d: d["frames"][0].update(fixed_rotation=[["x", 1e308]]),
        "frames[0] (torso).fixed_rotation[0]",
        "in [-360, 360]",
    ),
    (
        "a-thousand-joints",
        lambda d: d.update(joints=[{"name": f"j{i}", "range_deg": [-90.0, 90.0]} for i in range(1000)]),
        "joints",
        "at most 32 joints",
    ),
    (  # issue 24: names that would break the package's own build
        "cmake-reserved-name",
        lambda d: d["robot"].update(name="test"),
        "robot.name",
        "reserved by CMake",
    ),
    (
        "case-folded-motor-names",
        lambda d: d["motors"][1].update(name="Q1"),
        "motors[1] (q1).name",
        "ignoring case",
    ),
    (  # issue 24: integers the generated C cannot hold (an int command, long counts)
        "huge-command-scale",
        lambda d: d["robot"].update(command_full_scale=10**12),
        "robot.command_full_scale",
        "must be in [1, 16,777,216] (got 1000000000000)",
    ),
    (
        "bigint-encoder",
        lambda d: d["robot"].update(encoder_counts_per_rev=10**400),
        "robot.encoder_counts_per_rev",
        "an integer of 401 digits",
    ),
    (
        "bad-branch",
        lambda d: trans(d, "elbow").update(branch_deg=[-90.0, 90.0]),
        "transmissions[2] (elbow).branch_deg",
        "half turn",
    ),
    (
        "unknown-frame",
        lambda d: body(d, "forearm").update(frame="hand"),
        "bodies[0] (forearm).frame",
        "unknown frame 'hand'",
    ),
    (
        "unknown-coordinate",
        lambda d: d["frames"][1].update(angle={"knee": 1}),
        "frames[1] (humerus).angle",
        "unknown coordinates",
    ),
    (
        "bad-variant",
        lambda d: d["variants"].update(drive_velocity="sideways"),
        "variants.drive_velocity",
        "input should be",
    ),
    (
        "bad-rotation",
        lambda d: body(d, "torso").update(rotation=[[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 1.0]]),
        "bodies[2] (torso).rotation",
        "not a proper rotation",
    ),
    (
        "linear-without-reduction",
        lambda d: trans(d, "waist").update(type="linear"),
        "transmissions[0] (waist).reduction",
        "missing required field for a linear transmission",
    ),
    (
        "zero-reduction",
        lambda d: trans(d, "waist").update(type="linear", reduction=0.0),
        "transmissions[0] (waist).reduction",
        "1e-3 <= |reduction| <= 1e5",
    ),
    (
        "reduction-not-finite",
        lambda d: trans(d, "waist").update(type="linear", reduction=float("inf")),
        "transmissions[0] (waist).reduction",
        "1e-3 <= |reduction| <= 1e5",
    ),
    (
        "reduction-on-direct",
        lambda d: trans(d, "waist").update(reduction=10.0),
        "transmissions[0] (waist).reduction",
        "not used by a direct transmission",
    ),
    (
        "gradient-on-linear",
        lambda d: trans(d, "waist").update(type="linear", reduction=10.0, gradient_deg=30.0),
        "transmissions[0] (waist).gradient_deg",
        "not used by a linear transmission",
    ),
    (
        "reduction-on-gimbal",
        lambda d: trans(d, "shoulder").update(reduction=10.0),
        "transmissions[1] (shoulder).reduction",
        "not used by a gimbal_drive transmission",
    ),
    (
        "prismatic-with-degrees",
        lambda d: joint(d, "waist").update(kind="prismatic"),
        "joints[0] (waist).range_deg",
        "not the range of a prismatic joint (use range_m)",
    ),
    (
        "metres-on-revolute",
        lambda d: joint(d, "waist").update(range_m=[0.0, 0.5]),
        "joints[0] (waist).range_m",
        "not the range of a revolute joint (use range_deg)",
    ),
    (
        "prismatic-without-range",
        lambda d: (joint(d, "waist").update(kind="prismatic"), joint(d, "waist").pop("range_deg")),
        "joints[0] (waist).range_m",
        "missing required field",
    ),
    (
        "prismatic-range-in-mm",
        lambda d: (
            joint(d, "waist").update(kind="prismatic", range_m=[0.0, 500.0]),
            joint(d, "waist").pop("range_deg"),
        ),
        "joints[0] (waist).range_m",
        "not plausible in m",
    ),
    (
        "gimbal-on-prismatic",
        lambda d: (
            joint(d, "shoulder").update(kind="prismatic", range_m=[0.0, 0.3]),
            joint(d, "shoulder").pop("range_deg"),
        ),
        "transmissions[1] (shoulder).type",
        "a gimbal_drive turns a revolute",
    ),
    (
        "asymmetric-mass-pattern",
        lambda d: d["simplified"].update(mass_pattern=[[1, 1], [1, 2], [2, 2], [3, 3]]),
        "simplified.mass_pattern",
        "not symmetric",
    ),
]


@pytest.mark.parametrize("case,mutate,field,problem", CASES, ids=[c[0] for c in CASES])
def test_invalid_description_names_file_field_problem(tmp_path, case, mutate, field, problem):
    d = sprinta_dict()
    mutate(d)
    path = tmp_path / f"{case}.toml"
    path.write_text(tomli_w.dumps(d))
    with pytest.raises(DescriptionError) as info:
        load_robot(path)
    err = info.value
    assert err.file == str(path)
    assert err.field == field, str(err)
    assert problem.lower() in err.problem.lower(), str(err)


def test_not_toml(tmp_path):
    path = tmp_path / "robot.toml"
    path.write_text("[robot\nname = ")
    with pytest.raises(DescriptionError, match="is not valid TOML"):
        load_robot(path)


def test_not_text(tmp_path):
    path = tmp_path / "robot.toml"
    path.write_bytes(b"\xff\xfe\x00binary")
    with pytest.raises(DescriptionError, match="not UTF-8"):
        load_robot(path)


def test_missing_file(tmp_path):
    with pytest.raises(DescriptionError, match="no such file"):
        load_robot(tmp_path / "nope.toml")


def test_unreadable_file(tmp_path):
    path = tmp_path / "dir.toml"
    path.mkdir()
    with pytest.raises(DescriptionError, match="dir.toml: \\(file\\): is a folder; give a TOML file"):
        load_robot(path)
    locked = tmp_path / "locked.toml"
    locked.write_text("[robot]\n")
    locked.chmod(0)
    try:
        if not os.access(locked, os.R_OK):  # root reads a mode-0 file anyway: then only the folder is checked
            with pytest.raises(DescriptionError, match="cannot be read"):
                load_robot(locked)
    finally:
        locked.chmod(0o644)


def test_builtin_robots_load_and_round_trip_through_a_file(tmp_path, sprinta):
    path = tmp_path / "copy.toml"
    path.write_bytes((resources.files("modelgen.description") / "robots" / "sprinta.toml").read_bytes())
    copy = load_robot(path)
    assert copy.data == sprinta.data
    assert copy.hash == sprinta.hash  # the hash is of the file's bytes, wherever it lives
    assert load_robot("planar2").n == 2


def test_integers_are_accepted_where_floats_are_expected():
    d = sprinta_dict()
    body(d, "torso")["mass"] = 4
    robot = parse_robot(tomli_w.dumps(d).encode(), "<test>")
    assert next(b for b in robot.data.bodies if b.name == "torso").mass == 4.0


def test_cli_reports_one_line_and_nonzero_exit(tmp_path):
    d = sprinta_dict()
    body(d, "forearm")["mass"] = -0.5
    path = tmp_path / "bad.toml"
    path.write_text(tomli_w.dumps(d))
    proc = subprocess.run([sys.executable, "-m", "modelgen.cli", "derive", str(path)], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1
    assert str(path) in lines[0] and "bodies[0] (forearm).mass" in lines[0] and "positive" in lines[0]
    assert proc.stdout == ""


def test_the_default_sample_does_not_grow_as_nine_to_the_n():
    """sample = "auto" (the default): the 9-point grid up to 4 joints (6,561 states), random points
    beyond (9^7 would be 4.8 million states for a 7-joint arm); a stated sample is kept."""
    from modelgen.description.robot import GRID_AUTO_MAX_STATES, SimplifiedOptions, sample_kind

    auto = SimplifiedOptions(mass_pattern=[[1, 1]], coriolis_monomials=[[1, 1, 1]])
    assert auto.sample == "auto"
    assert [sample_kind(auto, n) for n in (2, 3, 4, 5, 7)] == ["workspace_grid"] * 3 + ["workspace_random"] * 2
    assert 9**4 <= GRID_AUTO_MAX_STATES < 9**5
    grid = SimplifiedOptions(sample="workspace_grid", mass_pattern=[[1, 1]], coriolis_monomials=[[1, 1, 1]])
    assert sample_kind(grid, 5) == "workspace_grid"
