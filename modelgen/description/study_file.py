"""Study data files: which tests a robot runs, which runs compare its controllers, and the
measurements of the real robot those runs are compared with (``<robot>.study.toml``)."""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from modelgen.description.feedforward import Feedforward
from modelgen.description.robot import Robot, data_file, number_field, read_data_file
from modelgen.errors import DescriptionError


@dataclass(frozen=True)
class ComparisonRun:
    controller: str
    model: Feedforward  # NONE for a law without one


TIME_SCALINGS = ("constant_speed", "trapezoidal", "quintic")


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


def _fail(source: str, fld: str, problem: str) -> DescriptionError:
    return DescriptionError(source, fld, problem)


def parse_study(text: str, source: str) -> StudyPlan:
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise _fail(source, "(file)", f"is not valid TOML: {exc}") from None
    known = {
        "tests",
        "comparison",
        "measured",
        "end_point_figures",
        "trajectory",
        "time_scaling_comparison",
        "experiment",
    }
    for key in raw:
        if key not in known:
            raise _fail(source, key, f"unknown field (known: {', '.join(sorted(known))})")
    tests = raw.get("tests", [])
    if not (isinstance(tests, list) and all(isinstance(t, str) for t in tests) and len(set(tests)) == len(tests)):
        raise _fail(source, "tests", "must be a list of distinct test names")
    comp = raw.get("comparison", {})
    if not isinstance(comp, dict):
        raise _fail(source, "comparison", "must be a table")
    runs = []
    if not isinstance(comp.get("runs", []), list):
        raise _fail(source, "comparison.runs", "must be a list of {controller = NAME, model = ...} tables")
    for i, r in enumerate(comp.get("runs", [])):
        if not (
            isinstance(r, dict)
            and isinstance(r.get("controller"), str)
            and isinstance(r.get("model", ""), str)
            and set(r) <= {"controller", "model"}
        ):
            raise _fail(source, f"comparison.runs[{i}]", 'must be {controller = NAME, model = "simplified"|"full"}')
        model = r.get("model") or None
        if model not in (None, "simplified", "full"):
            raise _fail(source, f"comparison.runs[{i}].model", f"must be simplified or full (got {model!r})")
        runs.append(ComparisonRun(r["controller"], Feedforward.parse(model)))
    for key in comp:
        if key not in {"runs", "model_scale", "ideal_sensing", "decimation", "description"}:
            raise _fail(source, f"comparison.{key}", "unknown field")
    scale = comp.get("model_scale", 1.0)
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not 0.0 < scale < 10.0:
        raise _fail(source, "comparison.model_scale", f"must be a number in (0, 10) (got {scale!r})")
    decimation = comp.get("decimation", 10)
    if isinstance(decimation, bool) or not isinstance(decimation, int) or not 1 <= decimation <= 10_000:
        raise _fail(source, "comparison.decimation", f"must be an integer in [1, 10000] (got {decimation!r})")
    ideal = comp.get("ideal_sensing", False)
    if not isinstance(ideal, bool):
        raise _fail(source, "comparison.ideal_sensing", "must be true or false")
    measured = raw.get("measured", {})
    if not isinstance(measured, dict):
        raise _fail(source, "measured", "must be a table of tests")
    controllers = {r.controller for r in runs}
    for test, table in measured.items():
        if test not in tests:
            raise _fail(source, f"measured.{test}", "not one of the tests")
        if not isinstance(table, dict) or set(table) != {"max", "integral", "cartesian"}:
            raise _fail(source, f"measured.{test}", "must have exactly max, integral and cartesian")
        for kind, per_controller in table.items():
            where = f"measured.{test}.{kind}"
            if not isinstance(per_controller, dict) or not controllers <= set(per_controller):
                raise _fail(
                    source, where, f"must give a value for each compared controller ({', '.join(sorted(controllers))})"
                )
            for ctl, v in per_controller.items():
                values = v if kind != "cartesian" else [v]
                if not (
                    isinstance(values, list)
                    and values
                    and all(
                        isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x >= 0
                        for x in values
                    )
                ):
                    raise _fail(
                        source,
                        f"{where}.{ctl}",
                        "must be finite non-negative numbers" + (" (one per motor)" if kind != "cartesian" else ""),
                    )
    options = _trajectory_options(source, raw.get("trajectory", {}))
    experiment = _experiment(source, raw.get("experiment", {}))
    scaling = _scaling_comparison(source, raw.get("time_scaling_comparison"))
    figures = raw.get("end_point_figures", False)
    if not isinstance(figures, bool):
        raise _fail(source, "end_point_figures", "must be true or false")
    return StudyPlan(
        source,
        tuple(tests),
        tuple(runs),
        float(scale),
        ideal,
        decimation,
        str(comp.get("description", "")),
        figures,
        measured,
        options,
        scaling,
        experiment,
    )


def _trajectory_options(source: str, table: Any) -> TrajectoryOptions:
    if not isinstance(table, dict):
        raise _fail(source, "trajectory", "must be a table")
    default = TrajectoryOptions()
    known = {"time_scaling", "acceleration", "blend_corners", "blend_time", "hold"}
    for key in table:
        if key not in known:
            raise _fail(source, f"trajectory.{key}", f"unknown field (known: {', '.join(sorted(known))})")
    scaling = table.get("time_scaling", default.time_scaling)
    if scaling not in TIME_SCALINGS:
        raise _fail(source, "trajectory.time_scaling", f"must be one of {', '.join(TIME_SCALINGS)} (got {scaling!r})")
    blend = table.get("blend_corners", default.blend_corners)
    if not isinstance(blend, bool):
        raise _fail(source, "trajectory.blend_corners", "must be true or false")
    return TrajectoryOptions(
        scaling,
        number_field(
            source, "trajectory.acceleration", table.get("acceleration", default.acceleration), 0.1, 1000.0, "m/s^2"
        ),
        blend,
        number_field(
            source, "trajectory.blend_time", table.get("blend_time", default.blend_time), 0.001, 0.3, "seconds"
        ),
        number_field(source, "trajectory.hold", table.get("hold", default.hold), 0.0, 10.0, "seconds"),
    )


def _experiment(source: str, table: Any) -> Experiment:
    if not isinstance(table, dict) or not set(table) <= {"time_scaling", "gains", "note"}:
        raise _fail(source, "experiment", "must be a table of time_scaling, gains and note")
    scaling = table.get("time_scaling")
    if scaling is not None and scaling not in TIME_SCALINGS:
        raise _fail(source, "experiment.time_scaling", f"must be one of {', '.join(TIME_SCALINGS)} (got {scaling!r})")
    gains = table.get("gains", {})
    if not (isinstance(gains, dict) and all(isinstance(v, dict) for v in gains.values())):
        raise _fail(source, "experiment.gains", "must be a table of controller tables")
    return Experiment(scaling, gains)


def _scaling_comparison(source: str, table: Any) -> ScalingComparison | None:
    if table is None:
        return None
    where = "time_scaling_comparison"
    if not isinstance(table, dict) or not set(table) <= {"controller", "model", "scalings"}:
        raise _fail(source, where, 'must be {controller = NAME, model = "simplified"|"full", scalings = [...]}')
    controller, model = table.get("controller"), table.get("model") or None
    if not isinstance(controller, str):
        raise _fail(source, f"{where}.controller", "must be a controller name")
    if model not in (None, "simplified", "full"):
        raise _fail(source, f"{where}.model", f"must be simplified or full (got {model!r})")
    scalings = table.get("scalings", list(TIME_SCALINGS))
    if not (isinstance(scalings, list) and scalings and all(x in TIME_SCALINGS for x in scalings)):
        raise _fail(source, f"{where}.scalings", f"must be a list of {', '.join(TIME_SCALINGS)}")
    return ScalingComparison(controller, Feedforward.parse(model), tuple(dict.fromkeys(scalings)))


def load_study(robot: Robot, path: str | Path | None = None) -> StudyPlan:
    """The study file ``path``, or the one that goes with the robot's description (none: no tests)."""
    source, where = data_file(robot, "study", path)
    if path is None and not where.is_file():
        return StudyPlan(f"{source} (absent: no tests)")
    return parse_study(read_data_file(source, where), source)
