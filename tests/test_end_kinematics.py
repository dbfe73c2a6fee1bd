"""Kinematics in C (issue 22): the end frame's pose, its geometric Jacobian and J'(q, qd) qd, in double
and float32, against Pinocchio's joint placement, ``getJointJacobian`` and classical acceleration at
1,000 random states, on the UR5 and the Panda (URDFs given as ROBOT) and on the SCARA of
tests/robots (behind gears, with a linear quill), carried through the transmissions; float32 within
its derived rounding bound."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from codegen_support import REFERENCE_BUILD

from modelgen.codegen import package_files
from modelgen.description import load_robot
from modelgen.model.bundle import DerivedModel
from modelgen.model.sampling import random_motor_states
from modelgen.model.transmission import Transmissions
from modelgen.verify.c_library import CLibrary, compile_shared, rounding_error_bound

pin = pytest.importorskip("pinocchio")
from test_urdf import REAL, robots_folder, to_pinocchio  # noqa: E402

ROBOTS = Path(__file__).parent / "robots"
STATES = 1000


def _library(derived: DerivedModel, folder: Path) -> CLibrary:
    files = package_files(derived.robot, derived.specs)
    pkg = folder / "pkg"
    for name, blob in files.items():
        (pkg / name).parent.mkdir(parents=True, exist_ok=True)
        (pkg / name).write_bytes(blob)
    return CLibrary(compile_shared(pkg, folder / "build", extra=REFERENCE_BUILD), pkg / "manifest.json")


def _pinocchio_end_frame(model, data, theta, thd):
    """Pinocchio's pose, LOCAL_WORLD_ALIGNED Jacobian and classical acceleration (zero joint
    acceleration) of the last joint's frame."""
    jid = model.njoints - 1
    qp = to_pinocchio(model, theta)
    pin.forwardKinematics(model, data, qp, thd, np.zeros(model.nv))
    M = data.oMi[jid]
    J = pin.computeJointJacobians(model, data, qp)
    J = pin.getJointJacobian(model, data, jid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    v, a = data.v[jid], data.a[jid]  # spatial, in the joint's frame
    classical = a.linear + np.cross(v.angular, v.linear)
    acc = np.concatenate([M.rotation @ classical, M.rotation @ a.angular])
    return M.rotation, M.translation, J, acc


def _check(robot, model, lib: CLibrary, derived: DerivedModel, seed: int) -> dict[str, float]:
    """Largest relative error (per state) of each function's double C against Pinocchio through the
    transmissions (linear here: qd_motor = N thd, J_motor = J diag(dtheta/dq)); and float32 against
    its bound."""
    data = model.createData()
    trans = Transmissions(robot)
    q, qd, _ = random_motor_states(robot, STATES, seed=seed)
    worst = dict.fromkeys(("R", "p", "J", "Jdot_qd"), 0.0)
    call = lambda name, *x: lib.call(f"{robot.name}_{name}", "double", *x)[1]  # noqa: E731
    for k in range(STATES):
        theta = trans.joint_angles(q[k])
        Jt = trans.jacobian(q[k])
        R, p, J, acc = _pinocchio_end_frame(model, data, theta, Jt @ qd[k])
        Rc, pc = call("end_pose", q[k])
        (Jc,) = call("end_jacobian", q[k])
        (ac,) = call("end_jacobian_dot_qd", q[k], qd[k])
        got = {"R": Rc.reshape(3, 3), "p": pc, "J": Jc.reshape(6, robot.n), "Jdot_qd": ac}
        expected = {"R": R, "p": p, "J": J @ Jt, "Jdot_qd": acc}
        for key, e in expected.items():
            worst[key] = max(worst[key], float(np.max(np.abs(got[key] - e)) / max(np.max(np.abs(e)), 1e-12)))
    specs = {s.name: s for s in derived.specs}
    x = [v.astype(np.float32).astype(np.float64) for v in (q[:200], qd[:200])]
    for name, ins in (("end_pose", x[:1]), ("end_jacobian", x[:1]), ("end_jacobian_dot_qd", x)):
        status, outs = lib.call_batch(f"{robot.name}_{name}", "float", *ins)
        assert np.all(status == 0), name
        ref_status, ref = lib.call_batch(f"{robot.name}_{name}", "double", *ins)
        bound_fn = rounding_error_bound(specs[name].function)
        for k in range(len(ins[0])):
            b = bound_fn(*[v[k] for v in ins])  # one column of every output's bounds
            bound = np.concatenate([np.array(x).ravel() for x in (b if isinstance(b, (tuple, list)) else [b])])
            exact = np.concatenate([o[k] for o in ref])
            bound = bound + np.abs(exact) * 2.0**-24 + 1e-30  # the float result's own rounding
            err = np.abs(np.concatenate([o[k] for o in outs]) - exact)
            assert np.all(err <= bound), (name, k, float(np.max(err / bound)))
    return worst


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_end_frame_kinematics_of_urdf_arms_equal_pinocchio(name, tmp_path):
    urdf_rel, _, tip, _ = REAL[name]
    urdf = tmp_path / Path(urdf_rel).name
    shutil.copy(robots_folder() / urdf_rel, urdf)
    # the URDF's chain as a model-only description, its angles as written (Pinocchio does not snap)
    (tmp_path / "arm.toml").write_text(
        f'[robot]\nname = "{name}"\ngravity = 9.81\n\n[urdf]\nfile = "{urdf.name}"\ntip = "{tip}"\nsnap = false\n'
    )
    robot = load_robot(tmp_path / "arm.toml")
    derived = DerivedModel(robot)
    lib = _library(derived, tmp_path)
    full = pin.buildModelFromUrdf(str(urdf))
    lock = [i for i in range(1, full.njoints) if full.names[i] not in robot.joint_names]
    model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
    assert [model.names[i] for i in range(1, model.njoints)] == robot.joint_names
    worst = _check(robot, model, lib, derived, seed=41)
    print(f"{name} end frame vs Pinocchio at {STATES} states: {worst}")
    assert all(v < 1e-10 for v in worst.values()), worst


def test_end_frame_kinematics_of_the_scara_behind_gears_and_a_linear_quill(tmp_path):
    for f in ("scara.toml", "scara.urdf"):
        shutil.copy(ROBOTS / f, tmp_path / f)
    robot = load_robot(tmp_path / "scara.toml")
    assert robot.linear_motors == [False, False, True, False]
    derived = DerivedModel(robot)
    lib = _library(derived, tmp_path)
    model = pin.buildModelFromUrdf(str(tmp_path / "scara.urdf"))
    worst = _check(robot, model, lib, derived, seed=42)
    print(f"SCARA end frame vs Pinocchio at {STATES} states: {worst}")
    assert all(v < 1e-10 for v in worst.values()), worst
