"""Sensitivity of a zone controller to Delta, Gamma and the Psi radius (the thesis's further work),
and Controller 2's transition band (ours: the thesis gives the transitions' direction, not their width).

Each parameter the controller's table has is scaled by each factor, one at a time (the others at the
data file's values; for Controller 2 Circles 1 and 2 scale with the Psi radius), and the controller runs every test
on the study plant with the experiment's time scaling: a batch of independent runs
(:mod:`modelgen.analysis.batch`, serial or on Dask, stored and resumable).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from modelgen.analysis.batch import ResultStore, run_batch, run_spec
from modelgen.analysis.study import Study
from modelgen.analysis.tuning import scaled_fields

PARAMETERS = {
    "delta": ("delta",),
    "gamma": ("gamma",),
    "psi_radius": ("psi_radius", "psi_inner", "psi_outer"),
    "band": ("band",),
}


def sensitivity(
    study: Study,
    controller: str,
    factors: tuple[float, ...],
    store: ResultStore,
    client: Any = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[dict[str, Any]]:
    """One row per (parameter, factor): the summed integral |E| and the largest |E|max per test; a
    scaled value the law's table refuses (Controller 2's band above 1) is a row with ``skipped``
    saying why, and no runs."""
    from modelgen.control.laws import check_gains
    from modelgen.errors import DescriptionError

    plant = study.study_plant
    base = study.experiment_gains(plant)
    planned = []
    skipped = []
    for name, fields in PARAMETERS.items():
        if fields[0] not in base.table(controller):
            continue
        for factor in factors:
            table = scaled_fields(base.table(controller), fields, factor)
            gains = base.with_table(controller, table, note=f"{name} x{factor}")
            try:
                check_gains(study.robot, gains)
            except DescriptionError as exc:
                skipped.append({"parameter": name, "factor": factor, "skipped": str(exc).split(": ", 1)[-1]})
                continue
            for test in study.study_plan.tests:
                planned.append(((name, factor, test), run_spec(study, controller, test, plant, gains=gains)))
    report = run_batch([s for _, s in planned], store, client, progress)
    rows: dict[tuple[str, float], dict[str, Any]] = {}
    for ((name, factor, test), _), m in zip(planned, report.results):
        row = rows.setdefault((name, factor), {"parameter": name, "factor": factor, "tests": {}})
        row["tests"][test] = {
            "integral_sum": round(float(np.sum(m["abs_error_integral_counts_s"])), 1),
            "max": round(float(max(m["abs_error_max_counts"])), 1),
            "chattering_max": round(float(max(m["chattering_Nm_per_s"])), 1),
        }
    return list(rows.values()) + skipped


__all__ = ["PARAMETERS", "sensitivity"]
