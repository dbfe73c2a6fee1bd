"""A fair, rerunnable tuning procedure for the controllers' gains (`modelgen tune`).

The thesis tuned on the robot and reports no gains. Every controller here gets the same search:
its gains follow one rule from a closed-loop bandwidth w (and, for fixed-bound switching
controllers, a bound scale s), and a golden-section search over log w in [w_lo, w_hi] (then
over log s) with the same number of closed-loop evaluations for every controller minimises

    J = sum over the tests and motors of  integral |E| dt  (counts s)

subject to the constraints of a usable controller: no run may leave the workspace or exceed
20 000 counts of error, and the chattering (torque total variation per second) of every motor
must stay under `chatter_limit` times the torque limit per second. A violating candidate gets
J = infinity. The rule (per motor, with the eq. 96 average inertia M_ii):

    pid, pd_gravity:            kp = M w^2, kd = 2 M w, ki = kp w / 4
    computed_torque (outer):    kp = w^2, kd = 2 w, ki = w^3 / 8
    sliding controllers:        lambda = w, k1 = M w^2, k2 = 2 M w, ki = k1 w / 4; fixed k scaled by s
Zone values (Gamma, Delta, Psi, factors) are kept from the data file.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from modelgen.analysis.study import Study
from modelgen.control import TuningRule, spec
from modelgen.sim.simulation import SimulationConfig

GOLDEN = (math.sqrt(5) - 1) / 2


@dataclass
class TuningResult:
    controller: str
    model: str
    omega: float
    scale: float
    cost: float
    evaluations: list[tuple[float, float, float]]  # (omega, scale, J)
    table: dict
    feasible: bool = True


def rule_table(study: Study, name: str, omega: float, scale: float, base: dict) -> dict:
    """The data table of controller ``name`` at bandwidth ``omega`` and bound scale ``scale``, by its
    law's tuning rule; fields the rule does not set are kept from ``base``."""
    mass = study.family["eq96"].mass
    assert mass is not None, "eq. 96 has a constant M"
    M = np.diag(mass)
    w = omega
    t = dict(base)
    rule = spec(name).tuning
    if rule is TuningRule.JOINT_PD:
        t.update(kp=list(M * w**2), kd=list(2 * M * w))
        if "ki" in base:
            t["ki"] = list(M * w**3 / 4)
    elif rule is TuningRule.OUTER_LOOP:
        n = len(M)
        t.update(kp=[w**2] * n, kd=[2 * w] * n, ki=[w**3 / 8] * n)
    else:
        t["lam"] = [w] * len(M)
        if "k1" in base:
            t.update(k1=list(M * w**2), k2=list(2 * M * w))
        if "ki" in base:
            t["ki"] = list(M * w**3 / 4)
        if "k" in base:
            t["k"] = [float(x) * scale for x in base["k"]]
    return {
        k: ([float(x) if isinstance(x, (int, float)) else x for x in v] if isinstance(v, list) else v)
        for k, v in t.items()
    }


def _golden(f: Callable[[float], float], lo: float, hi: float, budget: int) -> tuple[float, float]:
    """Golden-section search on [lo, hi] (log scale) with exactly `budget` evaluations."""
    a, b = math.log(lo), math.log(hi)
    c, d = b - GOLDEN * (b - a), a + GOLDEN * (b - a)
    fc, fd = f(math.exp(c)), f(math.exp(d))
    used = 2
    while used < budget:
        if fc <= fd:
            b, d, fd = d, c, fc
            c = b - GOLDEN * (b - a)
            fc = f(math.exp(c))
        else:
            a, c, fc = c, d, fd
            d = a + GOLDEN * (b - a)
            fd = f(math.exp(d))
        used += 1
    return (math.exp(c), fc) if fc <= fd else (math.exp(d), fd)


def tune(
    study: Study,
    name: str,
    model: str = "simplified",
    tests: tuple[str, ...] | None = None,
    budget: int = 8,
    omega_range: tuple[float, float] = (10.0, 80.0),
    scale_range: tuple[float, float] = (0.25, 4.0),
    chatter_limit: float = 50.0,
    config: SimulationConfig = SimulationConfig(),
) -> TuningResult:
    """Search the gains of controller ``name`` on the study's gains (see the module's doc); ``tests``
    default to the robot's own."""
    if budget < 2:
        raise ValueError("the search needs a budget of at least 2 evaluations")
    gains = study.default_gains
    base = gains.table(name)
    tests = tuple(tests) if tests else study.study_plan.tests
    evaluations: list[tuple[float, float, float]] = []
    limits = study.robot.torque_limits

    def cost(omega: float, scale: float) -> float:
        candidate = gains.with_table(name, rule_table(study, name, omega, scale, base), note="tuning")
        J = 0.0
        for test in tests:
            m = study.run(name, test, model, 1.0, config, candidate, keep=False).metrics
            if max(m["abs_error_max_counts"]) > 20_000 or np.any(
                np.array(m["chattering_Nm_per_s"]) > chatter_limit * limits
            ):
                J = math.inf
                break
            J += float(np.sum(m["abs_error_integral_counts_s"]))
        evaluations.append((omega, scale, J))
        return J

    # fixed-bound switching controllers split the budget between w and the bound scale s; a share
    # too small for a golden-section step (< 2) goes to w, so every controller uses exactly `budget`
    switching_fixed = "k" in base and budget - max(2, budget // 2) >= 2
    w_budget = budget if not switching_fixed else max(2, budget // 2)
    omega, J = _golden(lambda w: cost(w, 1.0), *omega_range, w_budget)
    scale = 1.0
    if switching_fixed:
        scale, J2 = _golden(lambda s: cost(omega, s), *scale_range, budget - w_budget)
        if J2 > J:
            scale = 1.0
        J = min(J, J2)
    if not math.isfinite(J):
        # no candidate met the constraints: keep the data file's gains and say so
        return TuningResult(name, model, math.nan, math.nan, J, evaluations, dict(base), feasible=False)
    return TuningResult(name, model, omega, scale, J, evaluations, rule_table(study, name, omega, scale, base))


def fair_tuning(
    study: Study,
    laws: list[tuple[str, str]],
    plant: Any,
    store: Any,
    client: Any = None,
    grid: tuple[float, ...] = (10.0, 13.6, 18.4, 25.0, 33.9, 46.0, 62.5, 76.54),
    chatter_limit: float = 50.0,
    progress: Callable[[int, int], None] | None = None,
) -> list[dict[str, Any]]:
    """Every (law, feedforward model) on ``plant`` with the same budget: its gains by its law's rule at
    each bandwidth of ``grid`` (log-spaced up to the cap, the data file's w), every test, one batch of
    independent runs; the best w is the one with the smallest summed integral |E| dt among those
    that keep |E| < 20 000 counts and the chattering limit. A grid, not a golden-section search, so
    that an infeasible start cannot send the search the wrong way; zone values, fixed-bound scales
    and the adaptive law's kr and gamma keep the data file's values."""
    from modelgen.analysis.batch import run_batch, run_spec

    gains = study.default_gains
    planned = []
    for name, model in laws:
        base = gains.table(name)
        for w in grid:
            candidate = gains.with_table(name, rule_table(study, name, w, 1.0, base), note=f"w = {w}")
            for test in study.study_plan.tests:
                planned.append(
                    ((name, model, w, test), run_spec(study, name, test, plant, model=model, gains=candidate))
                )
    report = run_batch([s for _, s in planned], store, client, progress)
    limits = study.robot.torque_limits
    scores: dict[tuple[str, str], dict[float, dict[str, Any]]] = {}
    for ((name, model, w, test), _), m in zip(planned, report.results):
        cell = scores.setdefault((name, model), {}).setdefault(w, {"J": 0.0, "feasible": True, "tests": {}})
        if max(m["abs_error_max_counts"]) > 20_000 or np.any(
            np.array(m["chattering_Nm_per_s"]) > chatter_limit * limits
        ):
            cell["feasible"] = False
        cell["J"] += float(np.sum(m["abs_error_integral_counts_s"]))
        cell["tests"][test] = {"max": m["abs_error_max_counts"], "integral": m["abs_error_integral_counts_s"]}
    rows = []
    for (name, model), by_w in scores.items():
        feasible = {w: c for w, c in by_w.items() if c["feasible"]}
        best = min(feasible, key=lambda w: feasible[w]["J"]) if feasible else None
        rows.append(
            {
                "controller": name,
                "model": model,
                "omega": best,
                "J": None if best is None else round(feasible[best]["J"], 1),
                "feasible_omegas": sorted(feasible),
                "tests": None if best is None else feasible[best]["tests"],
            }
        )
    return rows
