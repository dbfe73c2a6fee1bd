"""The stages of `modelgen build` (and of `modelgen report`, which runs a subset), wired in order.

description -> symbolic model (model) -> controllers (control) -> C package (codegen)
-> verification (verify) -> reference simulations (sim, analysis) -> model accuracy (analysis)
-> timing budgets (verify) -> report (report). Each stage is a function of the objects the
earlier ones made; files are read by :func:`load_inputs` and written by :func:`write_build` only.
Everything is written to a temporary folder and moved into place only when complete; a failed
check still writes its results (so they can be read) but makes the exit status non-zero.
"""

from __future__ import annotations

import json
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from modelgen import __version__
from modelgen.analysis.accuracy import AccuracyReport, assess
from modelgen.analysis.study import ComparisonRow, Study
from modelgen.codegen import package_files
from modelgen.control import Controller, build_controllers, check_gains, run_label
from modelgen.description import (
    Budgets,
    Feedforward,
    Gains,
    Robot,
    StudyPlan,
    has_gains,
    load_budgets,
    load_gains,
    load_study,
)
from modelgen.errors import ModelgenError
from modelgen.fileio import foreign_content
from modelgen.model.ops import format_calls
from modelgen.report import Report, build_report
from modelgen.sim.engines import Engine
from modelgen.sim.trajectory import check_tests
from modelgen.verify.budgets import BudgetReport, measure
from modelgen.verify.package import Check, verify_package
from modelgen.verify.target_budgets import TargetReport, measure_targets


class Progress(Protocol):
    """What the stages tell a user: a stage starts (with a count of steps, if it has one), a step ends."""

    def stage(self, name: str, total: int | None = None) -> Any: ...

    def advance(self) -> None: ...


class Silent:
    @contextmanager
    def stage(self, name: str, total: int | None = None) -> Iterator[None]:
        yield

    def advance(self) -> None:
        pass


@dataclass(frozen=True)
class Inputs:
    """A robot and its data files, read once at the edge."""

    robot: Robot
    gains: Gains | None  # None: the description has no controller data (the model only)
    budgets: Budgets
    plan: StudyPlan
    # stored study records by kind, and notes on those left out (analysis/records.py)
    studies: tuple[dict[str, dict[str, Any]], list[str]] = ({}, [])
    # an overlay's identification and validation records (analysis/identification.py), for the report
    identification: dict[str, Any] | None = None

    def study(self) -> Study:
        return Study(self.robot, self.gains, self.plan, engine=Engine.C)


def load_inputs(
    robot: Robot,
    gains_path: str | Path | None = None,
    budgets_path: str | Path | None = None,
    study_path: str | Path | None = None,
    studies_path: str | Path | None = None,
) -> Inputs:
    """The data files that go with ``robot`` (or the given ones) and the stored study records (in
    ``studies_path``, default build/ROBOT/studies); bad files fail here, before any work."""
    from modelgen.analysis.identification import read_identification_record
    from modelgen.analysis.records import default_folder, read_records

    gains = load_gains(robot, gains_path) if gains_path is not None or has_gains(robot) else None
    if gains is not None:
        check_gains(robot, gains)
    folder = Path(studies_path) if studies_path is not None else default_folder(robot.name)
    if studies_path is not None and not folder.is_dir():
        raise ModelgenError(f"{folder}: --studies: is not a folder")
    studies = read_records(folder, robot.hash)
    study = load_study(robot, study_path)
    check_tests(robot, study.tests, study.source)
    return Inputs(robot, gains, load_budgets(robot, budgets_path), study, studies, read_identification_record(robot))


@dataclass
class BuildResult:
    robot: str
    out: Path
    checks: list[Check] = field(default_factory=list)
    headline: dict[str, str] = field(default_factory=dict)
    files: dict[str, bytes] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return all(c.passed is not False for c in self.checks)


# ------------------------------------------------------------------------------------ stages


def controllers_stage(inputs: Inputs, study: Study) -> list[Controller]:
    """Every controller of the data file, with each feedforward model where it has one."""
    if inputs.gains is None:
        return []
    return build_controllers(inputs.robot, study.specs, study.family, inputs.gains, study.model)


def generate_stage(inputs: Inputs, study: Study, controllers: list[Controller]) -> dict[str, bytes]:
    return package_files(inputs.robot, study.specs, controllers, inputs.gains.source if inputs.gains else None)


def _row_label(row: ComparisonRow) -> str:
    return run_label(row["controller"], row["model"])


def simulate_stage(study: Study, progress: Progress) -> list[ComparisonRow] | None:
    """The study file's comparison runs, or None when there is nothing to run."""
    plan = study.comparison_plan()
    if not plan or study.gains is None:
        return None
    requests = study.build_requests()
    total = len(requests)
    with progress.stage(f"simulate the tests ({total} closed-loop runs, one process per core)", total=total):
        # every run the tables and the report read, in parallel and memoised: the comparison, the
        # demands' time scalings and the comparison under the other footing
        study.prefetch(requests, progress=progress.advance)
        return study.comparison()


def accuracy_stage(study: Study) -> AccuracyReport:
    return assess(study.model, study.family, study.study_plan.tests, options=study.study_plan.trajectory)


def budget_stage(inputs: Inputs, files: dict[str, bytes]) -> BudgetReport:
    with tempfile.TemporaryDirectory(prefix="modelgen-budget-") as tmp:
        return measure(inputs.robot, _materialise(files, Path(tmp) / inputs.robot.name), inputs.budgets)


def report_stage(
    inputs: Inputs,
    study: Study,
    accuracy: AccuracyReport,
    rows: list[ComparisonRow] | None,
    budgets: BudgetReport | None,
    budget_problem: str | None = None,
    checks: list[Check] | None = None,
    targets: list[TargetReport] | None = None,
) -> Report:
    return build_report(
        inputs.robot,
        study,
        accuracy,
        rows,
        budgets,
        budget_problem,
        inputs.gains.source if inputs.gains else None,
        studies=inputs.studies,
        checks=checks,
        targets=targets or [],
        identification=inputs.identification,
    )


def _materialise(files: dict[str, bytes], folder: Path) -> Path:
    folder.mkdir(parents=True)
    for k, v in files.items():
        (folder / k).parent.mkdir(parents=True, exist_ok=True)
        (folder / k).write_bytes(v)
    return folder


# ---------------------------------------------------------------------------- the chain


def build(
    inputs: Inputs,
    out: Path,
    progress: Progress | None = None,
    budgets: bool = True,
    targets: tuple[str, ...] = (),
) -> BuildResult:
    """Run every stage and collect what `modelgen build` writes (nothing is written here);
    ``budgets=False`` leaves the timing budgets out; ``targets``: firmware targets measured beside
    the default one (instructions, and cycles where modelled; reported, not gated)."""
    robot = inputs.robot
    p = progress or Silent()
    res = BuildResult(robot.name, Path(out))
    from modelgen.analysis.records import STUDIES_FOLDER

    check_writable(res.out, (STUDIES_FOLDER,))  # fail before a minute of work, not after
    t_all = time.perf_counter()
    study = inputs.study()

    with p.stage("derive the symbolic model"):
        t0 = time.perf_counter()
        _ = study.model, study.family, study.specs
        res.timings["derive"] = time.perf_counter() - t0

    with p.stage("build controllers and generate C (double and float32)"):
        t0 = time.perf_counter()
        controllers = controllers_stage(inputs, study)
        files = generate_stage(inputs, study, controllers)
        res.timings["generate"] = time.perf_counter() - t0
    manifest = json.loads(files["manifest.json"])
    res.files.update({f"c/{k}": v for k, v in files.items()})

    with tempfile.TemporaryDirectory(prefix="modelgen-build-") as tmp:
        package = _materialise(files, Path(tmp) / robot.name)

        with p.stage("compile and verify the C against the reference"):
            t0 = time.perf_counter()
            res.checks += verify_package(package, robot, study.specs, study.model, controllers)
            res.timings["verify"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        rows = simulate_stage(study, p) if controllers else None
        if rows is not None:
            res.timings["simulate"] = time.perf_counter() - t0
            for r in rows:
                ff = Feedforward.parse(r["model"])
                key = f"{r['test']}_{r['controller']}" + ("" if ff is Feedforward.NONE else f"_{ff.value}")
                res.files[f"simulations/{key}.json"] = (json.dumps(r["metrics"], indent=2) + "\n").encode()
            limits = robot.torque_limits
            over = [r for r in rows if np.any(np.array(r["metrics"]["peak_torque_Nm"]) > limits + 1e-9)]
            left_out = study.left_out()
            share, where = max(
                (max(r["metrics"]["torque_saturation_pct"]), f"{r['test']} {_row_label(r)}") for r in rows
            )
            res.checks.append(
                Check(
                    "simulated runs stay within the torque limits",
                    not over,
                    f"{len(rows)} runs, peak torque <= limit + 1e-9 N m (the loop saturates the command)"
                    + (f"; over: {[r['controller'] for r in over]}" if over else "")
                    + f"; at the limit: up to {share:g} % of samples ({where})"
                    + (f"; {left_out}" if left_out else ""),
                )
            )
        else:
            why = (
                "no controller data file (--gains)"
                if not controllers
                else (study.left_out() or f"no tests in {inputs.plan.source}")
            )
            res.checks.append(Check("reference simulations", None, f"skipped: {why}"))

        with p.stage("model accuracy of the simplified models"):
            t0 = time.perf_counter()
            accuracy = accuracy_stage(study)
            res.timings["accuracy"] = time.perf_counter() - t0
        res.files["accuracy.json"] = (json.dumps(accuracy.to_dict(), indent=2) + "\n").encode()

        report_budgets = None
        if budgets:
            with p.stage("timing budgets (Cortex-M4 under QEMU, callgrind, bench)"):
                t0 = time.perf_counter()
                report_budgets = measure(robot, package, inputs.budgets)
                res.timings["budgets"] = time.perf_counter() - t0
            res.files["budgets.json"] = report_budgets.to_json().encode()
            failed = [f"{r.name}: {v}" for r in report_budgets.rows for v in r.verdicts.values() if v != "pass"]
            checked = report_budgets.limits_checked
            res.checks.append(
                Check(
                    "timing budgets",
                    report_budgets.passed if checked or not report_budgets.passed else None,
                    (f"{checked} limits from {report_budgets.budgets_source}" if checked else
                     f"not gated: no limits in {report_budgets.budgets_source}; measured and reported only")
                    + (f"; {'; '.join(failed + report_budgets.problems)}" if not report_budgets.passed else ""),
                    gated=bool(checked) or not report_budgets.passed,
                )
            )  # fmt: skip
        else:
            res.checks.append(Check("timing budgets", None, "skipped: --no-budgets"))

        target_reports: list[TargetReport] = []
        if targets:
            with p.stage(f"counts on {', '.join(targets)} under QEMU"):
                t0 = time.perf_counter()
                target_reports = measure_targets(robot, package, list(targets), inputs.budgets)
                res.timings["targets"] = time.perf_counter() - t0
            for tr in target_reports:
                res.files[f"budgets-{tr.target}.json"] = tr.to_json().encode()
                res.checks.append(
                    Check(
                        f"counting on {tr.target}",
                        tr.passed,
                        f"every function and step measured, the 1,000-instruction block counted as "
                        f"{', '.join(str(c) for c in tr.calibration.values())}; {tr.verdict_text()}"
                        + (f"; {'; '.join(tr.problems)}" if tr.problems else ""),
                    )
                )

    with p.stage("write the report (HTML, Markdown, figures)"):
        t0 = time.perf_counter()
        report = report_stage(inputs, study, accuracy, rows, report_budgets, checks=res.checks, targets=target_reports)
        res.files.update({f"report/{k}": v for k, v in report.files().items()})
        res.timings["report"] = time.perf_counter() - t0

    res.headline = _headline(robot, manifest, report_budgets, rows, accuracy)
    res.timings["total"] = time.perf_counter() - t_all
    summary = {
        "robot": robot.name,
        "generator": f"modelgen {__version__}",
        "passed": res.passed,
        "checks": [c.__dict__ for c in res.checks],
        "headline": res.headline,
        "timings_s": {k: round(v, 2) for k, v in res.timings.items()},
    }
    res.files["summary.json"] = (json.dumps(summary, indent=2) + "\n").encode()
    return res


def report_only(inputs: Inputs, progress: Progress | None = None, with_budgets: bool = True) -> dict[str, bytes]:
    """The files of the report alone (`modelgen report`): the same stages as :func:`build`, unverified."""
    p = progress or Silent()
    study = inputs.study()
    controllers = controllers_stage(inputs, study)
    rows = simulate_stage(study, p) if controllers else None
    with p.stage("model accuracy"):
        accuracy = accuracy_stage(study)
    budgets: BudgetReport | None = None
    problem: str | None = "left out (--no-budgets)"
    if with_budgets:
        with p.stage("timing budgets"):
            budgets, problem = budget_stage(inputs, generate_stage(inputs, study, controllers)), None
    with p.stage("figures and pages"):
        return report_stage(inputs, study, accuracy, rows, budgets, problem).files()


def check_writable(out: Path, keep: tuple[str, ...] = ()) -> None:
    """Refuse an output folder that cannot be written or that modelgen did not write, before any work
    (``keep``: the subfolders the write carries over)."""
    if out.exists() and not out.is_dir():
        raise ModelgenError(f"{out}: exists and is not a folder")
    why = foreign_content(out, keep) if out.is_dir() else None
    if why is not None:
        raise ModelgenError(
            f"{out}: modelgen did not write this folder as it is ({why}); refusing to replace it: "
            "give a new or empty folder"
        )
    parent = out.resolve().parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=parent, prefix=f".{out.name}.probe"):
            pass
    except OSError as exc:
        raise ModelgenError(f"{out}: cannot write there: {exc.strerror or exc}") from None


def _headline(
    robot: Robot,
    manifest: dict[str, Any],
    budgets: BudgetReport | None,
    rows: list[ComparisonRow] | None,
    accuracy: AccuracyReport,
) -> dict[str, str]:
    h = {}
    fn = {f["name"]: f for f in manifest["functions"]}
    idn = fn[f"{robot.name}_inverse_dynamics"]["operations"]
    trans = format_calls(idn["transcendental"], empty="")
    h["inverse dynamics"] = f"{idn['arithmetic']} arithmetic + {trans}"
    r = budgets.find("inverse_dynamics") if budgets is not None else None
    if r is not None and r.m4_max is not None:
        h["inverse dynamics on Cortex-M4F"] = f"{r.m4_max} instructions worst case ({r.m4_us} us)"
    for name in ("controller2_simplified", "controller2_full"):
        r = budgets.find(name) if budgets is not None else None
        if r is not None and r.m4_max is not None and r.period_share is not None:
            h[f"{name} step on Cortex-M4F"] = (
                f"{r.m4_max} instructions worst case, {r.m4_us} us, {100 * r.period_share:.2f} % of the sample period"
            )
    eq96 = [r for r in accuracy.rows if r.model == "eq96" and r.case != "workspace"]
    if eq96:
        worst = max(max(r.total["rms_pct_limit"]) for r in eq96)
        h["eq96 model error on the tests"] = f"up to {worst:.1f} % of the torque limit (RMS)"
    if rows:
        ws = sorted({w for r in rows if (w := r["metrics"].get("provenance", {}).get("bandwidth_rad_s")) is not None})
        h["simulated plant"] = (
            f"{rows[0]['metrics'].get('plant', 'ideal')}, {rows[0].get('footing', 'own')} footing (feedback "
            f"bandwidth {', '.join(f'{w:.2f}' for w in ws) or '-'} rad/s)"
        )
    # the last measured test: PID against the last comparison controller with the full model
    measured = [r for r in rows or [] if r["thesis"] is not None]
    if rows and not measured:  # the robot's own tests: every compared run's largest error on the last
        test = rows[-1]["test"]
        h[f"{test} |E|max (counts)"] = "; ".join(
            f"{_row_label(r)} {'/'.join(f'{v:.0f}' for v in r['metrics']['abs_error_max_counts'])}"
            for r in rows
            if r["test"] == test
        )
    if measured:
        test = measured[-1]["test"]
        by = {(r["controller"], Feedforward.parse(r["model"])): r["metrics"] for r in measured if r["test"] == test}
        pid = by.get(("pid", Feedforward.NONE))
        full = [k for k in by if k[1] == Feedforward.FULL]
        if pid and full:
            best = full[-1]
            h[f"{test} |E|max, PID vs {best[0]} (full model)"] = (
                f"{'/'.join(f'{v:.0f}' for v in pid['abs_error_max_counts'])} vs "
                f"{'/'.join(f'{v:.0f}' for v in by[best]['abs_error_max_counts'])} counts"
            )
    return h


BUILDS_KEPT = 4  # whole builds kept in cache_root()/builds, the oldest removed beyond


def build_key(inputs: Inputs, out: Path, budgets: bool, targets: tuple[str, ...] = ()) -> dict[str, Any]:
    """Everything a build's files depend on, each named: the description (with its URDF), every data
    file beside it and the ones given, the stored study records, the output folder, modelgen's own
    code and templates, the Python packages and the compilers and emulators it runs. Two builds with
    equal keys compute the same files (the bench's wall-clock ns aside)."""
    import hashlib
    import importlib.metadata
    import sys

    from modelgen.fileio import code_fingerprint
    from modelgen.verify.budgets import tool_versions

    def data_file(kind: str) -> str | None:
        _, where = inputs.robot.source.companion(kind)
        try:
            return hashlib.sha256(where.read_bytes()).hexdigest()
        except OSError:
            return None

    packages = ("casadi", "sympy", "numpy", "scipy", "matplotlib", "plotly", "jinja2", "pydantic")
    return {
        "description": inputs.robot.hash,
        "source": str(inputs.robot.source),
        "data_files": {k: data_file(k) for k in ("controllers", "study", "plant", "budgets")},
        "gains": None if inputs.gains is None else [inputs.gains.source, inputs.gains.key],
        "budgets": repr(inputs.budgets) if budgets else None,
        "targets": list(targets),
        "study": repr(inputs.plan),
        "studies": hashlib.sha256(json.dumps(inputs.studies, sort_keys=True, default=str).encode()).hexdigest(),
        "identification": hashlib.sha256(json.dumps(inputs.identification, sort_keys=True).encode()).hexdigest(),
        "out": str(Path(out).absolute()),
        "modelgen": [__version__, code_fingerprint()],
        "python": sys.version,
        "packages": {name: importlib.metadata.version(name) for name in packages},
        "tools": tool_versions(),
    }


def _build_digest(key: dict[str, Any]) -> str:
    import hashlib

    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()


def stored_build(key: dict[str, Any], out: Path) -> BuildResult | None:
    """The build of equal inputs stored by an earlier run, or None (absent or unreadable)."""
    from modelgen.fileio import stored_value

    stored = stored_value("builds", _build_digest(key))
    if not isinstance(stored, BuildResult) or not stored.passed:
        return None
    stored.out = Path(out)
    return stored


def store_build(key: dict[str, Any], res: BuildResult) -> None:
    """Keep a passed build for the next run of equal inputs (a failed one is always run again)."""
    from modelgen.fileio import store_value

    if res.passed:
        store_value("builds", _build_digest(key), res, kept=BUILDS_KEPT)


def write_build(res: BuildResult) -> None:
    from modelgen.analysis.records import STUDIES_FOLDER
    from modelgen.fileio import PACKAGE_PRODUCTS, write_tree_atomically

    # the package's build products under c/, and the stored study records carried from build to build
    products = PACKAGE_PRODUCTS + tuple(f"c/{p}" for p in PACKAGE_PRODUCTS)
    write_tree_atomically(res.files, res.out, products=products, keep=(STUDIES_FOLDER,))


__all__ = [
    "BuildResult",
    "Check",
    "Inputs",
    "build",
    "build_key",
    "check_writable",
    "load_inputs",
    "report_only",
    "store_build",
    "stored_build",
    "write_build",
]
