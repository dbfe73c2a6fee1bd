"""Study data files: which tests a robot runs, which runs compare its controllers, and the
measurements of the real robot those runs are compared with (``<robot>.study.toml``)."""

from __future__ import annotations

import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, ValidationError

from modelgen.description.feedforward import Feedforward
from modelgen.description.formats import Format, register_format
from modelgen.description.robot import Robot, data_file, data_file_present, read_data_file
from modelgen.description.schema import StrictModel, validation_error
from modelgen.errors import DescriptionError


@dataclass(frozen=True)
class ComparisonRun:
    controller: str
    model: Feedforward  # NONE for a law without one


TimeScaling = Literal["constant_speed", "trapezoidal", "quintic"]
TIME_SCALINGS: tuple[TimeScaling, ...] = typing.get_args(TimeScaling)


@dataclass(frozen=True)
class TrajectoryOptions:
    """How a Cartesian test's moves are timed (sim/trajectory.py explains each choice)."""

    time_scaling: str = "constant_speed"  # the thesis's "rectilinear interpolation", read literally
    acceleration: float = 20.0  # m/s^2 along the path (trapezoidal only)
    blend_corners: bool = False  # round the goalpost's corners (not in the thesis)
    blend_time: float = 0.05  # s, the moving-average window of the blend
    hold: float = 1.0  # s held after a point-to-point move (the thesis's "within 1 s" steady state)

    def with_scaling(self, time_scaling: str) -> TrajectoryOptions:
        return TrajectoryOptions(time_scaling, self.acceleration, self.blend_corners, self.blend_time, self.hold)


@dataclass(frozen=True)
class ScalingComparison:
    """One controller run on every test under each time scaling (how much the choice matters)."""

    controller: str
    model: Feedforward
    scalings: tuple[str, ...]


@dataclass(frozen=True)
class Experiment:
    time_scaling: str | None = None  # None: the [trajectory] table's
    gains: dict[str, dict[str, Any]] = field(default_factory=dict)
    # the shared feedback bandwidth (rad/s) of the equal-footing comparison; None: each law's own gains
    bandwidth: float | None = None


@dataclass(frozen=True)
class StudyPlan:
    """What a robot is tested on; empty (no tests, no runs) when it has no study file."""

    source: str
    tests: tuple[str, ...] = ()
    runs: tuple[ComparisonRun, ...] = ()
    model_scale: float = 1.0  # error on the controllers' model parameters (1.2: 20 % too large)
    ideal_sensing: bool = False  # no encoder or command quantisation, true velocity
    decimation: int = 10  # plant steps per stored sample
    description: str = ""
    end_point_figures: bool = False  # the tests are end-point paths worth drawing
    # measured on the real robot, per test: "max" and "integral" per controller and motor, "cartesian" per controller
    measured: dict[str, dict[str, Any]] = field(default_factory=dict)
    trajectory: TrajectoryOptions = TrajectoryOptions()
    scaling_comparison: ScalingComparison | None = None
    # how the real robot's experiments are reproduced on a calibrated plant, where the calibration
    # chose it: the demands' time scaling and controller tables (the thesis prints neither)
    experiment: Experiment = Experiment()

    @property
    def has_measurements(self) -> bool:
        return bool(self.measured)


ModelName = Literal["simplified", "full", ""]  # "" or left out: a law without feedforward
Measure = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]


class RunTable(StrictModel):
    """One compared run: a law and the feedforward model it uses."""

    controller: str
    """A registered law (`modelgen simulate --help` lists them)."""
    model: ModelName | None = None
    """simplified or full; leave out for a law without a model (PID)."""


class ComparisonTable(StrictModel):
    """[comparison]: the runs `modelgen build` simulates on every test, and how."""

    runs: list[RunTable] = []
    """The compared runs."""
    model_scale: Annotated[float, Field(gt=0.0, lt=10.0)] = 1.0
    """Error on the controllers' model parameters (1.2: every mass and inertia 20 % too large)."""
    ideal_sensing: bool = False
    """No encoder or command quantisation, the true velocity."""
    decimation: Annotated[int, Field(ge=1, le=10_000)] = 10
    """Plant steps per stored sample."""
    description: str = ""
    """Free text for the report."""


class MeasuredTest(StrictModel):
    """The real robot's numbers of one test: per compared controller, per motor (the Cartesian
    deviation once)."""

    max: dict[str, Annotated[list[Measure], Field(min_length=1)]]
    """Largest |E| per motor, counts, by controller label."""
    integral: dict[str, Annotated[list[Measure], Field(min_length=1)]]
    """Integral of |E| per motor, counts s, by controller label."""
    cartesian: dict[str, Measure]
    """Largest Cartesian deviation of the end point, mm, by controller label."""


class TrajectoryTable(StrictModel):
    """[trajectory]: how a Cartesian test's moves are timed."""

    time_scaling: TimeScaling = "constant_speed"
    """constant_speed, trapezoidal or quintic."""
    acceleration: Annotated[float, Field(ge=0.1, le=1000.0, allow_inf_nan=False)] = 20.0
    """Acceleration along the path, m/s^2 (trapezoidal)."""
    blend_corners: bool = False
    """Round a path's corners by a moving average."""
    blend_time: Annotated[float, Field(ge=0.001, le=0.3, allow_inf_nan=False)] = 0.05
    """The blend's window, s."""
    hold: Annotated[float, Field(ge=0.0, le=10.0, allow_inf_nan=False)] = 1.0
    """Time held after a point-to-point move, s."""


class ExperimentTable(StrictModel):
    """[experiment]: how the real robot's experiments are reproduced, where a calibration chose it."""

    time_scaling: TimeScaling | None = None
    """The demands' time scaling (default: [trajectory]'s)."""
    gains: dict[str, dict[str, Any]] = {}
    """Controller tables that replace the data file's in these runs."""
    bandwidth: Annotated[float, Field(gt=0.0, le=1e4, allow_inf_nan=False)] | None = None
    """The shared feedback bandwidth (rad/s) of the primary comparison: every compared law's gains by
    its tuning rule at this bandwidth (equal footing); the calibration's. Leave out to run each law
    at its own gains (the data file's, with `gains` above)."""
    note: Any = None
    """Free text."""


class ScalingComparisonTable(StrictModel):
    """[time_scaling_comparison]: one run on every test under each time scaling."""

    controller: str
    """A registered law."""
    model: ModelName | None = None
    """simplified or full; leave out for a law without a model."""
    scalings: Annotated[list[TimeScaling], Field(min_length=1)] = list(TIME_SCALINGS)
    """The time scalings compared."""


class StudyFile(StrictModel):
    """A study file (``ROBOT.study.toml``): what `modelgen build` simulates and compares."""

    tests: list[str] = []
    """Built-in tests (joint_sweep for any arm) or CSV trajectory files, relative to this file."""
    comparison: ComparisonTable = ComparisonTable()
    measured: dict[str, MeasuredTest] = {}
    """The real robot's numbers, per test: the report compares the simulation with them."""
    end_point_figures: bool = False
    """Draw the end point's path for each test (Cartesian tests)."""
    trajectory: TrajectoryTable = TrajectoryTable()
    time_scaling_comparison: ScalingComparisonTable | None = None
    experiment: ExperimentTable = ExperimentTable()


def parse_study(text: str, source: str) -> StudyPlan:
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DescriptionError(source, "(file)", f"is not valid TOML: {exc}") from None
    try:
        f = StudyFile.model_validate(raw)
    except ValidationError as exc:
        raise validation_error(source, raw, exc, StudyFile) from None
    if len(set(f.tests)) != len(f.tests):
        raise DescriptionError(source, "tests", "must be a list of distinct test names")
    runs = tuple(ComparisonRun(r.controller, Feedforward.parse(r.model or None)) for r in f.comparison.runs)
    controllers = {r.controller for r in runs}
    for test, table in f.measured.items():
        if test not in f.tests:
            raise DescriptionError(source, f"measured.{test}", "not one of the tests")
        for kind in ("max", "integral", "cartesian"):
            if not controllers <= set(getattr(table, kind)):
                raise DescriptionError(
                    source,
                    f"measured.{test}.{kind}",
                    f"must give a value for each compared controller ({', '.join(sorted(controllers))})",
                )
    t = f.trajectory
    sc = f.time_scaling_comparison
    return StudyPlan(
        source,
        tuple(f.tests),
        runs,
        float(f.comparison.model_scale),
        f.comparison.ideal_sensing,
        f.comparison.decimation,
        f.comparison.description,
        f.end_point_figures,
        raw.get("measured", {}),
        TrajectoryOptions(t.time_scaling, float(t.acceleration), t.blend_corners, float(t.blend_time), float(t.hold)),
        None
        if sc is None
        else ScalingComparison(sc.controller, Feedforward.parse(sc.model or None), tuple(dict.fromkeys(sc.scalings))),
        Experiment(f.experiment.time_scaling, dict(f.experiment.gains), f.experiment.bandwidth),
    )


def load_study(robot: Robot, path: str | Path | None = None) -> StudyPlan:
    """The study file ``path``, or the one that goes with the robot's description (none: no tests)."""
    source, where = data_file(robot, "study", path)
    if path is None and not data_file_present(source, where):
        return StudyPlan(f"{source} (absent: no tests)")
    return parse_study(read_data_file(source, where), source)


register_format(
    Format(
        "study",
        "ROBOT.study.toml",
        StudyFile,
        "What `modelgen build` simulates: the tests (built-in or CSV trajectories), the compared runs, "
        "and the real robot's measurements where there are some.",
    )
)
