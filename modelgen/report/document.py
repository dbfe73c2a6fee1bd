"""The model-accuracy and controller report: one structure of sections, rendered twice.

The report states no number of its own: every value comes from the objects the other commands
print — :class:`~modelgen.accuracy.AccuracyReport` (``modelgen accuracy``), the study's memoised
simulation metrics (``modelgen simulate`` / ``modelgen tables``) and the
:class:`~modelgen.budgets.BudgetReport` (``modelgen budget``). ``report.json`` holds those objects
as they were; ``report.md`` (PNG figures beside it) and ``report.html`` (figures embedded) are
rendered from one list of sections by the templates in ``templates/report``.
"""

from __future__ import annotations

import base64
import datetime as _dt
import json
import math
import platform
import re
import subprocess
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import jinja2
import numpy as np

from modelgen import __version__
from modelgen.analysis.accuracy import WORKSPACE, AccuracyReport
from modelgen.analysis.study import ComparisonRow, Study
from modelgen.control import registry, run_label
from modelgen.description import Feedforward, Robot
from modelgen.description.citations import cited
from modelgen.templates import environment
from modelgen.verify.budgets import BudgetReport
from modelgen.verify.package import Check, unchecked_text, verdict_counts
from modelgen.verify.target_budgets import TargetReport


@dataclass
class Table:
    header: list[str]
    rows: list[list[str]]
    caption: str = ""
    text: bool = False  # cells of words, aligned left (numbers align right)


@dataclass
class Figure:
    name: str  # file name under figures/
    caption: str
    png: bytes = field(repr=False, default=b"")

    @property
    def data_uri(self) -> str:
        return "data:image/png;base64," + base64.b64encode(self.png).decode()


@dataclass
class Interactive:
    """A figure the HTML page draws with Plotly (its JavaScript embedded once, no network), for a
    reader to zoom and read values off; the Markdown page has the PNG of the same data."""

    name: str  # unique in the page
    caption: str
    spec: dict  # Plotly's {"data": [...], "layout": {...}}

    @property
    def element_id(self) -> str:
        # a test's name is the user's (a CSV file name): only id-safe characters reach the page
        return "plot-" + re.sub(r"[^A-Za-z0-9_-]", "_", self.name)

    @property
    def spec_json(self) -> str:
        # inside a <script>: no "</" or "<!--" may close or comment it out (user text is in the names)
        return json.dumps(self.spec, separators=(",", ":")).replace("<", "\\u003c")


@dataclass
class Section:
    title: str
    level: int = 2
    text: list[str] = field(default_factory=list)
    tables: list[Table] = field(default_factory=list)
    figures: list[Figure] = field(default_factory=list)
    interactive: list[Interactive] = field(default_factory=list)


def _v(x) -> str:
    """A metric exactly as the CLI prints it (the rounded value stored in the metrics)."""
    if isinstance(x, (list, tuple)):
        return " / ".join(_v(y) for y in x)
    return str(x)


def _counts(x) -> str:
    return f"{x:.0f}"


def _nm(x) -> str:
    return f"{x:.2f}"


def _per_motor(values, fmt=_counts) -> list[str]:
    return [fmt(v) for v in values]


def provenance(robot: Robot, gains_source: str | None, budgets_source: str | None) -> dict:
    import casadi
    import matplotlib
    import sympy

    try:
        commit = (
            subprocess.run(
                ["git", "rev-parse", "--short", "HEAD"],
                capture_output=True,
                text=True,
                cwd=Path(__file__).resolve().parent,
                timeout=10,
            ).stdout.strip()
            or None
        )
    except (OSError, subprocess.SubprocessError):
        commit = None
    return {
        "robot": robot.name,
        "description": str(robot.source),
        "description_sha256": robot.hash,
        "variants": robot.data.variants.model_dump(),
        "controller_data": gains_source,
        "budgets": budgets_source,
        "generator": f"modelgen {__version__}" + (f" (git {commit})" if commit else ""),
        "dependencies": {
            "casadi": casadi.__version__,  # type: ignore[attr-defined]
            "sympy": sympy.__version__,
            "numpy": np.__version__,
            "matplotlib": matplotlib.__version__,
            "jinja2": jinja2.__version__,
            "python": platform.python_version(),
        },
        "machine": f"{platform.system()} {platform.machine()}",
        "date_utc": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M:%S UTC"),
    }


# ---------------------------------------------------------------------------- sections


def _accuracy_section(robot, acc: AccuracyReport, budgets, specs_ops) -> Section:
    from modelgen.report import plots

    sec = Section("Model accuracy: what the simplified models cost")
    if not acc.models:
        sec.text.append("The description has no [simplified] section: there are no simplified models to assess.")
        return sec
    sec.text.append(
        "Each simplified model (thesis eq. 96 and the rigid-average family) against the full "
        "motor-coordinate model, on the demand of each test and on a random workspace sample. "
        "The error is split exactly into its inertia, Coriolis and gravity terms (eq. 96 has no "
        "gravity; its gravity variants add the exact G(q) or a fitted trig polynomial). Torques are per motor ("
        + ", ".join(robot.motor_names)
        + "), limits "
        + " / ".join(f"{x:g}" for x in robot.torque_limits)
        + " N m."
    )
    for c in acc.cases:
        sec.text.append(f"`{c['name']}`: {c['description']}.")
    for name, m in acc.models.items():
        sec.text.append(f"`{name}`: {m['summary']}; fitted on {m['fitted_on']}.")
    motors = robot.motor_names
    rows = [
        [
            r.model,
            r.case,
            *_per_motor(r.total["rms_Nm"], _nm),
            *_per_motor(r.total["max_Nm"], _nm),
            f"{max(r.total['rms_pct_limit']):.1f}",
            *_per_motor(r.gravity["rms_Nm"], _nm),
        ]
        for r in acc.rows
    ]
    sec.tables.append(
        Table(
            [
                "model",
                "case",
                *[f"RMS {m} ({u.torque})" for m, u in zip(motors, _units(robot))],
                *[f"max {m} ({u.torque})" for m, u in zip(motors, _units(robot))],
                "worst RMS (% of limit)",
                *[f"gravity part RMS {m}" for m in motors],
            ],
            rows,
            "torque error per motor, simplified minus full (the inertia and Coriolis parts are in the figure)",
        )
    )
    # cost of each model: operations and M4 instructions of its generated inverse dynamics
    cost_rows, points = [], []
    tests = [c["name"] for c in acc.cases if c["name"] != WORKSPACE]
    for name in ["full"] + list(acc.models):
        fname = "inverse_dynamics" if name == "full" else f"simplified_{name}_inverse_dynamics"
        row = budgets.find(fname) if budgets is not None else None
        ops = row.arithmetic if row is not None else specs_ops.get(fname)
        m4 = row.m4_max if row is not None else None
        if name == "full":
            err_t, err_w = 0.0, 0.0
        else:
            # no tests (no study file): the tests' error column is NaN and shown as "-"
            err_t = (
                float(np.sqrt(np.mean([plots.pct_norm(acc.row(name, t).total) ** 2 for t in tests])))
                if tests
                else math.nan
            )
            err_w = plots.pct_norm(acc.row(name, WORKSPACE).total)
        points.append((name, ops, m4, err_t, err_w))
    front = _fronts(points)
    for k, (name, ops, m4, err_t, err_w) in enumerate(points):
        row = (
            budgets.find("inverse_dynamics" if name == "full" else f"simplified_{name}_inverse_dynamics")
            if (budgets is not None)
            else None
        )
        cost_rows.append(
            [
                name,
                str(ops),
                "-" if m4 is None else str(m4),
                "-" if row is None or row.m4_us is None else f"{row.m4_us:.2f}",
                f"{err_t:.2f}" if tests else "-",
                f"{err_w:.2f}",
                "yes" if tests and k in front[0] else "",
                "yes" if k in front[1] else "",
            ]
        )
    sec.tables.append(
        Table(
            [
                "model",
                "arithmetic ops",
                "M4 instructions (worst)",
                "M4 us",
                "error on tests (%)",
                "error on workspace (%)",
                "Pareto (tests)",
                "Pareto (workspace)",
            ],
            cost_rows,
            "cost against accuracy; errors are the RMS over motors of each motor's RMS % of limit; Pareto: no "
            "other model is both cheaper and more accurate",
        )
    )
    sec.figures += [
        Figure(
            "accuracy_rms.png",
            "RMS torque error of each simplified model per motor and case (% of the limit)",
            plots.accuracy_bars(acc, robot.motor_names),
        ),
        Figure("accuracy_terms.png", "Which term contributes what, per model and case", plots.term_contributions(acc)),
        Figure(
            "accuracy_cost.png",
            "Cost (Cortex-M4 instructions of the generated inverse dynamics) against "
            "accuracy: the trade-off in one plot",
            plots.cost_tradeoff(points, front),
        ),
    ]
    if acc.study:
        study_rows = [
            [s.pattern, s.sample] + [_nm(max(s.errors[c["name"]]["rms_Nm"])) for c in acc.cases] for s in acc.study
        ]
        sec.tables.append(
            Table(
                ["sparsity pattern", "fitted on"] + [f"RMS {c['name']} (N m, worst motor)" for c in acc.cases],
                study_rows,
                "eq. 96 refitted for each sparsity pattern and averaging sample (modelling notes, decision 10)",
            )
        )
        sec.figures.append(
            Figure("accuracy_patterns.png", "Sparsity pattern and averaging sample of eq. 96", plots.pattern_study(acc))
        )
    return sec


def _verification_section(checks: list[Check] | None) -> Section | None:
    """The build's checks, each with what it compared, its tolerance and its worst case."""
    if checks is None:
        return None
    header = ["check", "result", "what was compared, the worst case and the limit"]
    return Section(
        "Verification",
        text=[
            "What `modelgen build` checked before writing this report: the generated C against the "
            "CasADi functions it was printed from and against the independent reference, the float32 "
            "build against its derived rounding bound, every controller step, the simulated torques "
            'and the timing budgets. A check with nothing to compare with says "not gated", never pass.'
        ],
        tables=[Table(header, [[c.name, c.verdict, c.detail] for c in checks], text=True)],
    )


def _fronts(points: list[tuple]) -> tuple[list[int], list[int]]:
    """The Pareto fronts (M4 instructions, or operations where not measured, against error) of the
    cost table's points, on the tests and on the workspace."""
    from modelgen.analysis.accuracy import pareto_front

    cost = [float(p[2] if p[2] is not None else p[1]) for p in points]
    return pareto_front(list(zip(cost, [p[3] for p in points]))), pareto_front(list(zip(cost, [p[4] for p in points])))


def _summary_section(robot, acc: AccuracyReport, budgets, specs_ops, study, rows, checks=None) -> Section:
    """One screen of findings, each computed from the same objects as the detailed sections below;
    first the build's checks (``checks``: None when the report is drawn alone, without verifying)."""
    from modelgen.report import plots

    sec = Section("Summary")
    if checks is None:
        sec.text.append(
            "**Checks.** Not run: `modelgen report` draws the report from the model and the simulations "
            "without compiling or verifying the C; `modelgen build` runs the checks and lists them here."
        )
    else:
        counts = verdict_counts(checks)
        failed = [c.name for c in checks if c.verdict == "FAIL"]
        sec.text.append(
            f"**Checks.** {counts['pass']} of {len(checks)} passed, {counts['FAIL']} failed"
            + (f" ({', '.join(failed)})" if failed else "")
            + unchecked_text(counts)
            + "; each comparison, its tolerance and its worst case are under Verification."
        )
    tests = [c["name"] for c in acc.cases if c["name"] != WORKSPACE]
    points = []
    for name in ["full"] + list(acc.models):
        fname = "inverse_dynamics" if name == "full" else f"simplified_{name}_inverse_dynamics"
        row = budgets.find(fname) if budgets is not None else None
        cost = row.m4_max if row is not None and row.m4_max is not None else specs_ops.get(fname, 0)
        err = (
            0.0
            if name == "full" or not tests
            else float(np.sqrt(np.mean([plots.pct_norm(acc.row(name, t).total) ** 2 for t in tests])))
        )
        points.append((name, cost, err))
    if tests:
        front = _fronts([(n, c, c, e, e) for n, c, e in points])[0]
        unit = "Cortex-M4 instructions" if budgets is not None else "operations"
        sec.text.append(
            f"**Models.** Cheapest to most accurate, the Pareto front on the tests ({unit} per inverse-dynamics "
            "call against the RMS torque error in % of the limit): "
            + "; ".join(f"`{points[k][0]}` {points[k][1]} / {points[k][2]:.1f} %" for k in front)
            + ". Every other model costs more for a larger error."
        )
    if rows:
        by_test: dict[str, list[tuple[float, str]]] = {}
        for r in rows:
            by_test.setdefault(r["test"], []).append(
                (float(np.sum(r["metrics"]["abs_error_integral_counts_s"])), _label(r))
            )
        table = []
        has_measured = any(r["thesis"] for r in rows)
        for test, scores in by_test.items():
            ranked = sorted(scores)
            thesis = sorted(
                (
                    (float(np.sum(r["thesis"]["integral"])), r["controller"])
                    for r in rows
                    if r["test"] == test and r["thesis"] and Feedforward.parse(r["model"]) is not Feedforward.FULL
                ),
            )
            table.append(
                [test, ranked[0][1], " < ".join(lab for _, lab in ranked)]
                + ([" < ".join(c for _, c in thesis) if thesis else "-"] if has_measured else [])
            )
        sec.tables.append(
            Table(
                ["test", "smallest error in simulation", "simulation, by summed int |E| dt"]
                # the measured robot's column only where the study file has its numbers
                + (["the thesis's robot (its tables)"] if has_measured else []),
                table,
                "which controller wins where: ranked by the integral of |E| summed over the motors",
            )
        )
        measured = [r for r in rows if r["thesis"]]
        if measured:
            ratios = [
                s_ / t_
                for r in measured
                for s_, t_ in zip(r["metrics"]["abs_error_max_counts"], r["thesis"]["max"])
                if t_ > 0
            ]
            plant = study.study_plant
            described = (
                "the full rigid model without friction, drive flexibility or noise"
                if plant.is_ideal
                else f"the `{plant.name}` plant profile ({plant.note or 'see the plant file'})"
            )
            sec.text.append(
                "**Simulation against the thesis's robot.** The simulated |E|max is "
                f"{np.median(ratios):.2f} times the measured one (median over {len(ratios)} controller, test and "
                f"motor cells; range {min(ratios):.2f} to {max(ratios):.2f}). The plant is {described}, and the "
                "gains and zone values are ours, not the thesis's."
            )
        occ = [r["metrics"]["zone_occupancy"] for r in rows if r["metrics"].get("zone_occupancy")]
        if occ:
            z3 = [row[2] for o in occ for row in o["zone_pct"]]
            inside = [o["inside_psi_pct"] for o in occ]
            sec.text.append(
                f"**Zones.** With the {occ[0]['zone_measure']} measure and the {occ[0]['psi_placement']} placement "
                f"every Controller 1/2 run visits the zones: zone 3 takes {min(z3):.1f} to {max(z3):.1f} % of a "
                f"motor's samples; the end point is inside Psi for {min(inside):.1f} to {max(inside):.1f} % of a run."
            )
    scaling = study.scaling_comparison() if rows else []
    if scaling:
        totals: dict[str, float] = {}
        for r in scaling:
            totals[r["time_scaling"]] = totals.get(r["time_scaling"], 0.0) + float(
                np.sum(r["metrics"]["abs_error_integral_counts_s"])
            )
        sec.text.append(
            f"**Time scaling.** {_label(scaling[0])}'s integral |E| summed over the tests and motors: "
            + "; ".join(f"{k} {v:.0f} counts s" for k, v in totals.items())
            + (
                f" (the comparison runs {used})."
                if (used := (rows[0]["metrics"].get("provenance") or {}).get("time_scaling"))
                else "."
            )
        )
    if budgets is not None:
        sec.text.append("**Budgets.** " + budgets.verdict_text())
    return sec


FOOTING_TEXT = {
    "shared": "every law at one shared bandwidth",
    "own": "each law at its own gains",
}


def _bandwidths(rows) -> dict[str, float | None]:
    """Each run's feedback bandwidth as its provenance records it, per controller label."""
    return {_label(r): r["metrics"].get("provenance", {}).get("bandwidth_rad_s") for r in rows}


def _w(x) -> str:
    return "-" if x is None else f"{x:.2f}"


def prediction_summary(study: Study, rows: list[ComparisonRow]) -> dict[str, Any] | None:
    """The calibration's prediction under both footings: each controller's bandwidth, the orderings of
    the thesis's numbers each keeps (per measure), and the orderings that change with the footing.
    None without measurements on a non-ideal plant."""
    from modelgen.analysis.calibration import entries_from_rows, ordering_counts, orderings

    measured = [r for r in rows if r["thesis"] and Feedforward.parse(r["model"]) is not Feedforward.FULL]
    if study.study_plant.is_ideal or not measured:
        return None
    by_footing = {measured[0].get("footing", "own"): measured}
    other = study.footing_comparison()
    if other:
        by_footing[other[0].get("footing", "own")] = other
    out: dict[str, Any] = {"primary": measured[0].get("footing", "own"), "footings": {}}
    pairs = {}
    for footing, rs in by_footing.items():
        pairs[footing] = orderings(entries_from_rows(rs))
        out["footings"][footing] = {
            "bandwidth_rad_s": _bandwidths(rs),
            "gains": sorted({r["metrics"].get("provenance", {}).get("gains", "") for r in rs}),
            "kept": sum(o.kept for o in pairs[footing]),
            "compared": len(pairs[footing]),
            "ordering_counts": {k: {"kept": a, "compared": n} for k, (a, n) in ordering_counts(pairs[footing]).items()},
        }
    if len(pairs) == 2:
        first, second = (list(pairs.values())[i] for i in (0, 1))
        other_by = {o.label: o for o in second}
        out["changed_with_footing"] = [
            o.label for o in first if o.label in other_by and other_by[o.label].simulated_below != o.simulated_below
        ]
    return out


def _calibration_section(robot, study, rows) -> Section | None:
    """The calibrated plant: the fitted controller's entries and the others' (a prediction) as
    simulated / measured, and which of the thesis's pairwise orderings the simulation keeps, under
    the primary comparison's footing and the other one."""
    from modelgen.analysis.calibration import ORDERING_METRICS, entries_from_rows, ordering_text, orderings

    plant = study.study_plant
    measured = [r for r in rows if r["thesis"] and Feedforward.parse(r["model"]) is not Feedforward.FULL]
    if plant.is_ideal or not measured:
        return None
    summary = prediction_summary(study, rows)
    assert summary is not None
    calib = study.plant_file.calibration
    fitted = calib.controller if calib else None
    sec = Section("Calibrated plant: the fit and the prediction")
    sec.text.append(
        f"Plant profile `{plant.name}` ({plant.note}) from {study.plant_file.source}; demands "
        f"{study.experiment_scaling(plant) or study.study_plan.trajectory.time_scaling}. "
        + (
            f"The `{fitted}` column was fitted; every other column is a prediction, run without refitting. "
            if fitted
            else ""
        )
        + "Each entry is simulated / measured (1 = the real robot's number). The prediction is shown under "
        "two footings: every law at the calibrated controller's bandwidth by its own tuning rule (the primary "
        "comparison, equal footing), and each law at its own gains (Controllers 1 and 2 at the data file's, "
        "tuned on the rigid plant)."
    )
    motors = robot.motor_names
    sets = {summary["primary"]: measured}
    other = study.footing_comparison()
    if other:
        sets[other[0].get("footing", "own")] = other
    for footing, rs in sets.items():
        entries = entries_from_rows(rs)
        names = list(entries)
        ws = summary["footings"][footing]["bandwidth_rad_s"]
        by = {c: {(e.test, e.metric, e.motor): e for e in es} for c, es in entries.items()}
        table = []
        for test in dict.fromkeys(r["test"] for r in rs):
            keys = [
                (label, (test, metric, i), m)
                for label, metric in (("|E|max", "max"), ("int |E|", "integral"))
                for i, m in enumerate(motors)
            ]
            for label, key, m in keys + [("mm", (test, "cartesian", None), "-")]:
                cells = [f"{by[c][key].ratio:.2f}" if key in by[c] else "-" for c in names]
                table.append([test, label, m, *cells])
        w_of = {r["controller"]: ws.get(_label(r)) for r in rs}
        heads = [c + (" (fitted)" if c == fitted else "") + f", w {_w(w_of.get(c))}" for c in names]
        sec.tables.append(
            Table(
                ["test", "measure", "motor", *heads],
                table,
                f"simulated / measured, per entry: {FOOTING_TEXT[footing]} ({footing} footing"
                + (", the primary comparison" if footing == summary["primary"] else "")
                + "; w in rad/s)",
            )
        )
        pairs = orderings(entries)
        claims = [
            f"{o.test} {ORDERING_METRICS[o.metric]} {motors[o.motor] if o.motor is not None else 'mm'}: the thesis "
            f"has {o.a} {'<' if o.thesis_below else '>'} {o.b}"
            for o in pairs
            if not o.kept
        ]
        sec.text.append(
            f"Orderings, {FOOTING_TEXT[footing]} (each pair of controllers per test, per motor and the Cartesian "
            f"deviation): the simulation keeps {sum(o.kept for o in pairs)} of the thesis's {len(pairs)}: "
            f"{ordering_text(pairs)}." + (" Reversed: " + "; ".join(claims) + "." if claims else "")
        )
    changed = summary.get("changed_with_footing")
    if changed is not None:
        sec.text.append(
            "**Does the ordering depend on the footing?** "
            + (
                f"Yes: {len(changed)} of the {summary['footings'][summary['primary']]['compared']} simulated "
                f"orderings change between the two footings ({'; '.join(changed)})."
                if changed
                else "No: every simulated ordering is the same under both footings."
            )
        )
    return sec


def _units(robot: Robot) -> list:
    return [robot.motor_units(i) for i in range(robot.n)]


def _label(row) -> str:
    return run_label(row["controller"], row["model"])


def _controller_sections(robot, study, rows: list[ComparisonRow]) -> tuple[Section, list[Callable[[], Section]]]:
    """The simulated tables, and the drawing of one section of figures per test."""
    plan = study.study_plan
    sec = Section("Controllers: simulated tables")
    if plan.description:
        sec.text.append(plan.description)
    tests = list(dict.fromkeys(r["test"] for r in rows))
    footing = rows[0].get("footing", "own")
    gains = {(_label(r), r["metrics"].get("provenance", {}).get("gains", "")) for r in rows}
    sec.text.append(
        f"Gains: {FOOTING_TEXT[footing]} ({footing} footing); each run's feedback bandwidth w read back "
        "through its law's tuning rule (2 kp / kd, or lambda) and its gains source:"
    )
    sec.tables.append(
        Table(
            ["run", "w (rad/s)", "gains"],
            [[label, _w(_bandwidths(rows).get(label)), source] for label, source in sorted(gains)],
            "what each compared run's gains are",
        )
    )
    for test in tests:
        sec.tables += _test_tables(robot, study, test, [r for r in rows if r["test"] == test])
    scaling = study.scaling_comparison()
    if scaling:
        _scaling_table(sec, robot, scaling)
    zoned, zones, psi, coords = _zone_drawing(robot, study)
    return sec, [partial(_test_figures, robot, study, rows, test, zoned, zones, psi, coords) for test in tests]


_FORKED_JOB: Callable[[Any], Any] | None = None  # what a forked child of forked_map calls


def _forked_call(item: Any) -> Any:
    assert _FORKED_JOB is not None, "forked_map sets the job before it forks"
    return _FORKED_JOB(item)


def forked_map(fn: Callable[[Any], Any], items: list) -> list:
    """``[fn(x) for x in items]``, the items spread over forked processes (one per core); serial where
    fork is missing or there is one core or one item. The same results: each child runs the same code
    on a copy of this process."""
    import multiprocessing as mp
    import os
    from concurrent.futures import ProcessPoolExecutor

    global _FORKED_JOB
    n = min(os.cpu_count() or 1, len(items))
    if n <= 1 or "fork" not in mp.get_all_start_methods():
        return [fn(x) for x in items]
    _FORKED_JOB = fn
    try:
        with ProcessPoolExecutor(n, mp_context=mp.get_context("fork")) as pool:
            return list(pool.map(_forked_call, items))
    finally:
        _FORKED_JOB = None


def _test_tables(robot, study, test: str, runs: list[ComparisonRow]) -> list[Table]:
    """One test's tables: |E|max and the Cartesian deviation, integral |E|, the end errors and torques,
    and the zone occupancy of the zone laws."""
    motors = robot.motor_names
    out: list[Table] = []
    measured = all(r["thesis"] for r in runs)
    out.append(
        Table(
            ["controller", *[f"sim {m}" for m in motors]]
            + ([f"thesis {m}" for m in motors] if measured else [])
            + ["sim mm"]
            + (["thesis mm"] if measured else []),
            [
                [_label(r), *_per_motor(r["metrics"]["abs_error_max_counts"])]
                + (_per_motor((r["thesis"] or {})["max"]) if measured else [])
                + [f"{r['metrics']['cartesian_deviation_max_mm']:.1f}"]
                + ([_counts((r["thesis"] or {})["cartesian"])] if measured else [])
                for r in runs
            ],
            f"{test}: |E|max (encoder counts) per motor and the largest Cartesian deviation (mm)",
        )
    )
    out.append(
        Table(
            ["controller", *[f"sim {m}" for m in motors]] + ([f"thesis {m}" for m in motors] if measured else []),
            [
                [_label(r), *_per_motor(r["metrics"]["abs_error_integral_counts_s"])]
                + (_per_motor((r["thesis"] or {})["integral"]) if measured else [])
                for r in runs
            ],
            f"{test}: integral of |E| dt (counts s) per motor"
            + (" over the second cycle" if study.trajectory(test).cycle else ""),
        )
    )
    end = runs[0]["metrics"].get("end_of_motion_error_counts") is not None
    out.append(
        Table(
            ["controller"]
            + (["|E| at the end of motion (max over motors)"] if end else [])
            + ["final |E| (max over motors)"]
            + [f"peak torque {m} ({u.torque})" for m, u in zip(motors, _units(robot))]
            + [f"saturated {m} (%)" for m in motors]
            + [f"chattering {m} ({u.torque}/s)" for m, u in zip(motors, _units(robot))],
            [
                [_label(r)]
                + ([_counts(max(r["metrics"]["end_of_motion_error_counts"] or [0.0]))] if end else [])
                + [_counts(max(r["metrics"]["steady_state_error_counts"]))]
                + _per_motor(r["metrics"]["peak_torque_Nm"], _nm)
                + _per_motor(r["metrics"]["torque_saturation_pct"], lambda x: f"{x:.1f}")
                + _per_motor(r["metrics"]["chattering_Nm_per_s"])
                for r in runs
            ],
            f"{test}: "
            + (
                "end-of-motion error, the error after the 1 s hold (largest |E| over its last 0.1 s), "
                if end
                else "final error, "
            )
            + "peak torque, share of samples at the torque limit and torque total variation per second",
        )
    )
    zoned_rows = [r for r in runs if r["metrics"].get("zone_occupancy")]
    if zoned_rows:
        out.append(
            Table(
                [
                    "controller",
                    "motor",
                    "zone 1 (%)",
                    "zone 2 (%)",
                    "zone 3 (%)",
                    "Psi: inside (%)",
                    "transition (%)",
                    "outside (%)",
                ],
                [
                    [_label(r), m, *(f"{x:.1f}" for x in zs)]
                    + [f"{x:.1f}" for x in r["metrics"]["zone_occupancy"]["psi_region_pct"]]
                    for r in zoned_rows
                    for m, zs in zip(motors, r["metrics"]["zone_occupancy"]["zone_pct"])
                ],
                f"{test}: share of controller samples in each zone of eq. 98 and each Psi region "
                f"({zoned_rows[0]['metrics']['zone_occupancy']['zone_measure']} measure, "
                f"{zoned_rows[0]['metrics']['zone_occupancy']['psi_placement']} placement)",
            )
        )
    return out


def _scaling_table(sec: Section, robot, scaling: list[dict]) -> None:
    """How much the time scaling matters: the study file's controller under each scaling."""
    motors = robot.motor_names
    sec.text.append(
        "How much the time scaling matters (modelling notes, section 3): the same controller on every test "
        "under each time scaling of the straight segments; the circle runs at a constant rate under all three."
    )
    sec.tables.append(
        Table(
            ["time scaling", "test"]
            + [f"|E|max {m}" for m in motors]
            + [f"int |E| {m}" for m in motors]
            + [f"saturated {m} (%)" for m in motors],
            [
                [r["time_scaling"], r["test"]]
                + _per_motor(r["metrics"]["abs_error_max_counts"])
                + _per_motor(r["metrics"]["abs_error_integral_counts_s"])
                + _per_motor(r["metrics"]["torque_saturation_pct"], lambda x: f"{x:.1f}")
                for r in scaling
            ],
            f"{_label(scaling[0])} under each time scaling (counts, counts s)",
        )
    )


def _zone_drawing(robot, study):
    """What the phase-plane and Psi figures draw: the last zone law of the data file (Controller 2 for
    the SPRINTA), its Delta/Gamma zones, its Psi circles under both placements and the coordinates."""
    gains = study.default_gains
    zones = None
    psi = None
    coords = None
    # the zones drawn are those of the last zone controller in the data file (Controller 2 for the SPRINTA)
    zoned = [name for name, law in registry().items() if law.zones and name in gains]
    if zoned:
        from modelgen.control.laws import zone_options

        g = gains.table(zoned[-1])
        zones = {k: g[k] for k in ("gamma", "delta", "lam")}
        zopts = zone_options(robot, g, gains.source, zoned[-1])
        coords = zopts.coordinates
        psi = []
        centres: list[tuple[str, tuple[float, float] | None]] = [(zopts.placement, zopts.centre)]
        other = (
            ("literal", zopts.literal_centre)
            if zopts.placement != "literal"
            else ("drive_mid_travel", zopts.mid_travel_centre)
        )
        if other[1] is not None:
            centres.append(other)
        for placement, centre in centres:
            assert centre is not None
            a, b = centre
            psi.append(
                (
                    placement + (" (used)" if placement == zopts.placement else ""),
                    {
                        "radius": g["psi_radius"],
                        "centre_a": a,
                        "centre_b": b,
                        "inner": g.get("psi_inner"),
                        "outer": g.get("psi_outer"),
                    },
                )
            )
    return zoned, zones, psi, coords


def _test_figures(robot, study, rows: list[ComparisonRow], test: str, zoned, zones, psi, coords) -> Section:
    """One test's figures: motor tracking, errors, torques, the phase plane, Psi, zones, the path."""
    from modelgen.report import plots

    plan = study.study_plan
    chain = study.chain
    cpr = robot.counts_per_unit
    # the thesis's figures show the simplified-model controllers; the full-model runs are in the table
    of_test = [r for r in rows if r["test"] == test]
    shown = [r for r in of_test if Feedforward.parse(r["model"]) is not Feedforward.FULL] or of_test
    runs = [(_label(r), study.result(r)) for r in shown]
    tr = study.trajectory(test, study.experiment_scaling(study.study_plant))
    s = Section(f"Test `{test}`", level=3)
    s.text.append(tr.description)
    s.interactive.append(
        Interactive(
            f"{test}_errors",
            "Position errors (encoder counts), interactive: drag to zoom, double-click to reset, click a "
            "legend entry to hide a controller",
            plots.position_errors_spec(test, runs, robot.motor_names, cpr),
        )
    )
    figs = [
        Figure(
            f"{test}_motors.png",
            "Demands and responses in motor coordinates",
            plots.motor_tracking(test, runs, robot.motor_names, [u.position for u in _units(robot)]),
        ),
        Figure(
            f"{test}_errors.png",
            "Position errors (encoder counts)",
            plots.position_errors(test, runs, robot.motor_names, cpr),
        ),
        Figure(
            f"{test}_torques.png",
            "Torque demands",
            plots.torque_demands(test, runs, robot.motor_names, robot.torque_limits, [u.torque for u in _units(robot)]),
        ),
        Figure(
            f"{test}_phase.png",
            "Phase plane of the tracking error" + (f" with {zoned[-1]}'s Delta and Gamma zones" if zones else ""),
            plots.phase_plane(test, runs, robot.motor_names, zones),
        ),
    ]
    if coords is not None:
        figs.append(
            Figure(
                f"{test}_psi.png",
                "The Psi circle in differential motor coordinates, under both placements (the one the "
                "controllers use is marked)",
                plots.psi_circle(test, runs, cpr, psi or [], coords),
            )
        )
    occupancy = [
        (_label(r), r["metrics"]["zone_occupancy"])
        for r in rows
        if r["test"] == test and r["metrics"].get("zone_occupancy")
    ]
    if occupancy:
        figs.append(
            Figure(
                f"{test}_zones.png",
                "Zone occupancy: share of controller samples in each zone per motor, and in each Psi region",
                plots.zone_occupancy(test, occupancy, robot.motor_names),
            )
        )
    if plan.end_point_figures:
        stride = max(1, len(runs[0][1].t) // 1500)
        paths = [(lab, np.array([chain.end_point_from_motors(q) for q in res.q[::stride]]) * 1000) for lab, res in runs]
        figs.append(
            Figure(
                f"{test}_path.png",
                "End point path: top, front and 3D views against the demand",
                plots.end_point_path(test, tr.point * 1000, paths),
            )
        )
    s.figures = figs
    return s


def _fairtune_section(robot, rec, budgets=None) -> Section:
    sec = Section("Fair tuning on the study plant")
    tests = rec["tests"]
    sec.text.append(
        f"From {rec['path']} (`modelgen fairtune`, plant `{rec['plant']}`). Every law and feedforward model "
        "had the same 12 candidates: its tuning rule's gains at 8 bandwidths up to the data file's w (where "
        "the tuning search stopped on the rigid plant), "
        "then 4 scales of its second axis at the best one (fixed bounds k, the adaptation rate, or Gamma, Delta "
        "and the Psi circles together), or 4 bandwidths around it for a law without one. J is the summed "
        "integral |E| dt over the tests and motors; a candidate that reaches 20 000 counts or the chattering "
        "limit is infeasible."
    )
    table = []
    for r in sorted(rec["rows"], key=lambda r: (r["J"] is None, r["J"] or 0.0)):
        head = [r["controller"], r["model"]]
        if r["omega"] is None:
            table.append([*head, "-", "-", "none feasible", f"0/{r['candidates']}", *["-"] * len(tests)])
            continue
        axis = "/".join(r["second_axis"]) or "w refined"
        table.append(
            [
                *head,
                f"{r['omega']:.1f}",
                f"{axis} x{r['factor']:g}",
                f"{r['J']:.0f}",
                f"{r['feasible_candidates']}/{r['candidates']}",
                *[_counts(max(r["tests"][t]["max"])) for t in tests],
            ]
        )
    sec.tables.append(
        Table(
            ["controller", "model", "w (rad/s)", "second axis", "J (counts s)", "feasible"]
            + [f"{t} |E|max" for t in tests],
            table,
            "best feasible candidate per law; |E|max is the largest motor's, counts",
        )
    )
    if not rec.get("rankings"):
        sec.text.append(
            "This record predates the chattering-limit sensitivity: rerun `modelgen fairtune` for the rankings "
            "under other limits (not shown)."
        )
        return sec
    sec.text.append(
        f"**The chattering limit** ({rec['chatter_limit']:g} torque limits per second) is {rec['chatter_basis']}. "
        "The ranking under half, twice and without it, read off the same evaluated candidates (the second "
        "stage is not re-run under another limit):"
    )
    labels = ["no limit" if g["limit"] is None else f"x{g['factor']:g} ({g['limit']:g}/s)" for g in rec["rankings"]]
    depth = max(len(g["ranking"]) for g in rec["rankings"])

    def cell(x) -> str:
        c = x["candidate"]
        return f"{x['controller']}:{x['model']} " + ("none feasible" if c is None else f"{c['J']:.0f}")

    sec.tables.append(
        Table(
            ["rank", *labels],
            [
                [str(i + 1), *[cell(g["ranking"][i]) if i < len(g["ranking"]) else "-" for g in rec["rankings"]]]
                for i in range(depth)
            ],
            "law:model and its best J (counts s) under each chattering limit, best first",
        )
    )
    excluded = sorted(rec["excluded_by_limit"], key=lambda c: c["J"])
    sec.tables.append(
        Table(
            ["law", "model", "w (rad/s)", "factor", "J (counts s)", "chattering (torque limits/s)"],
            [
                [
                    c["controller"],
                    c["model"],
                    f"{c['omega']:.2f}",
                    f"x{c['factor']:g}",
                    f"{c['J']:.0f}",
                    f"{c['chatter_ratio']:.1f}",
                ]  # fmt: skip
                for c in excluded
            ],
            f"every candidate within 20 000 counts that the chattering limit excluded ({len(excluded)})",
        )
    )
    return sec


def _montecarlo_section(robot, rec, budgets=None) -> Section:
    from modelgen.report import plots

    sec = Section("Monte Carlo robustness")
    d = rec["draws"]
    sec.text.append(
        f"From {rec['path']} (`modelgen montecarlo`): {d['runs']} draws (seed {d['seed']}) around plant "
        f"`{rec['plant']}`: masses and inertias x U({1 - d['inertia_spread']:g}, {1 + d['inertia_spread']:g}), "
        f"payload U(0, {d['payload_kg']:g}) kg, friction x U({1 - d['friction_spread']:g}, "
        f"{1 + d['friction_spread']:g}) per motor, COG U(-{1000 * d.get('cog_spread_m', 0.0):g}, "
        f"{1000 * d.get('cog_spread_m', 0.0):g}) mm per axis and body, an encoder-noise seed per draw. "
        f"Runs beyond {d['error_bound_counts']:.0f} counts have left the workspace." + _record_footing(rec)
    )
    table = []
    for r in rec["rows"]:
        table.append(
            [
                r["test"],
                f"{r['controller']} ({r['model']})",
                _w(r.get("bandwidth_rad_s")),
                str(r["runs"]),
                "/".join(_counts(x) for x in r["max_percentiles"]["50"]),
                "/".join(_counts(x) for x in r["max_percentiles"]["95"]),
                "/".join(f"{x:.2f}" for x in r["integral_percentiles"]["50"]),
                f"{r['at_torque_limit_pct']:.0f} %",
                f"{r['saturated_samples_pct_median']:.1f} %",
                f"{r['beyond_error_bound_pct']:.0f} %",
            ]
        )
    sec.tables.append(
        Table(
            ["test", "controller", "feedback bandwidth (rad/s)", "runs", "|E|max median", "|E|max 95th pct"]
            + ["int |E| median"]
            + ["runs at a torque limit", "median share of samples saturated", "beyond the bound"],
            table,
            "per motor, counts and counts s",
        )
    )
    sec.figures.append(
        Figure(
            "montecarlo_boxes.png",
            "|E|max per motor over the draws (box: quartiles; whiskers 1.5 IQR; dashed: the bound)",
            plots.monte_carlo_boxes(rec["rows"], robot.motor_names, d["error_bound_counts"]),
        )
    )
    return sec


def _record_footing(rec: dict, per_row: bool = False) -> str:
    """What a stored study's runs were tuned at, from its record (none stated: an older record);
    ``per_row``: its table states each controller's bandwidth."""
    runs = rec.get("runs")
    if not runs:
        return " The record does not state its runs' footing (written before modelgen recorded it)."
    shared = (
        f" at one shared bandwidth of {_w(runs['shared_bandwidth_rad_s'])} rad/s" if runs["footing"] == "shared" else ""
    )
    engine = f", engine {rec['engine']}" if rec.get("engine") else ""
    return (
        f" Runs: {runs['footing']} footing{shared}, {runs['time_scaling']} time scaling, gains from "
        f"{runs['gains']}{engine}" + ("; each controller's feedback bandwidth is in the table." if per_row else ".")
    )


def _sensitivity_section(robot, rec, budgets=None) -> Section:
    from modelgen.report import plots

    sec = Section(f"Sensitivity of {rec['controller']} to its zone values")
    skipped = [r for r in rec["rows"] if "skipped" in r]
    rows = [r for r in rec["rows"] if "skipped" not in r]
    rec = {**rec, "rows": rows}
    tests = list(rows[0]["tests"]) if rows else []
    sec.text.append(
        f"From {rec['path']} (`modelgen sensitivity`, plant `{rec['plant']}`): each parameter scaled alone by "
        + ", ".join(f"{f:g}" for f in rec["factors"])
        + " (the Psi circles scale with the radius), every test run on the study plant."
        + _record_footing(rec)
    )
    sec.tables.append(
        Table(
            ["parameter", "scale", *[f"{t} int |E| / |E|max" for t in tests]],
            [
                [r["parameter"], f"{r['factor']:g}"]
                + [f"{r['tests'][t]['integral_sum']:.0f} / {_counts(r['tests'][t]['max'])}" for t in tests]
                for r in rec["rows"]
            ],
            "summed integral |E| (counts s) / largest |E|max (counts), per test",
        )
    )
    sec.figures.append(
        Figure("sensitivity.png", "Errors against each parameter's scale", plots.sensitivity_lines(rec["rows"], tests))
    )
    if skipped:
        sec.text.append(
            "Not run (outside the parameter's range): "
            + "; ".join(f"{r['parameter']} x{r['factor']:g} ({r['skipped']})" for r in skipped)
            + "."
        )
    return sec


def _vibration_section(robot, rec, budgets=None) -> Section:
    from modelgen.report import plots

    fit = rec["fit"]
    a, b = rec["ratio_of"]
    m = rec["sweep_motor"]
    sec = Section("A structural mode per drive: fitted, then swept")
    modes = ", ".join(
        f"q{i + 1} {f:.3g} Hz (damping ratio {z:.2g})"
        for i, (f, z) in enumerate(zip(fit["frequencies_hz"], fit["damping_ratios"]))
    )
    sec.text.append(
        f"From {rec['path']} (`modelgen vibration`, plant `{rec['plant']}` with a torsional mode per drive): "
        f"each drive's mode frequency and damping ratio fitted on the calibrated controller's measured column "
        f"alone, {fit['evaluations']} evaluations, "
        + ("converged" if fit["converged"] else "not converged within the budget")
        + f": {modes}. J {fit['cost']:.4f} with the modes against {fit['cost_without_modes']:.4f} without, lower by "
        f"{fit['improvement']:.4f} +- {fit['improvement_se']:.4f}: "
        + (
            "the measured column asks for the modes."
            if fit["decided_by_the_data"]
            else "the measured column does not ask for them (not more than two standard errors)."
        )  # fmt: skip
        + _record_footing(rec)
    )
    tests = list(rec["measured_ratio"])
    sec.tables.append(
        Table(
            ["q" + str(m) + " mode (Hz)", "J of the fitted column", *[f"{t} {b}/{a}" for t in tests]],
            [
                [f"{p['frequency_hz']:g}", f"{p['fitted_cost']:.4f}"] + [f"{p['ratio'][t]:.2f}" for t in tests]
                for p in rec["rows"]
            ]  # fmt: skip
            + [["measured", "-"] + [f"{rec['measured_ratio'][t]:.2f}" for t in tests]],
            f"|E|max of {b} over {a} on q{m} at each mode frequency, the other drives at their fitted modes",
        )
    )
    sec.text.append(rec["verdict"])
    sec.figures.append(Figure("mode_sweep.png", f"{b}/{a} against q{m}'s mode frequency", plots.mode_sweep_lines(rec)))
    return sec


def _uncertainty_section(robot, rec, budgets=None) -> Section:
    fit = rec["fit"]
    controllers = rec["controllers"]
    sec = Section("How far the measured column determines the plant, and the prediction's intervals")
    if rec["method"] == "profile":
        how = (
            f"profile intervals: each parameter held at points {fit['step_unit_box']:g} of its search range apart and "
            f"the others refitted, kept while the misfit stays under the likelihood-ratio threshold (RSS "
            f"{fit['threshold']:.4g}; lowest seen {fit['rss_min']:.4g}, at the calibration's fit {fit['rss_fit']:.4g}"
            + ("; the profiles found a better fit than the calibration's" if fit["better_fit_found"] else "")
            + "); a prediction's interval is its range over the profile points inside"
        )
    else:
        how = (
            "linearised intervals: the log errors' Jacobian at the fit and the delta method (too narrow where the "
            "misfit is not quadratic)"
        )
    sec.text.append(
        f"From {rec['path']} (`modelgen uncertainty`, plant `{rec['plant']}`): 95 % intervals of the calibrated "
        f"parameters from the {fit['numbers']} measured numbers of {controllers[0]}, {how}; residual sd "
        f"{fit['residual_sd']:.3f} (log), {rec['evaluations']} column evaluations." + _record_footing(rec)
    )
    sec.tables.append(
        Table(
            ["parameter", "fitted", "95 % interval", "determined by the column"],
            [
                [
                    p["label"],
                    f"{p['value']:.4g}",
                    f"{p['low']:.4g} to {p['high']:.4g}",
                    "yes" if p["determined"] else "no",
                ]
                for p in fit["parameters"]
            ],
            "A parameter is determined when its interval spans less than half of its search range",
        )
    )
    by_entry: dict[str, dict[str, dict]] = {}
    for row in rec["rows"]:
        c, entry = row["label"].split(" ", 1)
        by_entry.setdefault(entry, {})[c] = row
    sec.tables.append(
        Table(
            ["entry", *controllers],
            [
                [
                    entry,
                    *(
                        f"{r[c]['value']:.4g} ({r[c]['low']:.4g} to {r[c]['high']:.4g})" if c in r else "-"
                        for c in controllers
                    ),
                ]
                for entry, r in by_entry.items()
            ],
            f"Each simulated entry with its 95 % interval, {rec['footing']} footing",
        )
    )
    pairs = rec["orderings"]
    decided = [o for o in pairs if o["decided"]]
    sec.text.append(
        f"Of the {len(pairs)} orderings of two controllers on one entry, {sum(o['kept'] for o in pairs)} are as on "
        f"the robot at the fitted plant; the intervals decide {len(decided)}, of which "
        f"{sum(o['kept'] for o in decided)} are as on the robot"
        + (": the calibration leaves the prediction's orderings open." if not decided else ".")
    )
    return sec


def _pil_section(robot, rec, budgets=None) -> Section:
    from modelgen.report import plots

    sec = Section("Processor in the loop: instructions per step along each test")
    sweep = {} if budgets is None else {r.name: r.m4_max for r in budgets.rows if r.m4_max is not None}
    sec.text.append(
        f"From {rec['path']} (`modelgen pil`, plant `{rec['plant']}`): the float32 step on a Cortex-M4F under "
        "QEMU in closed loop with the plant, each sample's instructions counted on the target. "
        + ("Dashed: the budget sweep's worst case of the same step." if sweep else "The budget sweep was not measured.")
        + _record_footing(rec)
    )
    sec.tables.append(
        Table(
            ["test", "controller", "samples", "min", "mean", "max along the motion", "sweep's worst"],
            [
                [
                    r["test"],
                    f"{r['controller']} ({r['model']})",
                    str(r["samples"]),
                    str(r["min"]),
                    f"{r['mean']:.1f}",
                    str(r["max"]),
                    str(sweep.get(r["c_name"], "-")),
                ]
                for r in rec["rows"]
            ],
            "Cortex-M4F instructions per controller step",
        )
    )
    sec.figures.append(
        Figure("pil_instructions.png", "Instructions of each sample's step", plots.pil_instructions(rec["rows"], sweep))
    )
    return sec


STUDY_SECTIONS = {
    "fairtune": _fairtune_section,
    "montecarlo": _montecarlo_section,
    "sensitivity": _sensitivity_section,
    "vibration": _vibration_section,
    "uncertainty": _uncertainty_section,
    "pil": _pil_section,
}


def _study_sections(robot, records: dict, notes: list[str], budgets=None) -> list[Section]:
    """The stored studies' sections, from records checked when they were read (analysis/records.py:
    a record that lacks or mistypes a field the sections read is a one-line error there)."""
    out = []
    for kind, build in STUDY_SECTIONS.items():
        if kind in records:
            out.append(build(robot, records[kind], budgets))
    if notes or not out:
        sec = Section("Stored studies")
        sec.text += notes or [
            "No stored studies: `modelgen fairtune`, `montecarlo`, `sensitivity`, `vibration`, `uncertainty` and `pil` "
            "write their "
            "records to build/ROBOT/studies, and the report shows them."
        ]
        out.append(sec)
    return out


def _identification_section(robot, rec: dict[str, Any]) -> Section:
    """The overlay's identification (`modelgen identify`) and, when run, its held-out validation."""
    from modelgen.report import plots

    def _g(x: float) -> str:
        return f"{x:.5g}"

    ident = rec["identification"]
    sec = Section("Parameter identification")
    filt = ident["filter"]
    sec.text.append(
        f"This robot is an overlay: its inertial parameters and motor friction are the physically consistent "
        f"estimate of `modelgen identify` from `{Path(ident['log']).name}` ({rec['identification_path']}): "
        f"{ident['samples']} samples after a {filt['cutoff_hz']:g} Hz zero-phase low-pass and decimation; base "
        f"regressor of rank {ident['rank']}, condition number {ident['condition_number']:.4g}; physical estimate "
        f"by {ident['physical'].get('solver', 'an SDP')}. Intervals are OLS's ±3 standard deviations."
    )
    rows = []
    ols, wls, phys = ident["ols"]["parameters"], ident["wls"]["parameters"], ident["physical_base"]
    for b in ident["base_parameters"]:
        name = b["name"]
        o = ols[name]
        rows.append([
            b.get("in_lengths", b["combination"]), _g(b["cad"]), _g(o["value"]),
            f"[{_g(o['value'] - 3 * o['std'])}, {_g(o['value'] + 3 * o['std'])}]",
            f"{_g(wls[name]['value'])} ± {_g(wls[name]['std'])}", _g(phys[name]),
        ])  # fmt: skip
    sec.tables.append(
        Table(["base parameter", "CAD", "OLS", "OLS ±3σ", "WLS ± σ", "physical"], rows, "Base parameters (SI units)")
    )
    val = rec.get("validation")
    if val is None:
        sec.text.append(
            "Not validated: `modelgen validate OVERLAY HELD_OUT.csv` writes the held-out errors shown here."
        )
        return sec
    names = robot.motor_names
    sec.text.append(
        f"The second table: the RMS torque error per motor on the held-out log `{Path(val['log']).name}` "
        f"({rec['validation_path']}), of the description's (CAD) model and of each estimate."
    )
    sec.tables.append(
        Table(
            ["model", *names],
            [
                [
                    k,
                    *(
                        f"{e:.4g} N m ({p:.2f} %)"
                        for e, p in zip(val["rms_torque_error"][k], val["rms_percent_of_limit"][k])
                    ),
                ]
                for k in val["rms_torque_error"]
            ],
            "RMS torque error on the held-out log (% of the torque limit)",
        )
    )
    if val.get("series"):
        sec.figures.append(
            Figure(
                "identification_torques.png",
                "Held-out log: measured torque against the CAD and identified models",
                plots.identified_torques(val["series"], names),
            )  # fmt: skip
        )
    return sec


def _transmission_section(robot, study) -> Section:
    from modelgen.model.transmission import DirectDrive, GimbalDrive, LinearDrive, Transmissions
    from modelgen.report import plots

    model = study.model

    trans = Transmissions(robot)
    sec = Section("Transmission")
    drives = [(it.joint, it.law) for it in trans.items if isinstance(it.law, GimbalDrive)]
    ref = model.reference
    tests = []
    rows = []
    for name in study.study_plan.tests:
        tr = study.trajectory(name)
        tau = ref.inverse_dynamics(tr.q, tr.qd, tr.qdd)
        tests.append((name, tr.t, tau, tr.qd))
        rows.append(
            [
                name,
                _v(np.abs(tau).max(axis=0).round(2).tolist()),
                _v((100 * np.abs(tau).max(axis=0) / robot.torque_limits).round(1).tolist()),
                _v(np.abs(tr.qd).max(axis=0).round(3).tolist()),
            ]
        )
    if drives:
        sec.text.append(
            "Gimbal drives: theta = offset + atan(sign tan(gradient) cos u); the bold part of each "
            "curve is the branch the model uses (modelling notes, decision 8)."
        )
        sec.figures.append(
            Figure(
                "transmission_law.png",
                "Output angle and reduction ratio against the input angle (thesis figure 2)",
                plots.transmission_law(drives),
            )
        )
    else:
        sec.text.append("No gimbal drives.")
    geared = [(it.joint, it.law.reduction) for it in trans.items if isinstance(it.law, LinearDrive)]
    if geared:
        sec.text.append(
            "Constant-ratio gears (motor turns per joint turn): " + ", ".join(f"{j} {r:g}" for j, r in geared) + "."
        )
    direct = [it.joint for it in trans.items if isinstance(it.law, DirectDrive)]
    if direct:
        sec.text.append("Driven directly: " + ", ".join(direct) + ".")
    sec.tables.append(
        Table(
            ["test", "peak |torque| (N m)", "% of limit", "peak |speed| (rad/s)"],
            rows,
            "full-model inverse dynamics along each test's demand, per motor",
        )
    )
    if tests:
        sec.figures.append(
            Figure(
                "motor_demands.png",
                "Torque and speed each test asks of each motor",
                plots.motor_demands(tests, robot.motor_names, robot.torque_limits, robot.velocity_limits),
            )
        )
    return sec


def _budget_section(budgets, problem: str | None) -> Section:
    sec = Section("Timing budgets")
    if budgets is None:
        sec.text.append(f"Not measured: {problem}")
        return sec
    t = budgets.target
    sec.text.append(
        f"Budgets from {budgets.budgets_source}. M4: worst case over {t['sweep_count']} inputs, "
        f"{budgets.method['m4']}. Cycles {budgets.method['cycles']}; beside them (cyc WS) with "
        f"{t['flash_wait_states']} flash wait states charged to every pipeline refill and literal load; "
        f"microseconds are the zero-wait-state cycles at {t['clock_hz'] / 1e6:g} MHz. Host: "
        f"{budgets.method['host']}. ns from the bench main (wall clock, not gated)."
    )
    from modelgen.verify.budgets import Row

    sec.tables.append(Table(list(Row.COLUMNS), [r.cells() for r in budgets.rows]))
    sec.text.append(budgets.verdict_text())
    return sec


def _targets_section(reports: list[TargetReport]) -> Section:
    """One column group per target and build: worst-case instructions, cycles where the target has
    a cycle model, the share of each controller's sample period at the target's stated clock."""
    sec = Section("Other firmware targets")
    sec.text.append(
        "The same functions and controller steps built for each target and counted under QEMU like "
        "the default target's (each call exactly, the 1,000-instruction block as the self-check). "
        "Reported, not gated. % Ts is the step's share of its sample period at the target's clock: from the "
        "cycles where the target has a cycle model, else a lower bound (≥: instructions / issue width, as no "
        "instruction issues faster). Per target:"
    )
    for r in reports:
        checks = ", ".join(f"{p} {c}" for p, c in r.calibration.items())
        sec.text.append(
            f"**{r.target}**: {r.summary}; cycles: {r.cycle_model}; clock {r.clock_hz / 1e6:g} MHz "
            f"({r.clock_source}); self-check {checks}" + (f"; problems: {'; '.join(r.problems)}" if r.problems else "")
        )
    groups = [(r, p) for r in reports for p in dict.fromkeys(row.precision for row in r.rows)]
    columns = ["function / controller step"]
    for r, p in groups:
        label = r.target if p == "float" else f"{r.target} {p}"
        columns += [f"{label} instr", f"{label} cycles", f"{label} % Ts"]
    names = list(dict.fromkeys(row.name for r in reports for row in r.rows))
    rows = []
    for name in names:
        cells = [name]
        for r, p in groups:
            row = r.find(name, p)
            if row is None:
                share = "-"
            elif row.period_share is not None:
                share = f"{100 * row.period_share:.2f}"
            elif row.period_share_at_least is not None:  # instructions / issue width: a lower bound
                share = f"≥ {100 * row.period_share_at_least:.2f}"
            else:
                share = "-"
            cells += [
                "-" if row is None else str(row.instructions_max),
                "-" if row is None or row.cycles is None else str(row.cycles),
                share,
            ]
        rows.append(cells)
    sec.tables.append(Table(columns, rows))
    return sec


def _provenance_section(prov: dict) -> Section:
    sec = Section("Provenance")
    rows = [[k, json.dumps(v) if isinstance(v, dict) else str(v)] for k, v in prov.items()]
    sec.tables.append(Table(["item", "value"], rows))
    return sec


@dataclass
class Report:
    title: str
    sections: list[Section]
    data: dict
    cites_thesis: bool = True  # False: every text without the thesis's citations (another robot's report)

    def files(self) -> dict[str, bytes]:
        # every value escaped in the page (the templates are named *.html.j2, which an extension-based
        # autoescape would miss); in the Markdown, anything that would open an HTML tag is neutralised
        html = environment("report", autoescape=True)
        html.filters["code"] = _code_spans
        md = environment("report")
        md.finalize = _markdown_safe
        md.filters["code"] = _markdown_safe
        interactive = any(s.interactive for s in self.sections)
        ctx = {
            "title": self.title,
            "sections": self.sections,
            "provenance": self.data["provenance"],
            "plotly": interactive,
            "plotly_slot": PLOTLY_SLOT,
        }
        texts = {
            "report.md": md.get_template("report.md.j2").render(ctx),
            "report.html": html.get_template("report.html.j2").render(ctx),
            "report.json": json.dumps(self.data, indent=2, sort_keys=True, default=_json_default) + "\n",
        }
        out = {name: cited(text, self.cites_thesis).encode() for name, text in texts.items()}
        if interactive:  # the library goes in after the citation filter, which must not touch its code
            out["report.html"] = out["report.html"].replace(PLOTLY_SLOT.encode(), _plotly_js().encode(), 1)
        for s in self.sections:
            for f in s.figures:
                out[f"figures/{f.name}"] = f.png
        return out


PLOTLY_SLOT = "/* modelgen: plotly.js */"


def _plotly_js() -> str:
    import plotly.offline

    js: str = plotly.offline.get_plotlyjs()
    assert "</script" not in js.lower()
    return js


def _markdown_safe(value: Any) -> Any:
    """A value for the Markdown page: a ``<`` that could open an HTML tag, comment or declaration
    (followed by a letter, ``/``, ``!`` or ``?``) and every ``&`` become entities, so no text the user
    wrote (a title, a path, a file name) becomes HTML where the Markdown is rendered."""
    import re

    if not isinstance(value, str):
        return value
    return re.sub(r"<(?=[A-Za-z/!?])", "&lt;", value.replace("&", "&amp;"))


def _code_spans(text: str):
    """HTML of a Markdown line: escaped, with `spans` as <code>."""
    import re

    from markupsafe import Markup, escape

    html = re.sub(r"`([^`]+)`", r"<code>\1</code>", str(escape(text)))
    return Markup(re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", html))


def _json_default(x):
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    raise TypeError(type(x))


def build_report(
    robot: Robot,
    study: Study,
    accuracy: AccuracyReport,
    rows: list[ComparisonRow] | None,
    budgets: BudgetReport | None = None,
    budget_problem: str | None = None,
    gains_source: str | None = None,
    progress: Callable[[str], None] | None = None,
    studies: tuple[dict, list[str]] = ({}, []),
    checks: list[Check] | None = None,
    targets: list[TargetReport] | None = None,
    identification: dict[str, Any] | None = None,
) -> Report:
    """Sections from the given results; figures drawn from them (``progress`` is told each section);
    ``checks``: the build's verification, shown first (None: the report alone, nothing verified);
    ``targets``: counts on firmware targets beside the default one (a section when given)."""
    say = progress or (lambda msg: None)
    specs_ops = {s.name: _ops_of(s) for s in study.specs}
    prov = provenance(robot, gains_source, budgets.budgets_source if budgets else None)
    say("summary and tables")
    sections = [
        _summary_section(robot, accuracy, budgets, specs_ops, study, rows, checks),
        *([verification] if (verification := _verification_section(checks)) else []),
    ]
    # the sections of figures are drawn in forked processes (one per core), in the page's order:
    # drawing and encoding figures is most of the report's time, and a child reads the parent's
    # memoised runs
    accuracy_at = len(sections)
    drawings: list[Callable[[], Section]] = [partial(_accuracy_section, robot, accuracy, budgets, specs_ops)]
    if rows:
        calibrated = _calibration_section(robot, study, rows)
        if calibrated is not None:
            sections.append(calibrated)
        tables, per_test = _controller_sections(robot, study, rows)
        sections.append(tables)
        drawings += per_test
    tests_at = len(sections)
    drawings.append(partial(_transmission_section, robot, study))
    say(f"figures of {len(drawings)} sections")
    drawn = forked_map(lambda k: drawings[k](), list(range(len(drawings))))
    sections[tests_at:tests_at] = drawn[1:-1]
    sections.insert(accuracy_at, drawn[0])
    say("stored studies")
    sections += _study_sections(robot, *studies, budgets=budgets)
    if identification is not None:
        say("identification")
        sections.append(_identification_section(robot, identification))
    sections.append(drawn[-1])
    sections.append(_budget_section(budgets, budget_problem))
    if targets:
        sections.append(_targets_section(targets))
    sections.append(_provenance_section(prov))
    data = {
        "provenance": prov,
        "checks": None if checks is None else [{**c.__dict__, "verdict": c.verdict} for c in checks],
        "accuracy": accuracy.to_dict(),
        "simulations": [
            {k: r.get(k) for k in ("test", "controller", "model", "footing", "metrics", "thesis")} for r in rows or []
        ],
        "time_scaling_comparison": study.scaling_comparison() if rows else [],
        "prediction": prediction_summary(study, rows) if rows else None,
        "simulations_other_footing": [
            {k: r.get(k) for k in ("test", "controller", "model", "footing", "metrics", "thesis")}
            for r in (study.footing_comparison() if rows else [])
        ],
        "budgets": None if budgets is None else json.loads(budgets.to_json()),
        "studies": {k: {"path": r["path"], "plant": r["plant"]} for k, r in studies[0].items()},
        "identification": identification,
    }
    title = f"modelgen report: {robot.data.robot.title or robot.name}"
    return Report(title, sections, data, robot.cites_thesis)


def _ops_of(spec) -> int:
    from modelgen.model.ops import count_casadi_operations

    return count_casadi_operations(spec.function).arithmetic


__all__ = ["Report", "build_report", "provenance"]
