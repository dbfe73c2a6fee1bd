"""Forward kinematics (eq. 24-26), frames (eq. 121-125) and inverse kinematics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from modelgen.errors import OutOfRangeError
from modelgen.model.kinematics import KinematicChain


@pytest.fixture(scope="module")
def chain(sprinta):
    return KinematicChain(sprinta)


def random_joint_angles(robot, count, seed=0):
    rng = np.random.default_rng(seed)
    r = robot.joint_ranges
    return rng.uniform(r[:, 0], r[:, 1], size=(count, robot.n))


def test_end_point_is_eq_24_26(chain, sprinta):
    for wa, sh, el in random_joint_angles(sprinta, 200):
        rho = 0.4 * math.cos(sh) + 0.3 * math.cos(el)
        expected = [rho * math.cos(wa), rho * math.sin(wa), 0.4 * math.sin(sh) + 0.3 * math.sin(el)]
        np.testing.assert_allclose(chain.end_point_position([wa, sh, el]), expected, atol=1e-15)


def test_frames_are_eq_121_122_and_absolute_forearm(chain, sprinta):
    for wa, sh, el in random_joint_angles(sprinta, 50, seed=1):
        T = chain.frame_transforms([wa, sh, el])
        c1, s1 = math.cos(wa), math.sin(wa)
        R1 = np.array([[c1, 0, s1], [s1, 0, -c1], [0, 1, 0]])  # eq. 122 (0R1 = torso . fixed)
        R2 = np.array(
            [
                [c1 * math.cos(sh), -c1 * math.sin(sh), s1],
                [s1 * math.cos(sh), -s1 * math.sin(sh), -c1],
                [math.sin(sh), math.cos(sh), 0],
            ]
        )  # eq. 121
        # eq. 120 with the forearm angle absolute (decision 1): th_out-hum + th_out-for -> th_f
        R3 = np.array(
            [
                [c1 * math.cos(el), -c1 * math.sin(el), s1],
                [s1 * math.cos(el), -s1 * math.sin(el), -c1],
                [math.sin(el), math.cos(el), 0],
            ]
        )
        np.testing.assert_allclose(T["humerus"][:3, :3], R2, atol=1e-15)
        np.testing.assert_allclose(T["forearm"][:3, :3], R3, atol=1e-15)
        np.testing.assert_allclose(T["torso"][:3, :3] @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]]), R1, atol=1e-15)
        # eq. 124: the forearm frame sits at the humerus tip
        np.testing.assert_allclose(T["forearm"][:3, 3], R2 @ [0.4, 0, 0], atol=1e-15)


def test_inverse_kinematics_round_trip(chain, sprinta):
    for theta in random_joint_angles(sprinta, 60, seed=2):
        p = chain.end_point_position(theta)
        th = chain.inverse_kinematics(p)
        assert np.linalg.norm(chain.end_point_position(th) - p) < 1e-9
        r = sprinta.joint_ranges
        assert np.all(th >= r[:, 0] - 1e-9) and np.all(th <= r[:, 1] + 1e-9)


def test_inverse_kinematics_to_motor_angles(chain):
    p = np.array([0.65, 0.0, -0.1])  # straight-line test start
    q = chain.motor_angles_for_point(p)
    assert np.linalg.norm(chain.end_point_from_motors(q) - p) < 1e-9


def test_unreachable_point_fails_clearly(chain):
    with pytest.raises(OutOfRangeError, match="not reachable"):
        chain.inverse_kinematics([1.5, 0.0, 0.0])


def test_point_outside_joint_limits_fails_clearly(chain):
    # reachable with the elbow above the horizontal, which the elbow range (-120..-10 deg) forbids
    with pytest.raises(OutOfRangeError, match="outside the joint ranges"):
        chain.inverse_kinematics([0.2, 0.0, 0.6])


def test_planar2_inverse_kinematics(planar2):
    ch = KinematicChain(planar2)
    for theta in random_joint_angles(planar2, 30, seed=3):
        p = ch.end_point_position(theta)
        assert abs(p[1]) < 1e-15  # the arm moves in the base X-Z plane
        assert np.linalg.norm(ch.end_point_position(ch.inverse_kinematics(p)) - p) < 1e-9
    with pytest.raises(OutOfRangeError):
        ch.inverse_kinematics([0.5, 0.3, 0.5])  # off the arm's plane
