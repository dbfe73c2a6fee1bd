"""The main job and its stages run alone: build, accuracy, report, budget."""

from __future__ import annotations

import json
import sys

import click

from modelgen.cli.common import (
    ROBOT_HELP,
    _robot,
    gains_option,
    main,
    robot_argument,
    target_option,
)
from modelgen.errors import ModelgenError


class _RichStages:
    """Progress per stage on stderr: on a terminal a live spinner and elapsed time (a bar where the
    stage counts); in a log (output not a terminal) one line when a stage starts and one when it
    ends, with its time, each written at once."""

    def __init__(self):
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

        self.console = Console(stderr=True)
        self.live = self.console.is_terminal
        self.progress = (
            Progress(
                SpinnerColumn(finished_text="[green]done"),
                TextColumn("{task.description}"),
                BarColumn(bar_width=24),
                MofNCompleteColumn(),
                TimeElapsedColumn(),
                console=self.console,
            )
            if self.live
            else None
        )
        self._task = None
        self._counted = (0, None)

    def __enter__(self):
        if self.progress is not None:
            self.progress.start()
        return self

    def __exit__(self, *exc):
        if self.progress is not None:
            self.progress.stop()

    def _line(self, text: str) -> None:
        click.echo(text, err=True)
        sys.stderr.flush()

    def stage(self, name, total=None):
        import time
        from contextlib import contextmanager

        @contextmanager
        def run():
            if self.progress is None:
                started = time.perf_counter()
                self._counted = (0, total)
                self._line(f"start {name}")
                try:
                    yield
                finally:
                    done, of = self._counted
                    count = f" ({done} of {of})" if of else ""
                    self._line(f"done  {name}{count} in {time.perf_counter() - started:.1f} s")
                return
            self._task = self.progress.add_task(name, total=total)
            try:
                yield
            finally:
                t = self.progress.tasks[-1]
                self.progress.update(self._task, total=t.total or 1, completed=t.total or 1)

        return run()

    def advance(self):
        if self.progress is None:
            done, of = self._counted
            self._counted = (done + 1, of)
        elif self._task is not None:  # advance outside a stage: nothing to move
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
@robot_argument
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False),
    default=None,
    help="output folder (default: build/ROBOT); replaced only when everything is written",
)
@gains_option("the robot's own; a description file without one builds the model only")
@click.option("--no-budgets", is_flag=True, help="leave the timing budgets out (no QEMU or valgrind needed)")
@click.option(
    "--no-cache",
    is_flag=True,
    help="run every stage even when an earlier build had the same inputs, code and tools (default: reuse it)",
)
@target_option(
    allow_all=True,
    multiple=True,
    what="to count instructions (and cycles where modelled) on beside the default, repeatable; reported, "
    "gated only by the budget file's [targets.NAME] tables",
)
def build(
    robot: str, out_dir: str | None, gains: str | None, no_budgets: bool, no_cache: bool, target: tuple[str, ...]
) -> None:
    extra_targets = target
    from pathlib import Path

    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    from modelgen.pipeline import build as run_build
    from modelgen.pipeline import build_key, check_writable, load_inputs, store_build, stored_build, write_build
    from modelgen.verify.package import unchecked_text, verdict_counts

    inputs = load_inputs(_robot(robot), gains)  # bad data files fail here, before anything is computed
    r = inputs.robot
    out = Path(out_dir) if out_dir else Path("build") / r.name
    import time

    started = time.perf_counter()
    from modelgen.description import DEFAULT_TARGET, targets

    names = [*(targets() if "all" in extra_targets else ()), *(t for t in extra_targets if t != "all")]
    chosen = tuple(n for n in dict.fromkeys(names) if n != DEFAULT_TARGET)
    if chosen and no_budgets:
        raise ModelgenError("--target: the counts on other targets are budgets; not with --no-budgets")
    key = build_key(inputs, out, budgets=not no_budgets, targets=chosen)
    res = None if no_cache else stored_build(key, out)
    reused = res is not None
    if res is not None:
        from modelgen.analysis.records import STUDIES_FOLDER

        check_writable(out, (STUDIES_FOLDER,))
        click.echo(
            "reusing the build of identical inputs (description, data files, study records, output folder, "
            "modelgen's code, Python packages and tools: all equal; --no-cache runs every stage)"
        )
    else:
        with _RichStages() as stages:
            res = run_build(inputs, out, stages, budgets=not no_budgets, targets=chosen)
        store_build(key, res)
    write_build(res)
    con = Console(width=120)
    table = Table(title=f"modelgen build {r.name}: checks", show_lines=False)
    table.add_column("check")
    table.add_column("result")
    table.add_column("detail")
    for c in res.checks:
        colour = {"pass": "[green]", "FAIL": "[red]"}.get(c.verdict, "")
        table.add_row(escape(c.name), colour + c.verdict, escape(c.detail))  # details hold [brackets], not markup
    con.print(table)
    for k, v in res.headline.items():
        con.print(f"  {k}: {v}")
    budgets_json = "budgets.json, " if "budgets.json" in res.files else ""
    con.print(
        f"wrote {out}/: c/ ({sum(1 for k in res.files if k.startswith('c/'))} files), "
        f"report/report.html, report/report.md, {budgets_json}accuracy.json, "
        f"simulations/ ({sum(1 for k in res.files if k.startswith('simulations/'))} runs), summary.json "
        + (
            f"in {time.perf_counter() - started:.1f} s, reused (computed in {res.timings['total']:.0f} s)"
            if reused
            else f"in {res.timings['total']:.0f} s"
        )
    )
    if not res.passed:
        con.print("[red]build FAILED: a check did not pass (see above)")
        sys.exit(1)
    counts = verdict_counts(res.checks)
    con.print(
        f"[green]build passed: {counts['pass']} of {len(res.checks)} checks passed, none failed"
        + unchecked_text(counts)
    )


@main.command()
@robot_argument
@click.option("--json", "as_json", is_flag=True, help="print the report as JSON")
def accuracy(robot: str, as_json: bool) -> None:
    """Torque error of each simplified model against the full model: per test trajectory and over a
    workspace sample, split into inertia, Coriolis and gravity terms, and the eq. 96 sparsity-pattern
    and averaging-sample study (modelling notes, decision 10)."""
    from modelgen.pipeline import accuracy_stage, load_inputs

    acc = accuracy_stage(load_inputs(_robot(robot)).study())
    click.echo(json.dumps(acc.to_dict(), indent=2) if as_json else acc.table())


@main.command()
@robot_argument
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False),
    default=None,
    help="output folder (default: build/ROBOT/report)",
)
@gains_option()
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
@robot_argument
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
    help="also write a budget data file tightened to these measurements (+3 % M4, +20 % host)",
)
@target_option(allow_all=True, what="measured")
@click.option(
    "--cycles/--no-cycles",
    "with_cycles",
    default=True,
    show_default=True,
    help="on a target other than the default: also estimate cycles where it has a cycle model (a traced "
    "soft-float run takes minutes; the counts are kept, so a second run is quick)",
)
def budget(
    robot: str,
    package_dir: str | None,
    budgets_file: str | None,
    out_file: str | None,
    write_budgets: str | None,
    target: str,
    with_cycles: bool,
) -> None:
    """Measure ROBOT's generated C against its timing budgets and print the table.

    Per function and controller step: arithmetic operations and transcendental calls (static),
    Cortex-M4F instructions per call of the float32 build under qemu-system-arm (worst case and
    mean over a sweep of inputs, with microseconds at the stated clock and the share of the
    sample period), host instructions per call under callgrind, and ns per call from the bench
    main (reported only). Exits 1 when a budget is exceeded or a measure could not be made.

    Another --target (or all) counts the instructions of every build the target makes on its QEMU
    machine (cycles where it has a cycle model), written to build/ROBOT/budgets-TARGET.json: reported,
    not gated; the default target's table is the gated one."""
    import tempfile
    from pathlib import Path

    from modelgen import api
    from modelgen.description import DEFAULT_TARGET, targets
    from modelgen.fileio import write_file_atomically
    from modelgen.pipeline import load_inputs
    from modelgen.verify.budgets import measure
    from modelgen.verify.target_budgets import measure_targets

    names = list(targets()) if target == "all" else [target]
    others = [n for n in names if n != DEFAULT_TARGET]
    if write_budgets and DEFAULT_TARGET not in names:
        raise ModelgenError(
            f"--write-budgets: a budget file's tables are the default target's ({DEFAULT_TARGET}); measure it too "
            "(--target all) to write one with [targets.NAME] tables"
        )
    if out_file and len(names) > 1:
        raise ModelgenError("--out: one file per target; with --target all the tables go to build/ROBOT/")
    inputs = load_inputs(_robot(robot), budgets_path=budgets_file)
    r, budgets = inputs.robot, inputs.budgets
    say = lambda msg: click.echo(f"  {msg}", err=True)  # noqa: E731
    with tempfile.TemporaryDirectory(prefix="modelgen-") as tmp:
        if package_dir:
            package = Path(package_dir)
        else:
            package = api.write_package(api.generate(api.derive(r), inputs.gains), Path(tmp) / r.name)
        report = measure(r, package, budgets, progress=say) if DEFAULT_TARGET in names else None
        extra = measure_targets(r, package, others, budgets, progress=say, with_cycles=with_cycles)
    failed = False
    if report is not None:
        click.echo(report.table())
        out = Path(out_file) if out_file else Path("build") / r.name / "budgets.json"
        write_file_atomically(report.to_json(), out)
        click.echo(f"wrote {out}")
        failed = not report.passed
    for tr in extra:
        click.echo("")
        click.echo(tr.table())
        out = Path(out_file) if out_file else Path("build") / r.name / f"budgets-{tr.target}.json"
        write_file_atomically(tr.to_json(), out)
        click.echo(f"wrote {out}")
        failed = failed or not tr.passed
    if write_budgets and report is not None:
        from modelgen.verify.budgets import tightened_budgets

        write_file_atomically(tightened_budgets(report, note=budgets.note, others=extra), Path(write_budgets))
        click.echo(f"wrote {write_budgets}")
    if failed:
        sys.exit(1)


@main.command()
@robot_argument
@click.option(
    "--bandwidth",
    type=float,
    default=20.0,
    show_default=True,
    help="closed-loop bandwidth w of every tuning rule, rad/s",
)
@click.option("--sample-period", type=float, default=1e-3, show_default=True, help="the controllers' sample period, s")
@click.option(
    "--trajectory",
    "trajectories",
    multiple=True,
    type=click.Path(dir_okay=False, exists=True),
    help="a CSV trajectory the study runs beside joint_sweep (repeatable)",
)
@click.option("--no-budgets", is_flag=True, help="write no budget file (it measures the generated code under QEMU)")
@click.option(
    "--force",
    is_flag=True,
    help="replace the files an earlier `modelgen init` wrote and nobody changed since (never others)",
)
def init(
    robot: str, bandwidth: float, sample_period: float, trajectories: tuple[str, ...], no_budgets: bool, force: bool
) -> None:
    """Write the starter data files beside ROBOT's description: controller gains for every law it can
    build (each by its tuning rule at one bandwidth on this robot's own inertias), a study on
    joint_sweep, an ideal and a realistic plant, and a budget file from its measured code. A file
    that exists is kept; each written file says how its numbers were chosen."""
    import os

    from modelgen.starter import StarterOptions
    from modelgen.starter import init as run_init

    r = _robot(robot)
    base = os.path.dirname(os.path.abspath(robot))
    rel = tuple(os.path.relpath(os.path.abspath(t), base) for t in trajectories)
    options = StarterOptions(bandwidth, sample_period, rel, not no_budgets, force)
    result = run_init(r, options, progress=lambda s: click.echo(f"init: {s}", err=True))
    for path in result.written:
        click.echo(f"wrote {path}")
    for path, why in result.kept:
        click.echo(f"kept {path}: {why}")
    for note in result.notes:
        click.echo(f"note: {note}", err=True)


FORMAT_NAMES = (
    "description",
    "controllers",
    "study",
    "plant",
    "budgets",
    "target",
    "overlay",
)  # description.formats, restated for --help


@main.command()
@click.argument("kind", type=click.Choice(FORMAT_NAMES))
def schema(kind: str) -> None:
    """Print the JSON Schema of an input file KIND (the one modelgen validates with; its reference
    page is docs/formats/KIND.md)."""
    import modelgen.control  # noqa: F401  (registers the controller data file's format)
    from modelgen.description.formats import formats, schema_text

    click.echo(schema_text(formats()[kind]), nl=False)
