"""Plausibility of a derived model: what a description's numbers imply that its author would not
have meant (a likely unit mistake), reported as warnings."""

from __future__ import annotations

import numpy as np

from modelgen.description.robot import DirectTransmission
from modelgen.model.interfaces import DynamicsModel
from modelgen.model.transmission import Transmissions


def gravity_warnings(model: DynamicsModel) -> list[str]:
    """A warning when holding the arm still at mid-range needs more than a motor's torque limit."""
    robot = model.robot
    q = Transmissions(robot).motor_angles(robot.joint_ranges.mean(axis=1))
    g = np.abs(model.reference.gravity(q))
    limits = robot.torque_limits
    over = [(n, v, lim) for n, v, lim in zip(robot.motor_names, g, limits) if v > lim]
    if over:
        sliding = {j.name for j in robot.data.joints if j.kind == "prismatic"}
        # a motor driving a prismatic joint directly pushes (N); through a gear it turns (N m)
        pushing = {
            m
            for t in robot.data.transmissions
            if t.joint in sliding and isinstance(t, DirectTransmission)
            for m in t.input
        }
        held = ", ".join(f"{n} {v:.3g} {'N' if n in pushing else 'N m'} (limit {lim:g})" for n, v, lim in over)
        return [
            f"{robot.source}: bodies: holding the arm at the mid-range pose needs {held}: the motors cannot "
            "hold it against gravity (masses in g or lengths in mm entered as kg and m?)"
        ]
    return []
