"""Commands of the model stage: derive, generate, and the URDF commands."""

from __future__ import annotations

import json
from typing import Any

import click

from modelgen.cli.common import (
    ROBOT_HELP,
    _robot,
    _warn,
    gains_option,
    main,
    precision_option,
    robot_argument,
    target_option,
)
from modelgen.errors import ModelgenError


@main.command(
    help=f"""Derive the full and simplified models of ROBOT and print a summary.

    ROBOT is {ROBOT_HELP}. The summary lists each derived term, its size after
    common-subexpression elimination (arithmetic operations and transcendental calls) and the
    time taken."""
)
@robot_argument
@click.option("--json", "as_json", is_flag=True, help="print the summary as JSON")
def derive(robot: str, as_json: bool) -> None:
    import time

    from modelgen.model.derivation import summarise
    from modelgen.model.ops import format_calls
    from modelgen.model.plausibility import gravity_warnings
    from modelgen.model.routes import derive_model

    r = _robot(robot)
    t0 = time.perf_counter()
    model = derive_model(r)
    t_full = time.perf_counter() - t0
    _warn(gravity_warnings(model))  # at the first command that can see it, as generate and build do
    summary = summarise(r, model, t_full)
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
@robot_argument
@click.option(
    "--out", "out_dir", type=click.Path(file_okay=False), default=None, help="output folder (default: generated/ROBOT)"
)
@precision_option
@gains_option()
@click.option(
    "--trig",
    type=click.Choice(["kernel", "libm"]),
    default="kernel",
    show_default=True,
    help="sin and cos of both builds: the bounded-range kernels or libm's sin/cos and sinf/cosf",
)
@target_option()
def generate(robot: str, out_dir: str | None, precision: str, gains: str | None, trig: str, target: str) -> None:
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
        api.generate(derived, inputs.gains, precision, trig, target),
        Path(out_dir) if out_dir else Path("generated") / inputs.robot.name,
    )
    files = sorted(p.name for p in out.iterdir())
    click.echo(f"{inputs.robot.name}: wrote {len(files)} files to {out}: {', '.join(files)}")


def _gravity(ctx: click.Context, param: click.Parameter, value: str | None) -> tuple[float, float, float]:
    from modelgen.description.urdf import STANDARD_GRAVITY

    if value is None:
        return STANDARD_GRAVITY
    try:
        gx, gy, gz = (float(v) for v in value.split(","))
    except ValueError:
        raise click.BadParameter(f"must be three numbers x,y,z in m/s^2 (got {value!r})") from None
    return (gx, gy, gz)


gravity_option = click.option(
    "--gravity",
    metavar="X,Y,Z",
    default=None,
    callback=_gravity,
    help="gravity in m/s^2 in the URDF root's frame (default 0,0,-9.81: the root upright), e.g. 0,-9.81,0 for "
    "an arm mounted on a wall",
)


def _with_snap_change(chain: Any, urdf_file: str, base: str | None, tip: str | None, gravity: Any) -> Any:
    """``chain`` with a note of the model change its snap made, computed against the unsnapped chain."""
    import dataclasses

    from modelgen.description.urdf import load_chain
    from modelgen.model.rnea import snap_change

    if not chain.largest_snap:
        return chain
    states = 200
    change = snap_change(chain, load_chain(urdf_file, base, tip, 0.0, gravity), states)
    note = (
        f"the snap changed the model by at most {change:.2g} relative (the inverse dynamics and the mass matrix "
        f"at {states} random states, against --no-snap)"
    )
    return dataclasses.replace(chain, notes=(*chain.notes, note))


def _urdf_command(command: str, urdf_file: str, chain: Any, name: str | None, **flags: bool) -> str:
    """The command line that writes the same output again (the URDF by its file name only)."""
    import shlex
    from pathlib import Path

    from modelgen.description.urdf import STANDARD_GRAVITY

    args = [Path(urdf_file).name] + [f"--{k}={v}" for k, v in (("base", chain.base), ("tip", chain.tip)) if v]
    args += [f"--name={name}"] if name else []
    args += [] if chain.gravity == STANDARD_GRAVITY else ["--gravity=" + ",".join(repr(v) for v in chain.gravity)]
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
@gravity_option
def import_urdf(
    urdf_file: str,
    base: str | None,
    tip: str | None,
    name: str | None,
    out_file: str,
    no_snap: bool,
    model_only: bool,
    gravity: tuple[float, float, float],
) -> None:
    """Write a TOML description of a serial chain in a URDF (revolute and prismatic joints): frames, bodies and joint
    limits from the URDF; motors as direct drives, or linear transmissions of its SimpleTransmission
    reductions, with its effort and velocity limits; encoder, command scale and simplified-model
    section as flagged placeholders to edit (left out with --model-only). Then every modelgen
    command takes the TOML file, by the route [robot] derivation picks (auto: Lagrange up to 3
    joints of quarter-turn frames, Newton-Euler otherwise)."""
    from pathlib import Path

    from modelgen.description.robot import RobotSource, parse_robot
    from modelgen.description.urdf import SNAP_RAD, c_identifier, load_chain
    from modelgen.description.urdf_toml import description_toml
    from modelgen.fileio import file_written_by_modelgen, write_file_atomically

    chain = _with_snap_change(load_chain(urdf_file, base, tip, 0.0 if no_snap else SNAP_RAD, gravity), urdf_file,
                              base, tip, gravity)  # fmt: skip
    for note in chain.notes:
        click.echo(f"note: {note}", err=True)
    name = name or c_identifier(chain.name).lower()
    command = _urdf_command("import-urdf", urdf_file, chain, name=name, no_snap=no_snap, model_only=model_only)
    text = description_toml(chain, name, command, model_only)
    out = Path(out_file)
    if (out.exists() or out.is_symlink()) and not file_written_by_modelgen(out.resolve()):
        raise ModelgenError(f"{out}: exists and was not written by modelgen (or was changed since); not overwritten")
    # checked as a description, in memory and under the name it will have, before it takes the file's
    # place: nothing invalid is left behind, no other file is touched, and an error names the --out file
    robot = parse_robot(text.encode(), RobotSource(path=out))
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
@precision_option
@click.option("--no-snap", is_flag=True, help="keep rpy angles near a quarter turn as written")
@gravity_option
def urdf(
    urdf_file: str,
    base: str | None,
    tip: str | None,
    prefix: str | None,
    out_dir: str | None,
    precision: str,
    no_snap: bool,
    gravity: tuple[float, float, float],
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
    chain = _with_snap_change(load_chain(urdf_file, base, tip, 0.0 if no_snap else SNAP_RAD, gravity), urdf_file,
                              base, tip, gravity)  # fmt: skip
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
