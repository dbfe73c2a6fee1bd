"""The `modelgen` command line. Errors are one line on stderr and a non-zero exit, never a traceback."""

from __future__ import annotations

import json
import sys

import click

from . import __version__
from .errors import ModelgenError

ROBOT_HELP = "a built-in robot (sprinta, planar2) or the path of a description file (TOML)"


class _Group(click.Group):
    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except ModelgenError as exc:
            click.echo(f"modelgen: error: {exc}", err=True)
            sys.exit(2)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="modelgen")
def main():
    """modelgen: robot description -> symbolic model -> verified, firmware-ready C.

    Start with `modelgen derive sprinta`.
    """


@main.command()
@click.argument("robot", metavar="ROBOT")
@click.option("--json", "as_json", is_flag=True, help="print the summary as JSON")
def derive(robot, as_json):
    """Derive the full and simplified models of ROBOT and print a summary.

    ROBOT is """ + ROBOT_HELP + """. The summary lists each derived term, its size after
    common-subexpression elimination (arithmetic operations and transcendental calls) and the
    time taken."""
    from .derivation import summarise
    from .description import load_robot

    summary = summarise(load_robot(robot))
    if as_json:
        click.echo(json.dumps(summary, indent=2, sort_keys=True))
        return
    click.echo(f"{summary['robot']}: {summary['source']}  (sha256 {summary['description_sha256'][:12]})")
    click.echo(f"motor coordinates {summary['coordinates']['motors']}, joints {summary['coordinates']['joints']}")
    click.echo("variants: " + ", ".join(f"{k}={v}" for k, v in summary["variants"].items()))
    click.echo(f"\n{'term (motor coordinates)':34s} {'arith ops':>9s}  transcendental")
    for name, size in summary["terms"].items():
        trans = ", ".join(f"{v} {k}" for k, v in sorted(size["transcendental"].items())) or "-"
        click.echo(f"{name:34s} {size['arithmetic']:9d}  {trans}")
    click.echo(f"\n{'simplified model':34s} {'arith ops':>9s}  summary")
    for name, s in summary["simplified"].items():
        click.echo(f"{name:34s} {s['size']['arithmetic']:9d}  {s['summary']}")
    const = summary["simplified"]["eq96"]["constants"]
    click.echo("\neq. 96 constants: " + ", ".join(f"{k}={v:.5g}" for k, v in const.items()))
    click.echo(f"  fitted on: {summary['simplified']['eq96']['sample']}")
    click.echo(f"\nregressor Y: {summary['regressor_shape'][0]} x {summary['regressor_shape'][1]} "
               f"(tau = Y delta, eq. 20)")
    t = summary["timings_s"]
    click.echo(f"time: full model {t['full_model']} s, simplified fit {t['simplified_fit']} s, "
               f"regressor {t['regressor']} s, total {t['total']} s")


@main.command()
@click.argument("robot", metavar="ROBOT")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None,
              help="output folder (default: generated/ROBOT)")
@click.option("--precision", type=click.Choice(["double", "float", "both"]), default="both", show_default=True,
              help="which C builds to generate")
def generate(robot, out_dir, precision):
    """Generate the firmware C package of ROBOT's model.

    Writes ROBOT.h, the double (ROBOT.c) and single-precision (ROBOT_f32.c) sources, a Makefile,
    a CMakeLists.txt, a README, manifest.json and a bench main. The folder is replaced only when
    every file is complete; on any error nothing in it changes."""
    from .codegen import generate as run
    from .description import load_robot

    r = load_robot(robot)
    out = run(r, out_dir, precision)
    files = sorted(p.name for p in out.iterdir())
    click.echo(f"{r.name}: wrote {len(files)} files to {out}: {', '.join(files)}")


if __name__ == "__main__":  # pragma: no cover
    main()
