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
Zone values (Gamma, Delta, Psi, factors) are kept from the data file by this search;
:func:`fair_tuning` (`modelgen fairtune`) searches them as a second axis.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from modelgen.analysis.study import RunRequest, Study
from modelgen.control import spec
from modelgen.sim.simulation import SimulationConfig

GOLDEN = (math.sqrt(5) - 1) / 2

# Why 50: the thesis states no limit and reports that its controllers' high-frequency torque caused no
# vibration. The number is ours; its meaning is what a drive would have to follow: the total variation
# per second of a full-scale torque sine at f is 4 f tau_max, so 50 tau_max/s is a full-scale torque
# oscillation at 12.5 Hz, or one of +-10 % of the limit at 125 Hz. The rankings are shown under it
# x0.5, x1, x2 and without it (ranking_under), so that a reader sees what the choice depends on.
CHATTER_LIMIT = 50.0
CHATTER_BASIS = (
    "ours, not the thesis's (it reports no vibration from the controllers' high-frequency torque): 50 torque "
    "limits per second of torque total variation, what a full-scale torque sine at 12.5 Hz (4 f tau_max) or a "
    "+-10 % one at 125 Hz demands of the drive"
)
LIMIT_FACTORS: tuple[float | None, ...] = (0.5, 1.0, 2.0, None)  # None: no chattering limit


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
    law's tuning rule on the eq. 96 average inertia; fields the rule does not set are kept from ``base``."""
    return study.rule_table(name, omega, scale, base)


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
    chatter_limit: float = CHATTER_LIMIT,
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
            m = study.run(RunRequest(name, test, model, 1.0, config, candidate), keep=False).metrics
            J_test, feasible = _score(m, limits, chatter_limit)
            if not feasible:
                J = math.inf
                break
            J += J_test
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


def scaled_fields(table: dict[str, Any], fields: tuple[str, ...], factor: float) -> dict[str, Any]:
    """``table`` with each of ``fields`` it has (a number or a list of numbers) multiplied by ``factor``."""
    out = dict(table)
    for f in fields:
        if f in out:
            v = out[f]
            out[f] = [float(x) * factor for x in v] if isinstance(v, list) else float(v) * factor
    return out


# the second stage's budget: its factors on the law's second axis, or as many bandwidths between the
# best one's grid neighbours (offsets in grid steps; mirrored below when the best is the cap)
SECOND_FACTORS = (0.5, 0.71, 1.41, 2.0)
_REFINE_OFFSETS = (-0.375, -0.125, 0.125, 0.375)


def _refined(grid: tuple[float, ...], w: float, count: int) -> list[float]:
    i = grid.index(w)
    step = math.log(grid[min(i + 1, len(grid) - 1)] / grid[max(i - 1, 0)]) / (2 if 0 < i < len(grid) - 1 else 1)
    offsets = _REFINE_OFFSETS[:count] if i < len(grid) - 1 else tuple(o - 0.5 for o in _REFINE_OFFSETS[:count])
    return [w * math.exp(o * step) for o in offsets]


def _score(m: Mapping[str, Any], limits: np.ndarray, chatter_limit: float) -> tuple[float, bool]:
    """A run's summed integral |E| and whether it is usable: |E| within 20 000 counts and every
    motor's chattering within ``chatter_limit`` torque limits per second (both searches' test)."""
    feasible = max(m["abs_error_max_counts"]) <= 20_000 and not np.any(
        np.array(m["chattering_Nm_per_s"]) > chatter_limit * limits
    )
    return float(np.sum(m["abs_error_integral_counts_s"])), feasible


def fair_tuning(
    study: Study,
    laws: list[tuple[str, str]],
    plant: Any,
    store: Any,
    client: Any = None,
    grid: tuple[float, ...] = (10.0, 13.6, 18.4, 25.0, 33.9, 46.0, 62.5, 76.54),
    chatter_limit: float = CHATTER_LIMIT,
    progress: Callable[[int, int], None] | None = None,
    second_factors: tuple[float, ...] = SECOND_FACTORS,
) -> list[dict[str, Any]]:
    """Every (law, feedforward model) on ``plant`` with the same budget of len(grid) +
    len(second_factors) candidates, each run on every test, in two batches of independent runs.

    1. Its gains by its law's rule at each bandwidth of ``grid`` (log-spaced up to the cap, the
       data file's w); a grid, not a golden-section search, so that an infeasible start cannot send
       the search the wrong way.
    2. At the best bandwidth of stage 1 (the smallest J if none is feasible), the law's
       ``second_axis`` fields (fixed bounds k, the adaptation rate, or the zone sizes Gamma, Delta and
       the Psi circles together) scaled by each of ``second_factors``; a law without one refines
       the bandwidth with as many candidates between the best one's grid neighbours.

    The choice is the candidate with the smallest summed integral |E| dt among those that keep |E|
    below 20 000 counts and every motor's chattering below ``chatter_limit`` torque limits per
    second."""
    from modelgen.analysis.batch import run_batch, run_spec

    gains = study.default_gains
    tests = study.study_plan.tests
    limits = study.robot.torque_limits
    # (law, model) -> candidate label -> {"omega", "factor", "table"}
    candidates: dict[tuple[str, str], dict[tuple[float, float], dict[str, Any]]] = {}

    def evaluate(batch: list[tuple[tuple[str, str], float, float]]) -> None:
        planned = []
        for (name, model), w, factor in batch:
            base = gains.table(name)
            table = scaled_fields(rule_table(study, name, w, 1.0, base), spec(name).second_axis, factor)
            candidate = gains.with_table(name, table, note=f"w = {w:.4g}, x{factor:g}")
            for test in tests:
                run = run_spec(study, name, test, plant, model=model, gains=candidate)
                planned.append((((name, model), w, factor, table, test), run))
        report = run_batch([s for _, s in planned], store, client, progress)
        for (key, w, factor, table, test), m in zip((p for p, _ in planned), report.results):
            cell = candidates.setdefault(key, {}).setdefault(
                (w, factor), {"omega": w, "factor": factor, "table": table, "J": 0.0, "feasible": True, "tests": {}}
            )
            J, ok = _score(m, limits, chatter_limit)
            cell["J"] += J
            cell["feasible"] = cell["feasible"] and ok
            cell["tests"][test] = {"max": m["abs_error_max_counts"], "integral": m["abs_error_integral_counts_s"]}
            ratio = float(np.max(np.array(m["chattering_Nm_per_s"]) / limits))
            cell["chatter_ratio"] = max(cell.get("chatter_ratio", 0.0), ratio)
            cell["error_max"] = max(cell.get("error_max", 0.0), float(max(m["abs_error_max_counts"])))

    evaluate([(law, w, 1.0) for law in laws for w in grid])
    second = []
    for law in laws:
        if not second_factors:
            break
        cells = candidates[law]
        feasible = [c for c in cells.values() if c["feasible"]]
        start = min(feasible or cells.values(), key=lambda c: c["J"])
        if spec(law[0]).second_axis:
            second += [(law, start["omega"], f) for f in second_factors]
        else:
            second += [(law, w, 1.0) for w in _refined(grid, start["omega"], len(second_factors))]
    if second:
        evaluate(second)
    rows = []
    for (name, model), cells in candidates.items():
        feasible = [c for c in cells.values() if c["feasible"]]
        best = min(feasible, key=lambda c: c["J"]) if feasible else None
        rows.append(
            {
                "controller": name,
                "model": model,
                "candidates": len(cells),
                "second_axis": list(spec(name).second_axis),
                "omega": None if best is None else best["omega"],
                "factor": None if best is None else best["factor"],
                "J": None if best is None else round(best["J"], 1),
                "feasible_omegas": sorted({c["omega"] for c in feasible if c["factor"] == 1.0}),
                "feasible_candidates": len(feasible),
                "table": None if best is None else best["table"],
                "tests": None if best is None else best["tests"],
                # every candidate's score and limits, so that the choice under another chattering limit
                # can be read off the same runs (:func:`ranking_under`)
                "all_candidates": [
                    {
                        "omega": c["omega"],
                        "factor": c["factor"],
                        "J": round(c["J"], 1),
                        "chatter_ratio": round(c["chatter_ratio"], 2),
                        "error_max": round(c["error_max"], 1),
                    }
                    for c in cells.values()
                ],
            }
        )
    return rows


def ranking_under(rows: list[dict[str, Any]], chatter_limit: float | None) -> list[dict[str, Any]]:
    """Each law's best candidate (smallest J) among the same evaluated candidates with |E| within 20 000
    counts and chattering within ``chatter_limit`` torque limits per second (None: no chattering
    limit), best first; a law with none feasible last, with candidate None. The candidates are those
    the search evaluated under its own limit: its second stage is not re-run."""
    out = []
    for r in rows:
        ok = [
            c
            for c in r.get("all_candidates", [])
            if c["error_max"] <= 20_000 and (chatter_limit is None or c["chatter_ratio"] <= chatter_limit)
        ]
        out.append(
            {
                "controller": r["controller"],
                "model": r["model"],
                "candidate": min(ok, key=lambda c: c["J"]) if ok else None,
            }
        )
    return sorted(out, key=lambda x: (x["candidate"] is None, x["candidate"]["J"] if x["candidate"] else 0.0))


def excluded_by_limit(rows: list[dict[str, Any]], chatter_limit: float) -> list[dict[str, Any]]:
    """Every candidate within 20 000 counts that the chattering limit excluded, with its score."""
    return [
        {"controller": r["controller"], "model": r["model"], **c}
        for r in rows
        for c in r.get("all_candidates", [])
        if c["error_max"] <= 20_000 and c["chatter_ratio"] > chatter_limit
    ]
