"""Studies over many runs: tables, tune, calibrate, vibration, uncertainty, montecarlo, pil, sensitivity, fairtune."""

from __future__ import annotations

import json
import math
from typing import TYPE_CHECKING

import click

from modelgen.cli.common import (
    _controller_models,
    _law,
    _record_option,
    _robot,
    batch_options,
    footing_option,
    main,
    robot_argument,
    target_option,
)
from modelgen.errors import ModelgenError
from modelgen.sim.engines import BATCH_ENGINES, Engine

if TYPE_CHECKING:
    from modelgen.analysis.study import Study


@main.command()
@robot_argument
@click.option("--json", "as_json", is_flag=True, help="print the rows as JSON")
@click.option("--plant", "plant_name", default=None, help="plant profile (default: the plant file's study profile)")
@footing_option
def tables(robot: str, as_json: bool, plant_name: str | None, footing: str) -> None:
    """The thesis's tables 2-4 in simulation (PID, Controller 1 and 2, simplified and full model)
    beside its real-robot numbers (the robot's study file names the runs and the measurements)."""
    from modelgen.analysis.study import Study, format_tables

    study = Study(_robot(robot), plant_profile=plant_name, footing="own" if footing == "own" else "shared")
    _ = study.study_plant  # an unknown profile is one line naming the known ones
    rows = study.thesis_tables(progress=lambda t, c, m: click.echo(f"  simulated {t} / {c} ({m or '-'})", err=True))
    click.echo(json.dumps(rows, indent=2) if as_json else format_tables(rows))


@main.command()
@robot_argument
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
@robot_argument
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
    from modelgen.analysis.calibration import footing_changes, log_errors, ordering_text, predict, shared_bandwidth
    from modelgen.analysis.study import Study
    from modelgen.analysis.uncertainty import paired_difference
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
    preds = {footing: predict(study, cal, footing=footing) for footing in ("shared", "own")}
    click.echo(f"fitted {len(plan.parameters)} parameters on {cal.numbers} numbers ({plan.controller} column)")
    for f in cal.fits:
        values = ", ".join(f"{k} = {v:.4g}" for k, v in f.values.items())
        state = (
            ""
            if f.converged is None
            else ("converged" if f.converged else "NOT converged within the budget")
            + f" (best of {len(f.starts)} starts: "
            + ", ".join(f"J {st['J']:.4f}" for st in f.starts)
            + ")"
        )
        click.echo(
            f"  {f.time_scaling:15s} J = {f.cost:.4f} ({len(f.evaluations)} evaluations, {f.method}) {state}: {values}"
            + (f"; at a bound of its range: {', '.join(f.at_bound)}" if f.at_bound else "")
        )
    click.echo(f"chosen: {cal.best.time_scaling} ({cal.choice})")
    for footing, pred in preds.items():
        ws = ", ".join(f"{c} {w:.2f}" for c, w in pred.bandwidths.items() if w is not None)
        click.echo(f"prediction, {footing} footing (bandwidth rad/s: {ws})")
        for name, entries in pred.entries.items():
            click.echo(f"{name}: simulated / measured")
            for e in entries:
                click.echo(f"  {e.label:28s} {e.simulated:10.1f} / {e.measured:8.0f} = {e.ratio:5.2f}")
        kept = sum(o.kept for o in pred.orderings)
        click.echo(
            f"orderings of the thesis's numbers the {footing}-footing prediction keeps: {kept} of "
            f"{len(pred.orderings)} ({ordering_text(pred.orderings)})"
        )
    best_r = log_errors(cal.best.entries)
    for f in cal.fits:
        if f is cal.best:
            continue
        d, se = paired_difference(log_errors(f.entries), best_r)
        click.echo(
            f"time scaling {f.time_scaling} against {cal.best.time_scaling}: J differs by {d:+.4f} +- {se:.4f} "
            f"(paired over the entries): " + ("decided by the data" if d > 2 * se else "NOT decided by the data")
        )
    changed = footing_changes(preds["shared"], preds["own"])
    click.echo(
        f"orderings that change with the footing: {len(changed)} of {len(preds['shared'].orderings)}"
        + (": " + "; ".join(changed) if changed else "")
    )
    table = {"profiles": {"calibrated": profile_table(cal.profile)}}
    click.echo("\n# plant file:\n" + tomli_w.dumps(table))
    if plan.controller in {p for p in ("pid",)} and any(p.kind == "pid_bandwidth" for p in plan.parameters):
        click.echo(
            "# study file:\n"
            + tomli_w.dumps(
                {
                    "experiment": {
                        "bandwidth": shared_bandwidth(cal),
                        "gains": {plan.controller: cal.gains.table(plan.controller)},
                    }
                }
            )
        )
    if json_out:
        from pathlib import Path

        from modelgen.fileio import write_file_atomically

        data = {
            "calibration": cal.to_dict(),
            "prediction": {f: pr.to_dict() for f, pr in preds.items()},
            "changed_with_footing": changed,
            "profile": profile_table(cal.profile),
        }
        write_file_atomically(json.dumps(data, indent=2) + "\n", Path(json_out))
        click.echo(f"wrote {json_out}")


@main.command()
@robot_argument
@click.option("--budget", type=int, default=None, help="evaluations of the fitted column (default: the plant file's)")
@_record_option("vibration")
def vibration(robot: str, budget: int | None, out_file: str | None) -> None:
    """A structural mode per drive on ROBOT's study plant (its plant file's [vibration]): each drive's
    torsional mode frequency and damping ratio fitted on the calibrated controller's measured column
    alone, then one drive's mode frequency swept, the calibration's fitted and predicted laws run at
    each step. Prints the fit, whether the data ask for the modes, and per frequency the fitted
    column's J and the last predicted law's |E|max over the first's on the swept motor beside the
    measured ratio."""
    import dataclasses

    from modelgen.analysis.records import record, write_record
    from modelgen.analysis.study import Study
    from modelgen.analysis.vibration import fit_modes, measured_ratio, mode_sweep, vibration_body

    study = Study(_robot(robot))
    plan = study.plant_file.vibration
    if plan is None:
        raise ModelgenError(f"{study.plant_file.source}: no [vibration] table to run")
    if budget is not None:
        if not 2 <= budget <= 10_000:
            raise ModelgenError(f"--budget: must be in [2, 10000] (got {budget})")
        plan = dataclasses.replace(plan, budget=budget)
    calibration = study.plant_file.calibration
    assert calibration is not None  # fit_modes says so first
    fitted = fit_modes(
        study, plan, progress=lambda sc, k, J: click.echo(f"  modes: evaluation {k}, J = {J:.4f}", err=True)
    )
    laws = (calibration.controller, *calibration.predict)
    ratio_of = (calibration.predict[0], calibration.predict[-1]) if len(calibration.predict) >= 2 else None
    if ratio_of is None:
        raise ModelgenError(f"{study.plant_file.source}: [calibration] predict names fewer than two laws to compare")
    points = mode_sweep(study, plan, fitted, laws, ratio_of)
    measured = measured_ratio(study, plan.sweep_motor, ratio_of)
    body = vibration_body(study, plan, fitted, points, ratio_of, measured)
    for line in body["summary"]:
        click.echo(line)
    click.echo(f"wrote {write_record(record('vibration', study, study.study_plant.name, body), out_file)}")


@main.command()
@robot_argument
@click.option("--profile", "profile_name", default="calibrated", show_default=True, help="the calibrated plant profile")
@footing_option
@click.option(
    "--method",
    type=click.Choice(["profile", "linearised"]),
    default="profile",
    show_default=True,
    help="profile: each parameter held on a grid and the others refitted, the likelihood-ratio threshold "
    "(refits: minutes to an hour); linearised: central differences at the fit and the delta method (a few "
    "minutes; too narrow where the misfit is not quadratic)",
)
@click.option(
    "--step",
    type=click.FloatRange(min=1e-4, max=0.5),
    default=None,
    help="in the search's unit box: the profile's grid spacing (default 0.1) or the linearisation's "
    "finite-difference step (default 0.02)",
)
@_record_option("uncertainty")
def uncertainty(
    robot: str, profile_name: str, footing: str, method: str, step: float | None, out_file: str | None
) -> None:
    """How well ROBOT's calibration determines its parameters, and the predictions' intervals: each
    parameter's 95 % interval at the calibrated profile and whether the fitted column determines it,
    then every predicted entry's interval and which of the thesis's orderings the intervals decide.
    With --method profile (the default) each parameter is held at points of its range and the others
    refitted; with --method linearised the column's log errors are linearised at the fit."""
    from modelgen.analysis.calibration import calibration_uncertainty
    from modelgen.analysis.records import record, write_record
    from modelgen.analysis.study import Study

    study = Study(_robot(robot), footing="own" if footing == "own" else "shared")
    plan = study.plant_file.calibration
    if plan is None:
        raise ModelgenError(f"{study.plant_file.source}: no [calibration] table")
    if not study.study_plan.has_measurements:
        raise ModelgenError(f"{study.study_plan.source}: no measurements of the real robot")
    profile = study.plant_file.profile(profile_name)
    gains = study.experiment_gains(profile, "own")
    scaling = study.experiment_scaling(profile) or study.study_plan.trajectory.time_scaling
    res = calibration_uncertainty(
        study, plan, profile, gains, scaling, "own" if footing == "own" else "shared", step,
        method="profile" if method == "profile" else "linearised",
        progress=lambda line: click.echo(f"  profile: {line}", err=True),
    )  # fmt: skip
    fit = res.fit
    if method == "profile":
        click.echo(
            f"plant {profile.name}, time scaling {scaling}: {fit.numbers} numbers, profile intervals on a grid of "
            f"{fit.step:g} of each range; RSS at the fit {fit.rss_fit:.4g}, lowest seen {fit.rss_min:.4g} "
            f"({100 * (1 - fit.rss_min / fit.rss_fit):.2g} % below)"
            + (": the profiles found a better fit than the calibration's" if fit.better_fit_found else "")
            + f", threshold {fit.threshold:.4g}; residual sd {fit.residual_sd:.3f} (log)"
        )
    else:
        click.echo(
            f"plant {profile.name}, time scaling {scaling}: {fit.numbers} numbers, residual sd {fit.residual_sd:.3f} "
            f"(log), gradient |A^T r| / N = {fit.gradient_norm:.2e} in the unit box, singular values "
            + ", ".join(f"{x:.3g}" for x in fit.singular_values)
        )
    for p in fit.parameters:
        click.echo(
            f"  {p.label:24s} {p.value:10.4g}  95 % [{p.low:.4g}, {p.high:.4g}]  "
            + ("determined" if p.determined else "NOT determined by the fitted column")
        )
    click.echo(f"predictions ({res.footing} footing), 95 % intervals:")
    for q in res.predictions:
        click.echo(f"  {q.label:40s} {q.value:10.1f}  [{q.low:.1f}, {q.high:.1f}]")
    decided = [o for o in res.orderings if o["decided"]]
    click.echo(
        f"orderings: {sum(o['kept'] for o in res.orderings)} of {len(res.orderings)} kept; the intervals decide "
        f"{len(decided)}, of which {sum(o['kept'] for o in decided)} kept"
    )
    click.echo(f"{res.evaluations} column evaluations")
    click.echo(f"wrote {write_record(record('uncertainty', study, profile.name, res.to_dict()), out_file)}")


@main.command()
@robot_argument
@click.option("--runs", type=int, default=100, show_default=True, help="plants drawn per controller")
@click.option(
    "--controller",
    "names",
    multiple=True,
    help="NAME or NAME:MODEL, repeatable (default: the study file's comparison laws, each with its simplified "
    "model where it has one)",
)
@click.option("--seed", type=int, default=0, show_default=True)
@batch_options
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
    controllers = _controller_models(study, names or board_laws(study))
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
            f"{row['test']:14s} {row['controller']:12s} {row['model']:10s} "
            + ("" if row["bandwidth_rad_s"] is None else f"w {row['bandwidth_rad_s']:.1f} rad/s ")
            + "|E|max median "
            + "/".join(f"{x:.0f}" for x in med)
            + " p95 "
            + "/".join(f"{x:.0f}" for x in p95)
            + f"  runs at the limit {row['at_torque_limit_pct']:.0f} %"
            + f" (median {row['saturated_samples_pct_median']:.1f} % of samples)"
            + f"  beyond bound {row['beyond_error_bound_pct']:.0f} %"
        )
    click.echo(f"wrote {write_record(record('montecarlo', study, study.study_plant.name, summary), out_file)}")


def board_laws(study: Study) -> tuple[str, ...]:
    """montecarlo's default laws, from the robot's data: its study file's comparison laws, each once,
    with its simplified model where it has one (the model a controller board affords). The
    SPRINTA's: pid, controller1:simplified, controller2:simplified."""
    from modelgen.control import spec

    names: list[str] = []
    for r in study.study_plan.runs:
        name = f"{r.controller}:simplified" if spec(r.controller).feedforward else r.controller
        if name not in names:
            names.append(name)
    if not names:
        raise ModelgenError(f"{study.study_plan.source}: no comparison runs to take the laws from: give --controller")
    return tuple(names)


@main.command()
@robot_argument
@click.option(
    "--controller",
    "names",
    multiple=True,
    help="NAME[:MODEL], repeatable (default: the study file's comparison laws, each with its simplified model "
    "where it has one, as montecarlo's)",
)
@click.option("--test", "tests", multiple=True, help="a test of the study file, repeatable (default: all)")
@_record_option("pil")
@target_option(what="the steps run on")
def pil(robot: str, names: tuple[str, ...], tests: tuple[str, ...], out_file: str | None, target: str) -> None:
    """Processor in the loop on every test: each controller's float32 step on a firmware target under
    QEMU against the study plant, and the instructions of each sample's step along the real motion."""
    from modelgen.analysis.pil import pil_study
    from modelgen.analysis.records import record, write_record
    from modelgen.analysis.study import Study

    study = Study(_robot(robot))
    controllers = _controller_models(study, names or board_laws(study))
    for t in tests:
        if t not in study.study_plan.tests:
            raise ModelgenError(f"--test {t}: not a test of the study file ({', '.join(study.study_plan.tests)})")
    body = pil_study(study, controllers, tuple(tests) or None, target=target)
    for r in body["rows"]:
        click.echo(
            f"{r['test']:14s} {r['controller']:12s} {r['model']:10s} {target} step instructions max {r['max']}, "
            f"mean {r['mean']}, min {r['min']} over {r['samples']} samples"
        )
    click.echo(f"wrote {write_record(record('pil', study, study.study_plant.name, body), out_file)}")


@main.command()
@robot_argument
@click.option(
    "--controller",
    default=None,
    help="a zone controller (default: the last zone law of the study file's comparison runs)",
)
@click.option("--factors", default="0.25,0.5,1,2,4", show_default=True, help="scales of each parameter")
@batch_options
@_record_option("sensitivity")
def sensitivity(
    robot: str,
    controller: str | None,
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
    from modelgen.control import registry

    zone_laws = [name for name, law in registry().items() if law.zones]
    if controller is not None and not _law(controller).zones:
        raise ModelgenError(f"--controller {controller}: not a zone controller ({', '.join(zone_laws)})")
    try:
        scales = tuple(float(x) for x in factors.split(","))
    except ValueError:
        raise ModelgenError(f"--factors: must be numbers separated by commas (got {factors!r})") from None
    if not scales or not all(math.isfinite(x) and 0.01 <= x <= 100 for x in scales):
        raise ModelgenError(f"--factors: each must be in [0.01, 100] (got {factors!r})")
    study = Study(_robot(robot))
    if controller is None:
        compared = [r.controller for r in study.study_plan.runs if r.controller in zone_laws]
        if not compared:
            raise ModelgenError(
                f"{study.study_plan.source}: no zone law among the comparison runs: give --controller "
                f"({', '.join(zone_laws)})"
            )
        controller = compared[-1]
    with batch_session(workers, scheduler, store_dir) as (store, client):
        rows = run_sensitivity(study, controller, scales, store, client)
    tests = study.study_plan.tests
    click.echo(f"{controller}: summed integral |E| (counts s) per test; largest |E|max (counts)")
    click.echo(f"{'parameter':12s} {'factor':>7s} " + " ".join(f"{t:>26s}" for t in tests))
    for r in rows:
        if "skipped" in r:
            click.echo(f"{r['parameter']:12s} {r['factor']:>7g} not run: {r['skipped']}")
            continue
        cells = " ".join(f"{r['tests'][t]['integral_sum']:>12.0f} {r['tests'][t]['max']:>13.0f}" for t in tests)
        click.echo(f"{r['parameter']:12s} {r['factor']:>7g} {cells}")
    body = {"controller": controller, "factors": list(scales), "rows": rows}
    click.echo(f"wrote {write_record(record('sensitivity', study, study.study_plant.name, body), out_file)}")


@main.command()
@robot_argument
@click.option("--plant", "plant_name", default=None, help="plant profile (default: the plant file's study profile)")
@click.option(
    "--controller",
    "names",
    multiple=True,
    help="NAME or NAME:MODEL to tune (default: every law of the data file with each of its models)",
)
@click.option(
    "--chatter-limit",
    type=click.FloatRange(min=0.1, max=1e4),
    default=50.0,
    show_default=True,
    help="torque total variation per second a candidate may reach, in torque limits per second (ours; the "
    "rankings are also printed under half, twice and without it)",
)
@batch_options
@_record_option("fairtune")
def fairtune(
    robot: str,
    plant_name: str | None,
    names: tuple[str, ...],
    chatter_limit: float,
    workers: int | None,
    scheduler: str | None,
    store_dir: str | None,
    out_file: str | None,
) -> None:
    """Every law with each feedforward model, tuned the same way on the study plant with 12 candidates
    each: its rule's gains at 8 bandwidths up to the data file's w, then 4 scales of its second axis
    (fixed bounds, adaptation rate, or the zone sizes Gamma, Delta and Psi) at the best one, or 4
    bandwidths around it for a law without one; the best feasible by summed integral |E| (two Dask
    batches). Then the ranking under the chattering limit x0.5, x1, x2 and without it, from the same
    candidates, and every candidate the limit excluded with its score."""

    from modelgen.analysis.batch import batch_session
    from modelgen.analysis.records import record, write_record
    from modelgen.analysis.study import Study
    from modelgen.analysis.tuning import CHATTER_BASIS, LIMIT_FACTORS, excluded_by_limit, fair_tuning, ranking_under
    from modelgen.control import registry

    study = Study(_robot(robot), plant_profile=plant_name)
    plant = study.study_plant
    gains = study.default_gains
    laws = (
        _controller_models(study, names)
        if names
        else [(n, m or "simplified") for n, law in registry().items() if n in gains for m in law.models]
    )
    with batch_session(workers, scheduler, store_dir) as (store, client):
        rows = fair_tuning(study, laws, plant, store, client, chatter_limit=chatter_limit)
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
    click.echo(f"chattering limit {chatter_limit:g} torque limits per second: {CHATTER_BASIS}")
    rankings = []
    for factor in LIMIT_FACTORS:
        limit = None if factor is None else factor * chatter_limit
        ranked = ranking_under(rows, limit)
        rankings.append({"factor": factor, "limit": limit, "ranking": ranked})
        click.echo(
            f"ranking, {'no chattering limit' if limit is None else f'limit x{factor:g} ({limit:g})'}: "
            + ", ".join(
                f"{x['controller']}:{x['model']} "
                + (f"{x['candidate']['J']:.0f}" if x["candidate"] else "none feasible")
                for x in ranked
            )
        )
    excluded = excluded_by_limit(rows, chatter_limit)
    click.echo(f"candidates the limit excluded ({len(excluded)}; J counts s, chattering in torque limits/s):")
    for c in sorted(excluded, key=lambda c: c["J"]):
        click.echo(
            f"  {c['controller']}:{c['model']} w = {c['omega']:.2f} x{c['factor']:g}: J = {c['J']:.0f}, "
            f"chattering {c['chatter_ratio']:.1f}"
        )
    body = {
        "tests": list(tests),
        "rows": rows,
        "chatter_limit": chatter_limit,
        "chatter_basis": CHATTER_BASIS,
        "rankings": rankings,
        "excluded_by_limit": excluded,
    }
    click.echo(f"wrote {write_record(record('fairtune', study, plant.name, body), out_file)}")
