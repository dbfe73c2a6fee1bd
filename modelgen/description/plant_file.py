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
from typing import Annotated, Any, Literal

from pydantic import Field, ValidationError

from modelgen.description.formats import Format, register_format
from modelgen.description.robot import Robot, data_file, data_file_present, read_data_file
from modelgen.description.schema import StrictModel, validation_error
from modelgen.description.study_file import TimeScaling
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
    "torsion_frequency_hz": "one drive's torsional mode frequency (Hz), rotor and arm free on the spring, the arm's "
    "inertia the simplified model's constant M_ii (the tuning rule's); its damping ratio kept",
    "torsion_damping_ratio": "one drive's torsional mode damping ratio (its frequency kept)",
    "pid_bandwidth": "the PID gains by their tuning rule from a bandwidth w (rad/s), capped by the data "
    "file's w (where the tuning search stopped on the rigid plant)",
}


PER_MOTOR_KINDS = frozenset({"coulomb", "torsion_frequency_hz", "torsion_damping_ratio"})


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
    method: str = "nelder_mead"  # or "least_squares": bounded trust-region, restarted, to a tolerance
    starts: int = 1  # least_squares: the start profile's point, then seeded random points of the box
    tolerance: float = 1e-3  # least_squares: relative change of J and of the step that ends a start
    viscous_share: float | None = None  # viscous friction at the tests' peak speeds, at most this share of the limit


@dataclass(frozen=True)
class VibrationPlan:
    """A torsional mode per drive added to the study profile, fitted on the calibrated controller's
    column alone (everything else of the profile kept), then one drive's mode frequency swept."""

    rotor_inertia: tuple[float, ...]  # kg m^2 per motor rotor, on its side of the spring
    start_frequency_hz: float
    start_damping_ratio: float
    frequency_hz: tuple[float, float]  # the fit's search range
    damping_ratio: tuple[float, float]
    sweep_motor: int  # 0-based
    sweep_hz: tuple[float, ...]
    budget: int = 120
    starts: int = 1
    tolerance: float = 1e-3


@dataclass(frozen=True)
class PlantFile:
    source: str
    profiles: dict[str, PlantProfile] = field(default_factory=dict)
    study_profile: str = "ideal"
    calibration: CalibrationPlan | None = None
    vibration: VibrationPlan | None = None

    def profile(self, name: str | None = None) -> PlantProfile:
        """The named profile (default: the one controller studies use); an unknown name is an error."""
        key = name or self.study_profile
        if key not in self.profiles:
            hint = did_you_mean(key, self.profiles)
            raise DescriptionError(self.source, f"profiles.{key}", "no such plant profile" + hint)
        return self.profiles[key]


IDEAL = PlantProfile("ideal", note="the rigid model: no friction, lag, delay, flexibility or noise")


FitKind = Literal[
    "coulomb", "viscous_scale", "amplifier_bandwidth_hz", "delay_fraction", "torque_drop", "torsion_frequency_hz",
    "torsion_damping_ratio", "pid_bandwidth",
]  # fmt: skip

# the plant file's numbers and their ranges
Torque = Annotated[float, Field(ge=0.0, le=1e3, allow_inf_nan=False)]  # N m, or N m s/rad
Smoothing = Annotated[float, Field(ge=1e-4, le=10.0, allow_inf_nan=False)]  # rad/s
Bandwidth = Annotated[float, Field(ge=1.0, le=1e5, allow_inf_nan=False)]  # Hz
Drop = Annotated[float, Field(ge=0.0, le=0.9, allow_inf_nan=False)]  # fraction
Fraction = Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)]
Stiffness = Annotated[float, Field(ge=1.0, le=1e8, allow_inf_nan=False)]  # N m/rad
Damping = Annotated[float, Field(ge=0.0, le=1e5, allow_inf_nan=False)]  # N m s/rad
RotorInertia = Annotated[float, Field(ge=1e-6, le=10.0, allow_inf_nan=False)]  # kg m^2
Counts = Annotated[float, Field(ge=0.0, le=1e4, allow_inf_nan=False)]
Scale = Annotated[float, Field(ge=0.1, le=10.0, allow_inf_nan=False)]
Payload = Annotated[float, Field(ge=0.0, le=100.0, allow_inf_nan=False)]  # kg
Shift = Annotated[float, Field(ge=-0.5, le=0.5, allow_inf_nan=False)]  # m
Bound = Annotated[float, Field(ge=0.0, le=1e6, allow_inf_nan=False)]


class FrictionTable(StrictModel):
    """friction: Coulomb and viscous friction per motor, beyond the description's own."""

    coulomb: list[Torque]
    """Coulomb friction per motor, N m (N for a linear motor)."""
    viscous: list[Torque]
    """Viscous friction per motor, N m s/rad (N s/m)."""
    smoothing: Smoothing = 0.01
    """The speed at which the Coulomb part reaches tanh(1), rad/s."""


class AmplifierTable(StrictModel):
    """amplifier: the current loop as a first-order lag of the torque."""

    bandwidth_hz: Bandwidth
    """Its bandwidth, Hz."""


class TorqueSpeedTable(StrictModel):
    """torque_speed: the available torque falls linearly with speed."""

    drop_at_velocity_limit: Drop
    """The fraction it has fallen by at the motor's velocity limit."""


class DelayTable(StrictModel):
    """delay: the new command takes effect this long after the sample."""

    fraction: Fraction
    """Of a sample period."""


class TorsionTable(StrictModel):
    """torsion: a spring and damper between each motor rotor and the arm."""

    stiffness: list[Stiffness]
    """Per motor, N m/rad."""
    damping: list[Damping]
    """Per motor, N m s/rad."""
    motor_inertia: list[RotorInertia]
    """Per motor rotor, kg m^2."""


class NoiseTable(StrictModel):
    """noise: Gaussian encoder noise before quantisation."""

    encoder_counts: Counts
    """Standard deviation, counts."""


class InertiaTable(StrictModel):
    """inertia: the plant's bodies differ from the description's."""

    scale: Scale = 1.0
    """A uniform scale of every body's mass and inertia."""
    payload_kg: Payload = 0.0
    """A point mass at the end point, kg."""
    cog_shift_m: list[Annotated[list[Shift], Field(min_length=3, max_length=3)]] = []
    """[x, y, z] shift of each body's COG, m (one per body)."""


class ProfileTable(StrictModel):
    """[profiles.NAME]: one plant profile: each element present is on, with its numbers."""

    note: Any = ""
    """Free text: where the numbers come from."""
    friction: FrictionTable | None = None
    amplifier: AmplifierTable | None = None
    torque_speed: TorqueSpeedTable | None = None
    delay: DelayTable | None = None
    torsion: TorsionTable | None = None
    noise: NoiseTable | None = None
    inertia: InertiaTable | None = None


class FitParameterTable(StrictModel):
    """One fitted unknown of a calibration."""

    kind: FitKind
    """What is fitted."""
    lower: Bound
    """Its lower bound."""
    upper: Bound
    """Its upper bound."""
    motor: int | None = None
    """The motor, 1-based (coulomb and the torsion kinds only)."""


class CalibrationTable(StrictModel):
    """[calibration]: fit a profile on measured runs, then predict others without refitting."""

    start_profile: str
    """The profile the fit starts from."""
    parameters: Annotated[list[FitParameterTable], Field(min_length=1)]
    """The fitted unknowns."""
    budget: int = 60
    """Closed-loop evaluations per time scaling."""
    controller: str = "pid"
    """The law whose measured column is fitted."""
    time_scalings: Annotated[list[TimeScaling], Field(min_length=1)] = ["constant_speed"]
    """The time scalings fitted (the best is kept)."""
    predict: list[str] = []
    """Laws predicted on the fitted plant."""
    method: Literal["nelder_mead", "least_squares"] = "nelder_mead"
    """nelder_mead: a simplex search from the start profile, `budget` evaluations; least_squares: a
    bounded trust-region search on the log errors (SciPy's TRF, the Jacobian's columns run in
    parallel), restarted from `starts` points, each run to `tolerance` or the budget."""
    starts: Annotated[int, Field(ge=1, le=20)] = 1
    """least_squares: the start profile's point, then seeded random points of the search box."""
    tolerance: Annotated[float, Field(gt=0.0, le=0.1, allow_inf_nan=False)] = 1e-3
    """least_squares: a start ends when J or the step changes by less than this, relatively."""
    viscous_share: Annotated[float, Field(gt=0.0, le=1.0, allow_inf_nan=False)] | None = None
    """A physical bound on a viscous_scale parameter: the viscous friction torque at the tests' peak
    motor speeds takes at most this share of each motor's torque limit (a fit at the bound is
    reported as such)."""


class VibrationTable(StrictModel):
    """[vibration]: a torsional mode per drive fitted on the calibrated controller's column, then swept
    (`modelgen vibration`)."""

    rotor_inertia: list[RotorInertia]
    """Per motor, the rotor's inertia on its side of the spring, kg m^2 (kg for a linear motor)."""
    start_frequency_hz: Bandwidth
    """Every mode's frequency where the fit starts, Hz (rotor and arm free on the spring, the arm's
    inertia the simplified model's constant M_ii)."""
    start_damping_ratio: Annotated[float, Field(gt=0.0, le=2.0, allow_inf_nan=False)]
    """Every mode's damping ratio where the fit starts."""
    frequency_hz: Annotated[list[Bandwidth], Field(min_length=2, max_length=2)]
    """The fit's range of each mode frequency, [lower, upper], Hz."""
    damping_ratio: Annotated[
        list[Annotated[float, Field(gt=0.0, le=2.0, allow_inf_nan=False)]], Field(min_length=2, max_length=2)
    ]
    """The fit's range of each damping ratio, [lower, upper]."""
    sweep_motor: int
    """The motor (1-based) whose mode frequency the sweep varies, the others at their fitted modes."""
    sweep_hz: Annotated[list[Bandwidth], Field(min_length=1, max_length=40)]
    """The swept frequencies, Hz."""
    budget: Annotated[int, Field(ge=2, le=10_000)] = 120
    """Closed-loop evaluations of the fitted column."""
    starts: Annotated[int, Field(ge=1, le=20)] = 1
    """Least-squares starts: the start values, then seeded random points of the search box."""
    tolerance: Annotated[float, Field(gt=0.0, le=0.1, allow_inf_nan=False)] = 1e-3
    """A start ends when J or the step changes by less than this, relatively."""


class PlantFileTable(StrictModel):
    """A plant file (``ROBOT.plant.toml``): the plants controllers are simulated on. ``ideal`` (the
    rigid model) is built in."""

    profiles: dict[str, ProfileTable] = {}
    """Named profiles."""
    study_profile: str = "ideal"
    """The profile controller studies and `modelgen build` use."""
    calibration: CalibrationTable | None = None
    vibration: VibrationTable | None = None


def _vibration(source: str, v: VibrationTable, n: int) -> VibrationPlan:
    w = "vibration"
    for name in ("frequency_hz", "damping_ratio"):
        lower, upper = getattr(v, name)
        if not upper > lower:
            raise DescriptionError(source, f"{w}.{name}", f"the upper bound must be above the lower ({lower:g})")
    if not v.frequency_hz[0] <= v.start_frequency_hz <= v.frequency_hz[1]:
        raise DescriptionError(source, f"{w}.start_frequency_hz", "must lie in frequency_hz")
    if not v.damping_ratio[0] <= v.start_damping_ratio <= v.damping_ratio[1]:
        raise DescriptionError(source, f"{w}.start_damping_ratio", "must lie in damping_ratio")
    if not 1 <= v.sweep_motor <= n:
        raise DescriptionError(source, f"{w}.sweep_motor", f"must be a motor number in [1, {n}] (got {v.sweep_motor})")
    return VibrationPlan(
        _per_motor(source, f"{w}.rotor_inertia", v.rotor_inertia, n),
        float(v.start_frequency_hz),
        float(v.start_damping_ratio),
        (float(v.frequency_hz[0]), float(v.frequency_hz[1])),
        (float(v.damping_ratio[0]), float(v.damping_ratio[1])),
        v.sweep_motor - 1,
        tuple(float(f) for f in v.sweep_hz),
        v.budget,
        v.starts,
        v.tolerance,
    )


def _per_motor(source: str, where: str, values: list[float], n: int) -> tuple[float, ...]:
    if len(values) != n:
        raise DescriptionError(source, where, f"must be a list of {n} numbers (one per motor)")
    return tuple(float(v) for v in values)


def _profile(source: str, name: str, t: ProfileTable, n: int, bodies: int | None) -> PlantProfile:
    w = f"profiles.{name}"
    out = PlantProfile(name, note=str(t.note))
    if t.friction is not None:
        f = t.friction
        out = out.with_values(
            friction=Friction(
                _per_motor(source, f"{w}.friction.coulomb", f.coulomb, n),
                _per_motor(source, f"{w}.friction.viscous", f.viscous, n),
                float(f.smoothing),
            )
        )
    if t.amplifier is not None:
        out = out.with_values(amplifier_bandwidth_hz=float(t.amplifier.bandwidth_hz))
    if t.torque_speed is not None:
        out = out.with_values(torque_drop_at_velocity_limit=float(t.torque_speed.drop_at_velocity_limit))
    if t.delay is not None:
        out = out.with_values(delay_fraction=float(t.delay.fraction))
    if t.torsion is not None:
        tt = t.torsion
        out = out.with_values(
            torsion=Torsion(
                _per_motor(source, f"{w}.torsion.stiffness", tt.stiffness, n),
                _per_motor(source, f"{w}.torsion.damping", tt.damping, n),
                _per_motor(source, f"{w}.torsion.motor_inertia", tt.motor_inertia, n),
            )
        )
    if t.noise is not None:
        out = out.with_values(encoder_noise_counts=float(t.noise.encoder_counts))
    if t.inertia is not None:
        i = t.inertia
        shifts = tuple((float(x), float(y), float(z)) for x, y, z in i.cog_shift_m)
        if shifts and (bodies is None or len(shifts) != bodies):
            raise DescriptionError(
                source, f"{w}.inertia.cog_shift_m", f"must be a list of {bodies} [x, y, z] shifts (one per body)"
            )
        out = out.with_values(inertia_scale=float(i.scale), payload_kg=float(i.payload_kg), cog_shift_m=shifts)
    return out


def parse_profile(source: str, name: str, raw: Any, n: int, bodies: int | None = None) -> PlantProfile:
    """One profile table (as a plant file or a calibration writes it)."""
    wrapped = {"profiles": {name: raw}}  # validated where it sits in a file, so errors name its path
    try:
        t = PlantFileTable.model_validate(wrapped).profiles[name]
    except ValidationError as exc:
        raise validation_error(source, wrapped, exc, PlantFileTable) from None
    return _profile(source, name, t, n, bodies)


def parse_plant(text: str, source: str, n: int, bodies: int | None = None) -> PlantFile:
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DescriptionError(source, "(file)", f"is not valid TOML: {exc}") from None
    if "ideal" in raw.get("profiles", {}) if isinstance(raw.get("profiles"), dict) else False:
        raise DescriptionError(source, "profiles.ideal", "is built in (every element off) and cannot be redefined")
    try:
        f = PlantFileTable.model_validate(raw)
    except ValidationError as exc:
        raise validation_error(source, raw, exc, PlantFileTable) from None
    profiles = {"ideal": IDEAL}
    for name, table in f.profiles.items():
        profiles[name] = _profile(source, name, table, n, bodies)
    if f.study_profile not in profiles:
        raise DescriptionError(source, "study_profile", f"names no profile (known: {', '.join(profiles)})")
    plan = _calibration(source, f.calibration, profiles, n) if f.calibration is not None else None
    vibration = _vibration(source, f.vibration, n) if f.vibration is not None else None
    return PlantFile(source, profiles, f.study_profile, plan, vibration)


def _calibration(source: str, c: CalibrationTable, profiles: dict[str, PlantProfile], n: int) -> CalibrationPlan:
    w = "calibration"
    if c.start_profile not in profiles:
        raise DescriptionError(source, f"{w}.start_profile", f"names no profile (known: {', '.join(profiles)})")
    params = []
    for i, p in enumerate(c.parameters):
        where = f"{w}.parameters[{i}]"
        if not p.upper > p.lower:
            raise DescriptionError(source, f"{where}.upper", f"must be above lower ({p.lower:g})")
        if (p.kind in PER_MOTOR_KINDS) != (p.motor is not None):
            raise DescriptionError(
                source,
                f"{where}.motor",
                f"a motor index (1-based) for {', '.join(sorted(PER_MOTOR_KINDS))}, none otherwise",
            )
        if p.motor is not None and not 1 <= p.motor <= n:
            raise DescriptionError(source, f"{where}.motor", f"must be a motor number in [1, {n}] (got {p.motor!r})")
        params.append(FitParameter(p.kind, float(p.lower), float(p.upper), None if p.motor is None else p.motor - 1))
    if not len(params) + 1 <= c.budget <= 10_000:
        raise DescriptionError(
            source, f"{w}.budget", f"must be an integer in [{len(params) + 1}, 10000] (got {c.budget!r})"
        )
    return CalibrationPlan(
        c.start_profile,
        tuple(params),
        c.budget,
        c.controller,
        tuple(dict.fromkeys(c.time_scalings)),
        tuple(c.predict),
        c.method,
        c.starts,
        c.tolerance,
        c.viscous_share,
    )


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
    if path is None and not data_file_present(source, where):
        return PlantFile(f"{source} (absent: the ideal plant only)", {"ideal": IDEAL}, "ideal")
    return parse_plant(read_data_file(source, where), source, robot.n, len(robot.data.bodies))


register_format(
    Format(
        "plant",
        "ROBOT.plant.toml",
        PlantFileTable,
        "The plants controllers are simulated on: named profiles of plant elements beyond the rigid "
        "model, the study profile, and a calibration plan.",
    )
)
