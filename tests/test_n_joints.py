"""Controllers, tests and studies for an arm of any number of joints: the UR5 (6 joints, the
Newton-Euler route, imported from its URDF) with every law of the registry, its generated C
checked by `modelgen build`, closed loops on the joint-space test any arm can run, and the
parameter regressor of the Newton-Euler route against the Lagrangian one."""

from __future__ import annotations

import json

import numpy as np
import pytest
import tomli_w
from cli_support import run_modelgen

from modelgen.control import regressor_full
from modelgen.description import load_robot
from modelgen.errors import ModelgenError
from modelgen.model.routes import derive_model
from modelgen.model.sampling import random_motor_states
from modelgen.sim.trajectory import make_trajectory

pin = pytest.importorskip("pinocchio")
from test_newton_euler_route import builtin, sprinta_links, with_route  # noqa: E402
from test_urdf import REAL, robots_folder  # noqa: E402


@pytest.mark.parametrize("name", ["planar2", "sprinta_links"])
def test_newton_euler_regressor_equals_the_lagrangian_one(name):
    """Y(q, qd, v, a) delta = M a + C(q, qd) v + G, from the recursion's parameter-linear form: the
    same parameters (names and values) as the Lagrangian route's symbolic regressor, the same Y."""
    d = builtin("planar2") if name == "planar2" else sprinta_links()
    lag, ne = derive_model(with_route(d, "lagrange", name)), derive_model(with_route(d, "newton_euler", name))
    (fl, dl, nl), (fn, dn, nn) = regressor_full(lag), regressor_full(ne)
    assert nn == nl
    np.testing.assert_array_equal(dn, dl)
    q, qd, a = random_motor_states(lag.robot, 50, seed=3)
    v = np.random.default_rng(1).normal(size=q.shape)
    ref = lag.reference
    for k in range(len(q)):
        want = ref.mass_matrix(q[k]) @ a[k] + ref.coriolis_matrix(q[k], qd[k]) @ v[k] + ref.gravity(q[k])
        Yn, Yl = np.array(fn(q[k], qd[k], v[k], a[k])), np.array(fl(q[k], qd[k], v[k], a[k]))
        assert np.max(np.abs(Yn - Yl)) <= 1e-12 * max(np.max(np.abs(Yl)), 1.0)
        assert np.max(np.abs(Yn @ dn - want)) <= 1e-12 * np.max(np.abs(want))


@pytest.mark.parametrize("robot", ["sprinta", "planar2"])
def test_the_joint_sweep_is_consistent_through_the_transmissions(robot):
    """The demand any arm can run: joint angles through the gimbal drives' laws equal the planned
    quintic, and the motor rates and accelerations are the derivatives of the motor positions."""
    r = load_robot(robot)
    tr = make_trajectory(r, "joint_sweep")
    from modelgen.model.transmission import Transmissions

    theta = Transmissions(r).joint_angles(tr.q)
    home = r.joint_ranges.mean(axis=1)
    np.testing.assert_allclose(theta[0], home, atol=1e-12)
    mid = np.searchsorted(tr.t, 2.0)  # in the hold at the goal
    span = r.joint_ranges[:, 1] - r.joint_ranges[:, 0]
    np.testing.assert_allclose(theta[mid] - home, np.minimum(0.25 * span, 0.6), atol=1e-12)
    dt = tr.t[1] - tr.t[0]
    fd_qd = (tr.q[2:] - tr.q[:-2]) / (2 * dt)
    fd_qdd = (tr.qd[2:] - tr.qd[:-2]) / (2 * dt)
    assert np.max(np.abs(fd_qd - tr.qd[1:-1])) < 1e-5 * np.max(np.abs(tr.qd))
    assert np.max(np.abs(fd_qdd - tr.qdd[1:-1])) < 1e-3 * np.max(np.abs(tr.qdd))
    with pytest.raises(ModelgenError, match="is a SPRINTA test"):
        make_trajectory(load_robot("planar2"), "circle")


def _ur5_controllers(robot) -> dict:
    """Every law of the registry for the UR5, by the built-in files' rule: bandwidth w, critical
    damping on the mid-range inertia M_ii, sliding gains from the same numbers."""
    model = derive_model(robot)
    q0 = np.array(random_motor_states(robot, 1, seed=0)[0][0]) * 0 + robot.joint_ranges.mean(axis=1)
    Mii = np.diag(model.reference.mass_matrix(q0))
    w = 20.0
    kp, kd, ki = Mii * w**2, 2 * Mii * w, Mii * w**3 / 4
    lst = lambda x: [float(v) for v in x]  # noqa: E731
    n = robot.n
    base = {"sample_period": 1e-3}
    motors = robot.motor_names
    zones = {
        "psi_coordinates": [{motors[1]: 1}, {motors[2]: 1}],
        "psi_placement": "literal",
        "psi_centre_a": 0.0, "psi_centre_b": 0.0, "psi_radius": 500.0,
        "lam": [w] * n, "k1": lst(kp), "k2": lst(kd), "ki": lst(ki), "windup": [5.0] * n,
        "gamma": [0.002] * n, "delta": [0.05] * n, "k1_zone2": [0.8] * n, "k1_zone1": [0.5] * n,
        "k2_zone3": [0.5] * n, "psi_k1_divisor": [2.0] * n, "psi_k2_divisor": [2.0] * n,
    }  # fmt: skip
    return {
        "pid": {**base, "kp": lst(kp), "kd": lst(kd), "ki": lst(ki), "windup": [5.0] * n},
        "pd_gravity": {**base, "kp": lst(kp), "kd": lst(kd)},
        "computed_torque": {**base, "kp": [w * w] * n, "kd": [2 * w] * n, "ki": [w**3 / 4] * n, "windup": [5.0] * n},
        "vsc_fixed": {**base, "lam": [w] * n, "k": lst(0.05 * robot.torque_limits)},
        "vsc_indexed": {**base, "lam": [w] * n, "k1": lst(kp), "k2": lst(kd)},
        "controller1": {**base, **zones},
        "controller2": {**base, **zones, "band": [0.5] * n, "psi_inner": 400.0, "psi_outer": 600.0},
        "adaptive": {**base, "lam": [w] * n, "kr": lst(kd), "gamma": 0.5},
    }


def test_every_law_for_a_six_joint_arm_builds_verifies_and_tracks(tmp_path):
    """The UR5 through `modelgen build` (without the timing budgets: the URDF benchmark measures the
    UR5 on the Cortex-M4F): every law (zones on two motor coordinates, adaptive with
    the Newton-Euler regressor) generated, compiled and checked against its CasADi step, and on the
    rigid model with ideal sensing computed torque with the exact model tracks the sweep to the
    encoder's resolution while PID, with no model, lags by more."""
    toml = tmp_path / "ur5.toml"
    urdf = robots_folder() / REAL["ur5"][0]
    args = ("import-urdf", str(urdf), "--out", str(toml), "--name", "ur5", "--tip", "wrist_3_link")
    proc = run_modelgen(*args, timeout=300)
    assert proc.returncode == 0, proc.stderr
    robot = load_robot(str(toml))
    (tmp_path / "ur5.controllers.toml").write_text(tomli_w.dumps(_ur5_controllers(robot)))
    (tmp_path / "ur5.study.toml").write_text(
        tomli_w.dumps(
            {
                "tests": ["joint_sweep"],
                "comparison": {
                    "description": "the joint sweep on the rigid model, ideal sensing",
                    "ideal_sensing": True,
                    "decimation": 20,
                    "runs": [{"controller": "pid"}, {"controller": "computed_torque", "model": "full"}],
                },
            }
        )
    )
    proc = run_modelgen("build", "ur5.toml", "--out", "out", "--no-budgets", timeout=1200, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    checks = {c["name"]: c for c in summary["checks"]}
    assert checks["C controller steps = CasADi controllers"]["passed"], checks
    assert "C inverse dynamics = spatial-algebra reference" in checks
    manifest = json.loads((tmp_path / "out" / "c" / "manifest.json").read_text())
    steps = {c["name"] for c in manifest["controllers"]}
    for law in ("controller1_simplified", "controller2_full", "adaptive_full", "adaptive_simplified", "pid"):
        assert f"ur5_{law}" in steps, steps
    sims = tmp_path / "out" / "simulations"
    ct = json.loads((sims / "joint_sweep_computed_torque_full.json").read_text())
    pid = json.loads((sims / "joint_sweep_pid.json").read_text())
    print(
        "joint sweep |E|max (counts): computed torque", ct["abs_error_max_counts"], "PID", pid["abs_error_max_counts"]
    )
    assert max(ct["abs_error_max_counts"]) <= 2.0
    assert max(pid["abs_error_max_counts"]) > 5 * max(max(ct["abs_error_max_counts"]), 1.0)
