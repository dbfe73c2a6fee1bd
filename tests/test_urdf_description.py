"""A URDF as the chain of a description: `[urdf] file = ...` in a small TOML that holds what a URDF
does not (motors, gears, encoder, controllers), or the URDF file itself as ROBOT. The chain is the
one import-urdf writes; checked against the imported TOML, against Pinocchio through TOML-declared
gears, and for its one-line errors."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest
import tomli_w
from cli_support import run_modelgen
from codegen_support import REFERENCE_BUILD

from modelgen.description import load_robot
from modelgen.description.urdf import load_chain
from modelgen.errors import DescriptionError
from modelgen.verify.c_library import CLibrary, compile_shared

pin = pytest.importorskip("pinocchio")
from test_import_urdf import compare_through_gears  # noqa: E402
from test_urdf import REAL, pinocchio_chain, robots_folder  # noqa: E402

UR5 = REAL["ur5"][0]


def _cli(*args: str, cwd=None) -> subprocess.CompletedProcess:
    return run_modelgen(*args, timeout=600, cwd=cwd)


def test_the_urdf_itself_is_the_model_only_description_import_urdf_writes(tmp_path):
    urdf = tmp_path / "ur5_robot.urdf"
    shutil.copy(robots_folder() / UR5, urdf)
    toml = tmp_path / "imported.toml"
    proc = _cli("import-urdf", str(urdf), "--out", str(toml), "--model-only", "--name", "ur5_robot")
    assert proc.returncode == 0, proc.stderr
    direct, imported = load_robot(str(urdf)), load_robot(str(toml))
    assert direct.name == "ur5_robot"
    for key in ("joints", "motors", "transmissions", "frames", "bodies", "end_point"):
        assert getattr(direct.data, key) == getattr(imported.data, key), key
    assert any("snapped to a quarter turn" in n for n in direct.notes)  # the chain's notes are reported
    # the companion files go beside the URDF, as beside a TOML description
    assert direct.source.companion("controllers")[1] == tmp_path / "ur5_robot.controllers.toml"
    proc = _cli("build", str(urdf), "--out", str(tmp_path / "out"), "--no-budgets")
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]


GEARS = [100.0, -50.0, 80.5, 30.0, -30.0, 10.0]


def test_motors_and_gears_beside_the_urdf_equal_pinocchio_through_the_gears(tmp_path, monkeypatch):
    """A small TOML beside the URDF (found through package://) declares geared motors: the
    generated motor-space C is Pinocchio's model of the URDF carried through the gears."""
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(robots_folder()))
    chain = load_chain(robots_folder() / UR5, tip="wrist_3_link", snap_rad=0.0)
    names = [j.name for j in chain.joints]
    description = {
        "robot": {"name": "arm", "gravity": 9.81, "encoder_counts_per_rev": 65536, "command_full_scale": 32767},
        "urdf": {"file": "package://ur_description/urdf/ur5_robot.urdf", "tip": "wrist_3_link", "snap": False},
        "motors": [
            {"name": f"m{k}", "torque_limit": j.effort / abs(n), "velocity_limit": j.velocity * abs(n)}
            for k, (j, n) in enumerate(zip(chain.joints, GEARS))
        ],
        "transmissions": [
            {"joint": name, "type": "linear", "reduction": n, "input": {f"m{k}": 1}}
            for k, (name, n) in enumerate(zip(names, GEARS))
        ],
    }
    toml = tmp_path / "arm.toml"
    toml.write_text(tomli_w.dumps(description))
    robot = load_robot(str(toml))
    assert robot.motor_names == [f"m{k}" for k in range(6)] and robot.notes[-1].startswith("no [simplified]")
    pkg = tmp_path / "pkg"
    proc = _cli("generate", str(toml), "--out", str(pkg), "--precision", "double")
    assert proc.returncode == 0, proc.stderr
    lib = CLibrary(compile_shared(pkg, tmp_path / "build", extra=REFERENCE_BUILD), pkg / "manifest.json")
    worst = compare_through_gears(chain, pinocchio_chain(robots_folder() / UR5, chain), lib, "arm", np.array(GEARS),
                                  300, seed=11)  # fmt: skip
    print(f"UR5 URDF with gears declared beside it vs Pinocchio through the gears at 300 states: {worst}")
    assert all(v < 1e-12 for v in worst.values()), worst


@pytest.mark.parametrize(
    "urdf,extra,field,problem",
    [
        ({"file": "ur5_robot.urdf", "colour": "red"}, {}, "urdf.colour", "unknown field"),
        ({"tip": "tool0"}, {}, "urdf", 'file = "arm.urdf"'),
        ({"file": "ur5_robot.urdf", "tip": 3}, {}, "urdf.tip", "must be a link name"),
        (
            {"file": "ur5_robot.urdf"},
            {"joints": [{"name": "a", "range_deg": [0.0, 1.0]}]},
            "joints",
            "given by the URDF",
        ),
        ({"file": "package://nowhere/arm.urdf"}, {}, "urdf.file", "not found in ROS_PACKAGE_PATH"),
    ],
    ids=["unknown-key", "no-file", "tip-not-a-name", "joints-twice", "unknown-package"],
)
def test_a_bad_urdf_table_is_one_line_naming_the_field(tmp_path, urdf, extra, field, problem):
    shutil.copy(robots_folder() / UR5, tmp_path / "ur5_robot.urdf")
    toml = tmp_path / "arm.toml"
    toml.write_text(tomli_w.dumps({"robot": {"name": "arm", "gravity": 9.81}, "urdf": urdf, **extra}))
    with pytest.raises(DescriptionError) as info:
        load_robot(str(toml))
    assert info.value.file == str(toml) and info.value.field == field and problem in info.value.problem


def test_a_missing_urdf_names_the_urdf_file(tmp_path):
    toml = tmp_path / "arm.toml"
    toml.write_text(tomli_w.dumps({"robot": {"name": "arm", "gravity": 9.81}, "urdf": {"file": "gone.urdf"}}))
    proc = _cli("derive", str(toml))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "gone.urdf: (file): cannot be read" in proc.stderr, proc.stderr


@pytest.mark.parametrize(
    "file",
    ["package://../outside/arm.urdf", "package://pkg/../outside/arm.urdf", "package://pkg/link/arm.urdf"],
    ids=["dotdot-package", "dotdot-in-path", "symlink-out"],
)
def test_package_paths_stay_inside_their_package(tmp_path, monkeypatch, file):
    """Issue 24: package:// resolves only inside a package of ROS_PACKAGE_PATH: no '..' and no symlink
    leaves it; the refusal is one line naming the description and the field."""
    root = tmp_path / "ros"
    (root / "pkg").mkdir(parents=True)
    (root / "outside").mkdir()
    shutil.copy(robots_folder() / UR5, root / "outside" / "arm.urdf")
    (root / "pkg" / "link").symlink_to(root / "outside")
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(root))
    toml = tmp_path / "arm.toml"
    toml.write_text(tomli_w.dumps({"robot": {"name": "arm", "gravity": 9.81}, "urdf": {"file": file}}))
    with pytest.raises(DescriptionError) as info:
        load_robot(str(toml))
    assert info.value.file == str(toml) and info.value.field == "urdf.file", info.value
    assert "outside package" in info.value.problem or "needs a package name" in info.value.problem, info.value
