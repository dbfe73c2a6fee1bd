"""The controller registry: one spec per control law of the thesis.

Everything that depends on which law a controller runs reads its spec: the CasADi step
(:mod:`modelgen.control.laws`), the parameter and state structs of the C package, the CLI's
``--controller`` choices and help, and the tuning rule. Nothing dispatches on a law's name.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING

from modelgen.errors import ModelgenError, did_you_mean

if TYPE_CHECKING:
    from modelgen.control.laws import LawContext, LawOutput


class State(Enum):
    """What a controller's state vector z holds between samples."""

    NONE = "unused"
    INTEGRATOR = "integrator of the position error, rad s"
    ADAPTIVE = "estimates of the regressor's parameters (adaptive law); reset sets the model's values"


class TuningRule(Enum):
    """Which gain rule of :mod:`modelgen.analysis.tuning` sets the gains from a bandwidth w."""

    JOINT_PD = "kp = M w^2, kd = 2 M w, ki = M w^3 / 4"
    OUTER_LOOP = "kp = w^2, kd = 2 w, ki = w^3 / 8"
    SLIDING = "lambda = w, k1 = M w^2, k2 = 2 M w, ki = M w^3 / 4, fixed k scaled by s"

    def table(self, inertia: Sequence[float], omega: float, scale: float, base: dict) -> dict:
        """A law's data table at bandwidth ``omega`` and bound scale ``scale`` on the motors' average
        inertias ``inertia`` (the eq. 96 diagonal); fields the rule does not set are kept from ``base``."""
        M = [float(m) for m in inertia]
        w = float(omega)
        t = dict(base)
        if self is TuningRule.JOINT_PD:
            t.update(kp=[m * w**2 for m in M], kd=[2 * m * w for m in M])
            if "ki" in base:
                t["ki"] = [m * w**3 / 4 for m in M]
        elif self is TuningRule.OUTER_LOOP:
            n = len(M)
            t.update(kp=[w**2] * n, kd=[2 * w] * n, ki=[w**3 / 8] * n)
        else:
            t["lam"] = [w] * len(M)
            if "k1" in base:
                t.update(k1=[m * w**2 for m in M], k2=[2 * m * w for m in M])
            if "ki" in base:
                t["ki"] = [m * w**3 / 4 for m in M]
            if "k" in base:
                t["k"] = [float(x) * scale for x in base["k"]]
            if "kr" in base:
                t["kr"] = [2 * m * w for m in M]
        return {
            k: ([float(x) if isinstance(x, (int, float)) else x for x in v] if isinstance(v, list) else v)
            for k, v in t.items()
        }

    def bandwidth(self, table: dict) -> float | None:
        """The feedback bandwidth w (rad/s) of a data table read back through this rule: 2 kp / kd for
        the PD rules (w for any M, and the natural frequency of a critically damped loop), lambda for
        the sliding laws; the first motor's, or None if the table does not have the fields."""
        try:
            if self is TuningRule.SLIDING:
                return float(table["lam"][0])
            return float(2.0 * table["kp"][0] / table["kd"][0])
        except (KeyError, IndexError, TypeError, ZeroDivisionError):
            return None


@dataclass(frozen=True)
class Parameter:
    """One field of a controller's data table and of its C parameter struct."""

    name: str
    unit: str
    per_motor: bool = True  # a list of one value per motor; otherwise one scalar
    # the values that mean something (checked when a data file is read); None: the type's own range
    # (a gain >= 0, a scalar any finite number), exclusive: the minimum itself is refused
    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: bool = False


@dataclass(frozen=True)
class ControllerSpec:
    name: str
    summary: str  # what the law computes, with the thesis's equation numbers
    parameters: tuple[Parameter, ...]
    law: Callable[[LawContext], LawOutput]
    state: State = State.NONE
    feedforward: bool = False  # uses a model M^, C^, G^ (then generated with each feedforward model)
    tuning: TuningRule = TuningRule.SLIDING
    # zone controllers (eq. 98): (ctx) -> (zone 1/2/3 per motor, Psi region 0 inside / 1 between the
    # transition circles / 2 outside), the classification the law's gains follow
    zone_regions: Callable[[LawContext], tuple] | None = None
    # data-table fields a fair tuning scales together after the bandwidth (its second search axis:
    # bounds, zone sizes, adaptation rate); empty: that budget refines the bandwidth instead
    second_axis: tuple[str, ...] = ()

    @property
    def zones(self) -> bool:
        """It reads zone options and the Psi circle's coordinates from its data table."""
        return self.zone_regions is not None

    @property
    def per_motor(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters if p.per_motor)

    @property
    def scalars(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters if not p.per_motor)

    @property
    def field_names(self) -> tuple[str, ...]:
        """Fields in the order of the flat parameter vector p: per-motor ones, then scalars."""
        return self.per_motor + self.scalars

    @property
    def models(self) -> tuple[str | None, ...]:
        """The feedforward models it is generated with (None: it has no model)."""
        return ("simplified", "full") if self.feedforward else (None,)

    def unit(self, field: str) -> str:
        return next(p.unit for p in self.parameters if p.name == field)

    def c_name(self, model: str | None) -> str:
        """The controller's name in the C API (prefixed by the robot's name there)."""
        return self.name if model is None else f"{self.name}_{model}"


_REGISTRY: dict[str, ControllerSpec] = {}
_PLUGINS_LOADED = False
PLUGIN_GROUP = "modelgen.laws"  # entry points: modules that register laws when imported
# a law's and a parameter's name become C identifiers (struct fields, function names) and TOML keys
_NAME = re.compile(r"[a-z][a-z0-9_]{0,39}")


def register(spec: ControllerSpec) -> ControllerSpec:
    """Add a law (the thesis's in modelgen.control.laws; others from a plugin module, see
    :data:`PLUGIN_GROUP`). Its name and its parameters' names must be lower-case C identifiers,
    because they name the C API's functions and struct fields and the data file's keys."""
    for what, name in [("controller", spec.name), *((f"{spec.name}: parameter", p.name) for p in spec.parameters)]:
        if not _NAME.fullmatch(name):
            raise ModelgenError(f"{what} name {name!r}: not a lower-case identifier ([a-z][a-z0-9_]*, at most 40)")
    names = [p.name for p in spec.parameters]
    # doc and sample_period are a law's own keys in the data file, and derived is the parameter
    # struct's array of the values _prepare computes
    if len(set(names)) != len(names) or {"doc", "sample_period", "derived"} & set(names):
        raise ModelgenError(
            f"controller {spec.name!r}: parameter names repeat or take doc/sample_period/derived: {names}"
        )
    if spec.name in _REGISTRY:
        raise ModelgenError(f"controller {spec.name!r} registered twice")
    taken = {law.c_name(m): law.name for law in _REGISTRY.values() for m in law.models}
    clash = [c for c in (spec.c_name(m) for m in spec.models) if c in taken]
    if clash:
        raise ModelgenError(f"controller {spec.name!r}: its C name {clash[0]} is {taken[clash[0]]}'s")
    _REGISTRY[spec.name] = spec
    return spec


def registry() -> dict[str, ControllerSpec]:
    """Every registered law, in registration order (the order of the C package): the thesis's, then
    those of the installed plugins (entry points of the group ``modelgen.laws``, each a module that
    calls :func:`register` when imported), so that every command sees a plugin's laws."""
    global _PLUGINS_LOADED
    from modelgen.control import laws  # noqa: F401  (registers the thesis's laws)

    if not _PLUGINS_LOADED:
        _PLUGINS_LOADED = True
        from importlib.metadata import entry_points

        for ep in sorted(entry_points(group=PLUGIN_GROUP), key=lambda e: e.name):
            try:
                ep.load()
            except ModelgenError as exc:
                raise ModelgenError(f"law plugin {ep.name} ({ep.value}): {exc}") from None
            except Exception as exc:  # noqa: BLE001 - a plugin's own failure, reported in one line
                raise ModelgenError(f"law plugin {ep.name} ({ep.value}) failed to import: {exc!r}") from None
    return dict(_REGISTRY)


def spec(name: str) -> ControllerSpec:
    """The law ``name``; an unknown name is a one-line error naming the known ones (the caller, not
    the registry, knows whether it came from a command line or a file)."""
    known = registry()
    if name not in known:
        raise ModelgenError(f"unknown controller {name!r}" + did_you_mean(name, known))
    return known[name]


def run_label(controller: str, model: str | None) -> str:
    """How tables name a run: the law, and its feedforward model where the law has one (a record
    of PID may carry the default "simplified" it was built with and does not use)."""
    from modelgen.description.feedforward import Feedforward

    law = registry().get(controller)
    if law is not None and not law.feedforward:
        return controller
    return Feedforward.parse(model).label(controller)


def help_text() -> str:
    """One line per law for the CLI's --help."""
    return "; ".join(f"{s.name}: {s.summary}" for s in registry().values())
