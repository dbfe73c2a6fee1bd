"""Monte Carlo robustness: each controller on plants drawn around the study's plant.

Draws (seeded, stated): every body's masses and inertias scaled together by U(1 - s, 1 + s),
a payload at the end point U(0, payload) kg, each motor's friction (Coulomb and viscous) scaled
by U(1 - f, 1 + f), every body's COG moved by U(-c, c) m per axis in its own frame (its inertia
about the COG kept), and a fresh encoder-noise seed. Each draw runs every controller on every test, as a batch
(:mod:`modelgen.analysis.batch`: serial or on Dask, stored and resumable).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from modelgen.analysis.batch import ResultStore, RunSpec, run_batch, run_spec
from modelgen.analysis.study import Study
from modelgen.control import spec as law_spec
from modelgen.description.plant_file import Friction, PlantProfile
from modelgen.errors import ModelgenError
from modelgen.sim.engines import Engine
from modelgen.sim.simulation import SimulationConfig

STEP_TOLERANCE = 0.01  # the largest relative change of a metric a coarser plant step may make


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


def with_plant_step(config: SimulationConfig, plant_dt: float | None) -> SimulationConfig:
    """``config`` with another plant step, recording at the same times (the decimation scaled)."""
    if plant_dt is None or plant_dt == config.plant_dt:
        return config
    decimation = max(1, int(round(config.decimation * config.plant_dt / plant_dt)))
    return dataclasses.replace(config, plant_dt=plant_dt, decimation=decimation)


def plan_runs(
    study: Study,
    controllers: list[tuple[str, str]],
    draws: Draws,
    base: PlantProfile | None = None,
    tests: tuple[str, ...] | None = None,
    engine: Engine = Engine.PYTHON,
    plant_dt: float | None = None,
) -> list[tuple[int, RunSpec]]:
    """(draw index, spec) for every draw, controller (name, feedforward model) and test; ``engine``:
    the controller step as the CasADi function or the generated C (modelgen.analysis.c_engine);
    ``plant_dt``: the plant's RK4 step if not the study's (see :func:`step_check`)."""
    base = base or study.study_plant
    config = with_plant_step(study.comparison_config, plant_dt)
    out = []
    for k, profile in enumerate(draws.profiles(base, study.robot.n, len(study.robot.data.bodies))):
        for name, model in controllers:
            for test in tests or study.study_plan.tests:
                seed = draws.seed * 100_003 + k
                spec = run_spec(study, name, test, profile, model=model, seed=seed, engine=engine, config=config)
                out.append((k, spec))
    return out


def stiffest(draws: Draws, base: PlantProfile) -> PlantProfile:
    """The draw at the edge that asks most of an integrator: every friction at its top, the lightest
    inertias, no payload."""
    f = base.friction
    if f is not None:
        top = 1 + draws.friction_spread
        f = Friction(tuple(c * top for c in f.coulomb), tuple(v * top for v in f.viscous), f.smoothing)
    return base.with_values(
        name=f"{base.name}-stiffest", friction=f, inertia_scale=base.inertia_scale * (1 - draws.inertia_spread)
    )


def step_check(
    study: Study,
    controllers: list[tuple[str, str]],
    draws: Draws,
    plant_dt: float,
    store: ResultStore,
    client: Any = None,
    tests: tuple[str, ...] | None = None,
    engine: Engine = Engine.PYTHON,
) -> dict[str, Any]:
    """What a coarser plant step changes: every controller and test on the study plant and on the
    stiffest draw, at the study's step and at ``plant_dt``; the largest relative change of |E|max
    and integral |E| per motor (relative to max(|value|, 1 count)). A Monte Carlo study with the
    coarser step is only as good as this number, which its record carries."""
    fine = study.comparison_config
    coarse = with_plant_step(fine, plant_dt)
    pairs = []
    for profile in (study.study_plant, stiffest(draws, study.study_plant)):
        for name, model in controllers:
            for test in tests or study.study_plan.tests:
                a, b = (
                    run_spec(study, name, test, profile, model=model, engine=engine, config=c) for c in (fine, coarse)
                )
                pairs.append((profile.name, name, model, test, a, b))
    fine_results = run_batch([p[4] for p in pairs], store, client).results
    try:
        coarse_results = run_batch([p[5] for p in pairs], store, client).results
    except ModelgenError as exc:
        raise ModelgenError(
            f"--plant-dt {plant_dt:g}: a check run failed at that step ({exc}), where the study's {fine.plant_dt:g} s "
            "ran; refused"
        ) from None
    worst, where = 0.0, ""
    for (label, name, model, test, _, _), ra, rb in zip(pairs, fine_results, coarse_results):
        for key in ("abs_error_max_counts", "abs_error_integral_counts_s"):
            for x, y in zip(ra[key], rb[key]):
                change = abs(y - x) / max(abs(x), 1.0)
                if change > worst:
                    worst, where = change, f"{label} {name} {model} {test} {key}"
    return {
        "plant_dt_s": plant_dt,
        "reference_dt_s": fine.plant_dt,
        "largest_relative_change": worst,
        "where": where,
        "tolerance": STEP_TOLERANCE,
        "runs": len(pairs) * 2,
    }


def summarise(planned: list[tuple[int, RunSpec]], results: list[dict[str, Any]], draws: Draws) -> list[dict]:
    """Per controller and test: percentiles of |E|max and integral |E| per motor, and the share of
    runs that reached a torque limit or left the error bound; with the controller's feedback
    bandwidth read back from the gains its runs had (the same for every draw) and their source."""
    groups: dict[tuple[str, str, str], tuple[RunSpec, list[dict]]] = {}
    for (_, run), m in zip(planned, results):
        groups.setdefault((run.controller, run.model, run.test), (run, []))[1].append(m)
    rows = []
    for (controller, model, test), (run, ms) in groups.items():
        w = law_spec(controller).tuning.bandwidth(json.loads(run.gains_table))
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
                "bandwidth_rad_s": None if w is None else round(w, 4),
                "gains": run.gains_source,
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
    engine: Engine = Engine.PYTHON,
    plant_dt: float | None = None,
) -> dict[str, Any]:
    """Every controller on every draw and test (a resumable batch), summarised. With ``plant_dt``
    the runs use that plant step, after :func:`step_check` has shown it changes no metric by more
    than STEP_TOLERANCE (else an error); the record carries the check."""
    engine = Engine.parse(engine)
    check = None
    if plant_dt is not None and plant_dt != study.comparison_config.plant_dt:
        check = step_check(study, controllers, draws, plant_dt, store, client, tests, engine)
        if check["largest_relative_change"] > STEP_TOLERANCE:
            raise ModelgenError(
                f"--plant-dt {plant_dt:g}: changes {check['where']} by {100 * check['largest_relative_change']:.2f} % "
                f"against {check['reference_dt_s']:g} s (tolerance {100 * STEP_TOLERANCE:g} %); use a smaller step"
            )
    planned = plan_runs(study, controllers, draws, tests=tests, engine=engine, plant_dt=plant_dt)
    report = run_batch([s for _, s in planned], store, client, progress)
    return {
        "draws": draws.__dict__,
        "base_profile": study.study_plant.name,
        "engine": engine.value,
        "plant_dt_s": planned[0][1].config.plant_dt if planned else study.comparison_config.plant_dt,
        "step_check": check,
        "ran": report.ran,
        "reused": report.reused,
        "rows": summarise(planned, report.results, draws),
    }


__all__ = ["Draws", "monte_carlo", "plan_runs", "step_check", "summarise", "with_plant_step"]
