"""Generated C at run time: sanitizers, valgrind memcheck and reentrancy (two threads)."""

from __future__ import annotations

import json
import shutil

import c_harness
import numpy as np
import pytest
from codegen_support import GENERATED

from modelgen.description import load_robot
from modelgen.model.sampling import random_motor_states

ROBOTS = ["sprinta", "planar2"]


def _states(robot_name, count, seed):
    robot = load_robot(robot_name)
    q, qd, qdd = random_motor_states(robot, count, seed=seed, near_dead_points=0.2)
    tau = np.random.default_rng(seed).uniform(-robot.torque_limits, robot.torque_limits, size=q.shape)
    special = np.array([[np.nan] * 4 * robot.n, [np.inf] * 4 * robot.n, [1e300] * 4 * robot.n, [1e-310] * 4 * robot.n])
    return np.vstack([np.hstack([q, qd, qdd, tau]), special])


@pytest.fixture(scope="module", params=ROBOTS)
def builds(request, tmp_path_factory):
    work = tmp_path_factory.mktemp(f"harness_{request.param}")
    folder = GENERATED / request.param
    n_in, n_out = c_harness.write_harness(folder, work / "harness.c")
    plain = c_harness.build(folder, work, ["-O2"])
    san = c_harness.build(
        folder, work, ["-O1", "-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer"]
    )
    return request.param, work, plain, san, n_out


def test_sanitizers_clean_and_same_results(builds):
    name, work, plain, san, n_out = builds
    states = _states(name, 500, seed=41)
    ref, _ = c_harness.run(plain, states, work, n_out)
    got, stderr = c_harness.run(san, states, work, n_out)
    assert "runtime error" not in stderr and "AddressSanitizer" not in stderr, stderr
    np.testing.assert_array_equal(got, ref)
    assert np.all(np.isfinite(ref))  # never NaN, even for NaN/Inf/huge inputs


def test_valgrind_memcheck_clean(builds):
    if shutil.which("valgrind") is None:
        pytest.skip("valgrind is not installed")
    name, work, plain, san, n_out = builds
    states = _states(name, 40, seed=42)
    _, stderr = c_harness.run(
        plain, states, work, n_out, wrapper=["valgrind", "--error-exitcode=9", "--leak-check=full", "-q"]
    )
    assert "Invalid" not in stderr and "uninitialised" not in stderr, stderr


def test_two_interleaved_callers_match_sequential_calls(builds):
    name, work, plain, san, n_out = builds
    states = _states(name, 300, seed=43)
    seq, _ = c_harness.run(plain, states, work, n_out)
    threaded, _ = c_harness.run(plain, states, work, n_out, mode="threads")  # exits non-zero on any mismatch
    np.testing.assert_array_equal(threaded, seq)
    manifest = json.loads((GENERATED / name / "manifest.json").read_text())
    assert len(manifest["functions"]) >= 12
