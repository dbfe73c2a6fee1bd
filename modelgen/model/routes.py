"""Which derivation route a description takes: the registry of routes and the choice.

- ``lagrange`` (model/dynamics.py): Euler-Lagrange in SymPy, expanded trig polynomials, the
  symbolic regressor, drive bodies; exact and small for a few joints, but its cost grows 5-12x per
  joint.
- ``newton_euler`` (model/newton_euler_model.py): the recursive Newton-Euler algorithm in CasADi on
  the link chain, through the same transmissions; cost about n^2, no regressor, no drive bodies.

``auto`` (the default) takes the Lagrangian route up to LAGRANGE_MAX_JOINTS joints, where it is
affordable and serves as the independent check of the other route, and wherever the other route
cannot go (drive bodies); Newton-Euler beyond.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from modelgen.description import Robot
from modelgen.errors import DescriptionError
from modelgen.model.chain_reference import ChainReference
from modelgen.model.dynamics import Model, derive
from modelgen.model.newton_euler_model import NewtonEulerModel, newton_euler_problem
from modelgen.model.reference import ReferenceModel

LAGRANGE_MAX_JOINTS = 3  # UR5: 3 joints 1.8 s, 4 joints 12.7 s, 5 joints 647 s through the TOML route

DynamicsModel = Model | NewtonEulerModel
Reference = ReferenceModel | ChainReference  # a route's numeric model (``model.reference``)


def _newton_euler(robot: Robot) -> NewtonEulerModel:
    t0 = time.perf_counter()
    model = NewtonEulerModel(robot)
    _ = model.links
    model.timings["link_chain"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    _ = model.expressions
    model.timings["newton_euler"] = time.perf_counter() - t0
    return model


ROUTES: dict[str, Callable[[Robot], Any]] = {"lagrange": derive, "newton_euler": _newton_euler}


def route_name(robot: Robot) -> str:
    """The route ``robot`` takes: its ``robot.derivation``, or for ``auto`` the rule above."""
    choice = robot.data.robot.derivation
    problem = newton_euler_problem(robot)
    if choice == "newton_euler" and problem is not None:
        raise DescriptionError(str(robot.source), "robot.derivation", f"newton_euler is not possible here: {problem}")
    if choice == "auto":
        return "lagrange" if robot.n <= LAGRANGE_MAX_JOINTS or problem is not None else "newton_euler"
    return choice


def derive_model(robot: Robot) -> DynamicsModel:
    """The full motor-coordinate model of ``robot`` by its route."""
    return ROUTES[route_name(robot)](robot)


__all__ = ["DynamicsModel", "Reference", "LAGRANGE_MAX_JOINTS", "ROUTES", "derive_model", "route_name"]
