"""Robot description files: TOML in, validated plain typed data out.

This module is the first step of the pipeline. It only reads and checks data; it knows nothing
of SymPy or CasADi. Every problem is reported as a :class:`DescriptionError` naming the file,
the field and the problem.
"""

from __future__ import annotations

import hashlib
import math
import re
import tomllib
from dataclasses import dataclass, replace
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field, ValidationError

from modelgen.description.formats import Format, register_format
from modelgen.description.schema import StrictModel, validation_error
from modelgen.errors import DescriptionError, ModelgenError, did_you_mean

BUILTIN_ROBOTS = ("sprinta", "planar2")

# Plausibility limits: a length of more than this many metres almost always means the value
# was given in millimetres.
MAX_LENGTH_M = 20.0
MAX_ANGLE_DEG = 720.0


_Strict = StrictModel


Vector3 = list[float]


class RobotInfo(_Strict):
    """[robot]: the arm as a whole and its drive interface."""

    name: str
    """The robot's name: a C identifier, the prefix of every generated symbol."""
    title: str = ""
    """Free text for headers and reports (printed only into comments, filtered)."""
    gravity: float | Vector3
    """Gravitational acceleration, m/s^2: a number g for g along the base's -Z (0: a horizontal arm), or the
    vector [gx, gy, gz] in the base frame for a base that is not upright (a wall- or ceiling-mounted arm)."""
    base_height: float = 0.0
    """Height of the base frame above the floor, m (reports only)."""
    encoder_counts_per_rev: int | None = None
    """Encoder counts per revolution of a rotary motor; needed by controllers and simulations."""
    encoder_counts_per_m: int | None = None
    """Encoder counts per metre of a linear motor (one that drives a prismatic joint directly)."""
    command_full_scale: int | None = None
    """Drive command at the torque limit (commands are round(tau / limit * full scale))."""
    derivation: Literal["auto", "lagrange", "newton_euler"] = "auto"
    """The derivation route: auto (docs/tutorials/own-robot.md, "What a model needs"), or a forced one."""

    @property
    def gravity_vector(self) -> tuple[float, float, float]:
        """Gravity in the base frame, m/s^2."""
        if isinstance(self.gravity, list):
            gx, gy, gz = (float(v) for v in self.gravity)
            return (gx, gy, gz)
        return (0.0, 0.0, -float(self.gravity))

    @property
    def gravity_scaled(self) -> tuple[float, tuple[float, float, float]]:
        """(s, d) with gravity = s d, for a route that keeps g a symbol: s is the magnitude of a
        number gravity (d = -Z, so that its models are written as before vectors were allowed), 1
        of a vector (d its components, each a short decimal as the file gives it)."""
        if isinstance(self.gravity, list):
            return 1.0, self.gravity_vector
        return float(self.gravity), (0.0, 0.0, -1.0)


class Joint(_Strict):
    """[[joints]]: one joint of the chain, in order from the base."""

    name: str
    """A C identifier."""
    kind: Literal["revolute", "prismatic"] = "revolute"
    """revolute: turns its frame about the frame's axis; prismatic: slides it along the axis."""
    range_deg: list[float] | None = None
    """[lower, upper] of a revolute joint, deg."""
    range_m: list[float] | None = None
    """[lower, upper] of a prismatic joint, m."""
    torque_limit: float | None = None
    """Only without [[motors]]: the limit of the direct drive the joint then gets, N m (N prismatic)."""
    velocity_limit: float | None = None
    """Only without [[motors]]: the drive's speed limit, rad/s (m/s prismatic)."""


class Motor(_Strict):
    """[[motors]]: one actuator. A linear motor (driving a prismatic joint directly) is in m, m/s, N."""

    name: str
    """A C identifier."""
    description: str = ""
    """Free text."""
    torque_limit: float
    """The largest torque the drive gives, N m (N for a linear motor)."""
    velocity_limit: float
    """The motor's speed limit, rad/s (m/s for a linear motor)."""
    encoder_counts_per_rev: int | None = None
    """This motor's encoder counts per revolution, overriding [robot]'s (rotary motors)."""
    encoder_counts_per_m: int | None = None
    """This motor's encoder counts per metre, overriding [robot]'s (linear motors)."""
    rotor_inertia: float = 0.0
    """Rotor inertia about the motor shaft, kg m^2 (moving mass, kg, for a linear motor): enters M."""
    viscous_friction: float = 0.0
    """Viscous friction at the motor, N m s/rad (N s/m): enters the inverse dynamics."""
    coulomb_friction: float = 0.0
    """Coulomb friction at the motor, N m (N), as coulomb * tanh(velocity / friction_smoothing)."""
    friction_smoothing: float = 0.01
    """The speed at which the Coulomb term reaches tanh(1) = 76 % of its value, rad/s (m/s)."""


class _TransmissionBase(_Strict):
    joint: str
    """The joint it drives."""
    input: dict[str, int]
    """The input u as an integer combination of motor positions, e.g. { q2 = 1, q1 = -1 }."""
    output_offset_deg: float = 0.0
    """The joint's angle at u = 0, deg (must be 0 for a prismatic joint)."""


class DirectTransmission(_TransmissionBase):
    """theta = output_offset + u: the joint turns (or slides) with its motor combination."""

    type: Literal["direct"]
    """The transmission's law."""


class LinearTransmission(_TransmissionBase):
    """theta = output_offset + u / reduction (a gear, a belt, a lead screw)."""

    type: Literal["linear"]
    """The transmission's law."""
    reduction: float
    """Motor turns per joint turn (rad per m for a lead screw on a prismatic joint)."""


class GimbalDriveTransmission(_TransmissionBase):
    """theta = output_offset + atan(sign tan(gradient) cos(u + input_offset)) on one half turn of u
    (the SPRINTA's shoulder and elbow, thesis eq. 118-119)."""

    type: Literal["gimbal_drive"]
    """The transmission's law."""
    gradient_deg: float
    """The drive's gradient angle, deg."""
    branch_deg: list[float]
    """[lower, upper] of the input angle u on which the law is inverted, deg (half a turn at most)."""
    sign: int = 1
    """+1 or -1: the law's sign."""
    input_offset_deg: float = 0.0
    """Added to u inside the law, deg."""


# one schema per transmission type, chosen by its ``type`` field
Transmission = Annotated[DirectTransmission | LinearTransmission | GimbalDriveTransmission, Field(discriminator="type")]


class Frame(_Strict):
    """[[frames]]: a frame of the chain, moving with a joint (or fixed when ``angle`` is empty)."""

    name: str
    """Its name (bodies and the end point name frames)."""
    parent: str
    """The frame it is placed in ("base" or an earlier frame)."""
    translation: Vector3 = [0.0, 0.0, 0.0]
    """Its origin in the parent frame, m."""
    fixed_rotation: list[list[str | float]] = []
    """Fixed rotations before the joint, [[axis, deg], ...] in order, or a 3x3 rotation matrix."""
    axis: Literal["x", "y", "z"] | list[float]
    """The joint axis in this frame: a coordinate axis or a unit vector [x, y, z]."""
    angle: dict[str, int]
    """Its joint angle as an integer combination of joint (or, for a drive shaft, motor) angles."""
    thesis_relative_to: str | None = None
    """A motor the thesis measures this drive's velocity relative to (variants.drive_velocity)."""


class EndPoint(_Strict):
    """[end_point]: the tool point forward kinematics reports."""

    frame: str
    """The frame it is fixed in."""
    position: Vector3
    """Its position in that frame, m."""


class Body(_Strict):
    """[[bodies]]: a rigid body moving with a frame."""

    name: str
    """Its name."""
    frame: str
    """The frame it moves with."""
    mass: float
    """kg."""
    cog: Vector3
    """Centre of gravity in the frame, m."""
    inertia: list[list[float]]
    """3x3 inertia tensor at the COG in the body's own axes, kg m^2."""
    rotation: list[list[str | float]] | list[list[float]] = []
    """The body's axes in the frame: [[axis, deg], ...] or a 3x3 matrix (default: the frame's)."""
    drive: bool = False
    """A drive body: it turns with motor angles (its frame's angle names motors), Lagrangian route."""


class Variants(_Strict):
    """[variants]: modelling choices where the thesis is ambiguous (modelling notes, section 2)."""

    drive_velocity: Literal["motor_shaft", "relative_to_waist"] = "motor_shaft"
    """How a drive body's angular velocity is taken."""
    drive_inertia: Literal["rigid_body", "cog_only"] = "rigid_body"
    """rigid_body includes m d^2 of an off-axis drive COG; cog_only leaves it out."""


class SimplifiedOptions(_Strict):
    """[simplified]: the simplified models' sample, sparsity and gravity fit."""

    sample: Literal["auto", "workspace_grid", "workspace_random"] = "auto"
    """Where the constants are averaged: auto is the grid up to 4 joints, random points beyond."""
    grid_points: int = 9
    """Grid points per joint (workspace_grid)."""
    random_points: int = 2000
    """Random states (workspace_random)."""
    seed: int = 1
    """Seed of the random sample."""
    mass_pattern: list[list[int]]
    """The constant M's nonzero entries, [[row, column], ...], 1-based."""
    coriolis_monomials: list[list[int]]
    """The Coriolis terms kept, [[row, j, k], ...]: a coefficient times q_j' q_k' in that row, 1-based."""
    gravity_harmonics: int = 3
    """Harmonics of each transmission input in the fitted gravity."""
    gravity_cross_terms: bool = False
    """Whether first-harmonic products of two inputs are terms of the fitted gravity."""
    gravity_fit_points: int = 4000
    """Random joint states the gravity is fitted on."""
    controller_model: str = "eq96_gravity"
    """The family member the controllers' "simplified" feedforward uses."""


class UrdfTable(_Strict):
    """[urdf]: a serial chain of a URDF as the description's joints, frames and bodies."""

    file: str
    """The URDF: a path relative to the description, or package://NAME/... (ROS_PACKAGE_PATH)."""
    base: str | None = None
    """The chain's first link (default: the URDF's root)."""
    tip: str | None = None
    """The chain's last link (default: the one leaf of the chain)."""
    snap: bool = True
    """Snap rpy angles within 1e-6 rad of a quarter turn to it exactly."""


class DescriptionFile(_Strict):
    """A robot description (``ROBOT.toml``). Only [robot], the joints, frames and bodies are required:
    without [[motors]] each joint gets a direct motor of its own, the end point defaults to the last
    frame's origin, and without [simplified] there are no simplified models."""

    robot: RobotInfo
    joints: list[Joint]
    motors: list[Motor] = []
    transmissions: list[Transmission] = []
    """[[transmissions]]: how each joint follows its motors, one per joint: direct, linear or gimbal_drive."""
    frames: list[Frame]
    end_point: EndPoint | None = None
    bodies: list[Body]
    variants: Variants = Variants()
    simplified: SimplifiedOptions | None = None
    urdf: UrdfTable | None = None
    """Take the chain from a URDF instead of listing joints, frames and bodies."""


TRANSMISSION_TYPES = ("direct", "linear", "gimbal_drive")  # the ``type`` tags of Transmission


@dataclass(frozen=True)
class MotorUnits:
    """The units of one motor's coordinate, by whether it turns or slides."""

    position: str
    velocity: str
    acceleration: str
    torque: str
    counts: str  # the encoder's resolution unit


ROTARY_UNITS = MotorUnits("rad", "rad/s", "rad/s^2", "N m", "counts/rev")
LINEAR_UNITS = MotorUnits("m", "m/s", "m/s^2", "N", "counts/m")


@dataclass(frozen=True)
class RobotSource:
    """Where a description came from: a built-in robot or a file, and the variants applied to it."""

    builtin: str | None = None
    path: Path | None = None
    variants: str = ""  # "drive_inertia=cog_only": a modelling variant of the loaded description
    base: RobotSource | None = None  # an overlay's description (description/overlay.py)

    def __post_init__(self) -> None:
        if (self.builtin is None) == (self.path is None):
            raise ValueError("a robot source is a built-in name or a path, not both or neither")

    def __str__(self) -> str:
        base = f"<built-in {self.builtin}>" if self.builtin is not None else str(self.path)
        return f"{base} [{self.variants}]" if self.variants else base

    @property
    def argument(self) -> str:
        """What to pass to `modelgen` to load it again (no folders: generated files stay byte-identical)."""
        return self.builtin if self.builtin is not None else Path(str(self.path)).name

    def companion(self, kind: str) -> tuple[str, Path | Traversable]:
        """The data file of ``kind`` (controllers, budgets, study) that goes with this description:
        the built-in one, or ``<stem>.<kind>.toml`` beside a description file. Returns its label and
        its location, which need not exist."""
        if self.builtin is not None:
            return f"<built-in {self.builtin}.{kind}>", resources.files(
                "modelgen.description"
            ) / "robots" / f"{self.builtin}.{kind}.toml"
        path = Path(str(self.path))
        beside = path.with_name(f"{path.stem}.{kind}.toml")
        if self.base is not None and not beside.exists():  # an overlay's data files are its description's
            return self.base.companion(kind)
        return str(beside), beside


@dataclass(frozen=True)
class Robot:
    """A validated robot description plus the quantities every later step needs."""

    source: RobotSource
    data: DescriptionFile
    hash: str  # sha256 of the file's bytes, printed into generated code and reports
    notes: tuple[str, ...] = ()  # what a model-only description left to defaults

    def _missing(self, field: str, needed_by: str) -> DescriptionError:
        return DescriptionError(str(self.source), field, f"missing; needed by {needed_by}")

    @property
    def cites_thesis(self) -> bool:
        """Its outputs may cite the thesis's equations: it is one of the thesis's robots (built in)."""
        return self.source.builtin is not None

    @property
    def end_point(self) -> EndPoint:
        assert self.data.end_point is not None  # parse_robot fills in the default
        return self.data.end_point

    @property
    def simplified(self) -> SimplifiedOptions:
        """The [simplified] section; an error where something needs the simplified models and there is none."""
        if self.data.simplified is None:
            raise self._missing("simplified", "the simplified models (the controllers' simplified feedforward)")
        return self.data.simplified

    @property
    def command_full_scale(self) -> int:
        if self.data.robot.command_full_scale is None:
            raise self._missing("robot.command_full_scale", "the controllers (their drive commands)")
        return self.data.robot.command_full_scale

    @property
    def name(self) -> str:
        return self.data.robot.name

    @property
    def joint_names(self) -> list[str]:
        return [j.name for j in self.data.joints]

    @property
    def motor_names(self) -> list[str]:
        return [m.name for m in self.data.motors]

    @property
    def n(self) -> int:
        return len(self.data.joints)

    def transmission_for(self, joint: str) -> Transmission:
        return next(t for t in self.data.transmissions if t.joint == joint)

    @property
    def joint_ranges(self) -> np.ndarray:
        """Joint ranges in SI units, shape (n, 2): radians, metres for a prismatic joint."""
        return np.array(
            [np.radians(j.range_deg) if j.range_deg is not None else j.range_m for j in self.data.joints], dtype=float
        )

    @property
    def prismatic(self) -> list[bool]:
        return [j.kind == "prismatic" for j in self.data.joints]

    @property
    def torque_limits(self) -> np.ndarray:
        return np.array([m.torque_limit for m in self.data.motors], dtype=float)

    @property
    def velocity_limits(self) -> np.ndarray:
        return np.array([m.velocity_limit for m in self.data.motors], dtype=float)

    @property
    def linear_motors(self) -> list[bool]:
        """Which motors are linear: each drives a prismatic joint directly (its position is in m, its
        force in N). A motor behind a linear gear (a lead screw) turns: rad and N m."""
        linear = set()
        kinds = {j.name: j.kind for j in self.data.joints}
        for t in self.data.transmissions:
            if kinds.get(t.joint) == "prismatic" and t.type == "direct" and len(t.input) == 1:
                linear |= set(t.input)
        return [m.name in linear for m in self.data.motors]

    def motor_units(self, i: int) -> MotorUnits:
        return LINEAR_UNITS if self.linear_motors[i] else ROTARY_UNITS

    def _resolutions(self) -> list[tuple[float, bool]]:
        """(encoder counts per revolution or per metre, linear) of each motor; a one-line error naming
        the missing field where a motor has none."""
        out = []
        robot = self.data.robot
        for m, linear in zip(self.data.motors, self.linear_motors):
            if linear:
                counts = m.encoder_counts_per_m or robot.encoder_counts_per_m
                if counts is None:
                    raise self._missing(
                        "robot.encoder_counts_per_m", f"the controllers and simulations (motor {m.name} is linear)"
                    )
            else:
                counts = m.encoder_counts_per_rev or robot.encoder_counts_per_rev
                if counts is None:
                    raise self._missing(
                        "robot.encoder_counts_per_rev", "the controllers and simulations (errors in counts)"
                    )
            out.append((float(counts), linear))
        return out

    @property
    def counts_per_unit(self) -> np.ndarray:
        """Encoder counts per motor position unit, per motor: per rad for a rotary motor (its own
        encoder_counts_per_rev, else [robot]'s, / 2 pi), per m for a linear one (encoder_counts_per_m)."""
        return np.array([c if linear else c / (2.0 * math.pi) for c, linear in self._resolutions()])

    @property
    def units_per_count(self) -> np.ndarray:
        """One encoder count in each motor's unit (rad or m): the firmware's conversion."""
        return np.array([1.0 / c if linear else 2.0 * math.pi / c for c, linear in self._resolutions()])

    def with_variants(self, **changes: str) -> Robot:
        """The same robot with some modelling variants changed (for comparisons in reports)."""
        variants = self.data.variants.model_copy(update=changes)
        Variants.model_validate(variants.model_dump())
        data = self.data.model_copy(update={"variants": variants})
        tag = ",".join(f"{k}={v}" for k, v in sorted(changes.items()))
        digest = hashlib.sha256((self.hash + tag).encode()).hexdigest()
        tag = f"{self.source.variants},{tag}" if self.source.variants else tag
        return Robot(source=replace(self.source, variants=tag), data=data, hash=digest, notes=self.notes)


def elementary_rotation(axis: str, degrees: float) -> np.ndarray:
    """Rotation matrix about a coordinate axis; exact for multiples of 90 degrees."""
    quarter = degrees / 90.0
    if abs(quarter - round(quarter)) < 1e-12:
        k = int(round(quarter)) % 4
        c, s = (1.0, 0.0, -1.0, 0.0)[k], (0.0, 1.0, 0.0, -1.0)[k]
    else:
        c, s = math.cos(math.radians(degrees)), math.sin(math.radians(degrees))
    i = "xyz".index(axis)
    j, k_ = (i + 1) % 3, (i + 2) % 3
    r = np.eye(3)
    r[j, j], r[j, k_], r[k_, j], r[k_, k_] = c, -s, s, c
    return r


def rotation_matrix(spec: Any, file: str, field: str) -> np.ndarray:
    """A rotation given either as elementary rotations [["x", 90], ...] or as a 3x3 matrix."""
    if not spec:
        return np.eye(3)
    if all(len(row) == 2 and isinstance(row[0], str) for row in spec):
        r = np.eye(3)
        for idx, (axis, deg) in enumerate(spec):
            if axis not in ("x", "y", "z"):
                raise DescriptionError(file, f"{field}[{idx}]", f"axis must be x, y or z, not {axis!r}")
            if isinstance(deg, str) or not math.isfinite(deg) or abs(deg) > 360.0:
                raise DescriptionError(
                    file, f"{field}[{idx}]", f"angle must be a number of degrees in [-360, 360] (got {deg!r})"
                )
            r = r @ elementary_rotation(axis, float(deg))
        return r
    m = np.array(spec, dtype=object)
    if m.shape != (3, 3) or any(isinstance(v, str) for v in m.flat):
        raise DescriptionError(file, field, "must be a list of [axis, degrees] pairs or a 3x3 matrix of numbers")
    m = m.astype(float)
    if not np.all(np.isfinite(m)) or np.max(np.abs(m @ m.T - np.eye(3))) > 1e-9 or np.linalg.det(m) < 0:
        raise DescriptionError(file, field, "3x3 matrix is not a proper rotation (orthonormal, det +1)")
    return m


def resolve_robot_path(name_or_path: str | Path) -> tuple[RobotSource, bytes]:
    """A built-in robot name or a path to a TOML file -> (its source, file bytes)."""
    text = str(name_or_path)
    if text in BUILTIN_ROBOTS:
        res = resources.files("modelgen.description") / "robots" / f"{text}.toml"
        return RobotSource(builtin=text), res.read_bytes()
    path = Path(text)
    try:
        _regular_file(path, str(path))
        return RobotSource(path=path), path.read_bytes()
    except FileNotFoundError:
        known = ", ".join(BUILTIN_ROBOTS)
        raise DescriptionError(str(path), "(file)", f"no such file, and not a built-in robot ({known})") from None
    except OSError as exc:
        raise DescriptionError(str(path), "(file)", f"cannot be read: {exc.strerror or exc}") from None


def data_file(robot: Robot, kind: str, path: str | Path | None) -> tuple[str, Path | Traversable]:
    """Label and location of the robot's ``kind`` data file: ``path`` if given, else the one that
    goes with its description (:meth:`RobotSource.companion`); it need not exist."""
    if path is None:
        return robot.source.companion(kind)
    return str(path), Path(path)


def number_field(source: str, where: str, value: Any, lo: float, hi: float, unit: str = "") -> float:
    """A data file's number in [lo, hi] (not a bool, finite), or a one-line error naming the field."""
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not (math.isfinite(value) and lo <= value <= hi)
    ):
        of = f" of {unit}" if unit else ""
        raise DescriptionError(source, where, f"must be a number{of} in [{lo:g}, {hi:g}] (got {value!r})")
    return float(value)


MAX_INPUT_BYTES = 64 * 2**20  # no description or data file is this big; /dev/zero would be endless


def _regular_file(path: Path, label: str) -> None:
    """A FIFO, a device or a folder is not a file to read (reading a FIFO would block for ever)."""
    import stat

    info = path.stat()  # FileNotFoundError for the caller's message
    if not stat.S_ISREG(info.st_mode):
        kind = "a folder" if stat.S_ISDIR(info.st_mode) else "not a regular file (a FIFO, socket or device)"
        raise DescriptionError(label, "(file)", f"is {kind}; give a TOML file")
    if info.st_size > MAX_INPUT_BYTES:
        raise DescriptionError(label, "(file)", f"is larger than {MAX_INPUT_BYTES // 2**20} MB: not a data file")


def data_file_present(label: str, where: Path | Traversable) -> bool:
    """Whether a data file is there: absent is False; a folder, FIFO or device in its place is an
    error (never silently "no data")."""
    if not isinstance(where, Path):
        return where.is_file()
    if not where.exists():
        return False
    _regular_file(where, label)
    return True


def read_data_file(label: str, where: Path | Traversable) -> str:
    """A data file's text; an unreadable or non-UTF-8 file is a one-line error naming it."""
    try:
        if isinstance(where, Path):
            _regular_file(where, label)
        blob = where.read_bytes()
    except OSError as exc:
        raise DescriptionError(label, "(file)", f"cannot be read: {exc.strerror or exc}") from None
    try:
        return blob.decode("utf-8")
    except UnicodeDecodeError:
        raise DescriptionError(label, "(file)", "is not UTF-8 text, so not a TOML file") from None


def load_robot(name_or_path: str | Path) -> Robot:
    """Load and validate a robot description (built-in name, TOML file, or a URDF file: its chain as
    a model-only description, the data files beside it as for a TOML file)."""
    source, blob = resolve_robot_path(name_or_path)
    if source.path is not None and source.path.suffix.lower() == ".urdf":
        from modelgen.description.urdf import c_identifier

        name = c_identifier(source.path.stem.lower())[:31]  # as import-urdf names it, within robot.name's length
        raw = {"robot": {"name": name, "gravity": 9.81}, "urdf": {"file": source.path.name}}
        return _parse_raw(raw, source, blob)
    return parse_robot(blob, source)


URDF_KEYS = {"file", "base", "tip", "snap"}


def resolve_urdf_path(file: str, source: RobotSource, where: str) -> Path:
    """``urdf.file``: relative to the description's folder, or ``package://NAME/...`` found in a
    folder of ROS_PACKAGE_PATH."""
    import os

    if file.startswith("package://"):
        package, _, rest = file[len("package://") :].partition("/")
        if not package or package in (".", "..") or "/" in package or "\\" in package:
            raise DescriptionError(where, "urdf.file", f"{file!r}: package:// needs a package name")
        roots = [Path(p) for p in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if p]
        for root in roots:
            for top in (root / package, root) if root.name == package else (root / package,):
                candidate = top / rest
                if not candidate.is_file():
                    continue
                # inside the package, with every link resolved: no '..' or symlink leaves it
                if not candidate.resolve().is_relative_to(top.resolve()):
                    raise DescriptionError(
                        where, "urdf.file", f"{file!r} resolves to {candidate.resolve()}, outside package {package!r}"
                    )
                return candidate
        raise DescriptionError(
            where, "urdf.file", f"{file!r}: package {package!r} not found in ROS_PACKAGE_PATH ({len(roots)} folders)"
        )
    base = source.path.parent if source.path is not None else Path.cwd()
    return base / file


def with_urdf_chain(raw: dict, source: RobotSource, where: str) -> tuple[dict, str, list[str]]:
    """The description ``raw`` with its ``[urdf]`` chain's joints, frames, bodies and end point
    (and, without [[motors]], the joints' limits and SimpleTransmission gears) filled in, and the
    chain's hash and notes (snaps, merges). What the TOML states (motors, transmissions, the end
    point) wins."""
    from modelgen.description.urdf import SNAP_RAD, load_chain
    from modelgen.description.urdf_toml import description_data, model_only_data

    spec = raw["urdf"]
    if not isinstance(spec, dict) or not isinstance(spec.get("file"), str):
        raise DescriptionError(where, "urdf", 'must be a table with file = "arm.urdf" (and optional base, tip, snap)')
    unknown = sorted(set(spec) - URDF_KEYS)
    if unknown:
        raise DescriptionError(where, f"urdf.{unknown[0]}", f"unknown field (known: {', '.join(sorted(URDF_KEYS))})")
    for key in ("base", "tip"):
        if spec.get(key) is not None and not isinstance(spec[key], str):
            raise DescriptionError(where, f"urdf.{key}", "must be a link name")
    if not isinstance(spec.get("snap", True), bool):
        raise DescriptionError(where, "urdf.snap", "must be true or false")
    for key in ("joints", "frames", "bodies"):
        if key in raw:
            raise DescriptionError(where, key, "given by the URDF of [urdf]: leave it out of the description")
    path = resolve_urdf_path(spec["file"], source, where)
    chain = load_chain(path, spec.get("base"), spec.get("tip"), SNAP_RAD if spec.get("snap", True) else 0.0)
    robot: dict = raw["robot"] if isinstance(raw.get("robot"), dict) else {}
    try:  # the name is the TOML's (checked as any robot.name); "robot" only fills the data
        data = model_only_data(description_data(chain, "robot")[0])
    except ModelgenError as exc:  # a prismatic joint, gravity not along -z
        raise DescriptionError(where, "urdf", str(exc)) from None
    merged = {**data, **{k: v for k, v in raw.items() if k != "urdf"}}
    merged["robot"] = {**{k: v for k, v in data["robot"].items() if k in ("title",)}, **robot}
    if "motors" in raw:  # the TOML describes the drives: the URDF's limits and gears are not used
        for joint in merged["joints"]:
            joint.pop("torque_limit", None)
            joint.pop("velocity_limit", None)
        if "transmissions" not in raw:
            merged.pop("transmissions", None)
    return merged, chain.hash, [f"{path.name}: {note}" for note in chain.notes]


def parse_robot(blob: bytes, source: RobotSource | str) -> Robot:
    if isinstance(source, str):
        source = RobotSource(path=Path(source))
    return _parse_raw(_toml(blob, str(source)), source, blob)


def _toml(blob: bytes, where: str) -> dict:
    """A description file's TOML, or a one-line error naming the file."""
    try:
        return tomllib.loads(blob.decode("utf-8"))
    except UnicodeDecodeError:
        raise DescriptionError(where, "(file)", "is not UTF-8 text, so not a TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise DescriptionError(where, "(file)", f"is not valid TOML: {exc}") from None
    except RecursionError:
        raise DescriptionError(where, "(file)", "nests arrays or tables too deeply to be a description") from None


def _parse_raw(raw: dict, source: RobotSource, blob: bytes) -> Robot:
    if "overlay" in raw:
        return _parse_overlay(raw, source, blob)
    where = str(source)
    digest = hashlib.sha256(blob).hexdigest()
    chain_notes: list[str] = []
    if "urdf" in raw:
        raw, chain_hash, chain_notes = with_urdf_chain(raw, source, where)
        digest = hashlib.sha256((digest + chain_hash).encode()).hexdigest()
    try:
        data = DescriptionFile.model_validate(raw)
    except RecursionError:
        raise DescriptionError(where, "(file)", "nests arrays or tables too deeply to be a description") from None
    except ValidationError as exc:
        raise validation_error(where, raw, exc, DescriptionFile) from None
    data, notes = model_only_defaults(data, where)
    _check_semantics(data, where)
    return Robot(source=source, data=data, hash=digest, notes=tuple(chain_notes) + notes)


def _parse_overlay(raw: dict, source: RobotSource, blob: bytes) -> Robot:
    """A description overlay (description/overlay.py): its description loaded, then its bodies' and
    motors' numbers put in place by name, and the result validated as any description."""
    from modelgen.description.overlay import OverlayFile

    where = str(source)
    try:
        ov = OverlayFile.model_validate(raw)
    except ValidationError as exc:
        raise validation_error(where, raw, exc, OverlayFile) from None
    ref = ov.overlay.description
    if ref in BUILTIN_ROBOTS:
        base_source, base_blob = resolve_robot_path(ref)
    else:
        folder = source.path.parent if source.path is not None else Path.cwd()
        try:
            base_source, base_blob = resolve_robot_path(folder / ref)
        except DescriptionError as exc:
            raise DescriptionError(where, "overlay.description", f"{ref!r}: {exc.problem}") from None
    base_raw = (
        _toml(base_blob, str(base_source)) if base_source.path is None or base_source.path.suffix != ".urdf" else None
    )
    if base_raw is None or "overlay" in base_raw:
        raise DescriptionError(
            where, "overlay.description", f"{ref!r} must be a TOML description (not a URDF or another overlay)"
        )
    base_digest = hashlib.sha256(base_blob).hexdigest()
    chain_notes: list[str] = []
    if "urdf" in base_raw:
        base_raw, chain_hash, chain_notes = with_urdf_chain(base_raw, base_source, str(base_source))
        base_digest = hashlib.sha256((base_digest + chain_hash).encode()).hexdigest()
    if ov.overlay.description_sha256 is not None and ov.overlay.description_sha256 != base_digest:
        raise DescriptionError(
            where, "overlay.description_sha256",
            f"{ref!r} has changed since the overlay was written (sha256 {base_digest[:12]}..., the overlay "
            f"was identified on {ov.overlay.description_sha256[:12]}...): identify again",
        )  # fmt: skip
    merged: dict[str, Any] = {k: (list(v) if isinstance(v, list) else v) for k, v in base_raw.items()}
    changes: tuple[tuple[str, list[dict[str, Any]]], ...] = (
        ("bodies", [b.model_dump() for b in ov.bodies]),
        ("motors", [m.model_dump() for m in ov.motors]),
    )
    for key, items in changes:
        index = {d.get("name"): k for k, d in enumerate(merged.get(key, [])) if isinstance(d, dict)}
        for k, item in enumerate(items):
            if item["name"] not in index:
                hint = did_you_mean(item["name"], [str(n) for n in index])
                raise DescriptionError(where, f"{key}[{k}].name", f"{item['name']!r} is not one of {ref}'s {key}{hint}")
            target = dict(merged[key][index[item["name"]]])
            target.update({f: v for f, v in item.items() if f != "name" and v is not None})
            if key == "bodies":
                target.pop("rotation", None)  # the overlay's inertia is in the frame's axes
            merged[key][index[item["name"]]] = target
    if ov.overlay.name is not None:
        robot_table = merged.get("robot")
        merged["robot"] = {**(robot_table if isinstance(robot_table, dict) else {}), "name": ov.overlay.name}
    overlay_source = replace(source, base=base_source)
    try:
        data = DescriptionFile.model_validate(merged)
    except ValidationError as exc:
        raise validation_error(where, merged, exc, DescriptionFile) from None
    data, notes = model_only_defaults(data, where)
    _check_semantics(data, where)
    digest = hashlib.sha256(blob + base_digest.encode()).hexdigest()
    return Robot(source=overlay_source, data=data, hash=digest, notes=tuple(chain_notes) + notes)


# a model-only description's motors: placeholders, reported, and used only for sampling states and
# for the torque-error percentages (the model itself does not depend on them)
DEFAULT_TORQUE_LIMIT = 100.0  # N m
DEFAULT_VELOCITY_LIMIT = 3.0  # rad/s


def model_only_defaults(d: DescriptionFile, f: str) -> tuple[DescriptionFile, tuple[str, ...]]:
    """The description with what a model-only description may leave out filled in, and a note for each."""
    notes: list[str] = []
    update: dict[str, Any] = {}
    if not d.motors:
        motors, placeholder = [], []
        for j in d.joints:
            for key in ("torque_limit", "velocity_limit"):
                value = getattr(j, key)
                if value is None:
                    placeholder.append(f"{j.name}.{key}")
            motors.append(
                Motor(
                    name=f"{j.name}_motor",
                    description=f"direct drive of joint {j.name} (no [[motors]] in the description)",
                    torque_limit=DEFAULT_TORQUE_LIMIT if j.torque_limit is None else j.torque_limit,
                    velocity_limit=DEFAULT_VELOCITY_LIMIT if j.velocity_limit is None else j.velocity_limit,
                )
            )
        update["motors"] = motors
        notes.append(
            "no [[motors]]: each joint is driven directly by a motor named JOINT_motor"
            + (
                f"; placeholder limits {DEFAULT_TORQUE_LIMIT:g} N m and {DEFAULT_VELOCITY_LIMIT:g} rad/s "
                f"for {', '.join(placeholder)} (a joint's torque_limit and velocity_limit set them)"
                if placeholder
                else ""
            )
        )
        covered = {t.joint for t in d.transmissions}
        missing = [j.name for j in d.joints if j.name not in covered]
        if missing:
            extra = [DirectTransmission(joint=n, type="direct", input={f"{n}_motor": 1}) for n in missing]
            update["transmissions"] = list(d.transmissions) + extra
            if d.transmissions:
                notes.append(f"no transmission for {', '.join(missing)}: driven directly")
    else:
        for i, j in enumerate(d.joints):
            for key in ("torque_limit", "velocity_limit"):
                if getattr(j, key) is not None:
                    raise DescriptionError(
                        f, f"joints[{i}] ({j.name}).{key}", "a limit of the motors: with [[motors]] it goes there"
                    )
    if d.end_point is None:
        parents = {fr.parent for fr in d.frames}
        leaves = [fr.name for fr in d.frames if fr.name not in parents]
        if len(leaves) != 1:
            raise DescriptionError(
                f, "end_point", f"missing, and no single last frame to default to (frames ending a chain: {leaves})"
            )
        update["end_point"] = EndPoint(frame=leaves[0], position=[0.0, 0.0, 0.0])
        notes.append(f"no [end_point]: the origin of frame {leaves[0]}")
    if d.simplified is None:
        notes.append("no [simplified]: the full model only (no simplified models)")
    return (d.model_copy(update=update) if update else d), tuple(notes)


def _finite(values, file, field, what="value"):
    arr = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise DescriptionError(file, field, f"{what} must be finite (got {values})")
    return arr


def _unique(names, file, section, problem="duplicate name"):
    seen = set()
    for i, name in enumerate(names):
        if name in seen:
            raise DescriptionError(file, f"{section}[{i}] ({name}).name", problem)
        seen.add(name)


def _check_range(rng, file, field, unit="deg", limit=MAX_ANGLE_DEG):
    if len(rng) != 2:
        raise DescriptionError(file, field, f"must be [low, high] (got {len(rng)} values)")
    lo, hi = _finite(rng, file, field, "range ends")
    if not lo < hi:
        raise DescriptionError(file, field, f"range is empty or inverted: [{lo}, {hi}] {unit}")
    if max(abs(lo), abs(hi)) > limit:
        raise DescriptionError(file, field, f"range [{lo}, {hi}] is not plausible in {unit}")


C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if inline int long "
    "register restrict return short signed sizeof static struct switch typedef union unsigned void volatile while "
    "_Alignas _Alignof _Atomic _Bool _Complex _Generic _Imaginary _Noreturn _Static_assert _Thread_local".split()
)


def c_identifier_problem(name: str) -> str | None:
    """Why ``name`` cannot be (part of) a C identifier, or None: letters, digits and underscores,
    not a keyword, not reserved to the implementation (a leading "__" or "_" and a capital)."""
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]{0,30}", name):
        return f"{name!r} is not a C identifier (letters, digits, '_'; at most 31 characters)"
    if name in C_KEYWORDS:
        return f"{name!r} is a C keyword"
    if name.startswith("__") or re.match(r"_[A-Z]", name):
        return f"{name!r} is reserved in C (a leading '__' or '_' and a capital)"
    return None


# names the package's build files give meaning to: CMake's reserved targets (the package's library is
# a target named after the robot), the C and maths libraries (-lc, -lm) and the Makefile's own targets
RESERVED_ROBOT_NAMES = frozenset(
    "all help install preinstall clean edit_cache rebuild_cache test package package_source zero_check "
    "run_tests list_install_components install_local install_strip depend c m firmware bench".split()
)


def _check_semantics(d: DescriptionFile, f: str) -> None:
    r = d.robot
    if not re.fullmatch(r"[a-z][a-z0-9_]{0,30}", r.name):
        raise DescriptionError(
            f, "robot.name", f"must be a lower-case C identifier (it prefixes the generated API), got {r.name!r}"
        )
    if r.name in RESERVED_ROBOT_NAMES or r.name.startswith("cmake"):
        raise DescriptionError(
            f, "robot.name", f"{r.name!r} is reserved by CMake, make or the C libraries the package links; rename it"
        )
    if isinstance(r.gravity, list):
        g = _finite(r.gravity, f, "robot.gravity", "gravity")
        if g.shape != (3,) or not float(np.linalg.norm(g)) <= 100.0:
            raise DescriptionError(
                f, "robot.gravity", f"must be [gx, gy, gz] in m/s^2 with a magnitude of at most 100 (got {r.gravity})"
            )
    elif not (math.isfinite(r.gravity) and 0.0 <= r.gravity <= 100.0):
        raise DescriptionError(f, "robot.gravity", f"must be in [0, 100] m/s^2 (got {r.gravity})")
    if not (math.isfinite(r.base_height) and abs(r.base_height) <= MAX_LENGTH_M):
        raise DescriptionError(f, "robot.base_height", f"not a plausible length in metres (got {r.base_height})")
    # integers the generated C holds exactly: counts in a long (32 bits at least), the command in an
    # int, exact in float32 so that round(tau / limit * full scale) never casts beyond INT_MAX
    for key, most in (
        ("encoder_counts_per_rev", MAX_ENCODER_COUNTS),
        ("encoder_counts_per_m", MAX_ENCODER_COUNTS),
        ("command_full_scale", MAX_COMMAND_FULL_SCALE),
    ):
        value = getattr(r, key)
        if value is not None and not 0 < value <= most:
            digits = str(value)
            shown = digits if len(digits) <= 16 else f"an integer of {len(digits.lstrip('-'))} digits"
            raise DescriptionError(f, f"robot.{key}", f"must be in [1, {most:,}] (got {shown})")

    named: list[tuple[str, list[str]]] = [
        ("joints", [j.name for j in d.joints]),
        ("motors", [m.name for m in d.motors]),
    ]
    for section, names in named:
        for i, name in enumerate(names):
            problem = c_identifier_problem(name)
            if problem:
                raise DescriptionError(f, f"{section}[{i}].name", f"{problem}: it names C symbols and comments")
    # upper-cased in the header's macros (ROBOT_TORQUE_LIMIT_Q1): distinct after case folding too
    _unique(
        [j.name.casefold() for j in d.joints], f, "joints", "duplicate name (ignoring case: the C macros upper-case it)"
    )
    _unique(
        [m.name.casefold() for m in d.motors], f, "motors", "duplicate name (ignoring case: the C macros upper-case it)"
    )
    _unique([fr.name for fr in d.frames], f, "frames")
    _unique([b.name for b in d.bodies], f, "bodies")
    if not d.joints:
        raise DescriptionError(f, "joints", "at least one joint is needed")
    if len(d.joints) > MAX_JOINTS:
        raise DescriptionError(
            f, "joints", f"{len(d.joints)} joints: modelgen derives serial chains of at most {MAX_JOINTS} joints"
        )
    if len(d.motors) != len(d.joints):
        raise DescriptionError(f, "motors", f"{len(d.motors)} motors for {len(d.joints)} joints; need one each")
    joints = {j.name for j in d.joints}
    motors = {m.name for m in d.motors}
    # the C macros are upper case: names must differ after case folding (references stay exact)
    shared = {n.casefold() for n in joints} & {n.casefold() for n in motors}
    if shared:
        raise DescriptionError(f, "motors", f"names shared with joints (ignoring case): {sorted(shared)}")

    for i, j in enumerate(d.joints):
        where = f"joints[{i}] ({j.name})"
        used, unused = ("range_m", "range_deg") if j.kind == "prismatic" else ("range_deg", "range_m")
        if getattr(j, unused) is not None:
            raise DescriptionError(f, f"{where}.{unused}", f"not the range of a {j.kind} joint (use {used})")
        if getattr(j, used) is None:
            raise DescriptionError(f, f"{where}.{used}", "missing required field")
        if j.kind == "prismatic":
            _check_range(j.range_m, f, f"{where}.range_m", "m", MAX_LENGTH_M)
        else:
            _check_range(j.range_deg, f, f"{where}.range_deg")
    for i, m in enumerate(d.motors):
        where = f"motors[{i}] ({m.name})"
        if not (math.isfinite(m.torque_limit) and 0 < m.torque_limit <= 1e7):
            raise DescriptionError(
                f, f"{where}.torque_limit", f"must be positive, in N m, at most 1e7 (got {m.torque_limit})"
            )
        if not (math.isfinite(m.velocity_limit) and 0 < m.velocity_limit <= 1e5):
            raise DescriptionError(
                f, f"{where}.velocity_limit", f"must be positive, in rad/s, at most 1e5 (got {m.velocity_limit})"
            )
        for key in ("encoder_counts_per_rev", "encoder_counts_per_m"):
            value = getattr(m, key)
            if value is not None and not 0 < value <= MAX_ENCODER_COUNTS:
                digits = str(value)
                shown = digits if len(digits) <= 16 else f"an integer of {len(digits.lstrip('-'))} digits"
                raise DescriptionError(f, f"{where}.{key}", f"must be in [1, {MAX_ENCODER_COUNTS:,}] (got {shown})")
        for key, hi in (("rotor_inertia", 1e3), ("viscous_friction", 1e6), ("coulomb_friction", 1e7)):
            value = getattr(m, key)
            if not (math.isfinite(value) and 0.0 <= value <= hi):
                raise DescriptionError(f, f"{where}.{key}", f"must be in [0, {hi:g}] (got {value})")
        if not (math.isfinite(m.friction_smoothing) and 1e-6 <= m.friction_smoothing <= 1e3):
            raise DescriptionError(
                f, f"{where}.friction_smoothing", f"must be in [1e-06, 1000] (got {m.friction_smoothing})"
            )

    _check_transmissions(d, f, joints, motors)
    _check_frames(d, f, joints, motors)
    _check_bodies(d, f)
    _check_simplified(d, f)


def _check_gimbal_drive(t: GimbalDriveTransmission, joint: Joint, f: str, where: str) -> None:
    if joint.kind == "prismatic":
        raise DescriptionError(f, f"{where}.type", "a gimbal_drive turns a revolute joint, not a prismatic one")
    if not (math.isfinite(t.gradient_deg) and 0.0 < t.gradient_deg < 90.0):
        raise DescriptionError(f, f"{where}.gradient_deg", f"must be in (0, 90) degrees (got {t.gradient_deg})")
    if t.sign not in (-1, 1):
        raise DescriptionError(f, f"{where}.sign", f"must be -1 or 1 (got {t.sign})")
    _finite([t.input_offset_deg], f, where, "offsets")
    _check_range(t.branch_deg, f, f"{where}.branch_deg")
    b0, b1 = t.branch_deg
    n = b0 / 180.0
    if abs(b1 - b0 - 180.0) > 1e-9 or abs(n - round(n)) > 1e-9:
        raise DescriptionError(
            f,
            f"{where}.branch_deg",
            f"must be a half turn [k*180, (k+1)*180] on which the law is monotonic (got [{b0}, {b1}])",
        )
    # output range of the law over the branch: offset +/- gradient (a revolute joint's range)
    assert joint.range_deg is not None
    lo, hi = joint.range_deg
    out_lo, out_hi = t.output_offset_deg - t.gradient_deg, t.output_offset_deg + t.gradient_deg
    if lo < out_lo - 1e-6 or hi > out_hi + 1e-6:
        raise DescriptionError(
            f,
            f"{where}",
            f"output range [{out_lo:g}, {out_hi:g}] deg does not cover the joint range [{lo:g}, {hi:g}] deg",
        )


def _check_linear(t: LinearTransmission, joint: Joint, f: str, where: str) -> None:
    if not math.isfinite(t.reduction) or not 1e-3 <= abs(t.reduction) <= 1e5:
        raise DescriptionError(
            f,
            f"{where}.reduction",
            f"must be a motor-turns-per-joint-turn ratio with 1e-3 <= |reduction| <= 1e5 (got {t.reduction})",
        )


# what each transmission type checks beyond its schema
_TRANSMISSION_CHECKS: dict[type, Any] = {
    GimbalDriveTransmission: _check_gimbal_drive,
    LinearTransmission: _check_linear,
}


def _check_transmissions(d, f, joints, motors):
    covered = {}
    for i, t in enumerate(d.transmissions):
        where = f"transmissions[{i}] ({t.joint})"
        if t.joint not in joints:
            raise DescriptionError(f, f"{where}.joint", f"unknown joint {t.joint!r}")
        if t.joint in covered:
            raise DescriptionError(f, f"{where}.joint", "joint already has a transmission")
        covered[t.joint] = t
        if not t.input or any(m not in motors for m in t.input):
            bad = [m for m in t.input if m not in motors]
            raise DescriptionError(
                f, f"{where}.input", f"must combine known motors (unknown: {bad})" if bad else "empty"
            )
        if any(c == 0 for c in t.input.values()):
            raise DescriptionError(f, f"{where}.input", "zero coefficient")
        _finite([t.output_offset_deg], f, where, "offsets")
        joint = next(j for j in d.joints if j.name == t.joint)
        check = _TRANSMISSION_CHECKS.get(type(t))
        if check is not None:
            check(t, joint, f, where)
        if joint.kind == "prismatic" and t.output_offset_deg != 0.0:
            raise DescriptionError(f, f"{where}.output_offset_deg", "must be 0 for a prismatic joint")
    for j in d.joints:
        if j.name not in covered:
            raise DescriptionError(f, "transmissions", f"joint {j.name!r} has no transmission")
    # every motor must drive something, or the motor-coordinate model is singular
    used = {m for t in d.transmissions for m in t.input}
    for m in d.motors:
        if m.name not in used:
            raise DescriptionError(f, "transmissions", f"motor {m.name!r} drives no joint")


AXIS_UNIT_TOLERANCE = 1e-9  # |length - 1| of a vector axis; rounding in a written unit vector is allowed


def frame_axis(fr: Frame, file: str = "", where: str = "") -> np.ndarray:
    """A frame's rotation axis as a unit vector (a coordinate axis's exactly)."""
    if isinstance(fr.axis, str):
        return np.eye(3)["xyz".index(fr.axis)]
    a = _finite(fr.axis, file, f"{where}.axis", "axis")
    norm = float(np.linalg.norm(a)) if a.shape == (3,) else 0.0
    if a.shape != (3,) or abs(norm - 1.0) > AXIS_UNIT_TOLERANCE:
        raise DescriptionError(
            file, f"{where}.axis", f"must be x, y, z or a unit vector of 3 numbers (got {fr.axis}, length {norm:.9g})"
        )
    return a / norm


def _check_frames(d, f, joints, motors):
    known = {"base"}
    prismatic = {j.name for j in d.joints if j.kind == "prismatic"}
    frames = {fr.name: fr for fr in d.frames}
    for i, fr in enumerate(d.frames):
        where = f"frames[{i}] ({fr.name})"
        if fr.name == "base":
            raise DescriptionError(f, f"{where}.name", "'base' is the fixed frame and cannot be redefined")
        if fr.parent not in known:
            problem = "is defined after this frame" if fr.parent in frames else "is not a known frame"
            raise DescriptionError(
                f, f"{where}.parent", f"{fr.parent!r} {problem} (frames must be listed parents first)"
            )
        known.add(fr.name)
        t = _finite(fr.translation, f, f"{where}.translation", "translation")
        if t.shape != (3,):
            raise DescriptionError(f, f"{where}.translation", "must have 3 components (m)")
        if np.max(np.abs(t)) > MAX_LENGTH_M:
            raise DescriptionError(
                f, f"{where}.translation", f"not plausible in metres (got {fr.translation}; millimetres?)"
            )
        rotation_matrix(fr.fixed_rotation, f, f"{where}.fixed_rotation")
        frame_axis(fr, f, where)
        if not fr.angle:
            raise DescriptionError(f, f"{where}.angle", "empty: a fixed frame needs no entry, fold it into its child")
        if any(c == 0 for c in fr.angle.values()):
            raise DescriptionError(f, f"{where}.angle", "zero coefficient: every listed coordinate must turn the frame")
        unknown = [k for k in fr.angle if k not in joints and k not in motors]
        if unknown:
            raise DescriptionError(f, f"{where}.angle", f"unknown coordinates {unknown}")
        kinds = {k in joints for k in fr.angle}
        if len(kinds) > 1:
            raise DescriptionError(f, f"{where}.angle", "mixes joint and motor coordinates")
        sliding = [k for k in fr.angle if k in prismatic]
        if sliding and (len(fr.angle) != 1 or fr.angle[sliding[0]] != 1):
            raise DescriptionError(
                f, f"{where}.angle", f"a prismatic joint ({sliding[0]}) slides its frame alone, with coefficient 1"
            )
        if fr.thesis_relative_to is not None and fr.thesis_relative_to not in motors:
            raise DescriptionError(f, f"{where}.thesis_relative_to", f"not a motor: {fr.thesis_relative_to!r}")
        if any(k in motors for k in fr.angle) and fr.parent != "base":
            raise DescriptionError(f, f"{where}.parent", "a motor-shaft frame must hang from 'base'")
    if d.end_point.frame not in frames:
        raise DescriptionError(f, "end_point.frame", f"unknown frame {d.end_point.frame!r}")
    e = _finite(d.end_point.position, f, "end_point.position", "position")
    if e.shape != (3,) or np.max(np.abs(e)) > MAX_LENGTH_M:
        raise DescriptionError(f, "end_point.position", "must be 3 plausible lengths in metres")


def _check_bodies(d, f):
    frames = {fr.name: fr for fr in d.frames}
    if not d.bodies:
        raise DescriptionError(f, "bodies", "at least one body is needed")
    for i, b in enumerate(d.bodies):
        where = f"bodies[{i}] ({b.name})"
        if b.frame not in frames:
            raise DescriptionError(f, f"{where}.frame", f"unknown frame {b.frame!r}")
        if not (math.isfinite(b.mass) and MIN_MASS_KG <= b.mass <= 1e6):
            raise DescriptionError(
                f,
                f"{where}.mass",
                f"must be positive, in kg, from {MIN_MASS_KG:g} to 1e6 (got {b.mass})",
            )
        c = _finite(b.cog, f, f"{where}.cog", "COG")
        if c.shape != (3,):
            raise DescriptionError(f, f"{where}.cog", "must have 3 components (m)")
        if np.max(np.abs(c)) > MAX_LENGTH_M:
            raise DescriptionError(f, f"{where}.cog", f"not plausible in metres (got {b.cog}; millimetres?)")
        inertia = np.array(b.inertia, dtype=float) if all(len(r) == 3 for r in b.inertia) else None
        if inertia is None or inertia.shape != (3, 3):
            raise DescriptionError(f, f"{where}.inertia", "must be a 3x3 matrix (kg m^2)")
        _finite(inertia, f, f"{where}.inertia", "inertia entries")
        if np.max(np.abs(inertia - inertia.T)) > 1e-12 * max(1.0, np.max(np.abs(inertia))):
            raise DescriptionError(f, f"{where}.inertia", "not symmetric")
        eig = np.linalg.eigvalsh(inertia)
        if eig[0] <= 0:
            raise DescriptionError(
                f, f"{where}.inertia", f"not positive definite (principal moments {[float(f'{e:.9g}') for e in eig]})"
            )
        tol = 1e-9 * eig[-1]
        if eig[0] + eig[1] < eig[2] - tol:
            raise DescriptionError(
                f,
                f"{where}.inertia",
                f"violates the triangle inequality: principal moments {[float(f'{e:.9g}') for e in eig]} "
                "(no rigid body has them)",
            )
        if max(eig) > 1e4:
            raise DescriptionError(f, f"{where}.inertia", f"not plausible in kg m^2 (largest moment {max(eig):g})")
        rotation_matrix(b.rotation, f, f"{where}.rotation")
        drives = any(k not in {j.name for j in d.joints} for k in frames[b.frame].angle)
        if b.drive and not drives:
            raise DescriptionError(f, f"{where}.drive", "a drive body must move with a motor-shaft frame")


MAX_SAMPLE_STATES = 1_000_000  # states the simplified models are averaged over (memory and time)
GRID_AUTO_MAX_STATES = 10_000  # the largest grid sample = "auto" takes


def sample_kind(options: SimplifiedOptions, n: int) -> str:
    """The sample a description's simplified models are averaged over: its stated one, or for
    "auto" the grid while it is small enough."""
    if options.sample != "auto":
        return options.sample
    return "workspace_grid" if options.grid_points**n <= GRID_AUTO_MAX_STATES else "workspace_random"


MAX_GRAVITY_HARMONICS = 8
# members of the simplified family with a constant M and constant Coriolis coefficients (model/simplified.py)
CONTROLLER_MODELS = ("eq96", "eq96_gravity", "eq96_gravity_fit")
# a bound on the work one description can ask for: the derivation's cost grows steeply with the
# joints (a 7-joint arm takes seconds by Newton-Euler), and a 1,000-joint file would run for hours
MAX_JOINTS = 32
MIN_MASS_KG = 1e-9  # a microgram: below it a body's inertia is rounding, not a body
MAX_ENCODER_COUNTS = 2**31 - 1  # counts per revolution or metre: a C long holds a turn's worth
MAX_COMMAND_FULL_SCALE = 2**24  # exact in float32, well inside an int


def _check_simplified(d, f):
    s = d.simplified
    if s is None:
        return
    n = len(d.joints)
    if not 2 <= s.grid_points <= 50 or (s.sample == "workspace_grid" and s.grid_points**n > MAX_SAMPLE_STATES):
        raise DescriptionError(
            f,
            "simplified.grid_points",
            f"must be at least 2 with grid_points^{n} <= {MAX_SAMPLE_STATES:,} states (got {s.grid_points})",
        )
    if not 10 <= s.random_points <= MAX_SAMPLE_STATES:
        raise DescriptionError(
            f, "simplified.random_points", f"must be in [10, {MAX_SAMPLE_STATES:,}] (got {s.random_points})"
        )
    if not 0 <= s.seed < 2**32:
        raise DescriptionError(f, "simplified.seed", f"must be an integer in [0, 2^32) (got {s.seed})")
    for i, e in enumerate(s.mass_pattern):
        if len(e) != 2 or not all(1 <= v <= n for v in e):
            raise DescriptionError(f, f"simplified.mass_pattern[{i}]", f"must be [row, col] with 1 <= index <= {n}")
    pattern = {tuple(e) for e in s.mass_pattern}
    for a, b in pattern:
        if (b, a) not in pattern:
            raise DescriptionError(f, "simplified.mass_pattern", f"not symmetric: has [{a}, {b}] but not [{b}, {a}]")
    for i in range(1, n + 1):
        if (i, i) not in pattern:
            raise DescriptionError(
                f, "simplified.mass_pattern", f"diagonal entry [{i}, {i}] missing (M would be singular)"
            )
    for i, e in enumerate(s.coriolis_monomials):
        if len(e) != 3 or not all(1 <= v <= n for v in e):
            raise DescriptionError(
                f, f"simplified.coriolis_monomials[{i}]", f"must be [row, j, k] with 1 <= index <= {n}"
            )
    if not 1 <= s.gravity_harmonics <= MAX_GRAVITY_HARMONICS:
        raise DescriptionError(
            f, "simplified.gravity_harmonics", f"must be in [1, {MAX_GRAVITY_HARMONICS}] (got {s.gravity_harmonics})"
        )
    if not 10 <= s.gravity_fit_points <= MAX_SAMPLE_STATES:
        raise DescriptionError(
            f, "simplified.gravity_fit_points", f"must be in [10, {MAX_SAMPLE_STATES:,}] (got {s.gravity_fit_points})"
        )
    if s.controller_model not in CONTROLLER_MODELS:
        raise DescriptionError(
            f,
            "simplified.controller_model",
            f"must be a constant-M simplified model: {', '.join(CONTROLLER_MODELS)} (got {s.controller_model!r})",
        )


# Plausibility: values a robot arm's description can have but almost never does. Each is a warning
# naming the field and the likely unit mistake; `modelgen --strict` makes them errors.
MAX_PLAUSIBLE_MASS_KG = 500.0
MAX_PLAUSIBLE_TORQUE_NM = 1e5
MAX_PLAUSIBLE_SPEED_RAD_S = 500.0


def plausibility_warnings(robot: Robot) -> list[str]:
    """Likely unit mistakes in a valid description, one line each (file: field: problem)."""
    d, f = robot.data, str(robot.source)
    out = []
    reach = sum(float(np.linalg.norm(fr.translation)) for fr in d.frames)
    reach += float(np.linalg.norm(robot.end_point.position))
    for i, b in enumerate(d.bodies):
        where = f"bodies[{i}] ({b.name})"
        if b.mass > MAX_PLAUSIBLE_MASS_KG:
            out.append(f"{f}: {where}.mass: {b.mass:g} kg is implausible for a link (grams entered as kg?)")
        cog = float(np.linalg.norm(b.cog))
        if cog > 2.0 * reach + 0.1:
            out.append(
                f"{f}: {where}.cog: {cog:g} m from its frame, the arm reaches {reach:.3g} m "
                "(millimetres entered as metres?)"
            )
        moment = float(np.max(np.linalg.eigvalsh(np.array(b.inertia, dtype=float))))
        if moment > 10.0 * b.mass * max(reach, 0.1) ** 2:
            out.append(
                f"{f}: {where}.inertia: a principal moment of {moment:g} kg m^2 exceeds mass x reach^2 "
                "tenfold (kg mm^2 or g cm^2 entered as kg m^2?)"
            )
    for i, m in enumerate(d.motors):
        where = f"motors[{i}] ({m.name})"
        if m.torque_limit > MAX_PLAUSIBLE_TORQUE_NM:
            out.append(f"{f}: {where}.torque_limit: {m.torque_limit:g} N m is implausible (N mm entered as N m?)")
        if m.velocity_limit > MAX_PLAUSIBLE_SPEED_RAD_S:
            out.append(
                f"{f}: {where}.velocity_limit: {m.velocity_limit:g} rad/s is implausible "
                "(rpm or deg/s entered as rad/s?)"
            )
    return out


def _description_as_written(schema: dict[str, Any]) -> dict[str, Any]:
    """A description lists its chain (joints, frames, bodies) or takes it from [urdf]: not both."""
    chain = ["joints", "frames", "bodies"]
    out = dict(schema)
    out["required"] = [k for k in schema["required"] if k not in chain]
    out["oneOf"] = [
        {"required": chain, "not": {"required": ["urdf"]}},
        {"required": ["urdf"], "not": {"anyOf": [{"required": [k]} for k in chain]}},
    ]
    return out


register_format(
    Format(
        "description",
        "ROBOT.toml",
        DescriptionFile,
        "A robot: its joints, motors, transmissions, frames, bodies, the end point and the simplified "
        "models' options. SI units, angles in degrees where a field says `_deg`. Every command takes its "
        "path as ROBOT; its data files sit beside it as `ROBOT.controllers.toml`, `ROBOT.study.toml`, "
        "`ROBOT.plant.toml` and `ROBOT.budgets.toml` (`modelgen init ROBOT` writes them).",
        _description_as_written,
    )
)
