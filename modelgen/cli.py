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


@main.command(help=f"""Derive the full and simplified models of ROBOT and print a summary.

    ROBOT is {ROBOT_HELP}. The summary lists each derived term, its size after
    common-subexpression elimination (arithmetic operations and transcendental calls) and the
    time taken.""")
@click.argument("robot", metavar="ROBOT")
@click.option("--json", "as_json", is_flag=True, help="print the summary as JSON")
def derive(robot, as_json):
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


@main.command()
@click.argument("robot", metavar="ROBOT")
@click.argument("name", metavar="NAME")
@click.option("--out", "out_file", type=click.Path(dir_okay=False), default=None, help="CSV file (default: stdout)")
def trajectory(robot, name, out_file):
    """Write the demand of test NAME for ROBOT as CSV.

    NAME is straight_line, goalpost or circle (SPRINTA) or chapter5 (planar2). Columns: t (s),
    motor positions (rad), velocities (rad/s), accelerations (rad/s^2) and the Cartesian point (mm)."""
    from .description import load_robot
    from .trajectory import make_trajectory

    text = make_trajectory(load_robot(robot), name).csv()
    if out_file is None:
        click.echo(text, nl=False)
    else:
        from .codegen.package import write_file_atomically

        write_file_atomically(text, out_file)
        click.echo(f"wrote {out_file}")


@main.command()
@click.argument("robot", metavar="ROBOT")
@click.option("--controller", required=True, help="pid, pd_gravity, computed_torque, vsc_fixed, vsc_indexed, "
                                                  "vsc_integral, controller1, controller2")
@click.option("--trajectory", "traj", required=True, help="straight_line, goalpost, circle, chapter5")
@click.option("--model", type=click.Choice(["simplified", "full"]), default="simplified", show_default=True,
              help="the controller's feedforward model")
@click.option("--model-scale", type=float, default=1.0, show_default=True,
              help="scale of the controller's model parameters (1.2 = the 20 %% error of chapter 5)")
@click.option("--gains", type=click.Path(dir_okay=False), default=None, help="controller data file (TOML)")
@click.option("--ideal", is_flag=True, help="no encoder or command quantisation, true velocity")
@click.option("--engine", type=click.Choice(["python", "c"]), default="python", show_default=True,
              help="the Python reference loop or the C closed loop (generated plant and controller)")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None,
              help="folder for metrics.json and timeseries.csv")
def simulate(robot, controller, traj, model, model_scale, gains, ideal, engine, out_dir):
    """Simulate ROBOT tracking a test with a controller; print the metrics the thesis reports."""
    from .description import load_robot
    from .simulation import SimulationConfig, write_result
    from .study import Study

    config = SimulationConfig(quantise_encoder=not ideal, quantise_command=not ideal)
    study = Study(load_robot(robot))
    if engine == "python":
        res = study.run(controller, traj, model, model_scale, config, gains)
    else:
        import tempfile
        from pathlib import Path

        from .closed_loop import CClosedLoop
        from .codegen import generate as generate_package
        from .controllers import build_controller
        from .trajectory import make_trajectory

        if model_scale != 1.0 or gains is not None:
            raise click.UsageError("--engine c runs the generated controllers: their gains and model are built in")
        ctl = build_controller(study.robot, controller, study.specs, study.family, model=model)
        with tempfile.TemporaryDirectory() as tmp:
            package = generate_package(study.robot, Path(tmp) / study.robot.name)
            res = CClosedLoop(study.robot, package, [ctl], Path(tmp) / "build").simulate(
                ctl, make_trajectory(study.robot, traj), config)
    m = res.metrics
    for key in ("abs_error_max_counts", "abs_error_integral_counts_s", "steady_state_error_counts",
                "cartesian_deviation_max_mm", "peak_torque_Nm", "chattering_Nm_per_s"):
        click.echo(f"{key:30s} {m[key]}")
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
        self.progress = Progress(SpinnerColumn(finished_text="[green]done"), TextColumn("{task.description}"),
                                 BarColumn(bar_width=24), MofNCompleteColumn(), TimeElapsedColumn(),
                                 console=self.console)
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
        self.progress.advance(self._task)


@main.command(help=f"""Run the whole chain for ROBOT and write C, checks, budgets and the report.

    ROBOT is {ROBOT_HELP}. Stages: derive the symbolic model; generate the model and
    controller C (double and float32); compile it and verify it against CasADi and the SymPy
    reference; simulate the robot's tests; assess the simplified models; measure the timing
    budgets (Cortex-M4F under QEMU, callgrind); write the report. OUT gets c/ (the firmware
    package), simulations/, accuracy.json, budgets.json, report/ (report.html, report.md,
    figures/) and summary.json. Exits 1 when a check fails, 2 on bad input (nothing written).""")
@click.argument("robot", metavar="ROBOT")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None,
              help="output folder (default: build/ROBOT); replaced only when everything is written")
@click.option("--gains", type=click.Path(dir_okay=False, exists=True), default=None,
              help="controller data file (default: the robot's built-in one; a description file without one "
                   "builds the model only)")
def build(robot, out_dir, gains):
    from pathlib import Path

    from rich.console import Console
    from rich.table import Table

    from .build import build as run_build
    from .build import write_build
    from .description import load_robot

    r = load_robot(robot)
    out = Path(out_dir) if out_dir else Path("build") / r.name
    with _RichStages() as stages:
        res = run_build(r, out, gains, stages)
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
    con.print(f"wrote {out}/: c/ ({sum(1 for k in res.files if k.startswith('c/'))} files), "
              f"report/report.html, report/report.md, budgets.json, accuracy.json, "
              f"simulations/ ({sum(1 for k in res.files if k.startswith('simulations/'))} runs), summary.json "
              f"in {res.timings['total']:.0f} s")
    if not res.passed:
        con.print("[red]build FAILED: a check did not pass (see above)")
        sys.exit(1)
    con.print("[green]build passed: every check passed")


@main.command()
@click.argument("robot", metavar="ROBOT")
@click.option("--json", "as_json", is_flag=True, help="print the report as JSON")
def accuracy(robot, as_json):
    """Torque error of each simplified model against the full model: per test trajectory and over a
    workspace sample, split into inertia, Coriolis and gravity terms, and the eq. 96 sparsity-pattern
    and averaging-sample study (MODELLING.md decision 10)."""
    from .accuracy import assess
    from .description import load_robot
    from .study import Study

    st = Study(load_robot(robot))
    acc = assess(st.model, st.family)
    click.echo(json.dumps(acc.to_dict(), indent=2) if as_json else acc.table())


@main.command()
@click.argument("robot", metavar="ROBOT")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None,
              help="output folder (default: build/ROBOT/report)")
@click.option("--gains", type=click.Path(dir_okay=False, exists=True), default=None, help="controller data file")
@click.option("--no-budgets", is_flag=True, help="leave the timing budgets out (no QEMU or valgrind needed)")
def report(robot, out_dir, gains, no_budgets):
    """Write ROBOT's model-accuracy and controller report: report.html (self-contained, figures
    embedded), report.md with figures/*.png, and report.json with every number as data.

    Sections: model accuracy (each simplified model against the full one, per term, with its cost),
    the simulated tables beside the thesis's numbers with the figures of each test, the transmission
    (figure 2 and what the tests ask of each motor), the timing budgets and the provenance."""
    import tempfile
    from pathlib import Path

    from .accuracy import assess
    from .budgets import load_budgets, measure
    from .codegen import generate as generate_package
    from .codegen.package import write_tree_atomically
    from .controllers import load_gains
    from .description import load_robot
    from .report import build_report
    from .study import Study

    r = load_robot(robot)
    out = Path(out_dir) if out_dir else Path("build") / r.name / "report"
    st = Study(r, gains)
    with _RichStages() as stages:
        rows, source = None, None
        if gains or r.source == f"<built-in {r.name}>":
            source, _ = load_gains(r, gains)
            plan = st.comparison_plan()
            with stages.stage(f"simulate the tests ({len(plan)} runs)", total=len(plan)):
                rows = st.comparison(progress=lambda *a: stages.advance())
        with stages.stage("model accuracy"):
            acc = assess(st.model, st.family)
        budgets, problem = None, "left out (--no-budgets)"
        if not no_budgets:
            with stages.stage("timing budgets"), tempfile.TemporaryDirectory(prefix="modelgen-") as tmp:
                package = generate_package(r, Path(tmp) / r.name)
                budgets, problem = measure(r, package, load_budgets(r)), None
        with stages.stage("figures and pages"):
            files = build_report(r, st, acc, rows, budgets, problem, source).files()
    write_tree_atomically(files, out)
    click.echo(f"wrote {out}/report.html, {out}/report.md, {out}/report.json and "
               f"{sum(1 for k in files if k.startswith('figures/'))} figures in {out}/figures")


@main.command()
@click.argument("robot", metavar="ROBOT")
@click.option("--package", "package_dir", type=click.Path(file_okay=False, exists=True), default=None,
              help="a generated package to measure (default: generate ROBOT's package afresh in a temporary folder)")
@click.option("--budgets", "budgets_file", type=click.Path(dir_okay=False, exists=True), default=None,
              help="budget data file (default: the robot's built-in one, or DESCRIPTION.budgets.toml beside a file)")
@click.option("--out", "out_file", type=click.Path(dir_okay=False), default=None,
              help="JSON file for the table (default: build/ROBOT/budgets.json)")
@click.option("--write-budgets", "write_budgets", type=click.Path(dir_okay=False), default=None,
              help="also write a budget data file tightened to these measurements (+3 %% M4, +20 %% host)")
def budget(robot, package_dir, budgets_file, out_file, write_budgets):
    """Measure ROBOT's generated C against its timing budgets and print the table.

    Per function and controller step: arithmetic operations and transcendental calls (static),
    Cortex-M4F instructions per call of the float32 build under qemu-system-arm (worst case and
    mean over a sweep of inputs, with microseconds at the stated clock and the share of the
    sample period), host instructions per call under callgrind, and ns per call from the bench
    main (reported only). Exits 1 when a budget is exceeded or a measure could not be made."""
    import tempfile
    from pathlib import Path

    from .budgets import load_budgets, measure
    from .codegen import generate as generate_package
    from .codegen.package import write_file_atomically
    from .description import load_robot

    r = load_robot(robot)
    budgets = load_budgets(r, budgets_file)
    with tempfile.TemporaryDirectory(prefix="modelgen-") as tmp:
        package = Path(package_dir) if package_dir else generate_package(r, Path(tmp) / r.name)
        report = measure(r, package, budgets, progress=lambda msg: click.echo(f"  {msg}", err=True))
    click.echo(report.table())
    out = Path(out_file) if out_file else Path("build") / r.name / "budgets.json"
    write_file_atomically(report.to_json(), out)
    click.echo(f"wrote {out}")
    if write_budgets:
        from .budgets import tightened_budgets

        note = ("#\n# The issue's initial budgets were: inverse dynamics < 800 M4 instructions, Controller 2 step\n"
                "# < 600 (simplified model) and < 1500 (full model); tests/test_budgets.py checks them too.\n"
                if r.name == "sprinta" else "")
        write_file_atomically(tightened_budgets(report, note=note), Path(write_budgets))
        click.echo(f"wrote {write_budgets}")
    if not report.passed:
        sys.exit(1)


@main.command()
@click.argument("robot", metavar="ROBOT", default="sprinta")
@click.option("--json", "as_json", is_flag=True, help="print the rows as JSON")
def tables(robot, as_json):
    """The thesis's tables 2-4 in simulation (PID, Controller 1 and 2, simplified and full model)
    beside its real-robot numbers."""
    from .description import load_robot
    from .study import Study, format_tables

    rows = Study(load_robot(robot)).thesis_tables(
        progress=lambda t, c, m: click.echo(f"  simulated {t} / {c} ({m or '-'})", err=True))
    click.echo(json.dumps(rows, indent=2) if as_json else format_tables(rows))


@main.command()
@click.argument("robot", metavar="ROBOT", default="sprinta")
@click.option("--controller", "names", multiple=True, help="controller(s) to tune (default: all in the data file)")
@click.option("--model", "models", multiple=True, type=click.Choice(["simplified", "full"]),
              help="feedforward model(s) (default: both for model-based controllers)")
@click.option("--test", "tests", multiple=True, help="tests to tune on (default: the robot's three tests)")
@click.option("--budget", type=int, default=8, show_default=True,
              help="closed-loop evaluations per controller (the same for every controller)")
@click.option("--out", "out_file", type=click.Path(dir_okay=False), required=True, help="TOML file for the tuned gains")
def tune(robot, names, models, tests, budget, out_file):
    """Tune controller gains by the same budget-limited search for every controller (see modelgen/tuning.py).

    Minimises the summed integral |E| dt over the tests subject to staying on the workspace
    (|E| < 20 000 counts) and a chattering limit; writes a controller data file usable with
    `simulate --gains`."""
    from pathlib import Path

    import tomli_w

    from .controllers import MODEL_BASED, load_gains
    from .description import load_robot
    from .study import Study
    from .trajectory import PLANAR2_TESTS, SPRINTA_TESTS
    from .tuning import tune as run_tune

    study = Study(load_robot(robot))
    _, data = load_gains(study.robot)
    names = names or [k for k in data if isinstance(data[k], dict)]
    tests = tests or (SPRINTA_TESTS if study.robot.n == 3 else PLANAR2_TESTS)
    out = dict(data)
    for name in names:
        for model in (models or (("simplified", "full") if name in MODEL_BASED else ("simplified",))):
            res = run_tune(study, name, model, tests=tests, budget=budget)
            # one table per controller: the gains tuned with the controller's last listed model win
            out[name] = res.table
            if res.feasible:
                click.echo(f"{name:18s} {model:10s} w = {res.omega:6.2f} rad/s, bound scale {res.scale:5.2f}, "
                           f"J = {res.cost:10.1f} counts s ({len(res.evaluations)} evaluations)")
            else:
                click.echo(f"{name:18s} {model:10s} no candidate met the constraints in {len(res.evaluations)} "
                           f"evaluations: data-file gains kept")
    from .codegen.package import write_file_atomically

    write_file_atomically("# tuned by `modelgen tune` (modelgen/tuning.py); one table per controller\n"
                          + tomli_w.dumps(out), Path(out_file))
    click.echo(f"wrote {out_file}")


if __name__ == "__main__":  # pragma: no cover
    main()
