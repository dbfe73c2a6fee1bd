"""Deterministic samples of robot states inside the description's ranges."""

from __future__ import annotations

import numpy as np

from modelgen.description import Robot
from modelgen.model.transmission import GimbalDrive, Transmissions


def random_motor_states(
    robot: Robot, count: int, seed: int = 0, near_dead_points: float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q, qd, qdd) arrays of shape (count, n) with joint angles uniform inside the joint ranges.

    ``near_dead_points`` is the fraction of samples whose gimbal-drive inputs are put within
    0.01 rad of a dead point (the ends of the branch, where the reduction ratio vanishes).
    """
    rng = np.random.default_rng(seed)
    trans = Transmissions(robot)
    ranges = robot.joint_ranges
    theta = rng.uniform(ranges[:, 0], ranges[:, 1], size=(count, robot.n))
    q = trans.motor_angles(theta)
    n_dead = int(round(near_dead_points * count))
    if n_dead:
        u = trans.inputs(q[:n_dead])
        for i, it in enumerate(trans.items):
            if isinstance(it.law, GimbalDrive):
                lo, hi = it.law.branch
                end = np.where(rng.random(n_dead) < 0.5, lo, hi)
                inside = np.where(end == lo, 1.0, -1.0)
                u[:, i] = end + inside * rng.uniform(1e-6, 0.01, n_dead)
        q[:n_dead] = (u - trans.offsets) @ np.linalg.inv(trans.B).T
    vmax = robot.velocity_limits
    qd = rng.uniform(-vmax, vmax, size=(count, robot.n))
    qdd = rng.uniform(-10 * vmax, 10 * vmax, size=(count, robot.n))
    return q, qd, qdd


def workspace_grid(robot: Robot, points: int) -> np.ndarray:
    """Motor angles on a regular grid of joint angles (endpoints included), shape (points^n, n)."""
    trans = Transmissions(robot)
    axes = [np.linspace(lo, hi, points) for lo, hi in robot.joint_ranges]
    theta = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, robot.n)
    return trans.motor_angles(theta)
