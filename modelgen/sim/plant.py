"""The reference plant: the rigid motor-coordinate model plus the elements of a plant profile.

One CasADi function advances the plant over a controller sample,

    segment(x, tau_steps, theta) -> x after each plant step (RK4 at plant_dt),

with the torque command per plant step (a delayed command changes part-way through a sample)
and a parameter vector theta (friction, amplifier, torque-speed, torsion and the inertial
parameters delta of eq. 20), so that calibration and Monte Carlo studies vary the plant without
rebuilding it. The rigid dynamics come from the parameter-linear regressor of the symbolic model
(tau = Y(q, qd, v, a) delta): M(q) columns are Y(q, 0, 0, e_j) delta - G(q), the bias C(q, qd) qd
+ G(q) is Y(q, qd, qd, 0) delta, so scaled masses and a payload are a different delta, not a new
derivation. Tests check this route against the generated forward dynamics.

State x: motor angles and velocities; with ``torsion`` the arm side's angles and velocities
follow (each motor rotor is joined to the arm through a spring and damper); with an
``amplifier`` the lagged torques come last.
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np

from modelgen.control.laws import regressor_full
from modelgen.description import Robot
from modelgen.description.plant_file import PlantProfile
from modelgen.model.actuators import ACTUATOR_PARAMETERS
from modelgen.model.dynamics import PARAMETER_NAMES, body_parameters
from modelgen.model.interfaces import DynamicsModel
from modelgen.model.spec import FunctionSpec, ldlt_solve
from modelgen.verify.c_library import cached_shared_library


@dataclass(frozen=True)
class StateLayout:
    n: int
    torsion: bool
    amplifier: bool

    @property
    def size(self) -> int:
        return self.n * (2 + (2 if self.torsion else 0) + (1 if self.amplifier else 0))

    def motor_q(self, x: np.ndarray) -> np.ndarray:
        return x[..., : self.n]

    def motor_qd(self, x: np.ndarray) -> np.ndarray:
        return x[..., self.n : 2 * self.n]

    def arm_q(self, x: np.ndarray) -> np.ndarray:
        """The arm side's motor-coordinate angles (the motor's own without a torsional mode)."""
        return x[..., 2 * self.n : 3 * self.n] if self.torsion else x[..., : self.n]


# The plant elements' numbers in theta, by name: (name, size, the profile's value; an element a profile
# leaves out takes the value that switches it off). The inertial parameters follow them.
PLANT_PARAMETERS: tuple[tuple[str, str, Callable[[PlantProfile], Any]], ...] = (
    ("coulomb", "per motor", lambda p: p.friction.coulomb if p.friction else 0.0),  # N m
    ("viscous", "per motor", lambda p: p.friction.viscous if p.friction else 0.0),  # N m s/rad
    ("smoothing", "one", lambda p: p.friction.smoothing if p.friction else 1.0),  # rad/s
    ("amplifier_rad_s", "one", lambda p: 2 * math.pi * p.amplifier_bandwidth_hz if p.amplifier_bandwidth_hz else 0.0),
    ("torque_drop", "one", lambda p: p.torque_drop_at_velocity_limit),  # fraction at the velocity limit
    ("stiffness", "per motor", lambda p: p.torsion.stiffness if p.torsion else 0.0),  # N m/rad
    ("damping", "per motor", lambda p: p.torsion.damping if p.torsion else 0.0),  # N m s/rad
    ("rotor_inertia", "per motor", lambda p: p.torsion.motor_inertia if p.torsion else 1.0),  # kg m^2
)


def _point_inertia(mass: float, r: np.ndarray) -> np.ndarray:
    """Inertia about the origin of a point mass at r: m (|r|^2 E - r r^T), the parallel-axis term."""
    return mass * (float(r @ r) * np.eye(3) - np.outer(r, r))


class SteppedPlant:
    """What every plant offers the sample loops: one RK4 step ``_step`` (x, tau, theta) -> x, as
    CasADi's C for a loop written in C, and as a segment of steps, compiled."""

    plant_dt: float
    _compiled: dict[int, ca.Function]

    @property
    def _step(self) -> ca.Function:
        raise NotImplementedError

    def step_source(self, name: str = "plant_step") -> str:
        """One RK4 plant step, (x, tau, theta) -> x after one plant_dt, as CasADi's C function ``name``
        (for loops written in C: modelgen.sim.profile_loop)."""
        f = ca.Function(name, self._step.sx_in(), self._step.call(self._step.sx_in()))
        cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        cg.add(f)
        return cg.dump()

    def segment(self, steps: int) -> ca.Function:
        """(x, tau per plant step (n x steps), theta) -> the state after each step (size x steps)."""
        return self._step.mapaccum("plant_segment", steps, [0], [0])

    def compiled_segment(self, steps: int) -> ca.Function:
        """:meth:`segment` as C compiled once per content (CasADi's code generator, gcc -O2) and
        loaded; the build is cached on disk by the hash of its source (``plants`` in the cache root),
        so workers and later runs reuse it. Falls back to the interpreted function where no C
        compiler is found."""
        if steps in self._compiled:
            return self._compiled[steps]
        seg = self.segment(steps)
        if shutil.which("gcc") is None:
            self._compiled[steps] = seg
            return seg
        cg = ca.CodeGenerator(f"{seg.name()}.c", {"with_header": False})
        cg.add(seg)
        lib = cached_shared_library({"plant.c": cg.dump().encode()}, "plants")
        self._compiled[steps] = ca.external(seg.name(), str(lib))
        return self._compiled[steps]


class Plant(SteppedPlant):
    """A robot's plant under one profile (see the module docstring)."""

    def __init__(self, robot: Robot, model: DynamicsModel, profile: PlantProfile, plant_dt: float = 1e-5):
        self.robot, self.model, self.profile, self.plant_dt = robot, model, profile, plant_dt
        self.layout = StateLayout(robot.n, profile.torsion is not None, profile.amplifier_bandwidth_hz is not None)
        self._compiled: dict[int, ca.Function] = {}  # plant steps per segment -> compiled segment

    def variant(self, profile: PlantProfile) -> Plant:
        """The plant under another profile, sharing what does not depend on its numbers (the regressor
        and, when the state layout is the same, the compiled step)."""
        other = Plant(self.robot, self.model, profile, self.plant_dt)
        if "_regressor" in self.__dict__:
            other.__dict__["_regressor"] = self.__dict__["_regressor"]
        if other.layout == self.layout:
            if "_step" in self.__dict__:
                other.__dict__["_step"] = self.__dict__["_step"]
            other._compiled = self._compiled
        return other

    # --- parameters --------------------------------------------------------------------------
    @cached_property
    def _regressor(self) -> tuple[ca.Function, np.ndarray, list[str]]:
        return regressor_full(self.model)

    def parameters_with(self, inertial: Mapping[str, float], profile: PlantProfile | None = None) -> np.ndarray:
        """The profile's parameters (:meth:`parameters`) with the named inertial ones (the regressor's
        column names: ``m_link2``, ``Izz_torso``, ...) set to these values, the others kept: another
        mass distribution of the same robot on this plant."""
        theta = np.array(self.parameters(profile), dtype=float)
        delta = self.named(theta)["inertial"]  # a view into theta
        for k, name in enumerate(self._regressor[2]):
            if name in inertial:
                delta[k] = inertial[name]
        return theta

    def inertial_parameters(self, profile: PlantProfile | None = None) -> np.ndarray:
        """delta (the regressor's parameters) of the profile: every body scaled, plus the payload."""
        profile = profile or self.profile
        _, delta0, names = self._regressor
        # the bodies scale; the motors' rotor inertia and friction (model/actuators.py) do not
        body = np.array([not n.startswith(ACTUATOR_PARAMETERS) for n in names])
        delta = np.where(body, delta0 * profile.inertia_scale, delta0)
        if profile.cog_shift_m:
            delta = self._shift_cogs(delta, profile.cog_shift_m, profile.inertia_scale, names)
        if profile.payload_kg:
            delta = delta + self._payload(profile.payload_kg, names)
        return delta

    def _shift_cogs(
        self, delta: np.ndarray, shifts: tuple[tuple[float, float, float], ...], scale: float, names: list[str]
    ) -> np.ndarray:
        """delta with each body's COG moved by its shift and its inertia about the COG kept: m c gains
        m d and the inertia about the frame origin the parallel-axis change. The body's full ten
        parameters come from the description (the regressor keeps only those that act)."""
        out = delta.copy()
        index = {name: i for i, name in enumerate(names)}
        for body, d in zip(self.robot.data.bodies, shifts):
            full = np.array([float(v) for v in body_parameters(body, self.robot)]) * scale
            m, c = full[0], full[1:4] / full[0]

            c2 = c + np.array(d)
            dI = _point_inertia(m, c2) - _point_inertia(m, c)
            change = [0.0, *(m * np.array(d)), dI[0, 0], dI[0, 1], dI[0, 2], dI[1, 1], dI[1, 2], dI[2, 2]]
            for p, v in zip(PARAMETER_NAMES, change):
                i = index.get(f"{p}_{body.name}")
                if i is not None:
                    out[i] += v
        return out

    def _payload(self, mass: float, names: list[str]) -> np.ndarray:
        """A point mass at the end point, added to the first body in the end point's frame."""
        end = self.robot.end_point
        body = next((b for b in self.robot.data.bodies if b.frame == end.frame), None)
        if body is None:
            from modelgen.errors import DescriptionError

            raise DescriptionError(
                str(self.robot.source), "end_point.frame", "no body moves with it to carry a payload"
            )
        r = np.array(end.position, dtype=float)
        inertia = _point_inertia(mass, r)
        values = [
            mass,
            *(mass * r),
            inertia[0, 0],
            inertia[0, 1],
            inertia[0, 2],
            inertia[1, 1],
            inertia[1, 2],
            inertia[2, 2],
        ]
        extra = dict(zip((f"{p}_{body.name}" for p in PARAMETER_NAMES), values))
        return np.array([extra.get(name, 0.0) for name in names])

    @property
    def parameter_layout(self) -> tuple[tuple[str, int], ...]:
        """The names and sizes of theta's parts, in the order they are packed (PLANT_PARAMETERS, then
        the inertial parameters of the regressor)."""
        n = self.robot.n
        sizes = {"per motor": n, "one": 1}
        return tuple((name, sizes[size]) for name, size, _ in PLANT_PARAMETERS) + (
            ("inertial", len(self._regressor[1])),
        )

    def parameters(self, profile: PlantProfile | None = None) -> np.ndarray:
        """theta: the profile's numbers, each part by its name, packed in :attr:`parameter_layout`'s order."""
        p = profile or self.profile
        n = self.robot.n
        values = {name: np.broadcast_to(np.asarray(of(p), dtype=float), (n,) if size == "per motor" else (1,))
                  for name, size, of in PLANT_PARAMETERS}  # fmt: skip
        values["inertial"] = self.inertial_parameters(p)
        return np.concatenate([values[name] for name, _ in self.parameter_layout]).astype(float)

    def named(self, theta: Any) -> dict[str, Any]:
        """theta's parts by name (the inverse of :meth:`parameters`)."""
        out, k = {}, 0
        for name, size in self.parameter_layout:
            out[name] = theta[k : k + size]
            k += size
        return out

    # --- dynamics ----------------------------------------------------------------------------
    def _rigid(self, q, qd, tau, delta):
        """qdd of the rigid arm under motor-coordinate torques tau (regressor route)."""
        Y = self._regressor[0]
        n = self.robot.n
        zero = ca.SX.zeros(n, 1)
        G = ca.mtimes(Y(q, zero, zero, zero), delta)
        cols = []
        for j in range(n):
            e = ca.DM.zeros(n, 1)
            e[j] = 1.0
            cols.append(ca.mtimes(Y(q, zero, zero, e), delta) - G)
        M = ca.horzcat(*cols)
        bias = ca.mtimes(Y(q, qd, qd, zero), delta)
        return ldlt_solve(M, tau - bias)

    def _derivative(self, x, tau_cmd, theta):
        n, lay = self.robot.n, self.layout
        p = self.named(theta)
        coulomb, viscous, smoothing = p["coulomb"], p["viscous"], p["smoothing"]
        w_amp, drop = p["amplifier_rad_s"], p["torque_drop"]
        stiffness, damping, rotor = p["stiffness"], p["damping"], p["rotor_inertia"]
        delta = p["inertial"]
        q, qd = x[:n], x[n : 2 * n]
        tau_in = x[lay.size - n :] if lay.amplifier else tau_cmd
        vmax = ca.DM(self.robot.velocity_limits)
        tau = tau_in * (1.0 - drop * ca.fabs(qd) / vmax)  # the drive's torque at this speed
        friction = coulomb * ca.tanh(qd / smoothing) + viscous * qd
        parts = [qd]
        if lay.torsion:
            ql, qdl = x[2 * n : 3 * n], x[3 * n : 4 * n]
            spring = stiffness * (q - ql) + damping * (qd - qdl)
            parts.append((tau - friction - spring) / rotor)
            parts += [qdl, self._rigid(ql, qdl, spring, delta)]
        else:
            parts.append(self._rigid(q, qd, tau - friction, delta))
        if lay.amplifier:
            parts.append(w_amp * (tau_cmd - tau_in))
        return ca.vertcat(*parts)

    @cached_property
    def _step(self) -> ca.Function:
        lay, n, h = self.layout, self.robot.n, self.plant_dt
        x = ca.SX.sym("x", lay.size)
        tau = ca.SX.sym("tau", n)
        theta = ca.SX.sym("theta", len(self.parameters()))

        def f(s):
            return self._derivative(s, tau, theta)

        k1 = f(x)
        k2 = f(x + h / 2 * k1)
        k3 = f(x + h / 2 * k2)
        k4 = f(x + h * k3)
        # one evaluation of each shared subexpression (the regressor's trig terms recur across the
        # columns of M and the four stages): 29 % fewer operations for the SPRINTA's calibrated plant
        return ca.Function("plant_step", [x, tau, theta], [ca.cse(x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4))])

    def initial_state(self, q0: np.ndarray) -> np.ndarray:
        """At rest at motor angles q0 (the arm side aligned, no torque)."""
        n, lay = self.robot.n, self.layout
        x = np.zeros(lay.size)
        x[:n] = q0
        if lay.torsion:
            x[2 * n : 3 * n] = q0
        return x

    def static_deflection(self, x: np.ndarray) -> np.ndarray:
        """With torsion, shift the arm side so the spring holds gravity at rest (a start without a jolt)."""
        if not self.layout.torsion:
            return x
        n = self.robot.n
        t = self.profile.torsion
        assert t is not None
        g = self.model.reference.gravity(x[:n]) * self.profile.inertia_scale
        x = x.copy()
        x[2 * n : 3 * n] = x[:n] - g / np.array(t.stiffness)
        return x


class RigidPlant(SteppedPlant):
    """The description's rigid model as a plant: the generated forward dynamics (the model catalogue's
    ``forward_dynamics``) under RK4, with ideal actuation and sensing (the ideal profile: no delay,
    no noise) and no parameters. It offers what the sample loops use of :class:`Plant`, so the Python
    loop and the C loop run it as they run a profile."""

    def __init__(self, robot: Robot, specs: list[FunctionSpec], plant_dt: float = 1e-5):
        self.robot, self.plant_dt = robot, plant_dt
        self.profile = PlantProfile("rigid", note="the description's rigid model, ideal actuation and sensing")
        self.layout = StateLayout(robot.n, False, False)
        self._forward_dynamics = {s.name: s for s in specs}["forward_dynamics"].function
        self._compiled: dict[int, ca.Function] = {}

    def parameters(self, profile: PlantProfile | None = None) -> np.ndarray:
        return np.zeros(0)

    @cached_property
    def _step(self) -> ca.Function:
        n, h, fd = self.robot.n, self.plant_dt, self._forward_dynamics
        x, tau, theta = ca.SX.sym("x", 2 * n), ca.SX.sym("tau", n), ca.SX.sym("theta", 0)

        def f(s: ca.SX) -> ca.SX:
            return ca.vertcat(s[n:], fd(s[:n], s[n:], tau))

        k1 = f(x)
        k2 = f(x + h / 2 * k1)
        k3 = f(x + h / 2 * k2)
        k4 = f(x + h * k3)
        return ca.Function("plant_step", [x, tau, theta], [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])

    def initial_state(self, q0: np.ndarray) -> np.ndarray:
        return np.concatenate([q0, np.zeros_like(q0)])

    def static_deflection(self, x: np.ndarray) -> np.ndarray:
        return x


SimulatedPlant = Plant | RigidPlant


__all__ = ["Plant", "RigidPlant", "SimulatedPlant", "StateLayout", "SteppedPlant"]
