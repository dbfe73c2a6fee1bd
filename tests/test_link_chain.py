"""The TOML descriptions' link chains against Pinocchio: the joint-space part of the Lagrangian
derivation (the SPRINTA's and planar2's links, no transmissions, no drive bodies) equals
Pinocchio's RNEA, and Pinocchio's ABA inverts it. The chain is also what the benchmark's
Pinocchio peer runs (benchmarks/codegen.py)."""

from __future__ import annotations

import re

import numpy as np
import pytest
import sympy as sp

from modelgen.description import load_robot
from modelgen.description.link_chain import link_chain
from modelgen.errors import ModelgenError
from modelgen.model.lagrange import derive

pin = pytest.importorskip("pinocchio")


def pinocchio_model(chain):
    model = pin.Model()
    parent = 0
    joint_types = {
        (1.0, 0.0, 0.0): pin.JointModelRX,
        (0.0, 1.0, 0.0): pin.JointModelRY,
        (0.0, 0.0, 1.0): pin.JointModelRZ,
    }
    for j, b in zip(chain.joints, chain.bodies):
        placement = pin.SE3(np.array(j.rotation), np.array(j.translation))
        joint = joint_types[j.axis]() if j.axis in joint_types else pin.JointModelRevoluteUnaligned(np.array(j.axis))
        parent = model.addJoint(parent, joint, placement, j.name)
        model.appendBodyToJoint(parent, pin.Inertia(b.mass, np.array(b.com), np.array(b.inertia)), pin.SE3.Identity())
    model.gravity.linear = np.array(chain.gravity)
    return model


def joint_space_torque(robot):
    """tau = M(theta) theta'' + C(theta, theta') theta' + G(theta) of the derivation's link part."""
    m = derive(robot)
    jp = m.joint_part
    tau = m.numeric(
        jp.M * sp.Matrix([a.accel for a in jp.angles]) + jp.C * sp.Matrix([a.rate for a in jp.angles]) + jp.G
    )
    args = (
        [a.s for a in jp.angles] + [a.c for a in jp.angles] + [a.rate for a in jp.angles] + [a.accel for a in jp.angles]
    )
    fn = sp.lambdify(args, list(tau), modules="numpy")
    return lambda th, thd, thdd: np.array(fn(*np.sin(th), *np.cos(th), *thd, *thdd), dtype=float)


def _planar2_with_axes(tmp_path, first: str, second: str) -> str:
    from importlib import resources

    text = (resources.files("modelgen.description") / "robots" / "planar2.toml").read_text()
    one = 'fixed_rotation = [["x", 90.0]]\naxis = "z"'
    two = 'translation = [1.0, 0.0, 0.0]\naxis = "z"'
    assert one in text and two in text
    text = text.replace(one, f'fixed_rotation = [["x", 90.0]]\naxis = {first}')
    text = text.replace(two, f"translation = [1.0, 0.0, 0.0]\naxis = {second}")
    path = tmp_path / "tilted.toml"
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize("name", ["sprinta", "planar2", "vector-axes"])
def test_link_part_of_the_derivation_equals_pinocchio_rnea_and_aba(name, tmp_path):
    # vector axes: a negative coordinate axis and a tilted one (TOML axis = [x, y, z])
    path = _planar2_with_axes(tmp_path, "[0.0, 0.0, -1.0]", "[0.0, 0.6, 0.8]") if name == "vector-axes" else name
    robot = load_robot(path)
    links = link_chain(robot)
    model = pinocchio_model(links.chain)
    data = model.createData()
    lagrangian = joint_space_torque(robot)
    rng = np.random.default_rng(3)
    lo, hi = robot.joint_ranges[:, 0], robot.joint_ranges[:, 1]
    worst_rnea = worst_aba = 0.0
    for _ in range(200):
        th = rng.uniform(lo, hi)
        thd, thdd = rng.uniform(-2, 2, robot.n), rng.uniform(-5, 5, robot.n)
        qc, vc, ac = links.chain_state(th, thd, thdd)
        tau_pin = links.joint_torques(pin.rnea(model, data, qc, vc, ac))
        tau = lagrangian(th, thd, thdd)
        worst_rnea = max(worst_rnea, float(np.max(np.abs(tau_pin - tau)) / np.max(np.abs(tau))))
        # ABA in chain coordinates from the chain torques A^-T tau gives A theta''
        tau_chain = np.linalg.solve(links.coordinates.T, tau)
        worst_aba = max(
            worst_aba, float(np.max(np.abs(pin.aba(model, data, qc, vc, tau_chain) - ac)) / np.max(np.abs(ac)))
        )
    print(f"{name}: Lagrangian link part vs Pinocchio at 200 states: RNEA {worst_rnea:.1e}, ABA {worst_aba:.1e}")
    assert worst_rnea < 1e-12 and worst_aba < 1e-10, (worst_rnea, worst_aba)


def test_a_coordinate_axis_written_as_a_vector_derives_the_same_model(tmp_path):
    as_vectors = derive(load_robot(_planar2_with_axes(tmp_path, "[0, 0, 1]", "[0.0, 0.0, 1.0]")))
    as_letters = derive(load_robot("planar2"))
    assert as_vectors.joint_part.M == as_letters.joint_part.M and as_vectors.joint_part.G == as_letters.joint_part.G


def test_an_axis_that_is_not_a_unit_vector_is_a_clear_error(tmp_path):
    with pytest.raises(ModelgenError, match=r"frames\[1\] \(link2\)\.axis: must be x, y, z or a unit vector"):
        load_robot(_planar2_with_axes(tmp_path, '"z"', "[1.0, 1.0, 0.0]"))


def test_sprinta_forearm_turns_by_elbow_minus_shoulder():
    links = link_chain(load_robot("sprinta"))
    np.testing.assert_array_equal(links.coordinates, [[1, 0, 0], [0, 1, 0], [0, -1, 1]])
    # the drive bodies turn with the motors: they are not on the chain
    assert [b.links for b in links.chain.bodies] == [("torso",), ("humerus",), ("forearm",)]


def test_a_branched_description_is_refused(tmp_path):
    from importlib import resources

    text = (resources.files("modelgen.description") / "robots" / "planar2.toml").read_text()
    # hang the second link from the base as well: two link frames with parent 'base'
    mutated = re.sub(r'(name = "link2"[^\[]*?parent = )"link1"', r'\1"base"', text, flags=re.S)
    assert mutated != text
    path = tmp_path / "branched.toml"
    path.write_text(mutated)
    with pytest.raises(ModelgenError, match="not a serial chain"):
        link_chain(load_robot(str(path)))
