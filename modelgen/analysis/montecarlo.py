"""Monte Carlo robustness: each controller on plants drawn around the study's plant.

Draws (seeded, stated): every body's masses and inertias scaled together by U(1 - s, 1 + s),
a payload at the end point U(0, payload) kg, each motor's friction (Coulomb and viscous) scaled
by U(1 - f, 1 + f), every body's COG moved by U(-c, c) m per axis in its own frame (its inertia
about the COG kept), and a fresh encoder-noise seed. Each draw runs every controller on every test, as a batch
(:mod:`modelgen.analysis.batch`: serial or on Dask, stored and resumable).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from modelgen.analysis.batch import ResultStore, RunSpec, run_batch, run_spec
from modelgen.analysis.study import Study
from modelgen.description.plant_file import Friction, PlantProfile


@dataclass(frozen=True)
class Draws:
    runs: int
    seed: int = 0
    inertia_spread: float = 0.1  # +/- fraction
    payload_kg: float = 1.0  # upper bound
    friction_spread: float = 0.5  # +/- fraction
    cog_spread_m: float = 0.005  # +/- per axis and body
    error_bound_counts: float = 20_000.0  # a run beyond it has left the workspace

    def profiles(self, base: PlantProfile, n: int, bodies: int) -> list[PlantProfile]:
        rng = np.random.default_rng(self.seed)
        out = []
        for k in range(self.runs):
            scale = float(rng.uniform(1 - self.inertia_spread, 1 + self.inertia_spread))
            payload = float(rng.uniform(0.0, self.payload_kg))
            f = base.friction
            if f is not None:
                s = rng.uniform(1 - self.friction_spread, 1 + self.friction_spread, size=n)
                f = Friction(
                    tuple(float(c * x) for c, x in zip(f.coulomb, s)),
                    tuple(float(v * x) for v, x in zip(f.viscous, s)),
                    f.smoothing,
                )
            cog = rng.uniform(-self.cog_spread_m, self.cog_spread_m, size=(bodies, 3))
            if base.cog_shift_m:
                cog = cog + np.array(base.cog_shift_m)
            out.append(
                base.with_values(
                    name=f"{base.name}-draw{k}",
                    friction=f,
                    cog_shift_m=tuple((float(x), float(y), float(z)) for x, y, z in cog),
                    inertia_scale=scale * base.inertia_scale,
                    payload_kg=payload + base.payload_kg,
                )
            )
        return out


def plan_runs(
    study: Study,
    controllers: list[tuple[str, str]],
    draws: Draws,
    base: PlantProfile | None = None,
    tests: tuple[str, ...] | None = None,
    engine: str = "casadi",
) -> list[tuple[int, RunSpec]]:
    """(draw index, spec) for every draw, controller (name, feedforward model) and test; ``engine``:
    the controller step as the CasADi function or the generated C (modelgen.analysis.c_engine)."""
    base = base or study.study_plant
    out = []
    for k, profile in enumerate(draws.profiles(base, study.robot.n, len(study.robot.data.bodies))):
        for name, model in controllers:
            for test in tests or study.study_plan.tests:
                seed = draws.seed * 100_003 + k
                out.append((k, run_spec(study, name, test, profile, model=model, seed=seed, engine=engine)))
    return out


def summarise(planned: list[tuple[int, RunSpec]], results: list[dict[str, Any]], draws: Draws) -> list[dict]:
    """Per controller and test: percentiles of |E|max and integral |E| per motor, and the share of
    runs that reached a torque limit or left the error bound."""
    groups: dict[tuple[str, str, str], list[dict]] = {}
    for (_, spec), m in zip(planned, results):
        groups.setdefault((spec.controller, spec.model, spec.test), []).append(m)
    rows = []
    for (controller, model, test), ms in groups.items():
        emax = np.array([m["abs_error_max_counts"] for m in ms])
        eint = np.array([m["abs_error_integral_counts_s"] for m in ms])
        sat = np.array([max(m["torque_saturation_pct"]) > 0 for m in ms])
        out = np.max(emax, axis=1) > draws.error_bound_counts
        rows.append(
            {
                "controller": controller,
                "model": model,
                "test": test,
                "runs": len(ms),
                "max_percentiles": {str(p): np.percentile(emax, p, axis=0).round(1).tolist() for p in (5, 50, 95)},
                "integral_percentiles": {str(p): np.percentile(eint, p, axis=0).round(2).tolist() for p in (5, 50, 95)},
                "max_samples": emax.round(1).tolist(),
                "at_torque_limit_pct": round(100 * float(np.mean(sat)), 1),
                "saturated_samples_pct_median": round(
                    float(np.median([max(m["torque_saturation_pct"]) for m in ms])), 1
                ),
                "beyond_error_bound_pct": round(100 * float(np.mean(out)), 1),
            }
        )
    return rows


def monte_carlo(
    study: Study,
    controllers: list[tuple[str, str]],
    draws: Draws,
    store: ResultStore,
    client: Any = None,
    progress: Callable[[int, int], None] | None = None,
    tests: tuple[str, ...] | None = None,
    engine: str = "casadi",
) -> dict[str, Any]:
    """Every controller on every draw and test (a resumable batch), summarised."""
    planned = plan_runs(study, controllers, draws, tests=tests, engine=engine)
    report = run_batch([s for _, s in planned], store, client, progress)
    return {
        "draws": draws.__dict__,
        "base_profile": study.study_plant.name,
        "engine": engine,
        "ran": report.ran,
        "reused": report.reused,
        "rows": summarise(planned, report.results, draws),
    }


__all__ = ["Draws", "monte_carlo", "plan_runs", "summarise"]
