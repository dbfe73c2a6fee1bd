"""A user's own test as a CSV file (issue 22): joint or motor positions against time, splined (the
spline stated) or with the velocities given; bad files are one line naming the file, row and column."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from modelgen.description import load_robot
from modelgen.errors import DescriptionError
from modelgen.sim.trajectory import make_trajectory
from modelgen.sim.user_trajectory import read_csv_trajectory

ROBOTS = Path(__file__).parent / "robots"


@pytest.fixture
def beltarm(tmp_path):
    shutil.copy(ROBOTS / "beltarm.toml", tmp_path / "beltarm.toml")
    return load_robot(tmp_path / "beltarm.toml")


def _write(folder: Path, text: str, name: str = "moves.csv") -> Path:
    path = folder / name
    path.write_text(text)
    return path


def test_joint_positions_are_splined_at_rest_and_mapped_through_the_gears(beltarm, tmp_path):
    _write(tmp_path, "t,shoulder,elbow\n0,0,0\n0.5,0.3,-0.2\n1.0,0.5,0.1\n")
    tr = make_trajectory(beltarm, "moves.csv")  # found beside the description, as a study file names it
    assert "at rest at both ends" in tr.description and tr.name == "moves.csv"
    # through the rows, in motor coordinates (theta = u / reduction)
    k = int(np.argmin(np.abs(tr.t - 0.5)))
    np.testing.assert_allclose(tr.q[k], [0.3 * 10.0, -0.2 * 6.0], atol=1e-12)
    np.testing.assert_allclose(tr.qd[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(tr.qd[-1], 0.0, atol=1e-12)
    # velocity and acceleration are the position's derivatives (central differences of the samples)
    dt = tr.t[1] - tr.t[0]
    np.testing.assert_allclose(np.gradient(tr.q, dt, axis=0)[5:-5], tr.qd[5:-5], rtol=0, atol=2e-5)
    # (the spline's acceleration is continuous with a kink at each row: central differences see it there)
    np.testing.assert_allclose(np.gradient(tr.qd, dt, axis=0)[5:-5], tr.qdd[5:-5], rtol=2e-3, atol=2e-3)


def test_given_velocities_are_kept(beltarm, tmp_path):
    path = _write(tmp_path, "t,m_shoulder,m_elbow,m_shoulder.vel,m_elbow.vel\n0,0,0,0,0\n1,2,1,1,-1\n2,3,0,0,0\n")
    tr = read_csv_trajectory(beltarm, path)
    assert "Hermite" in tr.description
    k = int(np.argmin(np.abs(tr.t - 1.0)))
    np.testing.assert_allclose(tr.q[k], [2.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(tr.qd[k], [1.0, -1.0], atol=1e-12)


@pytest.mark.parametrize(
    "text,where,problem",
    [
        ("t,shoulder,elbow\n0,0,0\n0.5,0.1,0\n0.4,0.2,0\n", "row 4, column t", "time must increase"),
        ("t,shoulder,elbow\n0,0,0\n1,0.1\n", "row 3", "has 2 values"),
        ("t,shoulder,elbow\n0,0,0\n1,3.0,0\n", "row 3, column shoulder", "outside its range"),
        ("t,shoulder,elbo\n0,0,0\n1,0,0\n", "row 1, column 3", "did you mean 'elbow'"),
        ("t,shoulder\n0,0\n1,0.1\n", "row 1", "no column for elbow"),
        ("t,shoulder,elbow\n0,0,0\n1,x,0\n", "row 3, column shoulder", "not a number"),
        ("t,shoulder,elbow\n0,0,0\n1,nan,0\n", "row 3, column shoulder", "must be finite"),
        ("t,shoulder,elbow\n0.5,0,0\n1,0,0\n", "row 2, column t", "the first time must be 0"),
        ("t,shoulder,elbow\n0,0,0\n", "(file)", "at least two rows"),
        ("time,shoulder,elbow\n0,0,0\n1,0,0\n", "row 1, column 1", "must be t"),
    ],
    ids=[
        "non-monotone",
        "column-count",
        "out-of-range",
        "unknown-column",
        "missing-column",
        "text",
        "nan",
        "late-start",
        "one-row",
        "no-time",
    ],  # fmt: skip
)
def test_a_bad_file_is_one_line_naming_row_and_column(beltarm, tmp_path, text, where, problem):
    path = _write(tmp_path, text)
    with pytest.raises(DescriptionError) as err:
        read_csv_trajectory(beltarm, path)
    message = str(err.value)
    assert "\n" not in message and str(path) in message and where in message and problem in message, message


def test_a_study_names_a_csv_and_a_bad_one_fails_before_any_work(beltarm, tmp_path):
    from modelgen.pipeline import load_inputs

    (tmp_path / "beltarm.study.toml").write_text('tests = ["joint_sweep", "moves.csv"]\n')
    with pytest.raises(DescriptionError, match="moves.csv: \\(file\\): not found"):
        load_inputs(beltarm)
    _write(tmp_path, "t,shoulder,elbow\n0,0,0\n1,0.2,0.1\n")
    assert load_inputs(beltarm).plan.tests == ("joint_sweep", "moves.csv")
    (tmp_path / "beltarm.study.toml").write_text('tests = ["joint_swep"]\n')
    with pytest.raises(DescriptionError, match="did you mean 'joint_sweep'"):
        load_inputs(beltarm)


def test_an_unknown_study_test_names_the_study_file_in_every_command(tmp_path):
    """Issue 24: montecarlo (like build) reads the study file's tests and refuses an unknown one in one
    line naming the file, before any run."""
    import shutil
    import subprocess
    import sys

    shutil.copy(Path(__file__).parent / "robots" / "beltarm.toml", tmp_path / "beltarm.toml")
    (tmp_path / "beltarm.study.toml").write_text('tests = ["joint_sweep", "nonsense"]\n')
    (tmp_path / "beltarm.controllers.toml").write_text(
        "[pid]\nkp = [10.0, 5.0]\nkd = [1.0, 0.5]\nki = [1.0, 0.5]\nwindup = [0.4, 0.2]\n"
    )
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "modelgen.cli",
            "montecarlo",
            "beltarm.toml",
            "--runs",
            "2",
            "--workers",
            "0",
            "--controller",
            "pid",
        ],  # fmt: skip
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2, proc.stderr
    assert (
        proc.stderr.strip()
        .splitlines()[-1]
        .startswith("modelgen: error: beltarm.study.toml: tests: 'nonsense' is not a built-in test")
    ), proc.stderr
