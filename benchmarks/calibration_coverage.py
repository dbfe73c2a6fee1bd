"""How often the calibration's 95 % parameter intervals cover the truth (issue 23): a coverage
experiment of the calibration's intervals (modelgen/analysis/uncertainty.py: profile by default, or
linearised) on plants we know.

Per draw: a "true" plant (the SPRINTA's realistic profile with the plan's parameters drawn uniformly
in the middle 60 % of their search box), the PID column of the chosen tests simulated on it, each
number multiplied by exp(sigma * N(0, 1)) (the measurement error the intervals must account for;
the thesis's numbers carry none, so sigma is ours), then the calibration's bounded least squares
from the realistic profile, and the intervals at its fit (--method profile or linearised). A parameter's interval covers
when the true value lies inside it. Nothing is tuned on the outcome: the draws are seeded, the plan
fixed below.

Usage: python benchmarks/calibration_coverage.py [--draws 20] [--sigma 0.1] [--tests circle] [--method profile]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

import numpy as np

# the calibration allows one parameter per three fitted numbers: two on the circle's seven
PARAMETERS = (("coulomb", 0.05, 5.0, 1), ("viscous_scale", 0.1, 10.0, None))


def run(draws: int, sigma: float, tests: tuple[str, ...], seed: int, method: str = "profile") -> dict:
    from modelgen.analysis.calibration import (
        _Box,
        apply,
        calibrate,
        column,
        column_residuals,
        fitted_values,
        residual_function,
    )
    from modelgen.analysis.study import Study
    from modelgen.analysis.uncertainty import fit_uncertainty, profile_intervals
    from modelgen.description import load_robot
    from modelgen.description.plant_file import CalibrationPlan, FitParameter
    from modelgen.sim.engines import Engine

    robot = load_robot("sprinta")
    base = Study(robot, engine=Engine.C)
    params = tuple(FitParameter(k, lo, hi, motor=m) for k, lo, hi, m in PARAMETERS)
    plan = CalibrationPlan(
        "realistic", params, budget=60, controller="pid", time_scalings=("constant_speed",),
        method="least_squares", starts=1, tolerance=1e-4,
    )  # fmt: skip
    start = base.plant_file.profile("realistic")
    box = _Box(params)
    rng = np.random.default_rng(seed)
    rows = []
    t0 = time.perf_counter()
    for k in range(draws):
        truth = box.to_value(rng.uniform(0.2, 0.8, len(params)))
        given, gains = apply(base, start, base.default_gains, "pid", params, truth)
        entries = column(base, "pid", given, gains, "constant_speed", None, tests)
        noise = {id(e): float(np.exp(sigma * rng.standard_normal())) for e in entries}
        measured = {}
        for test in tests:
            mine = [e for e in entries if e.test == test]
            measured[test] = {
                "max": {"pid": [e.simulated * noise[id(e)] for e in mine if e.metric == "max"]},
                "integral": {"pid": [e.simulated * noise[id(e)] for e in mine if e.metric == "integral"]},
                "cartesian": {"pid": next(e.simulated * noise[id(e)] for e in mine if e.metric == "cartesian")},
            }
        study_plan = dataclasses.replace(base.study_plan, tests=tests, measured=measured)
        study = Study(robot, plan=study_plan, derived=base.derived, engine=Engine.C)
        cal = calibrate(study, plan, tests=tests)
        u = box.to_unit(fitted_values(study, plan, cal.profile, cal.gains))
        labels = [p.label for p in params]
        if method == "profile":
            many = column_residuals(study, "pid", params, start, study.default_gains, "constant_speed", tests)
            fit = profile_intervals(many, u, labels, box.to_value)
        else:
            fit = fit_uncertainty(residual_function(study, plan, "constant_speed", tests), u, labels, box.to_value)
        covered = [p.low <= t <= p.high for p, t in zip(fit.parameters, truth)]
        rows.append(
            {
                "draw": k,
                "truth": truth,
                "fitted": [p.value for p in fit.parameters],
                "intervals": [[p.low, p.high] for p in fit.parameters],
                "covered": covered,
                "determined": [p.determined for p in fit.parameters],
                "J": cal.best.cost,
                "converged": cal.best.converged,
                "evaluations": len(cal.best.evaluations),
            }
        )
        print(f"draw {k}: covered {covered}, J {cal.best.cost:.4f}", file=sys.stderr)
    per = [sum(r["covered"][i] for r in rows) / draws for i in range(len(params))]
    return {
        "settings": {
            "draws": draws,
            "sigma": sigma,
            "tests": list(tests),
            "seed": seed,
            "method": method,
            "parameters": [p.label for p in params],
        },
        "wall_s": round(time.perf_counter() - t0, 1),
        "coverage": dict(zip((p.label for p in params), per)),
        "all_covered": sum(all(r["covered"]) for r in rows) / draws,
        "converged": sum(bool(r["converged"]) for r in rows),
        "rows": rows,
    }


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--draws", type=int, default=20)
    ap.add_argument("--sigma", type=float, default=0.1)
    ap.add_argument("--tests", default="circle")
    ap.add_argument("--seed", type=int, default=23)
    ap.add_argument("--method", choices=("profile", "linearised"), default="profile")
    a = ap.parse_args(argv[1:])
    res = run(a.draws, a.sigma, tuple(a.tests.split(",")), a.seed, a.method)
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
