"""A vibration study (issue 23): does a structural mode per drive explain what the rigid-plus-actuator
plant does not, in particular the thesis's Controller 2 nearly halving Controller 1's elbow error?

Two steps, both on the study profile (the calibrated plant) with the plant file's [vibration] plan:

1. **Fit.** A torsional mode per drive (``torsion`` element: rotor, spring, damper) is added to the
   study profile and its frequency and damping ratio per drive are fitted on the calibrated
   controller's measured column alone (PID: 21 numbers), by the calibration's bounded least squares,
   everything else of the profile and the calibrated PID gains kept. The fit's J is compared with the
   profile's own (no mode) by the paired difference over the entries: whether the data ask for a mode.
2. **Sweep.** One drive's mode frequency is stepped through the plan's grid, the other drives at
   their fitted modes, and every comparison law runs at each step; the table gives, per frequency,
   the fitted column's J and each law's elbow-style |E|max of the swept motor beside the ratio of two
   laws (Controller 2 over Controller 1 for the SPRINTA), next to the measured ratio.

The modes' frequencies are those of rotor and arm free on the spring, the arm's inertia taken as the
simplified model's constant M_ii (what the tuning rule takes): ``calibration.mode_of``. Nothing here
reads the predicted laws' measured numbers except to print them beside the simulated ones.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from modelgen.analysis.calibration import (
    Calibration,
    Entry,
    arm_inertia,
    calibrate,
    column,
    column_requests,
    log_errors,
    misfit,
    mode_spring,
)
from modelgen.analysis.study import Study
from modelgen.analysis.uncertainty import paired_difference
from modelgen.description.plant_file import CalibrationPlan, FitParameter, PlantProfile, Torsion, VibrationPlan
from modelgen.errors import ModelgenError


def with_modes(
    study: Study, profile: PlantProfile, plan: VibrationPlan, frequencies: list[float], ratios: list[float]
) -> PlantProfile:
    """``profile`` with a torsional mode per drive at these frequencies (Hz) and damping ratios."""
    arm = arm_inertia(study)
    springs = [
        mode_spring(f, z, rotor, a) for f, z, rotor, a in zip(frequencies, ratios, plan.rotor_inertia, arm, strict=True)
    ]
    torsion = Torsion(tuple(k for k, _ in springs), tuple(c for _, c in springs), plan.rotor_inertia)
    return profile.with_values(torsion=torsion)


def mode_parameters(plan: VibrationPlan, n: int) -> tuple[FitParameter, ...]:
    return tuple(
        FitParameter(kind, *bounds, motor=i)
        for i in range(n)
        for kind, bounds in (("torsion_frequency_hz", plan.frequency_hz), ("torsion_damping_ratio", plan.damping_ratio))
    )


@dataclass
class ModeFit:
    calibration: Calibration  # the modes' fit (its best: frequencies and ratios, J, entries, trace)
    base_entries: list[Entry]  # the study profile's column without a mode
    base_cost: float
    improvement: float  # J without the modes minus J with them, paired over the entries
    improvement_se: float
    frequencies: list[float]  # Hz per motor, fitted
    ratios: list[float]

    @property
    def decided(self) -> bool:
        """Whether the modes lower J by more than two standard errors: the data ask for them."""
        return self.improvement > 2 * self.improvement_se

    def to_dict(self) -> dict[str, Any]:
        fit = self.calibration.best
        return {
            "frequencies_hz": self.frequencies,
            "damping_ratios": self.ratios,
            "cost": fit.cost,
            "cost_without_modes": self.base_cost,
            "improvement": self.improvement,
            "improvement_se": self.improvement_se,
            "decided_by_the_data": self.decided,
            "converged": fit.converged,
            "starts": fit.starts,
            "evaluations": len(fit.evaluations),
            "trace": [j for _, j in fit.evaluations],
            "at_bound": fit.at_bound,
            "time_scaling": fit.time_scaling,
        }


def fit_modes(study: Study, plan: VibrationPlan, progress: Callable[[str, int, float], None] | None = None) -> ModeFit:
    """Step 1: the drives' modes fitted on the calibrated controller's column (the module's docstring)."""
    calibration = study.plant_file.calibration
    if calibration is None:
        raise ModelgenError(f"{study.plant_file.source}: a vibration study fits on the [calibration]'s column")
    n = study.robot.n
    base = study.plant_file.profile()
    gains = study.experiment_gains(base, "own")  # the calibrated controller's fitted gains
    scaling = study.experiment_scaling(base) or study.study_plan.trajectory.time_scaling
    start = with_modes(study, base, plan, [plan.start_frequency_hz] * n, [plan.start_damping_ratio] * n)
    fit_plan = CalibrationPlan(
        base.name,
        mode_parameters(plan, n),
        budget=plan.budget,
        controller=calibration.controller,
        time_scalings=(scaling,),
        method="least_squares",
        starts=plan.starts,
        tolerance=plan.tolerance,
    )
    cal = calibrate(study, fit_plan, progress=progress, start=start, gains=gains)
    cal.profile = cal.profile.with_values(
        name=f"{base.name}+modes",
        note=f"{base.name} with a torsional mode per drive fitted on the {calibration.controller} column "
        f"(J = {cal.best.cost:.4f})",
    )
    base_entries = column(study, calibration.controller, base, gains, scaling, None)
    d, se = paired_difference(log_errors(base_entries), log_errors(cal.best.entries))
    values = cal.best.values
    return ModeFit(
        cal,
        base_entries,
        misfit(base_entries),
        d,
        se,
        [values[f"torsion_frequency_hz[{i}]"] for i in range(n)],
        [values[f"torsion_damping_ratio[{i}]"] for i in range(n)],
    )


@dataclass
class SweepPoint:
    frequency_hz: float
    fitted_cost: float  # J of the calibrated controller's column on this plant
    entries: dict[str, list[Entry]]  # law -> its entries on this plant
    ratio: dict[str, float] = field(default_factory=dict)  # test -> |E|max of laws[1] / laws[0], swept motor


def mode_sweep(
    study: Study,
    plan: VibrationPlan,
    fitted: ModeFit,
    laws: tuple[str, ...],
    ratio_of: tuple[str, str],
) -> list[SweepPoint]:
    """Step 2: the swept motor's mode frequency stepped through the plan's grid (its fitted damping
    ratio and the other drives' fitted modes kept); at each, the calibrated controller's column and
    every law of ``laws`` (simplified model, the study's footing) on every test."""
    calibration = study.plant_file.calibration
    assert calibration is not None
    base = study.plant_file.profile()
    scaling = fitted.calibration.best.time_scaling
    fitted_law = calibration.controller
    # the fitted law at its fitted gains, the others at the study's footing (as the prediction)
    shared = study.experiment_gains(base)
    gains = {fitted_law: study.experiment_gains(base, "own")} | {c: shared for c in laws if c != fitted_law}
    m = plan.sweep_motor
    plants = []
    for f in plan.sweep_hz:
        freqs = list(fitted.frequencies)
        freqs[m] = f
        plants.append((f, with_modes(study, base, plan, freqs, fitted.ratios)))
    requests = [
        r
        for _, profile in plants
        for c, g in gains.items()
        for r in column_requests(study, c, profile, g, scaling, None)
    ]
    study.prefetch(requests)
    points = []
    try:
        for f, profile in plants:
            entries = {c: column(study, c, profile, g, scaling, None) for c, g in gains.items()}
            point = SweepPoint(f, misfit(entries[fitted_law]), entries)
            a, b = ratio_of
            for test in study.study_plan.tests:
                ea, eb = (
                    next(e for e in entries[x] if e.test == test and e.metric == "max" and e.motor == m) for x in (a, b)
                )
                point.ratio[test] = eb.simulated / ea.simulated
            points.append(point)
    finally:
        study.forget(requests)
    return points


def measured_ratio(study: Study, motor: int, ratio_of: tuple[str, str]) -> dict[str, float]:
    """The measured |E|max ratio of the two laws on ``motor``, per test (for printing beside the sweep)."""
    a, b = ratio_of
    out = {}
    for test in study.study_plan.tests:
        table = study.study_plan.measured[test]["max"]
        if a in table and b in table:
            out[test] = table[b][motor] / table[a][motor]
    return out


RATIO_MATCH = 1.25  # a swept frequency "reproduces" the measured ratio within this factor on every test


def vibration_body(
    study: Study,
    plan: VibrationPlan,
    fitted: ModeFit,
    points: list[SweepPoint],
    ratio_of: tuple[str, str],
    measured: dict[str, float],
) -> dict[str, Any]:
    """The vibration study's record body, with its summary lines (what the CLI prints and the report
    says) computed from the numbers, never written by hand."""
    m = plan.sweep_motor
    a, b = ratio_of
    fit = fitted.calibration.best
    modes = ", ".join(
        f"q{i + 1} {f:.3g} Hz (damping {z:.3g})" for i, (f, z) in enumerate(zip(fitted.frequencies, fitted.ratios))
    )
    lines = [
        f"modes fitted on the {fitted.calibration.plan.controller} column ({fit.time_scaling} demands, "
        f"{len(fit.evaluations)} evaluations, "
        + ("converged" if fit.converged else "NOT converged within the budget")
        + f"): {modes}"
        + (f"; at a bound of its range: {', '.join(fit.at_bound)}" if fit.at_bound else ""),
        f"J with the modes {fit.cost:.4f}, without {fitted.base_cost:.4f}: lower by {fitted.improvement:+.4f} "
        f"+- {fitted.improvement_se:.4f} (paired over the entries): "
        + (
            "the data ask for the modes"
            if fitted.decided
            else "NOT decided by the data: the column does not ask for a mode"
        ),
        f"sweep of q{m + 1}'s mode, the other drives at their fitted modes; {b}/{a} |E|max on q{m + 1} "
        "per test, measured: " + ", ".join(f"{t} {r:.2f}" for t, r in measured.items()),
    ]
    tests = list(study.study_plan.tests)
    for p in points:
        lines.append(
            f"  {p.frequency_hz:7.3g} Hz  {fitted.calibration.plan.controller} J {p.fitted_cost:.4f}  "
            + "  ".join(f"{t} {p.ratio[t]:.2f}" for t in tests)
        )
    matching = [
        p.frequency_hz
        for p in points
        if measured and all(1 / RATIO_MATCH <= p.ratio[t] / measured[t] <= RATIO_MATCH for t in measured)
    ]
    lowest = min(((p.ratio[t], p.frequency_hz, t) for p in points for t in tests), default=None)
    if matching:
        verdict = (
            f"At {', '.join(f'{f:g}' for f in matching)} Hz the simulated {b}/{a} ratio on q{m + 1} is within a factor "
            f"{RATIO_MATCH:g} of the measured one on every test: a mode there reproduces the ratio in simulation "
            "(whether the robot has such a mode, the thesis does not say)."
        )
    else:
        verdict = (
            f"At no swept frequency ({plan.sweep_hz[0]:g}-{plan.sweep_hz[-1]:g} Hz) is the simulated {b}/{a} ratio on "
            f"q{m + 1} within a factor {RATIO_MATCH:g} of the measured one on every test"
            + (f" (lowest {lowest[0]:.2f}, {lowest[2]} at {lowest[1]:g} Hz)" if lowest else "")
            + ": a torsional mode of this drive does not reproduce the thesis's difference between the two laws."
        )
    lines.append(verdict)

    def entries(es: list[Entry]) -> list[dict[str, Any]]:
        return [e.__dict__ | {"ratio": e.ratio} for e in es]

    return {
        "fit": fitted.to_dict(),
        "rotor_inertia": list(plan.rotor_inertia),
        "sweep_motor": m + 1,
        "ratio_of": list(ratio_of),
        "measured_ratio": measured,
        "ratio_match": RATIO_MATCH,
        "matching_hz": matching,
        "verdict": verdict,
        "summary": lines,
        "rows": [  # the sweep, one row per frequency
            {
                "frequency_hz": p.frequency_hz,
                "fitted_cost": p.fitted_cost,
                "ratio": p.ratio,
                "entries": {c: entries(es) for c, es in p.entries.items()},
            }
            for p in points
        ],
    }


__all__ = [
    "RATIO_MATCH",
    "vibration_body",
    "ModeFit",
    "SweepPoint",
    "fit_modes",
    "measured_ratio",
    "mode_parameters",
    "mode_sweep",
    "with_modes",
]
