"""Plant data files: what the reference simulation adds to the rigid model (``<robot>.plant.toml``).

A plant file holds named profiles. Each profile switches plant elements on and gives their
numbers; an element absent from a profile is off. ``ideal`` (every element off: the rigid
model the generated code is verified against) always exists; the file's ``study_profile`` is
the one controller studies use. The elements and what they model:

=================  =========================================================================
``friction``       Coulomb and viscous friction per motor, the Coulomb part regularised as
                   coulomb * tanh(qd / smoothing) so that RK4 integrates it without chatter
``amplifier``      the current loop as a first-order lag of the torque, bandwidth in Hz
``torque_speed``   the drive's available torque falls linearly with speed, by the stated
                   fraction at the motor's velocity limit (thesis section 6.2)
``delay``          the new command takes effect this fraction of a sample after the sample
``torsion``        a spring and damper between each motor rotor (its own inertia) and the
                   arm: the drives' torsional mode
``noise``          Gaussian encoder noise, standard deviation in counts, before quantisation
``inertia``        a uniform scale of every body's mass and inertia, and a point payload at
                   the end point (kg)
=================  =========================================================================
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from modelgen.description.robot import Robot, data_file, number_field, read_data_file
from modelgen.errors import DescriptionError, did_you_mean


@dataclass(frozen=True)
class Friction:
    coulomb: tuple[float, ...]  # N m per motor
    viscous: tuple[float, ...]  # N m s/rad per motor
    smoothing: float = 0.01  # rad/s: the speed at which the Coulomb part reaches tanh(1) = 76 %


@dataclass(frozen=True)
class Torsion:
    stiffness: tuple[float, ...]  # N m/rad per motor
    damping: tuple[float, ...]  # N m s/rad per motor
    motor_inertia: tuple[float, ...]  # kg m^2 per motor rotor


@dataclass(frozen=True)
class PlantProfile:
    name: str
    friction: Friction | None = None
    amplifier_bandwidth_hz: float | None = None
    torque_drop_at_velocity_limit: float = 0.0
    delay_fraction: float = 0.0
    torsion: Torsion | None = None
    encoder_noise_counts: float = 0.0
    inertia_scale: float = 1.0
    payload_kg: float = 0.0
    # per body of the description, in its order: the COG moved by this vector (m) in the frame the
    # body moves with, its inertia about the COG kept (a mass distribution error, not a new body)
    cog_shift_m: tuple[tuple[float, float, float], ...] = ()
    note: str = ""

    @property
    def is_ideal(self) -> bool:
        return self == PlantProfile(self.name, note=self.note)

    def with_values(self, **changes: Any) -> PlantProfile:
        return replace(self, **changes)


# what a calibration may fit (analysis/calibration.py applies each to a profile or the PID gains)
FIT_KINDS = {
    "coulomb": "Coulomb friction of one motor (N m)",
    "viscous_scale": "every motor's viscous friction, as a multiple of the start profile's",
    "amplifier_bandwidth_hz": "current-loop bandwidth (Hz)",
    "delay_fraction": "command delay (fraction of a sample)",
    "torque_drop": "torque lost at the velocity limit (fraction)",
    "pid_bandwidth": "the PID gains by their tuning rule from a bandwidth w (rad/s), capped by the vibration limit",
}


@dataclass(frozen=True)
class FitParameter:
    kind: str
    lower: float
    upper: float
    motor: int | None = None  # 0-based, for a per-motor kind

    @property
    def label(self) -> str:
        return self.kind if self.motor is None else f"{self.kind}[{self.motor}]"


@dataclass(frozen=True)
class CalibrationPlan:
    """Fit the start profile's unknowns so that one controller's simulated column matches the thesis's."""

    start_profile: str
    parameters: tuple[FitParameter, ...]
    budget: int = 60  # closed-loop evaluations of the whole column per time scaling
    controller: str = "pid"
    time_scalings: tuple[str, ...] = ("constant_speed",)
    predict: tuple[str, ...] = ()  # controllers predicted on the calibrated plant (simplified model)


@dataclass(frozen=True)
class PlantFile:
    source: str
    profiles: dict[str, PlantProfile] = field(default_factory=dict)
    study_profile: str = "ideal"
    calibration: CalibrationPlan | None = None

    def profile(self, name: str | None = None) -> PlantProfile:
        """The named profile (default: the one controller studies use); an unknown name is an error."""
        key = name or self.study_profile
        if key not in self.profiles:
            hint = did_you_mean(key, self.profiles)
            raise DescriptionError(self.source, f"profiles.{key}", "no such plant profile" + hint)
        return self.profiles[key]


IDEAL = PlantProfile("ideal", note="the rigid model: no friction, lag, delay, flexibility or noise")


def _per_motor(source: str, where: str, value: Any, n: int, lo: float, hi: float) -> tuple[float, ...]:
    if not (isinstance(value, list) and len(value) == n):
        raise DescriptionError(source, where, f"must be a list of {n} numbers (one per motor)")
    return tuple(number_field(source, f"{where}[{i}]", v, lo, hi) for i, v in enumerate(value))


def _table(source: str, where: str, value: Any, keys: set[str], required: tuple[str, ...] = ()) -> dict:
    """A table whose fields are among ``keys`` and include ``required``."""
    if not isinstance(value, dict):
        raise DescriptionError(source, where, "must be a table")
    for key in value:
        if key not in keys:
            hint = did_you_mean(key, sorted(keys))
            raise DescriptionError(source, f"{where}.{key}", "unknown field" + hint)
    for key in required:
        if key not in value:
            raise DescriptionError(source, f"{where}.{key}", "missing required field")
    return value


ELEMENTS = {"note", "friction", "amplifier", "torque_speed", "delay", "torsion", "noise", "inertia"}


def _cog_shifts(source: str, where: str, value: Any, bodies: int | None) -> tuple[tuple[float, float, float], ...]:
    if value == []:
        return ()
    if bodies is None or not (isinstance(value, list) and len(value) == bodies):
        raise DescriptionError(source, where, f"must be a list of {bodies} [x, y, z] shifts (one per body)")
    out = []
    for i, v in enumerate(value):
        if not (isinstance(v, list) and len(v) == 3):
            raise DescriptionError(source, f"{where}[{i}]", "must be [x, y, z] in metres")
        x, y, z = (number_field(source, f"{where}[{i}][{k}]", c, -0.5, 0.5) for k, c in enumerate(v))
        out.append((x, y, z))
    return tuple(out)


def parse_profile(source: str, name: str, raw: Any, n: int, bodies: int | None = None) -> PlantProfile:
    w = f"profiles.{name}"
    raw = _table(source, w, raw, ELEMENTS)
    out = PlantProfile(name, note=str(raw.get("note", "")))
    if "friction" in raw:
        f = _table(
            source, f"{w}.friction", raw["friction"], {"coulomb", "viscous", "smoothing"}, ("coulomb", "viscous")
        )
        out = out.with_values(
            friction=Friction(
                _per_motor(source, f"{w}.friction.coulomb", f["coulomb"], n, 0.0, 1e3),
                _per_motor(source, f"{w}.friction.viscous", f["viscous"], n, 0.0, 1e3),
                number_field(source, f"{w}.friction.smoothing", f.get("smoothing", 0.01), 1e-4, 10.0),
            )
        )
    if "amplifier" in raw:
        a = _table(source, f"{w}.amplifier", raw["amplifier"], {"bandwidth_hz"})
        out = out.with_values(
            amplifier_bandwidth_hz=number_field(source, f"{w}.amplifier.bandwidth_hz", a.get("bandwidth_hz"), 1.0, 1e5)
        )
    if "torque_speed" in raw:
        t = _table(source, f"{w}.torque_speed", raw["torque_speed"], {"drop_at_velocity_limit"})
        out = out.with_values(
            torque_drop_at_velocity_limit=number_field(
                source, f"{w}.torque_speed.drop_at_velocity_limit", t.get("drop_at_velocity_limit"), 0.0, 0.9
            )
        )
    if "delay" in raw:
        d = _table(source, f"{w}.delay", raw["delay"], {"fraction"})
        out = out.with_values(delay_fraction=number_field(source, f"{w}.delay.fraction", d.get("fraction"), 0.0, 1.0))
    if "torsion" in raw:
        keys = ("stiffness", "damping", "motor_inertia")
        t = _table(source, f"{w}.torsion", raw["torsion"], set(keys), keys)
        out = out.with_values(
            torsion=Torsion(
                _per_motor(source, f"{w}.torsion.stiffness", t["stiffness"], n, 1.0, 1e8),
                _per_motor(source, f"{w}.torsion.damping", t["damping"], n, 0.0, 1e5),
                _per_motor(source, f"{w}.torsion.motor_inertia", t["motor_inertia"], n, 1e-6, 10.0),
            )
        )
    if "noise" in raw:
        s = _table(source, f"{w}.noise", raw["noise"], {"encoder_counts"})
        out = out.with_values(
            encoder_noise_counts=number_field(source, f"{w}.noise.encoder_counts", s.get("encoder_counts"), 0.0, 1e4)
        )
    if "inertia" in raw:
        i = _table(source, f"{w}.inertia", raw["inertia"], {"scale", "payload_kg", "cog_shift_m"})
        out = out.with_values(
            inertia_scale=number_field(source, f"{w}.inertia.scale", i.get("scale", 1.0), 0.1, 10.0),
            payload_kg=number_field(source, f"{w}.inertia.payload_kg", i.get("payload_kg", 0.0), 0.0, 100.0),
            cog_shift_m=_cog_shifts(source, f"{w}.inertia.cog_shift_m", i.get("cog_shift_m", []), bodies),
        )
    return out


def parse_plant(text: str, source: str, n: int, bodies: int | None = None) -> PlantFile:
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DescriptionError(source, "(file)", f"is not valid TOML: {exc}") from None
    _table(source, "(file)", raw, {"profiles", "study_profile", "calibration"})
    profiles = {"ideal": IDEAL}
    for name, table in _table(source, "profiles", raw.get("profiles", {}), set(raw.get("profiles", {}))).items():
        if name == "ideal":
            raise DescriptionError(source, "profiles.ideal", "is built in (every element off) and cannot be redefined")
        profiles[name] = parse_profile(source, name, table, n, bodies)
    study = raw.get("study_profile", "ideal")
    if study not in profiles:
        raise DescriptionError(source, "study_profile", f"names no profile (known: {', '.join(profiles)})")
    plan = _calibration(source, raw["calibration"], profiles, n) if "calibration" in raw else None
    return PlantFile(source, profiles, study, plan)


def _calibration(source: str, raw: Any, profiles: dict[str, PlantProfile], n: int) -> CalibrationPlan:
    from modelgen.description.study_file import TIME_SCALINGS

    w = "calibration"
    raw = _table(source, w, raw, {"start_profile", "parameters", "budget", "controller", "time_scalings", "predict"})
    start = raw.get("start_profile")
    if start not in profiles:
        raise DescriptionError(source, f"{w}.start_profile", f"names no profile (known: {', '.join(profiles)})")
    params = []
    for i, p in enumerate(raw.get("parameters", [])):
        where = f"{w}.parameters[{i}]"
        p = _table(source, where, p, {"kind", "lower", "upper", "motor"})
        kind = p.get("kind")
        if kind not in FIT_KINDS:
            raise DescriptionError(source, f"{where}.kind", f"must be one of {', '.join(FIT_KINDS)} (got {kind!r})")
        lower = number_field(source, f"{where}.lower", p.get("lower"), 0.0, 1e6)
        upper = number_field(source, f"{where}.upper", p.get("upper"), 0.0, 1e6)
        if not upper > lower:
            raise DescriptionError(source, f"{where}.upper", f"must be above lower ({lower:g})")
        motor = p.get("motor")
        if (kind == "coulomb") != (motor is not None):
            raise DescriptionError(source, f"{where}.motor", "a motor index (1-based) for coulomb, none otherwise")
        if motor is not None and (isinstance(motor, bool) or not isinstance(motor, int) or not 1 <= motor <= n):
            raise DescriptionError(source, f"{where}.motor", f"must be a motor number in [1, {n}] (got {motor!r})")
        params.append(FitParameter(kind, lower, upper, None if motor is None else motor - 1))
    if not params:
        raise DescriptionError(source, f"{w}.parameters", "must list at least one parameter to fit")
    budget = raw.get("budget", 60)
    if isinstance(budget, bool) or not isinstance(budget, int) or not len(params) + 1 <= budget <= 10_000:
        raise DescriptionError(
            source, f"{w}.budget", f"must be an integer in [{len(params) + 1}, 10000] (got {budget!r})"
        )
    scalings = raw.get("time_scalings", ["constant_speed"])
    if not (isinstance(scalings, list) and scalings and all(x in TIME_SCALINGS for x in scalings)):
        raise DescriptionError(source, f"{w}.time_scalings", f"must be a list of {', '.join(TIME_SCALINGS)}")
    predict = raw.get("predict", [])
    if not (isinstance(predict, list) and all(isinstance(x, str) for x in predict)):
        raise DescriptionError(source, f"{w}.predict", "must be a list of controller names")
    controller = raw.get("controller", "pid")
    if not isinstance(controller, str):
        raise DescriptionError(source, f"{w}.controller", "must be a controller name")
    return CalibrationPlan(start, tuple(params), budget, controller, tuple(dict.fromkeys(scalings)), tuple(predict))


def profile_table(p: PlantProfile) -> dict[str, Any]:
    """A profile as the TOML table it is read from (for writing a calibrated profile back)."""
    out: dict[str, Any] = {}
    if p.note:
        out["note"] = p.note
    if p.friction:
        out["friction"] = {
            "coulomb": list(p.friction.coulomb),
            "viscous": list(p.friction.viscous),
            "smoothing": p.friction.smoothing,
        }
    if p.amplifier_bandwidth_hz is not None:
        out["amplifier"] = {"bandwidth_hz": p.amplifier_bandwidth_hz}
    if p.torque_drop_at_velocity_limit:
        out["torque_speed"] = {"drop_at_velocity_limit": p.torque_drop_at_velocity_limit}
    if p.delay_fraction:
        out["delay"] = {"fraction": p.delay_fraction}
    if p.torsion:
        out["torsion"] = {
            "stiffness": list(p.torsion.stiffness),
            "damping": list(p.torsion.damping),
            "motor_inertia": list(p.torsion.motor_inertia),
        }
    if p.encoder_noise_counts:
        out["noise"] = {"encoder_counts": p.encoder_noise_counts}
    if p.inertia_scale != 1.0 or p.payload_kg or p.cog_shift_m:
        out["inertia"] = {"scale": p.inertia_scale, "payload_kg": p.payload_kg}
        if p.cog_shift_m:
            out["inertia"]["cog_shift_m"] = [list(v) for v in p.cog_shift_m]
    return out


def load_plant(robot: Robot, path: str | Path | None = None) -> PlantFile:
    """The plant file ``path``, or the one beside the robot's description (absent: only ``ideal``)."""
    source, where = data_file(robot, "plant", path)
    if path is None and not where.is_file():
        return PlantFile(f"{source} (absent: the ideal plant only)", {"ideal": IDEAL}, "ideal")
    return parse_plant(read_data_file(source, where), source, robot.n, len(robot.data.bodies))
