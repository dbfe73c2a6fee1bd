"""The links of a TOML description as a serial chain (``urdf.Chain``): the joint-space robot without
its transmissions and drive bodies, for the recursive Newton-Euler route and for peers such as
Pinocchio that know only serial chains of one-axis joints.

A description's link frame turns by an integer combination of joint angles (the SPRINTA's forearm
by elbow - shoulder, its absolute pitch); a chain joint turns by one coordinate relative to its
parent. So the chain's coordinates are ``A @ theta``, one row of A per link frame, and the joint
torques are ``A.T @ tau_chain``. A must be square and invertible: each link frame adds one
degree of freedom.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from modelgen.description.robot import Robot, frame_axis, rotation_matrix
from modelgen.description.urdf import Chain, ChainBody, ChainJoint, Inertial, matrix3, vector3
from modelgen.errors import ModelgenError


@dataclass(frozen=True)
class LinkChain:
    chain: Chain
    coordinates: np.ndarray  # A: chain coordinates = A @ joint angles (rows: chain joints)

    def chain_state(self, theta: np.ndarray, rate: np.ndarray, accel: np.ndarray) -> tuple[np.ndarray, ...]:
        A = self.coordinates
        return theta @ A.T, rate @ A.T, accel @ A.T

    def joint_torques(self, tau_chain: np.ndarray) -> np.ndarray:
        return tau_chain @ self.coordinates


def link_chain(robot: Robot) -> LinkChain:
    """The description's link frames (those moved by joints) and the bodies on them, in chain order."""
    d = robot.data
    source = str(robot.source)
    joints = list(robot.joint_names)
    links = [f for f in d.frames if set(f.angle) <= set(joints)]
    order, parent = [], "base"
    remaining = {f.name: f for f in links}
    while remaining:
        children = [f for f in remaining.values() if f.parent == parent]
        if len(children) != 1:
            raise ModelgenError(
                f"{source}: field 'frames': the link frames are not a serial chain "
                f"({len(children)} link frames have parent '{parent}')"
            )
        order.append(children[0])
        parent = children[0].name
        del remaining[parent]
    A = np.array([[float(f.angle.get(j, 0)) for j in joints] for f in order])
    if A.shape[0] != A.shape[1] or abs(np.linalg.det(A)) < 0.5:
        raise ModelgenError(
            f"{source}: field 'frames': the link frames' angles are not one new joint coordinate each "
            f"({A.shape[0]} link frames for {len(joints)} joints)"
        )
    sliding = {j.name for j in d.joints if j.kind == "prismatic"}
    chain_joints, bodies = [], []
    for f in order:
        R = rotation_matrix(f.fixed_rotation, source, f"frames ({f.name}).fixed_rotation")
        chain_joints.append(
            ChainJoint(
                f.name,
                "prismatic" if set(f.angle) & sliding else "revolute",
                matrix3(R),
                vector3(f.translation),
                vector3(frame_axis(f)),
                None,
                None,
                None,
                None,
            )
        )
        total = Inertial(0.0, np.zeros(3), np.zeros((3, 3)))
        names = []
        for b in d.bodies:
            if b.frame != f.name:
                continue
            Rb = rotation_matrix(b.rotation, source, f"bodies ({b.name}).rotation")
            part = Inertial(b.mass, np.array(b.cog, dtype=float), np.array(b.inertia, dtype=float))
            total = total + part.moved(Rb, np.zeros(3))
            names.append(b.name)
        bodies.append(
            ChainBody(
                total.mass,
                vector3(total.com),
                matrix3(total.inertia),
                tuple(names),
            )
        )
    chain = Chain(
        robot.name,
        source,
        "base",
        order[-1].name,
        tuple(chain_joints),
        tuple(bodies),
        gravity=d.robot.gravity_vector,
    )
    return LinkChain(chain, A)
