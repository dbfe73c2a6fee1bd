"""Closed-loop runs whose torques come from the generated float32 C step, on the host
(``host-f32``) or on a firmware target under QEMU (``pil``; the Cortex-M4F by default), with the study's plant in Python
(:mod:`modelgen.verify.pil` has the two engines). The controller runs with the gains built into
the package (the data file's), as firmware would."""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from modelgen.analysis.study import RunRequest, Study
from modelgen.codegen import package_files, write_package
from modelgen.codegen.package import parameter_struct_size
from modelgen.description import DEFAULT_TARGET, firmware_target
from modelgen.sim.engines import GENERATED_F32, Engine
from modelgen.sim.simulation import SimulationConfig, SimulationResult, Stepper
from modelgen.verify.pil import HostStep, PilStep, build_pil


def generated_step_run(
    study: Study,
    controller: str,
    trajectory: str,
    engine: Engine,
    model: str = "simplified",
    config: SimulationConfig = SimulationConfig(),
    plant: Any = None,
    time_scaling: str | None = None,
    target: str = DEFAULT_TARGET,
) -> SimulationResult:
    """One run; with ``engine="pil"`` on the firmware ``target`` its metrics gain
    ``pil_step_instructions`` (max, mean, min and the count of every sample's step, the target's
    instructions) and its provenance names the target."""
    engine = Engine.parse(engine)
    if engine not in GENERATED_F32:
        raise ValueError(f"engine must be one of {', '.join(GENERATED_F32)}")
    robot = study.robot
    ctl = study.controller(controller, model)
    with tempfile.TemporaryDirectory() as tmp:
        files = package_files(robot, study.specs, [ctl], study.default_gains.source)
        package = write_package(files, Path(tmp) / robot.name)

        def run(stepper: Stepper) -> SimulationResult:
            request = RunRequest(controller, trajectory, model, 1.0, config, study.default_gains, time_scaling, plant)
            return study.run(request, keep=False, stepper=stepper)

        if engine is Engine.HOST_F32:
            host = HostStep(
                package, robot.name, ctl.c_name, robot.n, parameter_struct_size(ctl), ctl.n_state, Path(tmp) / "h"
            )
            return run(host)
        board = firmware_target(target)
        elf = build_pil(package, robot.name, ctl.c_name, robot.n, Path(tmp) / "pil", board)
        with PilStep(elf, robot.n, board) as on_target:
            res = run(on_target)
        counts = np.array(on_target.instructions)
        res.metrics["provenance"]["target"] = board.name
        res.metrics["pil_step_instructions"] = {
            "target": board.name,
            "max": int(counts.max()),
            "mean": round(float(counts.mean()), 1),
            "min": int(counts.min()),
            "samples": len(counts),
            "per_sample": counts.tolist(),
        }
        return res


def pil_study(
    study: Study,
    controllers: list[tuple[str, str]],
    tests: tuple[str, ...] | None = None,
    plant: Any = None,
    target: str = DEFAULT_TARGET,
) -> dict[str, Any]:
    """Every controller on every test in the loop with the target: each sample's step instructions
    along the real motion (the body of a ``pil`` study record)."""
    plant = plant if plant is not None else study.study_plant
    rows = []
    for test in tests or study.study_plan.tests:
        for name, model in controllers:
            res = generated_step_run(
                study,
                name,
                test,
                Engine.PIL,
                model,
                study.comparison_config,
                plant,
                study.experiment_scaling(plant),
                target,
            )
            counts = res.metrics["pil_step_instructions"]
            ctl = study.controller(name, model)
            rows.append(
                {
                    "test": test,
                    "controller": name,
                    "model": model,
                    "c_name": ctl.c_name,
                    "sample_period": ctl.sample_period,
                    "target": target,
                    **counts,
                }
            )
    return {"rows": rows}


__all__ = ["generated_step_run", "pil_study"]
