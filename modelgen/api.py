"""The Python API, for scripting studies: load a robot, derive its model, generate its C, simulate.

Each function is one stage of the pipeline and takes the objects the earlier ones return::

    from modelgen import api

    robot = api.load_robot("sprinta")              # or the path of a description file
    derived = api.derive(robot)                     # symbolic model, simplified family, CasADi functions
    gains = api.load_gains(robot)                   # the controller data file that goes with it
    files = api.generate(derived, gains)            # the firmware package, file name -> bytes
    api.write_package(files, "out/sprinta")
    result = api.simulate(derived, gains, "controller2", "straight_line")
    print(result.metrics["abs_error_max_counts"])  # result.metrics["provenance"]: what ran

:class:`~modelgen.analysis.study.Study` memoises runs over many controllers and tests, and
:mod:`modelgen.pipeline` runs every stage as `modelgen build` does.
"""

from __future__ import annotations

from pathlib import Path

from modelgen.analysis.study import RunRequest, Study
from modelgen.codegen import PRECISIONS, package_files
from modelgen.codegen import write_package as _write_package
from modelgen.control import Controller, build_controllers, registry
from modelgen.description import DEFAULT_TARGET, Gains, Robot, firmware_target, load_gains, load_robot, load_study
from modelgen.description.plant_file import PlantProfile
from modelgen.errors import ModelgenError
from modelgen.model.bundle import DerivedModel
from modelgen.sim.engines import GENERATED_F32, Engine
from modelgen.sim.simulation import SimulationConfig, SimulationResult


def derive(robot: Robot) -> DerivedModel:
    """The model stage: what it derives is computed on first use and kept (``.model``,
    ``.family``, ``.specs``)."""
    return DerivedModel(robot)


def controllers(derived: DerivedModel, gains: Gains) -> list[Controller]:
    """Every controller the data file has gains for, with each of its feedforward models."""
    return build_controllers(derived.robot, derived.specs, derived.family, gains, derived.model)


def generate(
    derived: DerivedModel,
    gains: Gains | None = None,
    precision: str = "both",
    trig: str = "kernel",
    target: str = DEFAULT_TARGET,
) -> dict[str, bytes]:
    """The firmware package's files: the model functions and, with ``gains``, the controllers
    (``trig``: sin and cos of both builds, "kernel" or "libm"; ``target``: the processor the
    firmware example and the build files' cross flags are for)."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}")
    if trig not in ("kernel", "libm"):
        raise ValueError("trig must be kernel or libm")
    ctls = controllers(derived, gains) if gains is not None else []
    firmware_target(target)  # a clear error for an unknown name
    return package_files(derived.robot, derived.specs, ctls, gains.source if gains else None, precision, trig, target)


def write_package(files: dict[str, bytes], out_dir: str | Path) -> Path:
    """Write a package folder whole (through a temporary sibling)."""
    return _write_package(files, Path(out_dir))


def simulate(
    derived: DerivedModel,
    gains: Gains,
    controller: str,
    trajectory: str,
    model: str = "simplified",
    model_scale: float = 1.0,
    config: SimulationConfig | None = None,
    plant: str | None = None,
    time_scaling: str | None = None,
    footing: str = "shared",
) -> SimulationResult:
    """One closed-loop run of the Python reference loop with ``modelgen simulate``'s defaults: the
    robot's study plant (``plant="ideal"``: the rigid model), on a calibrated plant the study file's
    experiment time scaling and footing (``footing="own"``: each law's own gains), ``gains`` as the
    robot's data file. ``result.metrics["provenance"]`` says what ran (plant, time scaling, gains,
    bandwidth, engine)."""
    study = Study(derived.robot, gains, derived=derived, footing="own" if footing == "own" else "shared")
    profile = study.plant_file.profile(plant)
    return run_engine(
        study, controller, trajectory, Engine.PYTHON, model, model_scale, config or SimulationConfig(), profile,
        time_scaling,
    )  # fmt: skip


def run_engine(
    study: Study,
    controller: str,
    trajectory: str,
    engine: Engine,
    model: str = "simplified",
    model_scale: float = 1.0,
    config: SimulationConfig | None = None,
    plant: PlantProfile | None = None,
    time_scaling: str | None = None,
    gains_given: bool = False,
    target: str = DEFAULT_TARGET,
) -> SimulationResult:
    """One run of ``modelgen simulate``: ``controller`` on ``trajectory`` on ``plant`` (default the
    study's plant profile) by ``engine``, with the experiment's gains and time scaling on a calibrated
    plant unless the caller gave its own gains (``gains_given``: the study's data file is the user's);
    the ``pil`` engine runs the step on the firmware ``target``."""
    engine = Engine.parse(engine)
    config = config or SimulationConfig()
    plant = plant or study.plant_file.profile(None)
    scaling = time_scaling or study.experiment_scaling(plant)
    if target != DEFAULT_TARGET and engine is not Engine.PIL:
        raise ModelgenError(f"--target {target}: only the pil engine runs on a firmware target (got --engine {engine})")
    if engine is not Engine.PYTHON and (model_scale != 1.0 or gains_given):
        raise ModelgenError(
            f"--engine {engine}: runs the generated controllers, whose gains and model are built in "
            "(no --gains, no --model-scale)"
        )
    if engine is Engine.PYTHON:
        gains = study.experiment_gains(plant) if not gains_given else study.default_gains
        return study.run(RunRequest(controller, trajectory, model, model_scale, config, gains, scaling, plant))
    if engine in GENERATED_F32:
        from modelgen.analysis.pil import generated_step_run

        return generated_step_run(study, controller, trajectory, engine, model, config, plant, scaling, target)
    from modelgen.analysis.c_engine import run_in_c, step_package

    gains = study.experiment_gains(plant)
    ctl = study.controller(controller, model, gains=gains)
    request = RunRequest(controller, trajectory, model, model_scale, config, gains, scaling, plant)
    return run_in_c(study, ctl, step_package(study, ctl), request)


def study(robot: Robot, gains: Gains | None = None, derived: DerivedModel | None = None) -> Study:
    """A :class:`Study` of the robot with its data files (or the given gains)."""
    return Study(robot, gains, load_study(robot), derived)


__all__ = [
    "DerivedModel",
    "Gains",
    "Robot",
    "SimulationConfig",
    "SimulationResult",
    "Study",
    "controllers",
    "derive",
    "generate",
    "load_gains",
    "load_robot",
    "registry",
    "run_engine",
    "simulate",
    "study",
    "write_package",
]
