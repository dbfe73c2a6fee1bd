"""`modelgen import-urdf`: a URDF chain written as a full TOML description, then the TOML route
(Lagrangian derivation, motor space through direct drives, the whole package) checked against
Pinocchio reading the URDF itself; its refusals leave nothing behind."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest
from cli_support import run_modelgen
from codegen_support import REFERENCE_BUILD

from modelgen.description import load_robot
from modelgen.description.urdf import load_chain
from modelgen.verify.c_library import CLibrary, compile_shared

pin = pytest.importorskip("pinocchio")
from test_urdf import REAL, compare, pinocchio_chain, robots_folder, to_pinocchio  # noqa: E402


def _cli(*args: str) -> subprocess.CompletedProcess:
    return run_modelgen(*args, timeout=600)


@pytest.mark.parametrize("robot,tip,joints", [("double_pendulum", None, 2), ("ur5", "forearm_link", 3)])
def test_imported_description_generates_c_equal_to_pinocchio(robot, tip, joints, tmp_path):
    """Without snapping (Pinocchio reads the URDF's 1.57079632679 as written; the frames are then not
    quarter turns, so auto takes the Newton-Euler route) the TOML route equals Pinocchio to 1e-12
    at every state; snapped to exact quarter turns (the default: the Lagrangian route), the model
    moves by the 4.9e-12 rad of the snap (1.1e-10 relative at the worst of the UR5's states)."""
    urdf = robots_folder() / REAL[robot][0]
    chain = load_chain(urdf, tip=tip, snap_rad=0.0)
    model = pinocchio_chain(urdf, chain)
    for snap in (False, True):
        toml = tmp_path / f"{robot}_{snap}.toml"
        args = ["import-urdf", str(urdf), "--out", str(toml), "--name", robot] + (["--tip", tip] if tip else [])
        proc = _cli(*args, *([] if snap else ["--no-snap"]))
        assert proc.returncode == 0, proc.stderr
        assert load_robot(str(toml)).n == joints
        pkg = tmp_path / f"pkg_{snap}"
        proc = _cli("generate", str(toml), "--out", str(pkg), "--precision", "double")
        assert proc.returncode == 0, proc.stderr
        lib = CLibrary(compile_shared(pkg, tmp_path / f"build_{snap}", extra=REFERENCE_BUILD), pkg / "manifest.json")
        quarter_turns = snap or robot == "double_pendulum"  # its origins have no rotation at all
        assert lib.manifest["route"].startswith("Lagrange" if quarter_turns else "recursive Newton-Euler")
        worst = compare(chain, model, lib, 200, seed=joints)
        print(
            f"{robot} through import-urdf ({'snapped' if snap else 'not snapped'}) and the TOML route vs Pinocchio, "
            f"worst relative error at 200 states: { ({k: f'{v:.1e}' for k, v in worst.items()}) }"
        )
        assert all(v < (1e-9 if snap else 1e-12) for k, v in worst.items() if k != "skew"), worst
        assert worst["skew"] < 1e-6, worst  # Mdot from central differences of Pinocchio's M


PRISMATIC = """<robot name="slider">
  <link name="base"/>
  <link name="carriage"><inertial><mass value="1.0"/><origin xyz="0 0 0"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="slide" type="prismatic"><parent link="base"/><child link="carriage"/>
    <axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="10" velocity="1"/></joint>
</robot>
"""


def test_a_prismatic_joint_imports_in_metres_and_takes_the_newton_euler_route(tmp_path):
    urdf = tmp_path / "slider.urdf"
    urdf.write_text(PRISMATIC)
    out = tmp_path / "slider.toml"
    proc = _cli("import-urdf", str(urdf), "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    robot = load_robot(str(out))
    joint = robot.data.joints[0]
    assert joint.kind == "prismatic" and joint.range_m == [-1.0, 1.0] and joint.range_deg is None
    np.testing.assert_array_equal(robot.joint_ranges, [[-1.0, 1.0]])
    from modelgen.model.routes import derive_model

    model = derive_model(robot)
    assert model.route.startswith("recursive Newton-Euler")
    # a 1 kg carriage sliding along x: M = 1 kg, no gravity along x, tau = m a
    assert model.reference.mass_matrix(np.array([0.3]))[0, 0] == pytest.approx(1.0, rel=1e-15)
    assert model.reference.inverse_dynamics(np.array([0.3]), np.array([0.5]), np.array([2.0]))[0] == pytest.approx(2.0)


def test_a_file_it_did_not_write_is_not_overwritten(tmp_path):
    out = tmp_path / "mine.toml"
    out.write_text("# my own description\n")
    proc = _cli("import-urdf", str(robots_folder() / REAL["double_pendulum"][0]), "--out", str(out))
    assert proc.returncode == 2 and "was not written by modelgen (or was changed since); not overwritten" in proc.stderr
    assert out.read_text() == "# my own description\n"
    # its own output it replaces
    again = tmp_path / "dp.toml"
    for _ in range(2):
        assert (
            _cli("import-urdf", str(robots_folder() / REAL["double_pendulum"][0]), "--out", str(again)).returncode == 0
        )


def test_the_written_description_flags_what_a_urdf_does_not_hold(tmp_path):
    out = tmp_path / "dp.toml"
    assert _cli("import-urdf", str(robots_folder() / REAL["double_pendulum"][0]), "--out", str(out)).returncode == 0
    text = out.read_text()
    assert text.startswith("# Written by modelgen import-urdf")
    for flag in ("placeholders", "No range in the URDF for joint1, joint2", "direct drive"):
        assert flag in text
    r = load_robot(str(out))
    np.testing.assert_allclose(np.degrees(r.joint_ranges), [[-180, 180], [-180, 180]])
    assert Path(str(r.source)).name == "dp.toml"


def compare_through_gears(chain, model, lib: CLibrary, prefix: str, N: np.ndarray, states: int, seed: int) -> dict:
    """Largest relative error (per state) of the generated motor-space C of ``chain`` behind gears
    theta = q / N against Pinocchio's joint-space ``model`` carried through J = diag(1/N):
    tau_m = tau / N, M_m = J M J, G_m = G / N, C_m qd_m = h / N (h the velocity terms)."""
    n = chain.n
    data = model.createData()
    still = model.copy()
    still.gravity.linear[:] = 0.0
    still_data = still.createData()
    rng = np.random.default_rng(seed)
    worst = dict.fromkeys(("inverse_dynamics", "mass_matrix", "coriolis_qd", "gravity"), 0.0)
    J = np.diag(1.0 / N)
    for _ in range(states):
        theta = rng.uniform(  # a continuous joint has no limits: a turn either way
            [j.lower if j.lower is not None else -np.pi for j in chain.joints],
            [j.upper if j.upper is not None else np.pi for j in chain.joints],
        )
        thd, thdd = rng.uniform(-2, 2, n), rng.uniform(-5, 5, n)
        q, qd, qdd = N * theta, N * thd, N * thdd
        call = lambda name, *x: lib.call(f"{prefix}_{name}", "double", *x)[1][0]  # noqa: E731
        M = J @ pin.crba(model, data, to_pinocchio(model, theta)) @ J
        expected = {
            "inverse_dynamics": pin.rnea(model, data, to_pinocchio(model, theta), thd, thdd) / N,
            "mass_matrix": np.triu(M) + np.triu(M, 1).T,
            "gravity": pin.computeGeneralizedGravity(model, data, to_pinocchio(model, theta)) / N,
            "coriolis_qd": pin.nonLinearEffects(still, still_data, to_pinocchio(model, theta), thd) / N,
        }
        got = {
            "inverse_dynamics": call("inverse_dynamics", q, qd, qdd),
            "mass_matrix": call("mass_matrix", q).reshape(n, n),
            "gravity": call("gravity", q),
            "coriolis_qd": call("coriolis_matrix", q, qd).reshape(n, n) @ qd,
        }
        for k in worst:
            scale = max(float(np.max(np.abs(expected[k]))), 1e-300)
            worst[k] = max(worst[k], float(np.max(np.abs(got[k] - expected[k]))) / scale)
    return worst


GEARS = (100.0, -50.0, 80.5, 30.0, -30.0, 10.0)  # the UR5's SimpleTransmissions, some reversed


@pytest.mark.parametrize("tip,joints", [("forearm_link", 3), ("wrist_3_link", 6)], ids=["lagrange", "newton_euler"])
def test_simple_transmission_reductions_become_linear_transmissions_in_motor_space(tip, joints, tmp_path):
    """A URDF's SimpleTransmission reductions N become linear transmissions theta = q / N: the
    generated motor-space C (3 joints: the Lagrangian route; 6: Newton-Euler) equals Pinocchio's
    joint-space dynamics carried through J = diag(1/N) (tau_m = tau / N, M_m = J M J, G_m = G / N,
    C_m qd_m = h / N with h the velocity terms), and the motors' limits are the joints' carried
    through the gears."""
    text = (robots_folder() / REAL["ur5"][0]).read_text()
    for n in GEARS:  # the transmissions are in joint order
        text = text.replace(
            "<mechanicalReduction>1</mechanicalReduction>", f"<mechanicalReduction>{n}</mechanicalReduction>", 1
        )
    urdf = tmp_path / "ur5_geared.urdf"
    urdf.write_text(text)
    toml = tmp_path / "ur5g.toml"
    proc = _cli("import-urdf", str(urdf), "--out", str(toml), "--name", "ur5g", "--tip", tip, "--no-snap")
    assert proc.returncode == 0, proc.stderr
    robot = load_robot(str(toml))
    assert [t.type for t in robot.data.transmissions] == ["linear"] * joints
    assert [t.reduction for t in robot.data.transmissions] == list(GEARS[:joints])
    chain = load_chain(urdf, tip=tip, snap_rad=0.0)
    N = np.array(GEARS[:joints])
    np.testing.assert_allclose(robot.torque_limits, [j.effort for j in chain.joints] / np.abs(N))
    np.testing.assert_allclose(robot.velocity_limits, [j.velocity for j in chain.joints] * np.abs(N))
    pkg = tmp_path / "pkg"
    proc = _cli("generate", str(toml), "--out", str(pkg), "--precision", "double")
    assert proc.returncode == 0, proc.stderr
    lib = CLibrary(compile_shared(pkg, tmp_path / "build", extra=REFERENCE_BUILD), pkg / "manifest.json")
    worst = compare_through_gears(chain, pinocchio_chain(urdf, chain), lib, "ur5g", N, 200, seed=7)
    print(
        f"UR5 to joint {joints} through reductions {GEARS[:joints]}, motor-space C vs Pinocchio through the gears, "
        f"worst relative error at 200 states: { ({k: f'{v:.1e}' for k, v in worst.items()}) }"
    )
    assert all(v < 1e-12 for v in worst.values()), worst


def test_other_urdf_transmissions_are_reported_not_imported(tmp_path):
    text = (robots_folder() / REAL["double_pendulum"][0]).read_text()
    tail = """<transmission name="pair"><type>transmission_interface/DifferentialTransmission</type>
      <joint name="joint1"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
      <joint name="joint2"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
      <actuator name="a1"><mechanicalReduction>2</mechanicalReduction></actuator>
      <actuator name="a2"><mechanicalReduction>2</mechanicalReduction></actuator></transmission></robot>"""
    urdf = tmp_path / "dp.urdf"
    urdf.write_text(text.replace("</robot>", tail))
    out = tmp_path / "dp.toml"
    proc = _cli("import-urdf", str(urdf), "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert (
        "transmission[pair] (transmission_interface/DifferentialTransmission) of joint1, joint2: not imported"
        in proc.stderr
    )
    assert [t.type for t in load_robot(str(out)).data.transmissions] == ["direct", "direct"]


def test_model_only_import_writes_what_the_model_needs(tmp_path):
    out = tmp_path / "ur5.toml"
    proc = _cli("import-urdf", str(robots_folder() / REAL["ur5"][0]), "--out", str(out), "--model-only")
    assert proc.returncode == 0, proc.stderr
    text = out.read_text()
    assert "\n[[motors]]" not in text and "\n[simplified]" not in text and "encoder_counts_per_rev" not in text
    robot = load_robot(str(out))
    chain = load_chain(robots_folder() / REAL["ur5"][0])
    assert robot.n == chain.n == 6
    np.testing.assert_array_equal(robot.torque_limits, [j.effort for j in chain.joints])
    assert robot.data.simplified is None and robot.data.robot.encoder_counts_per_rev is None


def test_forty_character_joint_names_import_compile_and_equal_pinocchio(tmp_path):
    """Issue 24: joint names too long for JOINT_motor (31 characters) are shortened to a head and a
    stable hash; the TOML, and through it the package, says which URDF joint each motor drives; the
    package compiles and equals Pinocchio; a user's file beside the output is never touched."""
    urdf = tmp_path / "finger.urdf"
    long = [f"finger_{i}_very_long_joint_name_for_test_x" for i in (1, 2, 3)]
    assert all(len(n) == 40 for n in long)
    links = "".join(
        f'<link name="l{i}"><inertial><mass value="{0.3 * i}"/><origin xyz="0.05 0.01 0"/>'
        f'<inertia ixx="0.001" iyy="0.002" izz="0.003" ixy="0" ixz="0" iyz="0"/></inertial></link>'
        for i in (1, 2, 3)
    )
    joints = "".join(
        f'<joint name="{n}" type="revolute"><parent link="l{i - 1}"/><child link="l{i}"/>'
        f'<origin xyz="0.1 0 0.02" rpy="0.3 0 0"/><axis xyz="0 1 0"/>'
        f'<limit lower="-1.5" upper="1.5" effort="2" velocity="5"/></joint>'
        for i, n in zip((1, 2, 3), long)
    )
    urdf.write_text(f'<robot name="finger"><link name="l0"/>{links}{joints}</robot>')
    mine = tmp_path / ".finger.import.toml"  # the name an earlier version probed with
    mine.write_text("# mine\n")
    toml = tmp_path / "finger.toml"
    proc = _cli("import-urdf", str(urdf), "--out", str(toml))
    assert proc.returncode == 0, proc.stderr
    assert mine.read_text() == "# mine\n"
    robot = load_robot(str(toml))
    assert all(len(m) <= 31 for m in robot.motor_names) and len(set(robot.joint_names)) == 3
    text = toml.read_text()
    assert all(f"URDF joint {n}" in text for n in long)  # the map, in the description
    pkg = tmp_path / "pkg"
    proc = _cli("generate", str(toml), "--out", str(pkg), "--precision", "double")
    assert proc.returncode == 0, proc.stderr
    assert all(f"URDF joint {n}" in (pkg / "manifest.json").read_text() for n in long)  # and in the package
    lib = CLibrary(compile_shared(pkg, tmp_path / "build", extra=REFERENCE_BUILD), pkg / "manifest.json")
    chain = load_chain(urdf, snap_rad=0.0)
    worst = compare(chain, pinocchio_chain(urdf, chain), lib, 100, seed=4)
    assert all(v < 1e-12 for k, v in worst.items() if k != "skew"), worst
