"""`modelgen build`: the whole chain for one robot, each stage owned by its module.

description -> symbolic model (dynamics, simplified) -> controllers -> C package (codegen)
-> verification (compile, compare with the reference) -> reference simulations (study)
-> model accuracy -> timing budgets -> report. Everything is written to a temporary folder and
moved into place only when complete; a failed check still writes its results (so they can be
read) but makes the exit status non-zero.
"""

from __future__ import annotations

import json
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .description import Robot
from .errors import ModelgenError


@dataclass
class Check:
    name: str
    passed: bool | None  # None: skipped
    detail: str


@dataclass
class BuildResult:
    robot: str
    out: Path
    checks: list[Check] = field(default_factory=list)
    headline: dict = field(default_factory=dict)
    files: dict[str, bytes] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return all(c.passed is not False for c in self.checks)


# ---------------------------------------------------------------------------- verification


def verify_package(package: Path, robot: Robot, study, controllers, count: int = 500, seed: int = 3) -> list[Check]:
    """The compiled package against CasADi (the functions it was printed from) and the independent
    SymPy-lambdified reference model, at random states inside the ranges."""
    from .reference import ReferenceModel
    from .sampling import random_motor_states
    from .verification import CLibrary, compile_shared, rounding_error_bound

    checks = []
    with tempfile.TemporaryDirectory(prefix="modelgen-verify-") as tmp:
        lib_path = compile_shared(package, Path(tmp))
        lib = CLibrary(lib_path, package / "manifest.json")
        q, qd, qdd = random_motor_states(robot, count, seed=seed)
        tau = np.random.default_rng(seed).uniform(-1, 1, size=q.shape) * robot.torque_limits
        values = {"q": q, "qd": qd, "qdd": qdd, "tau": tau}
        worst = 0.0
        worst_name = ""
        for spec in study.specs:
            ins = [values[p.name] for p in spec.inputs]
            _, outs = lib.call_batch(f"{robot.name}_{spec.name}", "double", *ins)
            for k in range(count):
                ref = spec.function(*[x[k] for x in ins])
                ref = ref if isinstance(ref, tuple) else (ref,)
                for j, r in enumerate(ref):
                    r = np.array(r).ravel()
                    err = np.max(np.abs(outs[j][k] - r)) / max(1.0, np.max(np.abs(r)))
                    if err > worst:
                        worst, worst_name = err, spec.name
        checks.append(Check("C double = CasADi functions", bool(worst <= 1e-12),
                            f"{len(study.specs)} functions x {count} states: worst relative error {worst:.1e} "
                            f"({worst_name or 'bit-identical: the C is their instruction list'}; limit 1e-12)"))
        ref_model = ReferenceModel(study.model)
        _, (c_tau,) = lib.call_batch(f"{robot.name}_inverse_dynamics", "double", q, qd, qdd)
        r_tau = ref_model.inverse_dynamics(q, qd, qdd)
        rel = float(np.max(np.abs(c_tau - r_tau) / np.maximum(1.0, np.abs(r_tau))))
        checks.append(Check("C inverse dynamics = SymPy reference", bool(rel <= 1e-10),
                            f"{count} states: worst relative error {rel:.1e} (limit 1e-10)"))
        spec = next(s for s in study.specs if s.name == "inverse_dynamics")
        bound_fn = rounding_error_bound(spec.function)
        qf, qdf, qddf = (x.astype(np.float32).astype(float) for x in (q, qd, qdd))
        _, (f_tau,) = lib.call_batch(f"{robot.name}_inverse_dynamics", "float", qf, qdf, qddf)
        ratio = 0.0
        for k in range(count):
            exact = np.array(spec.function(qf[k], qdf[k], qddf[k])).ravel()
            bound = np.array(bound_fn(qf[k], qdf[k], qddf[k])).ravel()
            ratio = max(ratio, float(np.max(np.abs(f_tau[k] - exact) / np.maximum(bound, 1e-300))))
        checks.append(Check("C float32 inverse dynamics within its rounding bound", bool(ratio <= 1.0),
                            f"{count} states: worst error / derived first-order bound = {ratio:.3f} (limit 1)"))
        if controllers:
            import ctypes

            worst_c, name_c = 0.0, "-"
            rng = np.random.default_rng(seed + 1)
            q_d, qd_d, qdd_d = random_motor_states(robot, 50, seed=seed + 2)
            for ctl in controllers:
                cname = f"{robot.name}_{ctl.name}" + (f"_{ctl.model}" if ctl.model else "")
                step = getattr(lib.lib, cname + "_step")
                init = getattr(lib.lib, cname + "_init")
                n_par = len(ctl.parameters)
                n_z = max(ctl.n_state, 1)
                params = (ctypes.c_double * n_par)()
                init(params)
                for k in range(50):
                    qm = q_d[k] + rng.normal(0, 0.01, robot.n)
                    qdm = qd_d[k] + rng.normal(0, 0.1, robot.n)
                    z = ctl.initial_state()
                    state = (ctypes.c_double * n_z)(*z)
                    vec = [np.ascontiguousarray(x, dtype=float) for x in (qm, qdm, q_d[k], qd_d[k], qdd_d[k])]
                    out = np.zeros(robot.n)
                    ptr = ctypes.POINTER(ctypes.c_double)
                    step(params, state, *[v.ctypes.data_as(ptr) for v in vec], out.ctypes.data_as(ptr))
                    ref_tau, _ = ctl.step(*vec, z, ctl.parameters)
                    ref_tau = np.array(ref_tau).ravel()
                    err = float(np.max(np.abs(out - ref_tau)) / max(1.0, np.max(np.abs(ref_tau))))
                    if err > worst_c:
                        worst_c, name_c = err, cname
            checks.append(Check("C controller steps = CasADi controllers", bool(worst_c <= 1e-9),
                                f"{len(controllers)} controllers x 50 inputs: worst relative error {worst_c:.1e} "
                                f"({name_c if worst_c else 'bit-identical'}; limit 1e-9)"))
    return checks


# ---------------------------------------------------------------------------- the chain


def build(robot: Robot, out: Path, gains: str | None = None, progress=None) -> BuildResult:
    """Run every stage; ``progress`` is a :class:`Stages`-like object (``stage(name, total)``,
    ``advance()``, ``note(text)``)."""
    from . import __version__
    from .accuracy import assess
    from .budgets import load_budgets, measure
    from .codegen import build_all_controllers, model_package_files
    from .report import build_report
    from .study import Study

    p = progress or _Silent()
    res = BuildResult(robot.name, Path(out))
    _check_writable(res.out)  # fail before a minute of work, not after
    t_all = time.perf_counter()
    budgets_spec = load_budgets(robot)  # a bad budget file fails here, before anything is computed
    study = Study(robot, gains)

    with p.stage("derive the symbolic model"):
        t0 = time.perf_counter()
        _ = study.model, study.family, study.specs
        res.timings["derive"] = time.perf_counter() - t0

    with p.stage("build controllers and generate C (double and float32)"):
        t0 = time.perf_counter()
        source, controllers = build_all_controllers(robot, study.specs, study.family, gains, study.model)
        package_files = model_package_files(robot, "both", gains, study.model, study.family, study.specs,
                                            (source, controllers))
        res.timings["generate"] = time.perf_counter() - t0
    manifest = json.loads(package_files["manifest.json"])
    res.files.update({f"c/{k}": v for k, v in package_files.items()})

    with tempfile.TemporaryDirectory(prefix="modelgen-build-") as tmp:
        package = Path(tmp) / robot.name
        package.mkdir()
        for k, v in package_files.items():
            (package / k).write_bytes(v)

        with p.stage("compile and verify the C against the reference"):
            t0 = time.perf_counter()
            res.checks += verify_package(package, robot, study, controllers)
            res.timings["verify"] = time.perf_counter() - t0

        rows = None
        if controllers:
            plan = study.comparison_plan()
            with p.stage(f"simulate the tests ({len(plan)} closed-loop runs)", total=len(plan)):
                t0 = time.perf_counter()
                rows = study.comparison(progress=lambda *a: p.advance())
                res.timings["simulate"] = time.perf_counter() - t0
            for r in rows:
                key = f"{r['test']}_{r['controller']}" + ("" if r["model"] == "-" else f"_{r['model']}")
                res.files[f"simulations/{key}.json"] = (json.dumps(r["metrics"], indent=2) + "\n").encode()
            limits = robot.torque_limits
            over = [r for r in rows if np.any(np.array(r["metrics"]["peak_torque_Nm"]) > limits + 1e-9)]
            res.checks.append(Check("simulated runs stay within the torque limits", not over,
                                    f"{len(rows)} runs" + (f"; over: {[r['controller'] for r in over]}" if over else "")))
        else:
            res.checks.append(Check("reference simulations", None, "skipped: no controller data file (--gains)"))

        with p.stage("model accuracy of the simplified models"):
            t0 = time.perf_counter()
            accuracy = assess(study.model, study.family)
            res.timings["accuracy"] = time.perf_counter() - t0
        res.files["accuracy.json"] = (json.dumps(accuracy.to_dict(), indent=2) + "\n").encode()

        with p.stage("timing budgets (Cortex-M4 under QEMU, callgrind, bench)"):
            t0 = time.perf_counter()
            budgets = measure(robot, package, budgets_spec)
            res.timings["budgets"] = time.perf_counter() - t0
        res.files["budgets.json"] = budgets.to_json().encode()
        failed = [f"{r.name}: {v}" for r in budgets.rows for v in r.verdicts.values() if v != "pass"]
        res.checks.append(Check("timing budgets", budgets.passed,
                                f"{sum(len(r.verdicts) for r in budgets.rows)} limits from {budgets.budgets_source}"
                                + (f"; {'; '.join(failed + budgets.problems)}" if not budgets.passed else "")))

    with p.stage("write the report (HTML, Markdown, figures)"):
        t0 = time.perf_counter()
        report = build_report(robot, study, accuracy, rows, budgets, None, source)
        res.files.update({f"report/{k}": v for k, v in report.files().items()})
        res.timings["report"] = time.perf_counter() - t0

    res.headline = _headline(robot, manifest, budgets, rows, accuracy)
    res.timings["total"] = time.perf_counter() - t_all
    summary = {"robot": robot.name, "generator": f"modelgen {__version__}", "passed": res.passed,
               "checks": [c.__dict__ for c in res.checks], "headline": res.headline,
               "timings_s": {k: round(v, 2) for k, v in res.timings.items()}}
    res.files["summary.json"] = (json.dumps(summary, indent=2) + "\n").encode()
    return res


def _check_writable(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise ModelgenError(f"{out}: exists and is not a folder")
    parent = out.resolve().parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=parent, prefix=f".{out.name}.probe"):
            pass
    except OSError as exc:
        raise ModelgenError(f"{out}: cannot write there: {exc.strerror or exc}") from None


def _headline(robot, manifest, budgets, rows, accuracy) -> dict:
    h = {}
    fn = {f["name"]: f for f in manifest["functions"]}
    idn = fn[f"{robot.name}_inverse_dynamics"]["operations"]
    trans = ", ".join(f"{v} {k}" for k, v in sorted(idn["transcendental"].items()))
    h["inverse dynamics"] = f"{idn['arithmetic']} arithmetic + {trans}"
    r = budgets.find("inverse_dynamics")
    if r is not None and r.m4_max is not None:
        h["inverse dynamics on Cortex-M4F"] = f"{r.m4_max} instructions worst case ({r.m4_us} us)"
    for name in ("controller2_simplified", "controller2_full"):
        r = budgets.find(name)
        if r is not None and r.m4_max is not None:
            h[f"{name} step on Cortex-M4F"] = (f"{r.m4_max} instructions worst case, {r.m4_us} us, "
                                                f"{100 * r.period_share:.2f} % of the sample period")
    eq96 = [r for r in accuracy.rows if r.model == "eq96" and r.case != "workspace"]
    if eq96:
        worst = max(max(r.total["rms_pct_limit"]) for r in eq96)
        h["eq. 96 model error on the tests"] = f"up to {worst:.1f} % of the torque limit (RMS)"
    if rows and robot.n == 3:
        circle = {(_r["controller"], _r["model"]): _r["metrics"] for _r in rows if _r["test"] == "circle"}
        pid = circle.get(("pid", "-"))
        c2 = circle.get(("controller2", "full"))
        if pid and c2:
            h["circle |E|max, PID vs Controller 2 (full model)"] = (
                f"{'/'.join(f'{v:.0f}' for v in pid['abs_error_max_counts'])} vs "
                f"{'/'.join(f'{v:.0f}' for v in c2['abs_error_max_counts'])} counts")
    return h


class _Silent:
    from contextlib import contextmanager

    @contextmanager
    def stage(self, name, total=None):
        yield

    def advance(self):
        pass


def write_build(res: BuildResult) -> None:
    from .codegen.package import write_tree_atomically

    write_tree_atomically(res.files, res.out)


__all__ = ["build", "write_build", "verify_package", "BuildResult", "Check", "ModelgenError"]
