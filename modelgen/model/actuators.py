"""The motors' own dynamics on top of a route's rigid-arm model: rotor inertia and friction.

Every model here is in motor coordinates, so a rotor of inertia I_r turning with its motor angle
q_i adds 1/2 I_r q_i'^2 to the kinetic energy whatever the transmission: I_r on the diagonal of
M(q), I_r q_i'' in the inverse dynamics. Seen from the joints this is Pinocchio's ``armature``
r^2 I_r behind a gear of reduction r, and J^-T diag(I_r) J^-1 behind a non-linear transmission
of Jacobian J (tests/test_actuators.py checks both). Friction acts at the motor:
viscous b q_i' and Coulomb f_c tanh(q_i' / s), regularised as the plant file's friction.

:func:`actuated` wraps any route's model (adam's thin adapter): its expressions, its numeric
reference and its parameter regressor (one column per actuator parameter that is not zero, so
the plant and the adaptive law carry them too) gain the same terms. A description without
actuator data keeps the route's model itself, unchanged.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from modelgen.description import Robot
from modelgen.model.interfaces import DynamicsModel, ModelExpressions, Reference

# regressor parameter names of the actuators: PREFIX + motor name (never scaled with the bodies)
ACTUATOR_PARAMETERS = ("rotor_inertia", "viscous_friction", "coulomb_friction")


@dataclass(frozen=True)
class Actuators:
    names: tuple[str, ...]
    rotor_inertia: np.ndarray  # kg m^2 (kg for a linear motor)
    viscous: np.ndarray  # N m s/rad
    coulomb: np.ndarray  # N m
    smoothing: np.ndarray  # rad/s

    @classmethod
    def of(cls, robot: Robot) -> Actuators | None:
        """The description's motor data; None when every motor is a bare torque source."""
        ms = robot.data.motors
        out = cls(
            tuple(m.name for m in ms),
            np.array([m.rotor_inertia for m in ms], dtype=float),
            np.array([m.viscous_friction for m in ms], dtype=float),
            np.array([m.coulomb_friction for m in ms], dtype=float),
            np.array([m.friction_smoothing for m in ms], dtype=float),
        )
        return out if out.any else None

    @property
    def any(self) -> bool:
        return bool(np.any(self.rotor_inertia) or np.any(self.viscous) or np.any(self.coulomb))

    @property
    def has_friction(self) -> bool:
        return bool(np.any(self.viscous) or np.any(self.coulomb))

    def friction_sx(self, qd: Any) -> Any:
        terms = []
        for i in range(len(self.names)):
            t = ca.SX(0)
            if self.viscous[i]:
                t = t + self.viscous[i] * qd[i]
            if self.coulomb[i]:
                t = t + self.coulomb[i] * ca.tanh(qd[i] / self.smoothing[i])
            terms.append(t)
        return ca.vertcat(*terms)

    def friction(self, qd: ArrayLike) -> np.ndarray:
        qd = np.asarray(qd, dtype=float)
        return self.viscous * qd + self.coulomb * np.tanh(qd / self.smoothing)

    def parameters(self) -> list[tuple[str, int, float]]:
        """(name, motor, value) of every actuator parameter that is not zero: the regressor's extra columns."""
        out = []
        for kind, values in zip(ACTUATOR_PARAMETERS, (self.rotor_inertia, self.viscous, self.coulomb)):
            out += [(f"{kind}_{self.names[i]}", i, float(v)) for i, v in enumerate(values) if v]
        return out


def actuated_expressions(e: ModelExpressions, act: Actuators) -> ModelExpressions:
    Ir = ca.DM(act.rotor_inertia)
    friction = act.friction_sx(e.qd) if act.has_friction else None
    tau = e.tau + Ir * e.qdd + (friction if friction is not None else 0)
    M = e.M + ca.diag(Ir)
    note = "with the motors' rotor inertia" + (" and friction" if friction is not None else "")
    notes = dict(e.notes)
    for name in ("inverse_dynamics", "mass_matrix", "forward_dynamics"):
        notes[name] = f"{notes[name]}; {note}" if name in notes else note
    return dataclasses.replace(e, tau=tau, M=M, friction=friction, notes=notes)


class ActuatedReference:
    """The route's numeric reference plus the same actuator terms, in numpy."""

    def __init__(self, base: Reference, act: Actuators):
        self.base, self.act, self.n = base, act, base.n

    def inverse_dynamics(self, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike) -> np.ndarray:
        return self.base.inverse_dynamics(q, qd, qdd) + self.act.rotor_inertia * np.asarray(qdd) + self.act.friction(qd)

    def mass_matrix(self, q: ArrayLike) -> np.ndarray:
        return self.base.mass_matrix(q) + np.diag(self.act.rotor_inertia)

    def coriolis(self, q: ArrayLike, qd: ArrayLike) -> np.ndarray:
        return self.base.coriolis(q, qd)

    def gravity(self, q: ArrayLike) -> np.ndarray:
        return self.base.gravity(q)

    def friction(self, qd: ArrayLike) -> np.ndarray:
        return self.act.friction(qd)

    def forward_dynamics(self, q: ArrayLike, qd: ArrayLike, tau: ArrayLike) -> np.ndarray:
        rhs = np.asarray(tau) - self.coriolis(q, qd) - self.gravity(q) - self.act.friction(qd)
        return np.linalg.solve(self.mass_matrix(q), rhs)

    def mass_matrix_dot(self, q: ArrayLike, qd: ArrayLike, h: float = 1e-6) -> np.ndarray:
        return self.base.mass_matrix_dot(q, qd, h)

    def energy(self, q: ArrayLike, qd: ArrayLike) -> np.ndarray:
        qd = np.asarray(qd, dtype=float)
        return self.base.energy(q, qd) + 0.5 * np.sum(self.act.rotor_inertia * qd**2, axis=-1)


class ActuatedModel:
    """A route's model with the motors' actuator terms (see the module's doc); everything else is the route's."""

    def __init__(self, base: DynamicsModel, act: Actuators):
        self.base, self.actuators = base, act

    def __getattr__(self, name: str) -> Any:  # the route's own attributes (robot, timings, motor, ...)
        return getattr(self.base, name)

    @property
    def n(self) -> int:
        return self.base.n

    @property
    def route(self) -> str:
        return self.base.route

    @property
    def reference_label(self) -> str:
        return self.base.reference_label + " with the motors' rotor inertia and friction"

    @cached_property
    def reference(self) -> ActuatedReference:
        return ActuatedReference(self.base.reference, self.actuators)

    @cached_property
    def expressions(self) -> ModelExpressions:
        return actuated_expressions(self.base.expressions, self.actuators)

    def parameter_regressor(self) -> tuple[ca.Function, np.ndarray, list[str]]:
        """The route's Y(q, qd, v, a) with a column per actuator parameter: I_r a_i, b v_i and
        f_c tanh(qd_i / s) in row i, so that Y delta is the actuated M a + C v + G + friction."""
        Y, delta, names = self.base.parameter_regressor()
        n = self.n
        q, qd, v, a = (ca.SX.sym(x, n) for x in ("q", "qd", "v", "a"))
        cols = [Y(q, qd, v, a)]
        extra_names, extra_values = [], []
        for name, i, value in self.actuators.parameters():
            col = ca.SX.zeros(n, 1)
            if name.startswith("rotor_inertia"):
                col[i] = a[i]
            elif name.startswith("viscous_friction"):
                col[i] = v[i]
            else:
                col[i] = ca.tanh(qd[i] / self.actuators.smoothing[i])
            cols.append(col)
            extra_names.append(name)
            extra_values.append(value)
        f = ca.Function("Y_actuated", [q, qd, v, a], [ca.horzcat(*cols)])
        return f, np.concatenate([np.asarray(delta, dtype=float), extra_values]), [*names, *extra_names]


def actuated(model: DynamicsModel) -> DynamicsModel:
    """``model`` with its robot's actuator terms, or ``model`` itself when the motors have none."""
    act = Actuators.of(model.robot)
    return model if act is None else ActuatedModel(model, act)


__all__ = ["ACTUATOR_PARAMETERS", "ActuatedModel", "Actuators", "actuated"]
