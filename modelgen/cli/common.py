"""What every command shares: the group and its error handling, the ROBOT argument, the options
several commands take, and loading a description at the edge. Errors are one line on stderr and a
non-zero exit, never a traceback."""

from __future__ import annotations

import functools
import os
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import click

from modelgen import __version__
from modelgen.errors import ModelgenError, one_line

# modelgen.description.TIME_SCALINGS, restated so that --help imports no stage (tests/test_cli_errors.py checks)
_TIME_SCALINGS = ("constant_speed", "trapezoidal", "quintic")
_SCALING_HELP = (
    "the demand's time scaling (default: on a calibrated plant the study file's [experiment] one, otherwise "
    "its [trajectory] one{builtin})"
)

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


@functools.cache  # read once per process: a command's help asks for it once per option
def builtin_defaults() -> dict[str, str]:
    """What the built-in SPRINTA's data files make the defaults (read from them, for help texts): its
    study plant, the time scalings there and on the ideal plant, and its comparison's footing."""
    from modelgen.description import load_robot, load_study
    from modelgen.description.plant_file import load_plant

    robot = load_robot("sprinta")
    study, plant = load_study(robot), load_plant(robot).profile(None)
    exp = study.experiment
    return {
        "plant": plant.name,
        "scaling": (exp.time_scaling if not plant.is_ideal and exp.time_scaling else None)
        or study.trajectory.time_scaling,
        "ideal_scaling": study.trajectory.time_scaling,
        "bandwidth": "-" if exp.bandwidth is None else f"{exp.bandwidth:.4g}",
    }


class _ScalingOption(click.Option):
    """--time-scaling: its help states the built-in robot's actual defaults, read when help is shown."""

    def get_help_record(self, ctx: click.Context) -> tuple[str, str] | None:
        d = builtin_defaults()
        self.help = _SCALING_HELP.format(
            builtin=f"; for the SPRINTA {d['scaling']} on its study plant `{d['plant']}`, {d['ideal_scaling']} "
            "on the ideal one"
        )
        return super().get_help_record(ctx)


class _FootingOption(click.Option):
    """--footing: its help states the built-in robot's shared bandwidth, read when help is shown."""

    def get_help_record(self, ctx: click.Context) -> tuple[str, str] | None:
        d = builtin_defaults()
        self.help = (
            "on a calibrated plant, shared: every law's gains by its tuning rule at the study file's [experiment] "
            f"bandwidth (equal footing; {d['bandwidth']} rad/s for the SPRINTA); own: each law's own gains (the "
            "data file's with the [experiment] tables)"
        )
        return super().get_help_record(ctx)


def footing_option(f: Callable[..., Any]) -> Callable[..., Any]:
    return click.option(
        "--footing", type=click.Choice(["shared", "own"]), default="shared", show_default=True, cls=_FootingOption
    )(f)


def time_scaling_option(f: Callable[..., Any]) -> Callable[..., Any]:
    return click.option("--time-scaling", type=click.Choice(_TIME_SCALINGS), default=None, cls=_ScalingOption)(f)


class _Group(click.Group):
    """Bad input is one line and exit 2; anything unexpected one line with a pointer to --debug and exit 3."""

    def invoke(self, ctx: click.Context) -> object:
        try:
            return super().invoke(ctx)
        except ModelgenError as exc:
            click.echo(f"modelgen: error: {exc}", err=True)
            sys.exit(2)
        except click.UsageError as exc:  # click's own checks of an option or argument: one line too
            where = f"modelgen {exc.ctx.info_name}" if exc.ctx is not None and exc.ctx.parent else "modelgen"
            click.echo(f"{where}: error: {one_line(exc.format_message())} (see --help)", err=True)
            sys.exit(2)
        except (KeyboardInterrupt, click.exceptions.Abort):
            # one line and the shell's exit for SIGINT, not click's "Aborted!" and 1: every output is
            # swapped in whole, so what was being written is either in place whole or not at all
            click.echo(
                "modelgen: interrupted; no output is half-written (each is its old content, or its new one if "
                "it was already in place)",
                err=True,
            )
            sys.exit(130)
        except BrokenPipeError:
            # whoever read stdout went away (`modelgen ... | head`): stop as a pipe's writer does, with
            # no message and the shell's status for SIGPIPE (what was written is in place whole)
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            sys.exit(141)
        except (click.exceptions.Exit, click.ClickException, SystemExit):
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

    Start with `modelgen build sprinta` (every stage on the built-in SPRINTA); `modelgen COMMAND --help`
    says what each command does.
    """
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


def robot_argument(f: Callable[..., Any]) -> Callable[..., Any]:
    """ROBOT, required by every command that takes one (no command defaults to a built-in robot)."""
    return click.argument("robot", metavar="ROBOT")(f)


def gains_option(default: str = "the robot's own, if it has one") -> Callable[[Any], Any]:
    """--gains of every command that takes a controller data file: it must exist."""
    return click.option(
        "--gains",
        type=click.Path(dir_okay=False, exists=True),
        default=None,
        help=f"controller data file (default: {default})",
    )


def precision_option(f: Callable[..., Any]) -> Callable[..., Any]:
    """--precision of a command that generates a package."""
    return click.option(
        "--precision",
        type=click.Choice(["double", "float", "both"]),
        default="both",
        show_default=True,
        help="which C builds to generate",
    )(f)


class TargetParam(click.ParamType):
    """A shipped firmware target's name, a user's own target file (NAME.toml), or ``all``."""

    name = "TARGET"

    def __init__(self, allow_all: bool = False):
        self.allow_all = allow_all

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> str:
        from modelgen.description import firmware_target

        if self.allow_all and value == "all":
            return "all"
        try:
            firmware_target(str(value))
        except ModelgenError as exc:
            self.fail(one_line(str(exc)), param, ctx)
        return str(value)


def target_option(
    allow_all: bool = False, what: str = "the firmware example and build files are for", multiple: bool = False
) -> Callable[[Any], Any]:
    """--target: a firmware target of the registry (modelgen/description/targets) by name, or the
    path of a target file of the user's own (NAME.toml, the format of `modelgen schema target`)."""
    from modelgen.description import DEFAULT_TARGET, targets

    listed = "; ".join(f"{n}: {t.table.summary}" for n, t in targets().items())
    return click.option(
        "--target",
        "target",
        type=TargetParam(allow_all),
        multiple=multiple,
        default=() if multiple else DEFAULT_TARGET,
        show_default=not multiple,
        help=f"the processor {what}"
        + (" (all: every shipped target)" if allow_all else "")
        + f": a shipped target ({listed}) or the path of a target file NAME.toml of your own",
    )


def batch_options(f: Callable[..., Any]) -> Callable[..., Any]:
    """--workers, --scheduler and --store of a command that runs a batch of closed-loop runs."""
    f = click.option(
        "--store",
        "store_dir",
        type=click.Path(file_okay=False),
        default=None,
        help="folder of stored runs (default: ~/.cache/modelgen/runs); a re-run resumes from it",
    )(f)
    f = click.option(
        "--scheduler", default=None, help="address of an existing Dask scheduler (instead of a LocalCluster)"
    )(f)
    return click.option(
        "--workers",
        type=click.IntRange(0, MAX_WORKERS),
        default=None,
        help=f"LocalCluster worker processes (default: one per core; 0: serial; at most {MAX_WORKERS}, and at most "
        "4 per core)",
        callback=_bounded_workers,
    )(f)


MAX_WORKERS = 256  # a LocalCluster of more processes than this is a mistake, not a study


def _bounded_workers(ctx: click.Context, param: click.Parameter, value: int | None) -> int | None:
    """More worker processes than 4 per core only queue behind each other (and each holds a model)."""
    import os

    cores = os.cpu_count() or 1
    if value is not None and value > 4 * cores:
        raise click.BadParameter(f"{value} workers on {cores} cores: at most {4 * cores} (4 per core)")
    return value
