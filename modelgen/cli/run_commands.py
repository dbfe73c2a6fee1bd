"""Commands that run one test: trajectory (the demand) and simulate (a closed-loop run)."""

from __future__ import annotations

import json
import math

import click

from modelgen.cli.common import (
    _TIME_SCALINGS,
    _ControllerOption,
    _law,
    _robot,
    footing_option,
    gains_option,
    main,
    robot_argument,
    target_option,
    time_scaling_option,
)
from modelgen.errors import ModelgenError
from modelgen.sim.engines import Engine


@main.command()
@robot_argument
@click.argument("name", metavar="NAME")
@click.option("--out", "out_file", type=click.Path(dir_okay=False), default=None, help="CSV file (default: stdout)")
@click.option(
    "--time-scaling",
    type=click.Choice(_TIME_SCALINGS),
    default=None,
    help="the demand's time scaling (default: the study file's [trajectory] one)",
)
def trajectory(robot: str, name: str, out_file: str | None, time_scaling: str | None) -> None:
    """Write the demand of test NAME for ROBOT as CSV.

    NAME is straight_line, goalpost or circle (SPRINTA) or chapter5 (planar2). Columns: t (s),
    motor positions (rad), velocities (rad/s), accelerations (rad/s^2) and the Cartesian point (mm)."""
    from modelgen.description import load_study
    from modelgen.sim.trajectory import make_trajectory

    r = _robot(robot)
    options = load_study(r).trajectory
    text = make_trajectory(r, name, options.with_scaling(time_scaling) if time_scaling else options).csv()
    if out_file is None:
        click.echo(text, nl=False)
    else:
        from pathlib import Path

        from modelgen.fileio import write_file_atomically

        write_file_atomically(text, Path(out_file))
        click.echo(f"wrote {out_file}")


@main.command()
@robot_argument
@click.option("--controller", required=True, cls=_ControllerOption)
@click.option(
    "--trajectory",
    "traj",
    required=True,
    help="straight_line, goalpost, circle (SPRINTA), chapter5 (2 joints), joint_sweep (any arm), or a CSV file",
)
@click.option(
    "--model",
    type=click.Choice(["simplified", "full"]),
    default="simplified",
    show_default=True,
    help="the controller's feedforward model",
)
@click.option(
    "--model-scale",
    type=float,
    default=1.0,
    show_default=True,
    help="scale of the controller's model parameters (1.2 = the 20 % error of chapter 5)",
)
@gains_option()
@click.option("--ideal", is_flag=True, help="no encoder or command quantisation, true velocity")
@time_scaling_option
@footing_option
@click.option(
    "--plant",
    "plant_name",
    default=None,
    help="plant profile of the robot's plant file (default: its study profile; 'ideal' is the rigid model)",
)
@click.option(
    "--engine",
    type=click.Choice([e.value for e in Engine]),
    default="python",
    show_default=True,
    help="the Python reference loop (the CasADi step); the whole loop in C (the generated double step, the same "
    "sample loop and plant); the Python loop with the generated float32 step on the host (host-f32) or on a "
    "firmware target under QEMU (pil, --target)",
)
@target_option(what="the pil engine runs the step on")
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False),
    default=None,
    help="folder for metrics.json and timeseries.csv",
)
def simulate(
    robot: str,
    controller: str,
    traj: str,
    model: str,
    model_scale: float,
    gains: str | None,
    ideal: bool,
    time_scaling: str | None,
    footing: str,
    plant_name: str | None,
    engine: str,
    out_dir: str | None,
    target: str,
) -> None:
    """Simulate ROBOT tracking a test with a controller; print the metrics the thesis reports."""
    from modelgen.analysis.study import Study
    from modelgen.api import run_engine
    from modelgen.description import load_gains
    from modelgen.sim.simulation import SimulationConfig, write_result

    _law(controller)
    if not (math.isfinite(model_scale) and 0.0 < model_scale <= 10.0):
        raise ModelgenError(f"--model-scale: must be a finite number in (0, 10] (got {model_scale})")
    config = SimulationConfig(quantise_encoder=not ideal, quantise_command=not ideal)
    r = _robot(robot)
    study = Study(r, load_gains(r, gains), footing="own" if footing == "own" else "shared")
    plant = study.plant_file.profile(plant_name)
    res = run_engine(
        study,
        controller,
        traj,
        Engine(engine),
        model,
        model_scale,
        config,
        plant,
        time_scaling,
        gains is not None,
        target,
    )
    m = res.metrics
    p = m.get("provenance", {})
    click.echo(
        f"{'ran':30s} plant {p.get('plant')}, time scaling {p.get('time_scaling')}, engine {p.get('engine')}"
        + (f" on {p['target']}" if "target" in p else "")
        + ", "
        f"gains {p.get('gains')} (sha256 {str(p.get('gains_sha256'))[:12]}), bandwidth "
        f"{p.get('bandwidth_rad_s')} rad/s, model scale {p.get('model_scale')}"
    )
    if "pil_step_instructions" in m:
        p = m["pil_step_instructions"]
        click.echo(
            f"{p['target'] + ' step instructions':30s} max {p['max']}, mean {p['mean']} over {p['samples']} samples"
        )
    for key in (
        "abs_error_max_counts",
        "abs_error_max",  # in each motor's unit:
        "position_units",
        "abs_error_integral_counts_s",
        "steady_state_error_counts",
        "end_of_motion_error_counts",
        "cartesian_deviation_max_mm",
        "peak_torque_Nm",
        "torque_saturation_pct",
        "chattering_Nm_per_s",
    ):
        if m.get(key) is not None:
            value = m[key]
            click.echo(f"{key:30s} {json.dumps(value) if key == 'position_units' else value}")
    occ = m.get("zone_occupancy")
    if occ:
        zones = "; ".join(
            f"{name} " + "/".join(f"{x:g}" for x in row) for name, row in zip(r.motor_names, occ["zone_pct"])
        )
        click.echo(f"{'zone occupancy % (1/2/3)':30s} {zones}  [{occ['zone_measure']}]")
        inside, between, outside = occ["psi_region_pct"]
        click.echo(
            f"{'Psi region % in/trans/out':30s} {inside:g}/{between:g}/{outside:g}; inside the Psi radius "
            f"{occ['inside_psi_pct']:g} %  [{occ['psi_placement']}, centre {occ['psi_centre_counts']} counts]"
        )
    if out_dir:
        write_result(res, out_dir)
        click.echo(f"wrote {out_dir}/metrics.json and {out_dir}/timeseries.csv")
