"""What every derivation route hands on, as types: the set of CasADi expressions a route derives
(``ModelExpressions``) and the protocols of a derived model and of its numeric reference. Nothing
here derives; the routes (model/lagrange.py, model/newton_euler_model.py) implement these, the
catalogue (model/catalogue.py) turns an expression set into generated-function specs."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:
    from modelgen.description import Robot


@dataclass(frozen=True)
class ModelExpressions:
    """One route's model of ``n`` motors as CasADi SX, all in motor coordinates (rad, rad/s,
    rad/s^2, N m). Matrices are n x n. ``velocity_terms(sm)`` gives a simplified model's torque
    without its gravity part, written in this route's inputs (each route translates its own
    symbols; the catalogue adds the gravity variant). ``notes`` add, per function name, which
    algorithm a route chose (it goes into that function's doc)."""

    route: str
    q: ca.SX
    qd: ca.SX
    qdd: ca.SX
    tau: ca.SX
    M: ca.SX
    C: ca.SX
    G: ca.SX
    velocity_terms: Callable[[Any], ca.SX]
    # what a joint-space chain has no use for (``modelgen urdf`` packages): left out there
    coriolis: ca.SX | None = None
    theta: ca.SX | None = None
    J: ca.SX | None = None
    end_point: ca.SX | None = None
    end_rotation: ca.SX | None = None  # 3x3: the end point frame's orientation in the base frame
    friction: ca.SX | None = None  # the motors' friction torque F(qd), part of tau (model/actuators.py)
    notes: dict[str, str] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.q.numel())


class Reference(Protocol):
    """A route's numeric model (numpy), computed independently of the CasADi graph."""

    n: int

    def inverse_dynamics(self, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike) -> np.ndarray: ...

    def mass_matrix(self, q: ArrayLike) -> np.ndarray: ...

    def coriolis(self, q: ArrayLike, qd: ArrayLike) -> np.ndarray: ...

    def gravity(self, q: ArrayLike) -> np.ndarray: ...

    def forward_dynamics(self, q: ArrayLike, qd: ArrayLike, tau: ArrayLike) -> np.ndarray: ...

    def mass_matrix_dot(self, q: ArrayLike, qd: ArrayLike, h: float = 1e-6) -> np.ndarray: ...

    def energy(self, q: ArrayLike, qd: ArrayLike) -> np.ndarray: ...


class DynamicsModel(Protocol):
    """A derived full model, whichever route made it."""

    robot: Robot
    timings: dict[str, float]

    @property
    def n(self) -> int: ...

    @property
    def route(self) -> str: ...

    @property
    def reference_label(self) -> str: ...

    @property
    def reference(self) -> Reference: ...

    @property
    def expressions(self) -> ModelExpressions: ...

    def parameter_regressor(self) -> tuple[ca.Function, np.ndarray, list[str]]: ...


__all__ = ["DynamicsModel", "ModelExpressions", "Reference"]
