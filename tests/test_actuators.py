"""Actuators in the model (issue 22): each motor's rotor inertia and friction enter M(q), the inverse
dynamics the generated C computes, the forward dynamics, the simplified family, the regressor and
so the plant. Checked against Pinocchio with ``model.armature`` (joint space, behind the URDF's
gears), against a closed form through the SPRINTA's gimbal drive, and the plant against the
generated forward dynamics."""

from __future__ import annotations

from importlib import resources

import casadi as ca
import numpy as np
import pytest
import tomli_w
from codegen_support import REFERENCE_BUILD

from modelgen.api import derive
from modelgen.codegen import package_files
from modelgen.description import load_robot
from modelgen.description.plant_file import IDEAL
from modelgen.description.urdf import load_chain
from modelgen.model.sampling import random_motor_states
from modelgen.model.transmission import GimbalDrive, Transmissions
from modelgen.sim.plant import Plant
from modelgen.verify.c_library import CLibrary, compile_shared

pin = pytest.importorskip("pinocchio")
from test_import_urdf import compare_through_gears  # noqa: E402
from test_urdf import REAL, pinocchio_chain, robots_folder  # noqa: E402

GEARS = np.array([100.0, -50.0, 80.5, 30.0, -30.0, 10.0])
ROTORS = np.array([3.0e-5, 2.5e-5, 2.0e-5, 1.0e-5, 1.0e-5, 0.5e-5])  # kg m^2 at the motor shaft


def _package(derived, folder):
    files = package_files(derived.robot, derived.specs, precision="double")
    pkg = folder / "pkg"
    pkg.mkdir(parents=True)
    for name, blob in files.items():
        (pkg / name).parent.mkdir(parents=True, exist_ok=True)
        (pkg / name).write_bytes(blob)
    return CLibrary(compile_shared(pkg, folder / "build", extra=REFERENCE_BUILD), pkg / "manifest.json")


def _ur5_with_motors(tmp_path, monkeypatch, friction: bool):
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(robots_folder()))
    chain = load_chain(robots_folder() / REAL["ur5"][0], tip="wrist_3_link", snap_rad=0.0)
    motors = []
    for k, (j, n) in enumerate(zip(chain.joints, GEARS)):
        m = {"name": f"m{k}", "torque_limit": j.effort / abs(n), "velocity_limit": j.velocity * abs(n)}
        m["rotor_inertia"] = float(ROTORS[k])
        if friction:
            m |= {"viscous_friction": 1e-4 * (k + 1), "coulomb_friction": 0.01 * (k + 1), "friction_smoothing": 0.5}
        motors.append(m)
    description = {
        "robot": {"name": "arm", "gravity": 9.81, "encoder_counts_per_rev": 65536, "command_full_scale": 32767},
        "urdf": {"file": "package://ur_description/urdf/ur5_robot.urdf", "tip": "wrist_3_link", "snap": False},
        "motors": motors,
        "transmissions": [
            {"joint": j.name, "type": "linear", "reduction": float(n), "input": {f"m{k}": 1}}
            for k, (j, n) in enumerate(zip(chain.joints, GEARS))
        ],
        "simplified": {
            "sample": "workspace_random",
            "random_points": 300,
            "mass_pattern": [[i, j] for i in range(1, 7) for j in range(1, 7)],
            "coriolis_monomials": [[r, j, j] for r in range(1, 7) for j in range(1, 7)],
        },
    }
    toml = tmp_path / "arm.toml"
    toml.write_text(tomli_w.dumps(description))
    return chain, load_robot(str(toml))


def test_rotor_inertia_is_pinocchios_armature_behind_the_gears(tmp_path, monkeypatch):
    """The generated motor-space C of the UR5 behind six SimpleTransmission-style gears with rotor
    inertias equals Pinocchio's joint-space model with armature = N^2 I_r carried through the gears
    (1,000 states): M, the inverse dynamics, C qd and G."""
    chain, robot = _ur5_with_motors(tmp_path, monkeypatch, friction=False)
    lib = _package(derive(robot), tmp_path)
    model = pinocchio_chain(robots_folder() / REAL["ur5"][0], chain)
    model.armature[:] = GEARS**2 * ROTORS
    worst = compare_through_gears(chain, model, lib, "arm", GEARS, 1000, seed=21)
    print(f"UR5 with rotor inertias vs Pinocchio with armature through the gears, 1,000 states: {worst}")
    assert all(v < 1e-12 for v in worst.values()), worst
    # the armature is not negligible here: without it the same comparison fails
    model.armature[:] = 0.0
    assert compare_through_gears(chain, model, lib, "arm", GEARS, 20, seed=21)["mass_matrix"] > 1e-3


def test_motor_friction_enters_the_inverse_and_forward_dynamics(tmp_path, monkeypatch):
    chain, robot = _ur5_with_motors(tmp_path, monkeypatch, friction=True)
    derived = derive(robot)
    lib = _package(derived, tmp_path)
    model = pinocchio_chain(robots_folder() / REAL["ur5"][0], chain)
    model.armature[:] = GEARS**2 * ROTORS
    data = model.createData()
    b = 1e-4 * np.arange(1, 7)
    fc = 0.01 * np.arange(1, 7)
    rng = np.random.default_rng(5)
    worst_id = worst_fd = 0.0
    for _ in range(300):
        theta = rng.uniform([j.lower for j in chain.joints], [j.upper for j in chain.joints])
        thd, thdd = rng.uniform(-2, 2, 6), rng.uniform(-5, 5, 6)
        q, qd, qdd = GEARS * theta, GEARS * thd, GEARS * thdd
        friction = b * qd + fc * np.tanh(qd / 0.5)  # the closed form, at the motors
        expected = pin.rnea(model, data, theta, thd, thdd) / GEARS + friction
        got = lib.call("arm_inverse_dynamics", "double", q, qd, qdd)[1][0]
        worst_id = max(worst_id, float(np.max(np.abs(got - expected)) / np.max(np.abs(expected))))
        np.testing.assert_allclose(lib.call("arm_friction", "double", qd)[1][0], friction, rtol=1e-13, atol=1e-15)
        back = lib.call("arm_forward_dynamics", "double", q, qd, got)[1][0]
        worst_fd = max(worst_fd, float(np.max(np.abs(back - qdd)) / np.max(np.abs(qdd))))
    print(f"UR5 with motor friction: inverse dynamics vs Pinocchio + closed-form friction {worst_id:.1e}, "
          f"forward(inverse) round trip {worst_fd:.1e}")  # fmt: skip
    assert worst_id < 1e-12 and worst_fd < 1e-9
    # every simplified model keeps the friction it knows exactly, and its M average carries the rotors
    constant_m = derived.family["constant_m"]
    assert np.all(np.diag(constant_m.mass) > ROTORS)
    simplified = {s.name: s.function for s in derived.specs}["simplified_constant_m_inverse_dynamics"]
    qd = GEARS * rng.uniform(-2, 2, 6)
    zero = np.zeros(6)
    only_friction = np.array(simplified(zero, qd, zero)).ravel()  # constant M only: no C, no G
    np.testing.assert_allclose(only_friction, b * qd + fc * np.tanh(qd / 0.5), rtol=1e-12)


def test_rotor_inertia_through_the_gimbal_drive_is_a_closed_form(tmp_path, sprinta):
    """Through a non-linear transmission the rotor's inertia seen at the joint is J^-T diag(I_r) J^-1;
    with J from finite differences of the literal atan law (eq. 118), not from the model."""
    text = (resources.files("modelgen.description") / "robots" / "sprinta.toml").read_text()
    rotors = [4e-4, 3e-4, 2e-4]
    for name, ir in zip(sprinta.motor_names, rotors):
        head = f'name = "{name}"\n'
        text = text.replace(head, head + f"rotor_inertia = {ir}\n", 1)
    (tmp_path / "sprinta_rotors.toml").write_text(text.replace('name = "sprinta"', 'name = "sprinta_rotors"', 1))
    actuated = derive(load_robot(tmp_path / "sprinta_rotors.toml"))
    plain = derive(sprinta)
    trans = Transmissions(sprinta)
    q, qd, qdd = random_motor_states(sprinta, 200, seed=3)
    worst = 0.0
    for k in range(200):
        dM = actuated.model.reference.mass_matrix(q[k]) - plain.model.reference.mass_matrix(q[k])
        J = np.zeros((3, 3))  # d theta / d q by central differences of the literal laws
        h = 1e-6
        for j in range(3):
            dq = np.zeros(3)
            dq[j] = h
            J[:, j] = (trans.joint_angles(q[k] + dq) - trans.joint_angles(q[k] - dq)) / (2 * h)
        Jinv = np.linalg.inv(J)
        joint_space = Jinv.T @ dM @ Jinv
        expected = Jinv.T @ np.diag(rotors) @ Jinv
        worst = max(worst, float(np.max(np.abs(joint_space - expected)) / np.max(np.abs(expected))))
        tau_a = actuated.model.reference.inverse_dynamics(q[k], qd[k], qdd[k])
        np.testing.assert_allclose(tau_a - plain.model.reference.inverse_dynamics(q[k], qd[k], qdd[k]),
                                   np.array(rotors) * qdd[k], rtol=1e-9, atol=1e-9)  # fmt: skip
    assert any(isinstance(it.law, GimbalDrive) for it in trans.items)
    print(f"SPRINTA rotor inertia through the gimbal drives vs the closed form: {worst:.1e}")
    assert worst < 1e-6  # central differences of the atan law


def test_the_plant_carries_the_actuators(tmp_path, monkeypatch):
    """The plant's rigid part (the regressor route, with the actuator columns) is the generated forward
    dynamics, friction and rotor inertia included."""
    _, robot = _ur5_with_motors(tmp_path, monkeypatch, friction=True)
    derived = derive(robot)
    plant = Plant(robot, derived.model, IDEAL.with_values(name="rigid"))
    x = ca.SX.sym("x", plant.layout.size)
    u = ca.SX.sym("u", 6)
    th = ca.SX.sym("th", len(plant.parameters()))
    f = ca.Function("f", [x, u, th], [plant._derivative(x, u, th)])
    fd = {s.name: s for s in derived.specs}["forward_dynamics"].function
    q, qd, _ = random_motor_states(robot, 20, seed=8)
    tau = np.random.default_rng(2).uniform(-1, 1, size=(20, 6))
    for k in range(20):
        expected = np.array(fd(q[k], qd[k], tau[k])).ravel()
        got = np.array(f(np.r_[q[k], qd[k]], tau[k], plant.parameters())).ravel()[6:]
        np.testing.assert_allclose(got, expected, rtol=1e-8, atol=1e-8)


def test_a_description_without_actuator_data_keeps_the_routes_model(sprinta, tmp_path):
    """No rotor inertia or friction: the route's model itself (generated/ stays byte-identical)."""
    from modelgen.model.actuators import ActuatedModel

    assert not isinstance(derive(sprinta).model, ActuatedModel)
