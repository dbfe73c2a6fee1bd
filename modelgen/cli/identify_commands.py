"""Commands that identify a robot's dynamic parameters from logged motion (analysis/identification.py):
excite (design the excitation trajectory), identify (estimate from a log, write an overlay) and
validate (a held-out log's torque errors)."""

from __future__ import annotations

import json
from pathlib import Path

import click

from modelgen.cli.common import _robot, main, robot_argument
from modelgen.errors import ModelgenError


def _model(robot_name: str):  # noqa: ANN202  (the CLI's edge: a derived model of the loaded robot)
    from modelgen import api

    return api.derive(_robot(robot_name)).model


def _write(text: str, path: Path) -> None:
    from modelgen.fileio import write_file_atomically

    write_file_atomically(text, path)
    click.echo(f"wrote {path}")


@main.command()
@robot_argument
@click.option("--out", "out_file", type=click.Path(dir_okay=False), required=True, help="the trajectory CSV to write")
@click.option("--period", type=click.FloatRange(1.0, 600.0), default=10.0, show_default=True, help="period (s)")
@click.option("--harmonics", type=click.IntRange(1, 20), default=5, show_default=True, help="harmonics per motor")
@click.option("--periods", type=click.IntRange(1, 100), default=2, show_default=True, help="periods written")
@click.option("--dt", type=click.FloatRange(1e-4, 0.1), default=1e-3, show_default=True, help="CSV row spacing (s)")
@click.option("--starts", type=click.IntRange(1, 50), default=4, show_default=True, help="optimiser starts")
@click.option("--seed", type=int, default=0, show_default=True, help="seed of the starts and the random peers")
@click.option("--velocity-share", type=click.FloatRange(0.05, 1.0), default=0.8, show_default=True,
              help="share of each motor's velocity limit the trajectory may use")  # fmt: skip
@click.option("--torque-share", type=click.FloatRange(0.05, 1.0), default=0.8, show_default=True,
              help="share of each torque limit the CAD model's torque may use")  # fmt: skip
@click.option("--min-height", type=float, default=None, help="lowest end-point z in the base frame (m)")
@click.option("--json", "json_out", type=click.Path(dir_okay=False), default=None, help="write the design as JSON")
def excite(
    robot: str, out_file: str, period: float, harmonics: int, periods: int, dt: float, starts: int, seed: int,
    velocity_share: float, torque_share: float, min_height: float | None, json_out: str | None,
) -> None:  # fmt: skip
    """Design an excitation trajectory for identifying ROBOT's parameters.

    A finite Fourier series per motor, at rest at its start and end, that minimises the condition
    number of the base regressor within the joint ranges (less 5 % at each end), the velocity and
    torque shares and the lowest end-point height. Writes motor positions, velocities and
    accelerations as a CSV test: run it on the robot, or `modelgen simulate ROBOT --test FILE.csv`."""
    from modelgen.analysis.identification import ExcitationOptions, design_excitation

    model = _model(robot)
    options = ExcitationOptions(
        period_s=period, harmonics=harmonics, starts=starts, seed=seed, velocity_share=velocity_share,
        torque_share=torque_share, min_end_height_m=min_height,
    )  # fmt: skip
    design = design_excitation(model, options)
    click.echo(
        f"{design.trajectory.describe()}: condition number {design.condition:.4g} (random Fourier trajectories "
        f"of the same limits: median {design.random_condition:.4g}); uses {design.use['joint_range']:.0%} of the "
        f"joint ranges, {design.use['velocity_limit']:.0%} of the velocity and {design.use['torque_limit']:.0%} "
        f"of the torque limits; {design.evaluations} evaluations, {design.seconds:.1f} s"
    )
    _write(design.trajectory.csv(model.robot, dt, periods), Path(out_file))
    if json_out:
        _write(json.dumps(design.to_dict(), indent=2) + "\n", Path(json_out))


@main.command()
@robot_argument
@click.argument("log", metavar="LOG.csv")
@click.option("--out", "out_file", type=click.Path(dir_okay=False), default=None,
              help="the overlay to write (default: ROBOT.identified.toml beside the description, or in the "
              "working folder for a built-in robot)")  # fmt: skip
@click.option("--name", default=None, help="the robot's name with the overlay (default: the description's)")
@click.option("--cutoff", type=click.FloatRange(0.1, 1000.0), default=10.0, show_default=True,
              help="zero-phase low-pass cut-off (Hz) of the regressor, the torques and the decimation")  # fmt: skip
@click.option("--differentiation-cutoff", type=click.FloatRange(0.1, 10000.0), default=None,
              help="the positions' low-pass before differentiation (Hz; default 4 x --cutoff, at most 0.8 x "
              "the log's Nyquist): above the motion's content, the loop's bandwidth included")  # fmt: skip
@click.option("--torque-delay", type=click.FloatRange(-1.0, 1.0), default=0.0, show_default=True,
              help="how long the logged torque lags the logged positions (s): half the sample period for a "
              "command the drive holds over each sample, and for `modelgen simulate`'s timeseries.csv, "
              "whose measured positions are held over each sample")  # fmt: skip
@click.option("--min-speed-share", type=click.FloatRange(0.0, 0.9), default=0.1, show_default=True,
              help="a motor's samples below this share of its velocity limit are not used (Coulomb friction "
              "turns sign there)")  # fmt: skip
@click.option("--no-c", is_flag=True, help="do not write the base regressor's C package")
def identify(
    robot: str, log: str, out_file: str | None, name: str | None, cutoff: float,
    differentiation_cutoff: float | None, torque_delay: float, min_speed_share: float, no_c: bool,
) -> None:  # fmt: skip
    """Identify ROBOT's dynamic parameters from LOG.csv.

    LOG.csv: t (s, evenly spaced), each motor's position (by its name) and torque (NAME.tau, N m) or
    command (NAME.cmd, counts); `modelgen simulate`'s result.csv also reads. Prints the base
    parameters by ordinary and weighted least squares with standard deviations, and writes the
    physically consistent estimate as a description overlay (every command takes it as ROBOT), the
    whole identification as JSON beside it and the base regressor as a C package (NAME_base_regressor/)."""
    from modelgen.analysis.identification import FilterOptions, identify, overlay_text, read_log

    model = _model(robot)
    r = model.robot
    if r.source.base is not None:
        raise ModelgenError(f"{r.source}: identify from the description itself, not from an overlay")
    options = FilterOptions(
        cutoff_hz=cutoff,
        torque_delay_s=torque_delay,
        min_speed_share=min_speed_share,
        differentiation_cutoff_hz=differentiation_cutoff,
    )
    ident = identify(model, read_log(r, log), options)
    if out_file is None:
        folder = r.source.path.parent if r.source.path is not None else Path.cwd()
        out = folder / f"{r.source.path.stem if r.source.path is not None else r.name}.identified.toml"
    else:
        out = Path(out_file)
    if r.source.path is not None:
        try:
            description = str(Path(r.source.path).resolve().relative_to(out.resolve().parent))
        except ValueError:
            description = str(Path(r.source.path).resolve())
    else:
        description = r.name
    click.echo(
        f"{ident.samples} samples after filtering ({cutoff:g} Hz) and decimation; base regressor: rank "
        f"{ident.base.rank} of {len(ident.regressor.columns)} columns, condition number {ident.condition:.4g}"
    )
    click.echo(f"{'base parameter':<34} {'CAD':>12} {'OLS':>12} {'± sd':>10} {'WLS':>12} {'± sd':>10} {'physical':>12}")
    phys_base = ident.base.values(ident.physical.values)
    for k, nm in enumerate(ident.base.names):
        click.echo(
            f"{nm:<34} {ident.cad_base[k]:12.5g} {ident.ols.values[k]:12.5g} {ident.ols.std[k]:10.3g} "  # type: ignore[index]
            f"{ident.wls.values[k]:12.5g} {ident.wls.std[k]:10.3g} {phys_base[k]:12.5g}"  # type: ignore[index]
        )
    click.echo("residual RMS per motor (N m): OLS " + ", ".join(f"{v:.4g}" for v in ident.ols.residual_rms)
               + "; physical " + ", ".join(f"{v:.4g}" for v in ident.physical.residual_rms))  # fmt: skip
    from modelgen.analysis.identification import insignificant_motor_terms

    zero = insignificant_motor_terms(ident)
    if zero:
        click.echo("written as 0 (not supported by the log: |OLS| < 3 sd, or held at 0): " + ", ".join(zero))
    _write(overlay_text(ident, description, name), out)
    _write(json.dumps(ident.to_dict(), indent=2) + "\n", out.with_suffix(".json"))
    if not no_c:
        from modelgen.codegen import write_package
        from modelgen.codegen.package import PackageConfig, render_model_package, robot_subject
        from modelgen.model.base_parameters import base_regressor_spec

        files = render_model_package(
            robot_subject(r, model.route), [base_regressor_spec(ident.regressor, ident.base)], PackageConfig()
        )
        folder = out.parent / f"{r.name}_base_regressor"
        write_package(files, folder)
        click.echo(f"wrote {folder}/ (the base regressor in C: {r.name}_base_regressor, double and float)")
    budgets = out.with_name(f"{out.stem}.budgets.toml")
    click.echo(
        f"next: modelgen validate {out} HELD_OUT.csv; identified friction and rotor inertia add terms to the "
        f"generated C, so the description's timing budgets may no longer hold: modelgen budget {out} "
        f"--write-budgets {budgets} measures them for the overlay"
    )


@main.command()
@click.argument("overlay", metavar="OVERLAY")
@click.argument("log", metavar="LOG.csv")
@click.option("--json", "json_out", type=click.Path(dir_okay=False), default=None, help="write the errors as JSON")
def validate(overlay: str, log: str, json_out: str | None) -> None:
    """Torque prediction errors on a held-out LOG.csv: the description's (CAD) model, the OLS and WLS
    base parameters and the physically consistent estimate of the identification OVERLAY (its JSON
    beside it), per motor as RMS and % of the torque limit; written beside the overlay as
    OVERLAY.validation.json, which the report of `modelgen build OVERLAY` shows."""
    from modelgen import api
    from modelgen.analysis.identification import from_dict, read_log, record_paths, validate
    from modelgen.description import RobotSource

    r = _robot(overlay)
    base: RobotSource | None = r.source.base
    paths = record_paths(r)
    if base is None or paths is None:
        raise ModelgenError(f"{overlay}: not an overlay (modelgen identify writes one)")
    record, validation_record = paths
    try:
        data = json.loads(record.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ModelgenError(f"{record}: the identification beside the overlay cannot be read ({exc})") from None
    cad = api.derive(api.load_robot(base.argument if base.builtin else str(base.path))).model
    ident = from_dict(cad, data, str(record))
    v = validate(ident, read_log(cad.robot, log))
    text = json.dumps(v.to_dict(), indent=2) + "\n"
    _write(text, validation_record)
    click.echo(f"held-out log {log}: RMS torque error per motor ({', '.join(cad.robot.motor_names)})")
    for k in v.rms:
        click.echo(
            f"  {k:<9} " + ", ".join(f"{e:.4g} N m ({p:.2f} % of limit)" for e, p in zip(v.rms[k], v.percent(k)))
        )
    if json_out:
        _write(text, Path(json_out))
