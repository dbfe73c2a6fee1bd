"""The `modelgen` command line. Errors are one line on stderr and a non-zero exit, never a traceback."""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import click

from modelgen import __version__
from modelgen.errors import ModelgenError
from modelgen.sim.engines import BATCH_ENGINES, GENERATED_F32, Engine

# modelgen.description.TIME_SCALINGS, restated so that --help imports no stage (tests/test_cli_errors.py checks)
_TIME_SCALINGS = ("constant_speed", "trapezoidal", "quintic")
_SCALING_HELP = "the demand's time scaling (default: the study file's, constant_speed for the SPRINTA)"

if TYPE_CHECKING:
    from modelgen.analysis.study import Study
    from modelgen.description import Robot

# Every stage is imported inside the command that needs it: `modelgen --help` and a one-line error
# must not pay for SymPy and CasADi.

ROBOT_HELP = "a built-in robot (sprinta, planar2), the path of a description file (TOML) or of a URDF"


class _ControllerOption(click.Option):
    """--controller: its help lists the registered laws, read only when help is shown."""

    def get_help_record(self, ctx: click.Context) -> tuple[str, str] | None:
        from modelgen.control import help_text

        self.help = f"the control law, one of: {help_text()}"
        return super().get_help_record(ctx)


class _Group(click.Group):
    """Bad input is one line and exit 2; anything unexpected one line with a pointer to --debug and exit 3."""

    def invoke(self, ctx: click.Context) -> object:
        try:
            return super().invoke(ctx)
        except ModelgenError as exc:
            click.echo(f"modelgen: error: {exc}", err=True)
            sys.exit(2)
        except (click.exceptions.Exit, click.exceptions.Abort, click.ClickException, SystemExit, KeyboardInterrupt):
            raise
        except Exception as exc:  # noqa: BLE001  (the one place that turns a bug into a clean exit)
            if ctx.params.get("debug"):
                raise
            first = str(exc).splitlines()[0] if str(exc) else ""
            click.echo(
                f"modelgen: internal error: {type(exc).__name__}: {first} (run `modelgen --debug ...` for "
                "the traceback)",
                err=True,
            )
            sys.exit(3)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="modelgen")
@click.option("--debug", is_flag=True, help="show the traceback of an unexpected error")
@click.option("--strict", is_flag=True, help="treat plausibility warnings (likely unit mistakes) as errors")
@click.pass_context
def main(ctx: click.Context, debug: bool, strict: bool) -> None:
    """modelgen: robot description -> symbolic model -> verified, firmware-ready C.

    Start with `modelgen derive sprinta`.
    """
    from modelgen.fileio import clean_stale_temporaries

    clean_stale_temporaries()  # folders of earlier runs that were killed (modelgen-*, older than a day)
    ctx.obj = {"strict": strict}


def _warn(warnings: list[str]) -> None:
    strict = bool((click.get_current_context().find_root().obj or {}).get("strict"))
    for warning in warnings:
        if strict:
            raise ModelgenError(f"{warning} (--strict)")
        click.echo(f"modelgen: warning: {warning}", err=True)


def _record_option(kind: str) -> Callable[[Any], Any]:
    """--out of a study command: where its record goes instead of build/ROBOT/studies/KIND.json."""
    return click.option(
        "--out",
        "out_file",
        type=click.Path(dir_okay=False),
        default=None,
        help=f"the study's JSON record (default: build/ROBOT/studies/{kind}.json, read by modelgen report)",
    )


def _law(name: str):
    """The law of a --controller value; an unknown one is a one-line error naming the option."""
    from modelgen.control import spec

    try:
        return spec(name)
    except ModelgenError as exc:
        raise ModelgenError(f"--controller: {exc}") from None


def _controller_models(study: Study, items: tuple[str, ...]) -> list[tuple[str, str]]:
    """(law, feedforward model) of each --controller NAME[:MODEL], the law checked against the study's
    controller data (an unknown one is a one-line error)."""
    out = []
    for item in items:
        name, _, model = item.partition(":")
        if model not in ("", "simplified", "full"):
            raise ModelgenError(f"--controller {item}: the model must be simplified or full")
        study.default_gains.table(name)
        out.append((name, model or "simplified"))
    return out


def _robot(name: str) -> Robot:
    """Load a description at the edge: warn about likely unit mistakes (errors with --strict)."""
    from modelgen.description import load_robot, plausibility_warnings

    robot = load_robot(name)
    for note in robot.notes:  # what a model-only description left to defaults
        click.echo(f"note: {robot.source}: {note}", err=True)
    _warn(plausibility_warnings(robot))
    return robot


@main.command(
    help=f"""Derive the full and simplified models of ROBOT and print a summary.

    ROBOT is {ROBOT_HELP}. The summary lists each derived term, its size after
    common-subexpression elimination (arithmetic operations and transcendental calls) and the
    time taken."""
)
@click.argument("robot", metavar="ROBOT")
@click.option("--json", "as_json", is_flag=True, help="print the summary as JSON")
def derive(robot: str, as_json: bool) -> None:
    from modelgen.model.derivation import summarise
    from modelgen.model.ops import format_calls

    summary = summarise(_robot(robot))
    if as_json:
        click.echo(json.dumps(summary, indent=2, sort_keys=True))
        return
    click.echo(f"{summary['robot']}: {summary['source']}  (sha256 {summary['description_sha256'][:12]})")
    click.echo(f"motor coordinates {summary['coordinates']['motors']}, joints {summary['coordinates']['joints']}")
    click.echo("variants: " + ", ".join(f"{k}={v}" for k, v in summary["variants"].items()))
    click.echo(f"route: {summary['route']}")
    click.echo(f"\n{'term (motor coordinates)':34s} {'arith ops':>9s}  transcendental")
    for name, size in summary["terms"].items():
        trans = format_calls(size["transcendental"], empty="-")
        click.echo(f"{name:34s} {size['arithmetic']:9d}  {trans}")
    click.echo(f"\n{'simplified model':34s} {'arith ops':>9s}  summary")
    for name, s in summary["simplified"].items():
        click.echo(f"{name:34s} {s['size']['arithmetic']:9d}  {s['summary']}")
    if "eq96" in summary["simplified"]:
        const = summary["simplified"]["eq96"]["constants"]
        click.echo("\neq. 96 constants: " + ", ".join(f"{k}={v:.5g}" for k, v in const.items()))
        click.echo(f"  fitted on: {summary['simplified']['eq96']['sample']}")
    rows, cols = summary["regressor_shape"]
    click.echo(f"\nregressor Y: {rows} x {cols} (tau = Y delta, eq. 20)")
    t = summary["timings_s"]
    click.echo(
        f"time: full model {t['full_model']} s, simplified fit {t['simplified_fit']} s, "
        f"regressor {t['regressor']} s, total {t['total']} s"
    )


@main.command()
@click.argument("robot", metavar="ROBOT")
@click.option(
    "--out", "out_dir", type=click.Path(file_okay=False), default=None, help="output folder (default: generated/ROBOT)"
)
@click.option(
    "--precision",
    type=click.Choice(["double", "float", "both"]),
    default="both",
    show_default=True,
    help="which C builds to generate",
)
@click.option(
    "--gains",
    type=click.Path(dir_okay=False, exists=True),
    default=None,
    help="controller data file (default: the robot's own, if it has one)",
)
@click.option(
    "--trig",
    type=click.Choice(["kernel", "libm"]),
    default="kernel",
    show_default=True,
    help="the float build's sin and cos: the bounded-range kernel or libm's sinf/cosf",
)
def generate(robot: str, out_dir: str | None, precision: str, gains: str | None, trig: str) -> None:
    """Generate the firmware C package of ROBOT's model (and its controllers, with controller data).

    Writes ROBOT.h, the double (ROBOT.c) and single-precision (ROBOT_f32.c) sources, a Makefile,
    a CMakeLists.txt, a README, manifest.json and a bench main. The folder is replaced only when
    every file is complete; on any error nothing in it changes."""
    from pathlib import Path

    from modelgen import api
    from modelgen.pipeline import load_inputs

    inputs = load_inputs(_robot(robot), gains)
    derived = api.derive(inputs.robot)
    from modelgen.model.plausibility import gravity_warnings

    _warn(gravity_warnings(derived.model))
    out = api.write_package(
        api.generate(derived, inputs.gains, precision, trig),
        Path(out_dir) if out_dir else Path("generated") / inputs.robot.name,
    )
    files = sorted(p.name for p in out.iterdir())
    click.echo(f"{inputs.robot.name}: wrote {len(files)} files to {out}: {', '.join(files)}")


def _urdf_command(command: str, urdf_file: str, chain: Any, name: str | None, **flags: bool) -> str:
    """The command line that writes the same output again (the URDF by its file name only)."""
    import shlex
    from pathlib import Path

    args = [Path(urdf_file).name] + [f"--{k}={v}" for k, v in (("base", chain.base), ("tip", chain.tip)) if v]
    args += [f"--name={name}"] if name else []
    args += [f"--{flag.replace('_', '-')}" for flag, on in flags.items() if on]
    return f"modelgen {command} " + " ".join(shlex.quote(a) for a in args)


@main.command("import-urdf")
@click.argument("urdf_file", metavar="FILE.urdf", type=click.Path(dir_okay=False))
@click.option("--base", default=None, help="the chain's base link (default: the URDF's root)")
@click.option("--tip", default=None, help="the chain's tip link (default: the only leaf below the base)")
@click.option("--name", "name", default=None, help="robot.name of the description (default: from the URDF)")
@click.option("--out", "out_file", type=click.Path(dir_okay=False), required=True, help="the TOML file to write")
@click.option("--no-snap", is_flag=True, help="keep rpy angles near a quarter turn as written")
@click.option(
    "--model-only", is_flag=True, help="write only what the model needs (no motors, encoder or simplified section)"
)
def import_urdf(
    urdf_file: str,
    base: str | None,
    tip: str | None,
    name: str | None,
    out_file: str,
    no_snap: bool,
    model_only: bool,
) -> None:
    """Write a TOML description of a serial chain in a URDF (revolute and prismatic joints): frames, bodies and joint
    limits from the URDF; motors as direct drives, or linear transmissions of its SimpleTransmission
    reductions, with its effort and velocity limits; encoder, command scale and simplified-model
    section as flagged placeholders to edit (left out with --model-only). Then every modelgen
    command takes the TOML file, by the route [robot] derivation picks (auto: Lagrange up to 3
    joints of quarter-turn frames, Newton-Euler otherwise)."""
    from pathlib import Path

    from modelgen.description import load_robot
    from modelgen.description.urdf import SNAP_RAD, c_identifier, load_chain
    from modelgen.description.urdf_toml import description_toml, written_by_import
    from modelgen.fileio import write_file_atomically

    chain = load_chain(urdf_file, base, tip, 0.0 if no_snap else SNAP_RAD)
    for note in chain.notes:
        click.echo(f"note: {note}", err=True)
    name = name or c_identifier(chain.name).lower()
    command = _urdf_command("import-urdf", urdf_file, chain, name=name, no_snap=no_snap, model_only=model_only)
    text = description_toml(chain, name, command, model_only)
    out = Path(out_file)
    if out.exists() and not (out.is_file() and written_by_import(out.read_text(errors="replace"))):
        raise ModelgenError(f"{out}: exists and was not written by modelgen import-urdf; not overwritten")
    # checked as a description before it takes the file's place: nothing invalid is left behind
    probe = out.with_name(f".{out.stem}.import.toml")
    write_file_atomically(text, probe)
    try:
        robot = load_robot(str(probe))
    finally:
        probe.unlink(missing_ok=True)
    write_file_atomically(text, out)
    click.echo(
        f"{robot.name}: {robot.n} joints ({', '.join(robot.joint_names)}) from {chain.base} to {chain.tip}; wrote {out}"
    )


@main.command("urdf")
@click.argument("urdf_file", metavar="FILE.urdf", type=click.Path(dir_okay=False))
@click.option("--base", default=None, help="the chain's base link (default: the URDF's root)")
@click.option("--tip", default=None, help="the chain's tip link (default: the only leaf below the base)")
@click.option(
    "--name", "prefix", default=None, help="C prefix of the package (default: the URDF's name made an identifier)"
)
@click.option(
    "--out", "out_dir", type=click.Path(file_okay=False), default=None, help="package folder (default: generated/NAME)"
)
@click.option(
    "--precision",
    type=click.Choice(["double", "float", "both"]),
    default="both",
    show_default=True,
    help="which C builds to generate",
)
@click.option("--no-snap", is_flag=True, help="keep rpy angles near a quarter turn as written")
def urdf(
    urdf_file: str,
    base: str | None,
    tip: str | None,
    prefix: str | None,
    out_dir: str | None,
    precision: str,
    no_snap: bool,
) -> None:
    """Generate the joint-space model package of a serial chain in a URDF: inverse dynamics, mass
    matrix, Coriolis matrix and gravity by the recursive Newton-Euler route (no motors, no
    transmissions). Fixed joints are merged, links off the chain are merged at their joints' zero,
    and near-quarter-turn rpy angles are snapped exactly; each is reported."""
    from pathlib import Path

    from modelgen.codegen import PRECISIONS, write_package
    from modelgen.codegen.package import PackageConfig, chain_subject, render_model_package
    from modelgen.description.urdf import SNAP_RAD, c_identifier, load_chain
    from modelgen.model.rnea import chain_functions

    if prefix is not None and c_identifier(prefix) != prefix:
        raise ModelgenError(f"--name: must be a C identifier (letters, digits, _; got {prefix!r})")
    chain = load_chain(urdf_file, base, tip, 0.0 if no_snap else SNAP_RAD)
    for note in chain.notes:
        click.echo(f"note: {note}", err=True)
    subject = chain_subject(chain, _urdf_command("urdf", urdf_file, chain, name=prefix, no_snap=no_snap), prefix)
    specs = chain_functions(chain)
    files = render_model_package(subject, specs, PackageConfig(PRECISIONS[precision]))
    out = write_package(files, Path(out_dir) if out_dir else Path("generated") / subject.prefix)
    ops = {
        s.name: json.loads(files["manifest.json"])["functions"][k]["operations"]["arithmetic"]
        for k, s in enumerate(specs)
    }
    click.echo(
        f"{subject.prefix}: {chain.n} joints ({', '.join(chain.joint_names)}) from {chain.base} to {chain.tip}; "
        f"wrote {len(files)} files to {out}; arithmetic ops " + ", ".join(f"{k} {v}" for k, v in ops.items())
    )


@main.command()
@click.argument("robot", metavar="ROBOT")
@click.argument("name", metavar="NAME")
@click.option("--out", "out_file", type=click.Path(dir_okay=False), default=None, help="CSV file (default: stdout)")
@click.option("--time-scaling", type=click.Choice(_TIME_SCALINGS), default=None, help=_SCALING_HELP)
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
@click.argument("robot", metavar="ROBOT")
@click.option("--controller", required=True, cls=_ControllerOption)
@click.option(
    "--trajectory",
    "traj",
    required=True,
    help="straight_line, goalpost, circle (SPRINTA), chapter5 (2 joints), joint_sweep (any arm)",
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
    help="scale of the controller's model parameters (1.2 = the 20 %% error of chapter 5)",
)
@click.option("--gains", type=click.Path(dir_okay=False), default=None, help="controller data file (TOML)")
@click.option("--ideal", is_flag=True, help="no encoder or command quantisation, true velocity")
@click.option("--time-scaling", type=click.Choice(_TIME_SCALINGS), default=None, help=_SCALING_HELP)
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
    "Cortex-M4F under QEMU (pil)",
)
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
    plant_name: str | None,
    engine: str,
    out_dir: str | None,
) -> None:
    """Simulate ROBOT tracking a test with a controller; print the metrics the thesis reports."""
    from modelgen.analysis.study import Study
    from modelgen.description import load_gains
    from modelgen.sim.simulation import SimulationConfig, write_result

    _law(controller)
    if not (math.isfinite(model_scale) and 0.0 < model_scale <= 10.0):
        raise ModelgenError(f"--model-scale: must be a finite number in (0, 10] (got {model_scale})")
    config = SimulationConfig(quantise_encoder=not ideal, quantise_command=not ideal)
    r = _robot(robot)
    study = Study(r, load_gains(r, gains))
    plant = study.plant_file.profile(plant_name)
    engine = Engine(engine)
    if engine is Engine.PYTHON:
        run_gains = study.experiment_gains(plant) if gains is None else study.default_gains
        scaling = time_scaling or study.experiment_scaling(plant)
        res = study.run(controller, traj, model, model_scale, config, run_gains, time_scaling=scaling, plant=plant)
    elif engine in GENERATED_F32:
        from modelgen.analysis.pil import generated_step_run

        if model_scale != 1.0 or gains is not None:
            raise click.UsageError(f"--engine {engine} runs the generated controllers: their gains are built in")
        scaling = time_scaling or study.experiment_scaling(plant)
        res = generated_step_run(study, controller, traj, engine, model, config, plant, scaling)
    else:  # the whole loop in C with the generated double step, on the plant profile
        from modelgen.analysis.c_engine import step_package
        from modelgen.sim.profile_loop import loop_library, run_profile_loop

        if model_scale != 1.0 or gains is not None:
            raise click.UsageError("--engine c runs the generated controllers: their gains and model are built in")
        ctl = study.controller(controller, model, gains=study.experiment_gains(plant))
        sim_plant = study.plant(plant, config.plant_dt)
        scaling = time_scaling or study.experiment_scaling(plant)
        run = loop_library(step_package(study, ctl), r.name, ctl, sim_plant)
        res = run_profile_loop(run, r, ctl, study.trajectory(traj, scaling), config, sim_plant, None, 0, study.chain)
        res.metrics["plant"] = plant.name
    m = res.metrics
    if "pil_step_instructions" in m:
        p = m["pil_step_instructions"]
        click.echo(f"{'Cortex-M4F step instructions':30s} max {p['max']}, mean {p['mean']} over {p['samples']} samples")
    for key in (
        "abs_error_max_counts",
        "abs_error_integral_counts_s",
        "steady_state_error_counts",
        "end_of_motion_error_counts",
        "cartesian_deviation_max_mm",
        "peak_torque_Nm",
        "torque_saturation_pct",
        "chattering_Nm_per_s",
    ):
        if m.get(key) is not None:
            click.echo(f"{key:30s} {m[key]}")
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


class _RichStages:
    """Live status per stage on stderr: a spinner and elapsed time, a bar where the stage counts."""

    def __init__(self):
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

        self.console = Console(stderr=True)
        if not self.console.is_terminal:  # a log: the final state of each stage, not truncated
            self.console = Console(stderr=True, width=120)
        self.progress = Progress(
            SpinnerColumn(finished_text="[green]done"),
            TextColumn("{task.description}"),
            BarColumn(bar_width=24),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            console=self.console,
        )
        self._task = None

    def __enter__(self):
        self.progress.start()
        return self

    def __exit__(self, *exc):
        self.progress.stop()

    def stage(self, name, total=None):
        from contextlib import contextmanager

        @contextmanager
        def run():
            self._task = self.progress.add_task(name, total=total)
            try:
                yield
            finally:
                t = self.progress.tasks[-1]
                self.progress.update(self._task, total=t.total or 1, completed=t.total or 1)

        return run()

    def advance(self):
        if self._task is not None:  # advance outside a stage: nothing to move
            self.progress.advance(self._task)


@main.command(
    help=f"""Run the whole chain for ROBOT and write C, checks, budgets and the report.

    ROBOT is {ROBOT_HELP}. Stages: derive the symbolic model; generate the model and
    controller C (double and float32); compile it and verify it against CasADi and the SymPy
    reference; simulate the robot's tests; assess the simplified models; measure the timing
    budgets (Cortex-M4F under QEMU, callgrind); write the report. OUT gets c/ (the firmware
    package), simulations/, accuracy.json, budgets.json, report/ (report.html, report.md,
    figures/) and summary.json. Exits 1 when a check fails, 2 on bad input (nothing written)."""
)
@click.argument("robot", metavar="ROBOT")
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False),
    default=None,
    help="output folder (default: build/ROBOT); replaced only when everything is written",
)
@click.option(
    "--gains",
    type=click.Path(dir_okay=False, exists=True),
    default=None,
    help="controller data file (default: the robot's built-in one; a description file without one "
    "builds the model only)",
)
@click.option("--no-budgets", is_flag=True, help="leave the timing budgets out (no QEMU or valgrind needed)")
def build(robot: str, out_dir: str | None, gains: str | None, no_budgets: bool) -> None:
    from pathlib import Path

    from rich.console import Console
    from rich.table import Table

    from modelgen.pipeline import build as run_build
    from modelgen.pipeline import load_inputs, write_build

    inputs = load_inputs(_robot(robot), gains)  # bad data files fail here, before anything is computed
    r = inputs.robot
    out = Path(out_dir) if out_dir else Path("build") / r.name
    with _RichStages() as stages:
        res = run_build(inputs, out, stages, budgets=not no_budgets)
    write_build(res)
    con = Console(width=120)
    table = Table(title=f"modelgen build {r.name}: checks", show_lines=False)
    table.add_column("check")
    table.add_column("result")
    table.add_column("detail")
    for c in res.checks:
        table.add_row(c.name, {True: "[green]pass", False: "[red]FAIL", None: "skipped"}[c.passed], c.detail)
    con.print(table)
    for k, v in res.headline.items():
        con.print(f"  {k}: {v}")
    budgets_json = "budgets.json, " if "budgets.json" in res.files else ""
    con.print(
        f"wrote {out}/: c/ ({sum(1 for k in res.files if k.startswith('c/'))} files), "
        f"report/report.html, report/report.md, {budgets_json}accuracy.json, "
        f"simulations/ ({sum(1 for k in res.files if k.startswith('simulations/'))} runs), summary.json "
        f"in {res.timings['total']:.0f} s"
    )
    if not res.passed:
        con.print("[red]build FAILED: a check did not pass (see above)")
        sys.exit(1)
    con.print("[green]build passed: every check passed")


@main.command()
@click.argument("robot", metavar="ROBOT")
@click.option("--json", "as_json", is_flag=True, help="print the report as JSON")
def accuracy(robot: str, as_json: bool) -> None:
    """Torque error of each simplified model against the full model: per test trajectory and over a
    workspace sample, split into inertia, Coriolis and gravity terms, and the eq. 96 sparsity-pattern
    and averaging-sample study (MODELLING.md decision 10)."""
    from modelgen.pipeline import accuracy_stage, load_inputs

    acc = accuracy_stage(load_inputs(_robot(robot)).study())
    click.echo(json.dumps(acc.to_dict(), indent=2) if as_json else acc.table())


@main.command()
@click.argument("robot", metavar="ROBOT")
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False),
    default=None,
    help="output folder (default: build/ROBOT/report)",
)
@click.option("--gains", type=click.Path(dir_okay=False, exists=True), default=None, help="controller data file")
@click.option("--no-budgets", is_flag=True, help="leave the timing budgets out (no QEMU or valgrind needed)")
@click.option(
    "--studies",
    "studies_dir",
    type=click.Path(file_okay=False),
    default=None,
    help="folder of stored study records (default: build/ROBOT/studies, where fairtune, montecarlo and "
    "sensitivity write them)",
)
def report(robot: str, out_dir: str | None, gains: str | None, no_budgets: bool, studies_dir: str | None) -> None:
    """Write ROBOT's model-accuracy and controller report: report.html (self-contained, figures
    embedded), report.md with figures/*.png, and report.json with every number as data.

    Sections: model accuracy (each simplified model against the full one, per term, with its cost),
    the simulated tables beside the thesis's numbers with the figures of each test, the stored
    studies (fair tuning, Monte Carlo box plots, sensitivity; read from their records, never re-run),
    the transmission (figure 2 and what the tests ask of each motor), the timing budgets and the
    provenance."""
    from pathlib import Path

    from modelgen.fileio import write_tree_atomically
    from modelgen.pipeline import load_inputs, report_only

    inputs = load_inputs(_robot(robot), gains, studies_path=studies_dir)
    out = Path(out_dir) if out_dir else Path("build") / inputs.robot.name / "report"
    with _RichStages() as stages:
        files = report_only(inputs, stages, with_budgets=not no_budgets)
    write_tree_atomically(files, out)
    click.echo(
        f"wrote {out}/report.html, {out}/report.md, {out}/report.json and "
        f"{sum(1 for k in files if k.startswith('figures/'))} figures in {out}/figures"
    )


@main.command()
@click.argument("robot", metavar="ROBOT")
@click.option(
    "--package",
    "package_dir",
    type=click.Path(file_okay=False, exists=True),
    default=None,
    help="a generated package to measure (default: generate ROBOT's package afresh in a temporary folder)",
)
@click.option(
    "--budgets",
    "budgets_file",
    type=click.Path(dir_okay=False, exists=True),
    default=None,
    help="budget data file (default: the robot's built-in one, or DESCRIPTION.budgets.toml beside a file)",
)
@click.option(
    "--out",
    "out_file",
    type=click.Path(dir_okay=False),
    default=None,
    help="JSON file for the table (default: build/ROBOT/budgets.json)",
)
@click.option(
    "--write-budgets",
    "write_budgets",
    type=click.Path(dir_okay=False),
    default=None,
    help="also write a budget data file tightened to these measurements (+3 %% M4, +20 %% host)",
)
def budget(
    robot: str, package_dir: str | None, budgets_file: str | None, out_file: str | None, write_budgets: str | None
) -> None:
    """Measure ROBOT's generated C against its timing budgets and print the table.

    Per function and controller step: arithmetic operations and transcendental calls (static),
    Cortex-M4F instructions per call of the float32 build under qemu-system-arm (worst case and
    mean over a sweep of inputs, with microseconds at the stated clock and the share of the
    sample period), host instructions per call under callgrind, and ns per call from the bench
    main (reported only). Exits 1 when a budget is exceeded or a measure could not be made."""
    import tempfile
    from pathlib import Path

    from modelgen import api
    from modelgen.fileio import write_file_atomically
    from modelgen.pipeline import load_inputs
    from modelgen.verify.budgets import measure

    inputs = load_inputs(_robot(robot), budgets_path=budgets_file)
    r, budgets = inputs.robot, inputs.budgets
    with tempfile.TemporaryDirectory(prefix="modelgen-") as tmp:
        if package_dir:
            package = Path(package_dir)
        else:
            package = api.write_package(api.generate(api.derive(r), inputs.gains), Path(tmp) / r.name)
        report = measure(r, package, budgets, progress=lambda msg: click.echo(f"  {msg}", err=True))
    click.echo(report.table())
    out = Path(out_file) if out_file else Path("build") / r.name / "budgets.json"
    write_file_atomically(report.to_json(), out)
    click.echo(f"wrote {out}")
    if write_budgets:
        from modelgen.verify.budgets import tightened_budgets

        write_file_atomically(tightened_budgets(report, note=budgets.note), Path(write_budgets))
        click.echo(f"wrote {write_budgets}")
    if not report.passed:
        sys.exit(1)


@main.command()
@click.argument("robot", metavar="ROBOT", default="sprinta")
@click.option("--json", "as_json", is_flag=True, help="print the rows as JSON")
@click.option("--plant", "plant_name", default=None, help="plant profile (default: the plant file's study profile)")
def tables(robot: str, as_json: bool, plant_name: str | None) -> None:
    """The thesis's tables 2-4 in simulation (PID, Controller 1 and 2, simplified and full model)
    beside its real-robot numbers (the robot's study file names the runs and the measurements)."""
    from modelgen.analysis.study import Study, format_tables

    study = Study(_robot(robot), plant_profile=plant_name)
    _ = study.study_plant  # an unknown profile is one line naming the known ones
    rows = study.thesis_tables(progress=lambda t, c, m: click.echo(f"  simulated {t} / {c} ({m or '-'})", err=True))
    click.echo(json.dumps(rows, indent=2) if as_json else format_tables(rows))


@main.command()
@click.argument("robot", metavar="ROBOT", default="sprinta")
@click.option("--controller", "names", multiple=True, help="controller(s) to tune (default: all in the data file)")
@click.option(
    "--model",
    "models",
    multiple=True,
    type=click.Choice(["simplified", "full"]),
    help="feedforward model(s) (default: both for model-based controllers)",
)
@click.option("--test", "tests", multiple=True, help="tests to tune on (default: the robot's three tests)")
@click.option(
    "--budget",
    type=int,
    default=8,
    show_default=True,
    help="closed-loop evaluations per controller (the same for every controller)",
)
@click.option("--out", "out_file", type=click.Path(dir_okay=False), required=True, help="TOML file for the tuned gains")
def tune(
    robot: str, names: tuple[str, ...], models: tuple[str, ...], tests: tuple[str, ...], budget: int, out_file: str
) -> None:
    """Tune controller gains by the same budget-limited search for every controller (see
    modelgen/analysis/tuning.py).

    Minimises the summed integral |E| dt over the tests subject to staying on the workspace
    (|E| < 20 000 counts) and a chattering limit; writes a controller data file usable with
    `simulate --gains`."""
    from pathlib import Path

    import tomli_w

    from modelgen.analysis.study import Study
    from modelgen.analysis.tuning import tune as run_tune
    from modelgen.control import registry, spec
    from modelgen.fileio import write_file_atomically

    if not 2 <= budget <= 1000:
        raise ModelgenError(f"--budget: the search needs 2 to 1000 closed-loop evaluations (got {budget})")
    for name in names:
        _law(name)
    study = Study(_robot(robot))
    gains = study.default_gains
    names = names or tuple(n for n in gains.controllers if n in registry())
    tests = tests or study.study_plan.tests
    if not tests:
        raise click.UsageError(f"{study.study_plan.source}: no tests to tune on (give --test)")
    out = dict(gains.tables)
    for name in names:
        law = spec(name)
        for model in models or tuple(m or "simplified" for m in law.models):
            res = run_tune(study, name, model, tests=tests, budget=budget)
            # one table per controller: the gains tuned with the controller's last listed model win
            out[name] = res.table
            if res.feasible:
                click.echo(
                    f"{name:18s} {model:10s} w = {res.omega:6.2f} rad/s, bound scale {res.scale:5.2f}, "
                    f"J = {res.cost:10.1f} counts s ({len(res.evaluations)} evaluations)"
                )
            else:
                click.echo(
                    f"{name:18s} {model:10s} no candidate met the constraints in {len(res.evaluations)} "
                    f"evaluations: data-file gains kept"
                )
    write_file_atomically(
        "# tuned by `modelgen tune` (modelgen/analysis/tuning.py); one table per controller\n" + tomli_w.dumps(out),
        Path(out_file),
    )
    click.echo(f"wrote {out_file}")


@main.command()
@click.argument("robot", metavar="ROBOT", default="sprinta")
@click.option("--budget", type=int, default=None, help="evaluations per time scaling (default: the plant file's)")
@click.option("--json", "json_out", type=click.Path(dir_okay=False), default=None, help="write the results as JSON")
def calibrate(robot: str, budget: int | None, json_out: str | None) -> None:
    """Fit ROBOT's plant (its plant file's [calibration]) on the thesis's PID column, then predict
    Controllers 1 and 2 on the fitted plant without refitting. Prints the fit per time scaling, every
    entry as simulated / measured, the prediction and which of the thesis's orderings it keeps, and
    the TOML of the calibrated profile and the fitted gains to put in the plant and study files."""
    import dataclasses

    import tomli_w

    from modelgen.analysis.calibration import calibrate as run_calibration
    from modelgen.analysis.calibration import predict
    from modelgen.analysis.study import Study
    from modelgen.description.plant_file import profile_table

    study = Study(_robot(robot))
    plan = study.plant_file.calibration
    if plan is None:
        raise ModelgenError(f"{study.plant_file.source}: no [calibration] table to run")
    if budget is not None:
        if not len(plan.parameters) + 1 <= budget <= 10_000:
            raise ModelgenError(f"--budget: must be in [{len(plan.parameters) + 1}, 10000] (got {budget})")
        plan = dataclasses.replace(plan, budget=budget)
    cal = run_calibration(
        study, plan, progress=lambda sc, k, J: click.echo(f"  {sc}: evaluation {k}, J = {J:.4f}", err=True)
    )
    pred = predict(study, cal)
    click.echo(f"fitted {len(plan.parameters)} parameters on {cal.numbers} numbers ({plan.controller} column)")
    for f in cal.fits:
        values = ", ".join(f"{k} = {v:.4g}" for k, v in f.values.items())
        click.echo(f"  {f.time_scaling:15s} J = {f.cost:.4f} ({len(f.evaluations)} evaluations): {values}")
    click.echo(f"chosen: {cal.best.time_scaling}")
    for name, entries in pred.entries.items():
        click.echo(f"{name}: simulated / measured")
        for e in entries:
            click.echo(f"  {e.label:28s} {e.simulated:10.1f} / {e.measured:8.0f} = {e.ratio:5.2f}")
    kept = sum(o.kept for o in pred.orderings)
    click.echo(f"orderings of the thesis's numbers the prediction keeps: {kept} of {len(pred.orderings)}")
    table = {"profiles": {"calibrated": profile_table(cal.profile)}}
    click.echo("\n# plant file:\n" + tomli_w.dumps(table))
    if plan.controller in {p for p in ("pid",)} and any(p.kind == "pid_bandwidth" for p in plan.parameters):
        click.echo(
            "# study file:\n" + tomli_w.dumps({"experiment_gains": {plan.controller: cal.gains.table(plan.controller)}})
        )
    if json_out:
        from pathlib import Path

        from modelgen.fileio import write_file_atomically

        data = {"calibration": cal.to_dict(), "prediction": pred.to_dict(), "profile": profile_table(cal.profile)}
        write_file_atomically(json.dumps(data, indent=2) + "\n", Path(json_out))
        click.echo(f"wrote {json_out}")


@main.command()
@click.argument("robot", metavar="ROBOT", default="sprinta")
@click.option("--runs", type=int, default=100, show_default=True, help="plants drawn per controller")
@click.option(
    "--controller",
    "names",
    multiple=True,
    help="NAME or NAME:MODEL (default: pid, controller1:simplified, controller2:simplified)",
)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option(
    "--workers", type=int, default=None, help="LocalCluster worker processes (default: one per core; 0: serial)"
)
@click.option("--scheduler", default=None, help="address of an existing Dask scheduler (instead of a LocalCluster)")
@click.option(
    "--store",
    "store_dir",
    type=click.Path(file_okay=False),
    default=None,
    help="folder of stored runs (default: ~/.cache/modelgen/runs); a re-run resumes from it",
)
@click.option(
    "--engine",
    type=click.Choice([e.value for e in BATCH_ENGINES]),
    default=Engine.C.value,
    show_default=True,
    help="c: the whole loop in C with the generated double step (each worker compiles the shipped package "
    "once); python: the Python loop with the CasADi step (the same sample loop and plant)",
)
@click.option(
    "--plant-dt",
    type=float,
    default=None,
    help="the plant's RK4 step (s; default the study's 1e-5): checked first against the study's step on "
    "the study plant and the stiffest draw, refused if it changes a metric by more than 1 %",
)
@_record_option("montecarlo")
def montecarlo(
    robot: str,
    runs: int,
    names: tuple[str, ...],
    seed: int,
    workers: int | None,
    scheduler: str | None,
    store_dir: str | None,
    engine: str,
    plant_dt: float | None,
    out_file: str | None,
) -> None:
    """Monte Carlo robustness of controllers on plants drawn around ROBOT's study plant (masses and
    inertias +/-10 %, COG +/-5 mm per axis, payload 0-1 kg, friction +/-50 %): |E|max and integral
    |E| percentiles per test and motor, and the share of runs at the torque limit or beyond 20 000
    counts."""

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn, TimeRemainingColumn

    from modelgen.analysis.batch import batch_session
    from modelgen.analysis.montecarlo import Draws, monte_carlo
    from modelgen.analysis.records import record, write_record
    from modelgen.analysis.study import Study

    if not 1 <= runs <= 1_000_000:
        raise ModelgenError(f"--runs: must be in [1, 1000000] (got {runs})")
    if plant_dt is not None and not 1e-7 <= plant_dt <= 1e-3:
        raise ModelgenError(f"--plant-dt: must be in [1e-7, 1e-3] s (got {plant_dt})")
    study = Study(_robot(robot))
    controllers = _controller_models(study, names or ("pid", "controller1:simplified", "controller2:simplified"))
    with (
        batch_session(workers, scheduler, store_dir) as (store, client),
        Progress(
            "{task.description}",
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            transient=False,
        ) as bar,
    ):
        task = bar.add_task("runs", total=None)
        summary = monte_carlo(
            study,
            controllers,
            Draws(runs, seed),
            store,
            client,
            progress=lambda done, total: bar.update(task, completed=done, total=total),
            engine=Engine(engine),
            plant_dt=plant_dt,
        )
    check = summary.get("step_check")
    if check:
        click.echo(
            f"plant step {check['plant_dt_s']:g} s: changes no metric by more than "
            f"{100 * check['largest_relative_change']:.3f} % against {check['reference_dt_s']:g} s "
            f"({check['where']}; {check['runs']} check runs)"
        )
    click.echo(f"{summary['ran']} runs computed, {summary['reused']} reused from {store.folder}")
    for row in summary["rows"]:
        med = row["max_percentiles"]["50"]
        p95 = row["max_percentiles"]["95"]
        click.echo(
            f"{row['test']:14s} {row['controller']:12s} {row['model']:10s} |E|max median "
            + "/".join(f"{x:.0f}" for x in med)
            + " p95 "
            + "/".join(f"{x:.0f}" for x in p95)
            + f"  runs at the limit {row['at_torque_limit_pct']:.0f} %"
            + f" (median {row['saturated_samples_pct_median']:.1f} % of samples)"
            + f"  beyond bound {row['beyond_error_bound_pct']:.0f} %"
        )
    click.echo(f"wrote {write_record(record('montecarlo', study, study.study_plant.name, summary), out_file)}")


@main.command()
@click.argument("robot", metavar="ROBOT", default="sprinta")
@click.option(
    "--controller",
    "names",
    multiple=True,
    help="NAME[:MODEL], repeatable (default: controller2:simplified, controller2:full, pid)",
)
@click.option("--test", "tests", multiple=True, help="a test of the study file, repeatable (default: all)")
@_record_option("pil")
def pil(robot: str, names: tuple[str, ...], tests: tuple[str, ...], out_file: str | None) -> None:
    """Processor in the loop on every test: each controller's float32 step on a Cortex-M4F under QEMU
    against the study plant, and the instructions of each sample's step along the real motion."""
    from modelgen.analysis.pil import pil_study
    from modelgen.analysis.records import record, write_record
    from modelgen.analysis.study import Study

    study = Study(_robot(robot))
    controllers = _controller_models(study, names or ("controller2:simplified", "controller2:full", "pid"))
    for t in tests:
        if t not in study.study_plan.tests:
            raise ModelgenError(f"--test {t}: not a test of the study file ({', '.join(study.study_plan.tests)})")
    body = pil_study(study, controllers, tuple(tests) or None)
    for r in body["rows"]:
        click.echo(
            f"{r['test']:14s} {r['controller']:12s} {r['model']:10s} step instructions max {r['max']}, "
            f"mean {r['mean']}, min {r['min']} over {r['samples']} samples"
        )
    click.echo(f"wrote {write_record(record('pil', study, study.study_plant.name, body), out_file)}")


@main.command()
@click.argument("robot", metavar="ROBOT", default="sprinta")
@click.option("--controller", default="controller2", show_default=True, help="a zone controller")
@click.option("--factors", default="0.25,0.5,1,2,4", show_default=True, help="scales of each parameter")
@click.option(
    "--workers", type=int, default=None, help="LocalCluster worker processes (default: one per core; 0: serial)"
)
@click.option("--scheduler", default=None, help="address of an existing Dask scheduler")
@click.option("--store", "store_dir", type=click.Path(file_okay=False), default=None, help="folder of stored runs")
@_record_option("sensitivity")
def sensitivity(
    robot: str,
    controller: str,
    factors: str,
    workers: int | None,
    scheduler: str | None,
    store_dir: str | None,
    out_file: str | None,
) -> None:
    """How a zone controller's errors change with Delta, Gamma and the Psi radius, each scaled alone."""

    from modelgen.analysis.batch import batch_session
    from modelgen.analysis.records import record, write_record
    from modelgen.analysis.sensitivity import sensitivity as run_sensitivity
    from modelgen.analysis.study import Study

    if not _law(controller).zones:
        raise ModelgenError(f"--controller {controller}: not a zone controller (controller1, controller2)")
    try:
        scales = tuple(float(x) for x in factors.split(","))
    except ValueError:
        raise ModelgenError(f"--factors: must be numbers separated by commas (got {factors!r})") from None
    if not scales or not all(math.isfinite(x) and 0.01 <= x <= 100 for x in scales):
        raise ModelgenError(f"--factors: each must be in [0.01, 100] (got {factors!r})")
    study = Study(_robot(robot))
    with batch_session(workers, scheduler, store_dir) as (store, client):
        rows = run_sensitivity(study, controller, scales, store, client)
    tests = study.study_plan.tests
    click.echo(f"{controller}: summed integral |E| (counts s) per test; largest |E|max (counts)")
    click.echo(f"{'parameter':12s} {'factor':>7s} " + " ".join(f"{t:>26s}" for t in tests))
    for r in rows:
        cells = " ".join(f"{r['tests'][t]['integral_sum']:>12.0f} {r['tests'][t]['max']:>13.0f}" for t in tests)
        click.echo(f"{r['parameter']:12s} {r['factor']:>7g} {cells}")
    body = {"controller": controller, "factors": list(scales), "rows": rows}
    click.echo(f"wrote {write_record(record('sensitivity', study, study.study_plant.name, body), out_file)}")


@main.command()
@click.argument("robot", metavar="ROBOT", default="sprinta")
@click.option("--plant", "plant_name", default=None, help="plant profile (default: the plant file's study profile)")
@click.option(
    "--workers", type=int, default=None, help="LocalCluster worker processes (default: one per core; 0: serial)"
)
@click.option("--scheduler", default=None, help="address of an existing Dask scheduler")
@click.option("--store", "store_dir", type=click.Path(file_okay=False), default=None, help="folder of stored runs")
@_record_option("fairtune")
def fairtune(
    robot: str,
    plant_name: str | None,
    workers: int | None,
    scheduler: str | None,
    store_dir: str | None,
    out_file: str | None,
) -> None:
    """Every law with each feedforward model, tuned the same way on the study plant with 12 candidates
    each: its rule's gains at 8 bandwidths up to the data file's w, then 4 scales of its second axis
    (fixed bounds, adaptation rate, or the zone sizes Gamma, Delta and Psi) at the best one, or 4
    bandwidths around it for a law without one; the best feasible by summed integral |E| (two Dask
    batches)."""

    from modelgen.analysis.batch import batch_session
    from modelgen.analysis.records import record, write_record
    from modelgen.analysis.study import Study
    from modelgen.analysis.tuning import fair_tuning
    from modelgen.control import registry

    study = Study(_robot(robot), plant_profile=plant_name)
    plant = study.study_plant
    gains = study.default_gains
    laws = [(n, m or "simplified") for n, law in registry().items() if n in gains for m in law.models]
    with batch_session(workers, scheduler, store_dir) as (store, client):
        rows = fair_tuning(study, laws, plant, store, client)
    tests = study.study_plan.tests
    click.echo(f"plant {plant.name}; J = summed integral |E| (counts s); |E|max per test (largest motor)")
    for r in sorted(rows, key=lambda r: (r["J"] is None, r["J"] or 0.0)):
        if r["omega"] is None:
            click.echo(f"{r['controller']:18s} {r['model']:10s} no bandwidth met the constraints")
            continue
        worst = " ".join(f"{max(r['tests'][t]['max']):>8.0f}" for t in tests)
        axis = f"x{r['factor']:<4g} {'/'.join(r['second_axis'][:3]) or '(w refined)':22s}"
        click.echo(
            f"{r['controller']:18s} {r['model']:10s} w = {r['omega']:6.2f} {axis} J = {r['J']:9.1f}  {worst}"
            f"  ({r['feasible_candidates']}/{r['candidates']} feasible)"
        )
    body = {"tests": list(tests), "rows": rows}
    click.echo(f"wrote {write_record(record('fairtune', study, plant.name, body), out_file)}")


if __name__ == "__main__":  # pragma: no cover
    main()
