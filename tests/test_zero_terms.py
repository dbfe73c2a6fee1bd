"""A valid arm whose gravity is identically zero (issue 24): both joint axes vertical, so G(q) = 0 at
every state. It derives, generates, compiles and builds end to end, and every stage says so in its
numbers: the full G is zero to rounding, the gravity fit has no terms, the generated C gravity returns
exact zeros, and the closed loop tracks."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
from cli_support import modelgen_succeeds

from modelgen.description import load_robot
from modelgen.model.bundle import DerivedModel

FLATARM = Path(__file__).parent / "robots" / "flatarm.toml"


def test_a_zero_gravity_arm_derives_with_an_empty_gravity_fit():
    robot = load_robot(str(FLATARM))
    derived = DerivedModel(robot)
    rng = np.random.default_rng(0)
    G = next(s for s in derived.specs if s.name == "gravity").function
    for q in rng.uniform(-2.0, 2.0, (50, robot.n)):
        assert np.max(np.abs(np.array(G(q)))) == 0.0
    fit = derived.family["eq96_gravity_fit"].gravity_fit
    assert fit is not None and fit.terms == () and fit.coefficients.shape == (0, robot.n)
    np.testing.assert_array_equal(fit.torque(rng.uniform(-1, 1, (5, robot.n))), np.zeros((5, robot.n)))


def test_a_zero_gravity_arm_through_derive_generate_and_build(tmp_path):
    shutil.copy(FLATARM, tmp_path / FLATARM.name)
    out = modelgen_succeeds("derive", FLATARM.name, cwd=tmp_path).stdout
    assert "regressor Y" in out
    modelgen_succeeds("generate", FLATARM.name, "--out", "pkg", cwd=tmp_path)
    make = subprocess.run(["make", "-C", str(tmp_path / "pkg")], capture_output=True, text=True, timeout=300)
    assert make.returncode == 0, make.stdout + make.stderr
    modelgen_succeeds("init", FLATARM.name, "--no-budgets", cwd=tmp_path)  # the budgets are not what is tested here
    modelgen_succeeds("build", FLATARM.name, "--no-budgets", cwd=tmp_path)
    summary = json.loads((tmp_path / "build" / "flatarm" / "summary.json").read_text())
    assert summary["passed"], summary
    metrics = json.loads(
        next((tmp_path / "build" / "flatarm" / "simulations").glob("joint_sweep_pid*.json")).read_text()
    )
    # the starter's PID on the sweep: tracks (measured 53 / 84 counts when written; gravity cannot be the excuse)
    assert max(metrics["abs_error_max_counts"]) < 300
