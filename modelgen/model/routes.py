"""Which derivation route a description takes: the registry of routes and the choice.

- ``lagrange`` (model/dynamics.py, model/lagrange.py): Euler-Lagrange in SymPy, expanded trig polynomials, the
  symbolic regressor, drive bodies; exact and small for a few joints, but its cost grows 5-12x per
  joint.
- ``newton_euler`` (model/newton_euler_model.py): the recursive Newton-Euler algorithm in CasADi on
  the link chain, through the same transmissions; cost about n^2, the regressor from the
  recursion's parameter-linear form, prismatic joints, no drive bodies.

``auto`` (the default) takes the Lagrangian route up to LAGRANGE_MAX_JOINTS joints when every link
frame is turned by quarter turns about coordinate axes (the SPRINTA, planar2: there it is
affordable, exact and the independent check of the other route), and wherever the other route
cannot go (drive bodies); Newton-Euler otherwise. Arbitrary rotations make the Lagrangian
polynomials dense: a random three-joint chain had not finished after 11 minutes.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from modelgen.description import Robot
from modelgen.description.robot import frame_axis, rotation_matrix
from modelgen.errors import DescriptionError
from modelgen.model.actuators import actuated
from modelgen.model.interfaces import DynamicsModel, Reference
from modelgen.model.lagrange import derive
from modelgen.model.newton_euler_model import NewtonEulerModel, newton_euler_problem

LAGRANGE_MAX_JOINTS = 3  # UR5: 3 joints 1.8 s, 4 joints 12.7 s, 5 joints 647 s through the TOML route


def _newton_euler(robot: Robot) -> NewtonEulerModel:
    t0 = time.perf_counter()
    model = NewtonEulerModel(robot)
    _ = model.links
    model.timings["link_chain"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    _ = model.expressions
    model.timings["newton_euler"] = time.perf_counter() - t0
    return model


ROUTES: dict[str, Callable[[Robot], DynamicsModel]] = {"lagrange": derive, "newton_euler": _newton_euler}


def lagrange_problem(robot: Robot) -> str | None:
    """Why the Lagrangian route cannot take ``robot`` (its trig polynomials know only angles), or None."""
    sliding = [j.name for j, p in zip(robot.data.joints, robot.prismatic) if p]
    return f"prismatic joints ({', '.join(sliding)})" if sliding else None


def quarter_turn_frames(robot: Robot) -> bool:
    """Whether every frame's fixed rotation has entries 0 and +/-1 and every axis is a coordinate axis."""
    for fr in robot.data.frames:
        R = rotation_matrix(fr.fixed_rotation, str(robot.source), fr.name)
        axis = frame_axis(fr)
        for values in (R.ravel(), axis):
            if np.any(np.min(np.abs(np.abs(values)[:, None] - np.array([0.0, 1.0])), axis=1) > 1e-12):
                return False
    return True


def route_name(robot: Robot) -> str:
    """The route ``robot`` takes: its ``robot.derivation``, or for ``auto`` the rule above
    (prismatic joints: Newton-Euler at any size)."""
    choice = robot.data.robot.derivation
    problems = {"newton_euler": newton_euler_problem(robot), "lagrange": lagrange_problem(robot)}
    if choice != "auto" and problems[choice] is not None:
        raise DescriptionError(
            str(robot.source), "robot.derivation", f"{choice} is not possible here: {problems[choice]}"
        )
    if choice == "auto":
        if problems["lagrange"] is not None:
            choice = "newton_euler"
        else:
            small = robot.n <= LAGRANGE_MAX_JOINTS and quarter_turn_frames(robot)
            choice = "lagrange" if small or problems["newton_euler"] else "newton_euler"
        if problems[choice] is not None:
            raise DescriptionError(str(robot.source), "joints", f"no derivation route: {problems[choice]} and "
                                   f"{problems['newton_euler' if choice == 'lagrange' else 'lagrange']}")  # fmt: skip
    return choice


def derive_model(robot: Robot) -> DynamicsModel:
    """The full motor-coordinate model of ``robot`` by its route, with its motors' rotor inertia
    and friction where the description gives them (model/actuators.py)."""
    return actuated(ROUTES[route_name(robot)](robot))


__all__ = ["DynamicsModel", "Reference", "LAGRANGE_MAX_JOINTS", "ROUTES", "derive_model", "route_name"]
