"""Calibrating the reference plant on the real robot's PID column, and predicting the other controllers.

The thesis measured each controller on its robot (tables 2-4: |E|max and integral |E| dt per
motor, the Cartesian deviation, per test). The plant's unknowns (friction, the current loop,
the delay, ...; the plant file's ``[calibration]`` table lists which, with bounds) are fitted so
that the simulated column of one controller (PID) matches the thesis's, entry by entry:

    J = mean over entries of log(simulated / measured)^2

a scale-free misfit (the entries span 7 mm to 10 000 counts). The search is Nelder-Mead in the
unit box (log-spaced between positive bounds) from the start profile's values, with a stated
budget of closed-loop evaluations of the whole column, once per candidate time scaling; the time
scaling with the smallest J on the PID column is kept. The other controllers are then run on
the calibrated plant *without refitting*: a prediction, reported entry by entry as simulated /
measured, with the orderings the thesis's numbers show and whether the prediction keeps them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from modelgen.analysis.study import Footing, RunRequest, Study
from modelgen.analysis.tuning import rule_table
from modelgen.control import spec
from modelgen.description import Gains
from modelgen.description.plant_file import CalibrationPlan, FitParameter, Friction, PlantProfile
from modelgen.errors import ModelgenError

UncertaintyMethod = Literal["profile", "linearised"]


@dataclass
class Entry:
    test: str
    metric: str  # "max", "integral" or "cartesian"
    motor: int | None
    simulated: float
    measured: float

    @property
    def ratio(self) -> float:
        return self.simulated / self.measured if self.measured else math.inf

    @property
    def label(self) -> str:
        return f"{self.test} {self.metric}" + ("" if self.motor is None else f" q{self.motor + 1}")


@dataclass
class Fit:
    time_scaling: str
    values: dict[str, float]
    cost: float
    entries: list[Entry]
    evaluations: list[tuple[list[float], float]] = field(default_factory=list)
    method: str = "nelder_mead"
    converged: bool | None = None  # least_squares: the best start met the tolerance (None: not asked)
    starts: list[dict[str, Any]] = field(default_factory=list)  # per start: J, evaluations, status
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)  # each parameter's search range
    at_bound: list[str] = field(default_factory=list)  # parameters the fit left at a bound of their range


@dataclass
class Calibration:
    plan: CalibrationPlan
    fits: list[Fit]
    best: Fit
    profile: PlantProfile  # the calibrated plant
    gains: Gains  # the data file's gains with the calibrated controller's, if its gains were fitted
    numbers: int  # fitted numbers (entries)
    choice: str = ""  # why best's time scaling was chosen (choose_time_scaling)

    def to_dict(self) -> dict[str, Any]:
        def fit(f: Fit) -> dict[str, Any]:
            return {
                "time_scaling": f.time_scaling,
                "values": f.values,
                "cost": f.cost,
                "evaluations": len(f.evaluations),
                "method": f.method,
                "converged": f.converged,
                "starts": f.starts,
                "bounds": f.bounds,
                "at_bound": f.at_bound,
                "trace": [j for _, j in f.evaluations],
                "entries": [e.__dict__ | {"ratio": e.ratio} for e in f.entries],
            }

        return {
            "controller": self.plan.controller,
            "parameters": [p.label for p in self.plan.parameters],
            "numbers": self.numbers,
            "budget": self.plan.budget,
            "fits": [fit(f) for f in self.fits],
            "chosen_time_scaling": self.best.time_scaling,
            "chosen_because": self.choice,
        }


def apply(
    study: Study,
    start: PlantProfile,
    gains: Gains,
    controller: str,
    params: tuple[FitParameter, ...],
    values: list[float],
) -> tuple[PlantProfile, Gains]:
    """The start profile and gains with the fitted parameters set to ``values``."""
    profile, table = start, None
    for p, v in zip(params, values):
        fit = FITTERS[p.kind]
        if fit.needs is not None and fit.needs(start) is None:
            raise ModelgenError(f"calibration: {p.label} needs {fit.needs_what} in the start profile")
        if fit.apply_profile is not None:
            profile = fit.apply_profile(profile, start, p, float(v), study)
        if fit.apply_gains is not None:
            table = fit.apply_gains(study, controller, float(v), gains)
    if table is not None:
        gains = gains.with_table(controller, table, note="calibrated")
    return profile, gains


def _start_value(p: FitParameter, start: PlantProfile, study: Study, controller: str) -> float:
    return FITTERS[p.kind].start_value(p, start, study, controller)


def _set_coulomb(profile: PlantProfile, start: PlantProfile, p: FitParameter, v: float, study: Study) -> PlantProfile:
    n = study.robot.n
    f = profile.friction or Friction(tuple([0.0] * n), tuple([0.0] * n))
    c = list(f.coulomb)
    assert p.motor is not None, "a coulomb parameter names its motor (checked when read)"
    c[p.motor] = v
    return profile.with_values(friction=Friction(tuple(c), f.viscous, f.smoothing))


def _set_viscous_scale(
    profile: PlantProfile, start: PlantProfile, p: FitParameter, v: float, study: Study
) -> PlantProfile:
    f0 = start.friction
    assert f0 is not None  # Fitter.needs
    f = profile.friction or f0
    return profile.with_values(friction=Friction(f.coulomb, tuple(v * x for x in f0.viscous), f.smoothing))


def _pid_bandwidth_start(p: FitParameter, start: PlantProfile, study: Study, controller: str) -> float:
    """The data file's gains read back through the rule (kp = M w^2)."""
    mass = study.family["eq96"].mass
    assert mass is not None
    kp = np.array(study.default_gains.table(controller)["kp"], dtype=float)
    return float(np.sqrt(kp[0] / mass[0, 0]))


@dataclass(frozen=True)
class Fitter:
    """How a calibration parameter kind (plant_file.FIT_KINDS) sets its value and where it starts."""

    start_value: Callable[[FitParameter, PlantProfile, Study, str], float]
    apply_profile: Callable[[PlantProfile, PlantProfile, FitParameter, float, Study], PlantProfile] | None = None
    apply_gains: Callable[[Study, str, float, Gains], dict] | None = None
    needs: Callable[[PlantProfile], Any] | None = None  # the start profile's element it scales
    needs_what: str = ""
    # the value a calibrated profile and gains hold (the inverse of apply): (p, profile, start, gains, ctl, study)
    read: Callable[[FitParameter, PlantProfile, PlantProfile, Gains, str, Study], float] | None = None


def _mode_fitter(which: int, field: str) -> Fitter:
    """A drive's torsional mode's frequency (which 0) or damping ratio (1), the other kept."""
    return Fitter(
        lambda p, start, study, ctl: _mode(start, study, p)[which],
        lambda profile, start, p, v, study: _set_mode(profile, study, p, **{field: v}),
        needs=lambda s: s.torsion,
        needs_what="a torsion element",
        read=lambda p, prof, start, gains, ctl, study: _mode(prof, study, p)[which],
    )


# one entry per kind the plant file may name (the keys are plant_file.FIT_KINDS', tested)
FITTERS: dict[str, Fitter] = {
    "coulomb": Fitter(
        lambda p, start, study, ctl: (
            start.friction.coulomb[p.motor] if start.friction and p.motor is not None else p.lower
        ),
        _set_coulomb,
        read=lambda p, prof, start, gains, ctl, study: prof.friction.coulomb[p.motor] if prof.friction else 0.0,  # type: ignore[index]
    ),
    "viscous_scale": Fitter(
        lambda p, start, study, ctl: 1.0,
        _set_viscous_scale,
        needs=lambda s: s.friction,
        needs_what="friction",
        read=lambda p, prof, start, gains, ctl, study: _viscous_scale(prof, start),
    ),
    "amplifier_bandwidth_hz": Fitter(
        lambda p, start, study, ctl: start.amplifier_bandwidth_hz or p.upper,
        lambda profile, start, p, v, study: profile.with_values(amplifier_bandwidth_hz=v),
        needs=lambda s: s.amplifier_bandwidth_hz,
        needs_what="an amplifier",
        read=lambda p, prof, start, gains, ctl, study: float(prof.amplifier_bandwidth_hz or p.upper),
    ),
    "delay_fraction": Fitter(
        lambda p, start, study, ctl: start.delay_fraction,
        lambda profile, start, p, v, study: profile.with_values(delay_fraction=v),
        read=lambda p, prof, start, gains, ctl, study: float(prof.delay_fraction),
    ),
    "torque_drop": Fitter(
        lambda p, start, study, ctl: start.torque_drop_at_velocity_limit,
        lambda profile, start, p, v, study: profile.with_values(torque_drop_at_velocity_limit=v),
        read=lambda p, prof, start, gains, ctl, study: float(prof.torque_drop_at_velocity_limit),
    ),
    "torsion_frequency_hz": _mode_fitter(0, "frequency_hz"),
    "torsion_damping_ratio": _mode_fitter(1, "damping_ratio"),
    "pid_bandwidth": Fitter(
        _pid_bandwidth_start,
        apply_gains=lambda study, ctl, v, gains: rule_table(study, ctl, v, 1.0, gains.table(ctl)),
        read=lambda p, prof, start, gains, ctl, study: float(spec(ctl).tuning.bandwidth(gains.table(ctl)) or p.upper),
    ),
}


def arm_inertia(study: Study) -> np.ndarray:
    """Each motor coordinate's arm inertia as the tuning rule takes it: the simplified model's constant
    diagonal M (eq. 96), kg m^2 (kg for a linear motor)."""
    mass = study.family["eq96"].mass
    assert mass is not None
    return np.diag(np.asarray(mass, dtype=float)).copy()


def mode_of(stiffness: float, damping: float, rotor: float, arm: float) -> tuple[float, float]:
    """A drive's torsional mode, rotor and arm free on the spring: its frequency (Hz) and damping ratio."""
    reduced = rotor * arm / (rotor + arm)
    return math.sqrt(stiffness / reduced) / (2 * math.pi), damping / (2 * math.sqrt(stiffness * reduced))


def mode_spring(frequency_hz: float, damping_ratio: float, rotor: float, arm: float) -> tuple[float, float]:
    """The spring and damper (N m/rad, N m s/rad) that give a drive's mode this frequency and damping
    ratio (the inverse of mode_of)."""
    reduced = rotor * arm / (rotor + arm)
    stiffness = reduced * (2 * math.pi * frequency_hz) ** 2
    return stiffness, 2 * damping_ratio * math.sqrt(stiffness * reduced)


def _mode(profile: PlantProfile, study: Study, p: FitParameter) -> tuple[float, float]:
    t = profile.torsion
    assert t is not None and p.motor is not None  # Fitter.needs; a per-motor kind (checked when read)
    arm = arm_inertia(study)[p.motor]
    return mode_of(t.stiffness[p.motor], t.damping[p.motor], t.motor_inertia[p.motor], arm)


def _set_mode(
    profile: PlantProfile,
    study: Study,
    p: FitParameter,
    frequency_hz: float | None = None,
    damping_ratio: float | None = None,
) -> PlantProfile:
    """One drive's mode set to a frequency or a damping ratio, the other kept."""
    t = profile.torsion
    assert t is not None and p.motor is not None
    i, arm = p.motor, arm_inertia(study)[p.motor]
    f, z = mode_of(t.stiffness[i], t.damping[i], t.motor_inertia[i], arm)
    f = frequency_hz if frequency_hz is not None else f
    z = damping_ratio if damping_ratio is not None else z
    k, c = mode_spring(f, z, t.motor_inertia[i], arm)
    stiffness, damping = list(t.stiffness), list(t.damping)
    stiffness[p.motor], damping[p.motor] = k, c
    return profile.with_values(torsion=dataclasses.replace(t, stiffness=tuple(stiffness), damping=tuple(damping)))


def _viscous_scale(profile: PlantProfile, start: PlantProfile) -> float:
    """The one scale between a profile's viscous friction and the start profile's."""
    assert profile.friction is not None and start.friction is not None
    ratios = [v / v0 for v, v0 in zip(profile.friction.viscous, start.friction.viscous) if v0 > 0]
    if not ratios or max(ratios) - min(ratios) > 1e-9 * max(ratios):
        raise ModelgenError("calibration: the profile's viscous friction is not one scale of the start profile's")
    return float(ratios[0])


class _Box:
    """The unit box of the search: log-spaced between positive bounds, linear from zero."""

    def __init__(self, params):
        self.params = params

    def to_value(self, u: np.ndarray) -> list[float]:
        out = []
        for p, x in zip(self.params, np.clip(u, 0.0, 1.0)):
            if p.lower > 0:
                out.append(float(math.exp(math.log(p.lower) + x * (math.log(p.upper) - math.log(p.lower)))))
            else:
                out.append(float(p.lower + x * (p.upper - p.lower)))
        return out

    def to_unit(self, values) -> np.ndarray:
        out = []
        for p, v in zip(self.params, values):
            v = min(max(v, p.lower), p.upper)
            if p.lower > 0:
                out.append((math.log(v) - math.log(p.lower)) / (math.log(p.upper) - math.log(p.lower)))
            else:
                out.append((v - p.lower) / (p.upper - p.lower))
        return np.array(out)


def column_requests(
    study: Study,
    controller: str,
    profile: PlantProfile,
    gains: Gains,
    time_scaling: str,
    model: str | None,
    tests: tuple[str, ...] | None = None,
) -> list[RunRequest]:
    """The runs of :func:`column`, one per test (to run them in parallel first: Study.prefetch)."""
    plan = study.study_plan
    config = study.comparison_config
    return [
        RunRequest(controller, test, model or "simplified", plan.model_scale, config, gains, time_scaling, profile)
        for test in tests or plan.tests
    ]


def column(
    study: Study,
    controller: str,
    profile: PlantProfile,
    gains: Gains,
    time_scaling: str,
    model: str | None,
    tests: tuple[str, ...] | None = None,
) -> list[Entry]:
    """The controller's simulated entries beside the measured ones, test by test."""
    plan = study.study_plan
    entries = []
    for test, request in zip(
        tests or plan.tests, column_requests(study, controller, profile, gains, time_scaling, model, tests)
    ):
        measured = plan.measured[test]
        m = study.run(request, keep=False).metrics
        for i, (s, t) in enumerate(zip(m["abs_error_max_counts"], measured["max"][controller])):
            entries.append(Entry(test, "max", i, float(s), float(t)))
        for i, (s, t) in enumerate(zip(m["abs_error_integral_counts_s"], measured["integral"][controller])):
            entries.append(Entry(test, "integral", i, float(s), float(t)))
        entries.append(
            Entry(
                test,
                "cartesian",
                None,
                float(m["cartesian_deviation_max_mm"]),
                float(measured["cartesian"][controller]),
            )
        )
    return entries


def misfit(entries: list[Entry]) -> float:
    return float(np.mean(log_errors(entries) ** 2))


def log_errors(entries: list[Entry]) -> np.ndarray:
    """Each entry's log(simulated / measured): the residuals whose mean square is the misfit J."""
    return np.array([math.log(max(e.simulated, 1e-9) / e.measured) for e in entries])


def calibrate(
    study: Study,
    plan: CalibrationPlan | None = None,
    progress: Callable[[str, int, float], None] | None = None,
    tests: tuple[str, ...] | None = None,
    start: PlantProfile | None = None,
    gains: Gains | None = None,
) -> Calibration:
    """Fit the plan's parameters on its controller's column for each time scaling and keep the one
    the data decide (:func:`choose_time_scaling`). The fit starts from the plan's start profile and
    the data file's gains unless given others."""
    from scipy.optimize import minimize

    plan = plan or study.plant_file.calibration
    if plan is None:
        raise ModelgenError(f"{study.plant_file.source}: no [calibration] table")
    if not study.study_plan.has_measurements:
        raise ModelgenError(f"{study.study_plan.source}: no measurements of the real robot to calibrate on")
    start = start or study.plant_file.profile(plan.start_profile)
    gains0 = gains or study.default_gains
    params = plan.parameters
    numbers = len(tests or study.study_plan.tests) * (2 * study.robot.n + 1)
    if 3 * len(params) > numbers:
        raise ModelgenError(
            f"calibration: {len(params)} parameters for {numbers} numbers (at most one third as many parameters)"
        )
    fits = []
    for scaling in plan.time_scalings:
        bounded = viscous_bounded(study, plan, params, start, scaling, tests)
        if plan.method == "least_squares":
            fits.append(_least_squares_fit(study, plan, bounded, start, gains0, scaling, tests, progress))
            continue
        box = _Box(bounded)
        evaluations: list[tuple[list[float], float]] = []

        def cost(u: np.ndarray, scaling: str = scaling, evaluations=evaluations, box=box, bounded=bounded) -> float:
            values = box.to_value(u)
            profile, gains = apply(study, start, gains0, plan.controller, bounded, values)
            J = misfit(column(study, plan.controller, profile, gains, scaling, None, tests))
            evaluations.append((values, J))
            if progress:
                progress(scaling, len(evaluations), J)
            return J

        u0 = box.to_unit([_start_value(p, start, study, plan.controller) for p in bounded])
        simplex = [u0] + [
            np.clip(u0 + 0.25 * np.eye(len(bounded))[i] * (1 if u0[i] < 0.75 else -1), 0, 1)
            for i in range(len(bounded))
        ]
        minimize(
            cost,
            u0,
            method="Nelder-Mead",
            options={"maxfev": plan.budget - 0, "initial_simplex": np.array(simplex), "xatol": 1e-3, "fatol": 1e-5},
        )
        best_values, best_J = min(evaluations, key=lambda e: e[1])
        profile, gains = apply(study, start, gains0, plan.controller, bounded, best_values)
        entries = column(study, plan.controller, profile, gains, scaling, None, tests)
        fits.append(
            Fit(
                scaling,
                {p.label: v for p, v in zip(bounded, best_values)},
                best_J,
                entries,
                evaluations,
                bounds={p.label: (p.lower, p.upper) for p in bounded},
                at_bound=_at_bound(bounded, best_values),
            )
        )
    best, choice = choose_time_scaling(fits, study.study_plan.trajectory.time_scaling)
    profile, gains = apply(study, start, gains0, plan.controller, params, list(best.values.values()))
    profile = profile.with_values(
        name="calibrated",
        note=f"fitted on the {plan.controller} column of the thesis's tables ({best.time_scaling} demands), "
        f"J = {best.cost:.4f}",
    )
    return Calibration(plan, fits, best, profile, gains, numbers, choice)


def choose_time_scaling(fits: list[Fit], default: str) -> tuple[Fit, str]:
    """The fit whose time scaling the data decide, and why: the lowest J's, where it is below the study
    file's time scaling's by more than two standard errors of the paired difference over the entries;
    otherwise the study file's (the thesis prints none, so the literal reading stands until the data
    say otherwise). Without a fit for the study file's scaling, the lowest J's."""
    from modelgen.analysis.uncertainty import paired_difference

    lowest = min(fits, key=lambda f: f.cost)
    home = next((f for f in fits if f.time_scaling == default), None)
    if home is None:
        return lowest, f"lowest J ({default}, the study file's time scaling, was not fitted)"
    if lowest is home:
        return home, "lowest J, and the study file's time scaling"
    d, se = paired_difference(log_errors(home.entries), log_errors(lowest.entries))
    if d > 2 * se:
        return lowest, f"lowest J, below {default}'s by {d:.4f} +- {se:.4f} (more than two standard errors)"
    return home, (
        f"the study file's time scaling: {lowest.time_scaling}'s J is lower by {d:.4f} +- {se:.4f}, "
        "not more than two standard errors, so the data do not decide"
    )


def viscous_bounded(
    study: Study,
    plan: CalibrationPlan,
    params: tuple[FitParameter, ...],
    start: PlantProfile,
    scaling: str,
    tests: tuple[str, ...] | None = None,
) -> tuple[FitParameter, ...]:
    """The plan's parameters with a viscous scale's upper bound lowered to the physical one, where the
    plan states ``viscous_share``: the start profile's viscous friction times the scale, at each motor's
    peak speed over the tests (under ``scaling``), takes at most that share of its torque limit."""
    if plan.viscous_share is None or start.friction is None:
        return params
    peak = np.zeros(study.robot.n)
    for test in tests or study.study_plan.tests:
        peak = np.maximum(peak, np.max(np.abs(study.trajectory(test, scaling).qd), axis=0))
    torque = np.array(start.friction.viscous) * peak
    limits = study.robot.torque_limits
    scales = [plan.viscous_share * lim / t for lim, t in zip(limits, torque) if t > 0]
    if not scales:
        return params
    most = float(min(scales))
    out = []
    for p in params:
        if p.kind == "viscous_scale" and most < p.upper:
            if most <= p.lower:
                raise ModelgenError(
                    f"calibration: viscous_share {plan.viscous_share:g} allows a viscous scale of at most {most:.3g}, "
                    f"below its lower bound {p.lower:g}"
                )
            p = dataclasses.replace(p, upper=most)
        out.append(p)
    return tuple(out)


def _at_bound(params: tuple[FitParameter, ...], values: list[float]) -> list[str]:
    """The parameters within 1 % of their search range from either end (in the search's coordinates)."""
    u = _Box(params).to_unit(values)
    return [p.label for p, x in zip(params, u) if x < 0.01 or x > 0.99]


def column_residuals(
    study: Study,
    controller: str,
    params: tuple[FitParameter, ...],
    start: PlantProfile,
    gains0: Gains,
    scaling: str,
    tests: tuple[str, ...] | None,
    on_evaluation: Callable[[list[float], np.ndarray], None] | None = None,
) -> Callable[[list[np.ndarray]], list[np.ndarray]]:
    """unit-box points -> the controller's log errors at each, the points not seen before run in
    parallel (Study.prefetch) and remembered, so a search asking twice for a point runs it once;
    ``on_evaluation(values, residuals)`` is called once per new point."""
    box = _Box(params)
    seen: dict[bytes, np.ndarray] = {}

    def residuals_at(points: list[np.ndarray]) -> list[np.ndarray]:
        todo = list({u.tobytes(): u for u in points if u.tobytes() not in seen}.values())
        setups = []
        for u in todo:
            values = box.to_value(u)
            profile, gains = apply(study, start, gains0, controller, params, values)
            setups.append((u, values, profile, gains))
        requests = [
            r
            for _, _, profile, gains in setups
            for r in column_requests(study, controller, profile, gains, scaling, None, tests)
        ]
        study.prefetch(requests)
        try:
            for u, values, profile, gains in setups:
                r = log_errors(column(study, controller, profile, gains, scaling, None, tests))
                seen[u.tobytes()] = r
                if on_evaluation:
                    on_evaluation(values, r)
        finally:
            study.forget(requests)
        return [seen[u.tobytes()] for u in points]

    return residuals_at


def _least_squares_fit(
    study: Study,
    plan: CalibrationPlan,
    params: tuple[FitParameter, ...],
    start: PlantProfile,
    gains0: Gains,
    scaling: str,
    tests: tuple[str, ...] | None,
    progress: Callable[[str, int, float], None] | None,
) -> Fit:
    """A bounded trust-region least-squares fit of the log errors (SciPy's TRF in the unit box),
    restarted from ``plan.starts`` points (the start profile's, then seeded random ones), each run to
    ``plan.tolerance`` on J, the step and the gradient, or to its share of the budget; the Jacobian by
    forward differences, its columns' closed-loop runs in parallel (Study.prefetch)."""
    from scipy.optimize import least_squares

    from modelgen.analysis.uncertainty import forward_jacobian

    box = _Box(params)
    evaluations: list[tuple[list[float], float]] = []

    def record(values: list[float], r: np.ndarray) -> None:
        evaluations.append((values, float(np.mean(r**2))))
        if progress:
            progress(scaling, len(evaluations), evaluations[-1][1])

    residuals_at = column_residuals(study, plan.controller, params, start, gains0, scaling, tests, record)

    step = 0.01  # of the unit box, forward differences (backward at the upper bound)

    def fun(u: np.ndarray) -> np.ndarray:
        return residuals_at([np.clip(u, 0.0, 1.0)])[0]

    def jac(u: np.ndarray) -> np.ndarray:
        return forward_jacobian(residuals_at, u, step)

    rng = np.random.default_rng(0)
    u_start = box.to_unit([_start_value(p, start, study, plan.controller) for p in params])
    points = [u_start] + [rng.uniform(0.05, 0.95, len(params)) for _ in range(plan.starts - 1)]
    per_start = max(2, plan.budget // (plan.starts * (len(params) + 1)))  # iterations: 1 + p runs of the column
    starts = []
    best: tuple[float, np.ndarray, bool] | None = None
    for k, u0 in enumerate(points):
        before = len(evaluations)
        res = least_squares(
            fun, u0, jac=jac, bounds=(0.0, 1.0), method="trf", ftol=plan.tolerance, xtol=plan.tolerance,
            gtol=plan.tolerance, max_nfev=per_start,
        )  # fmt: skip
        J = float(np.mean(res.fun**2))
        converged = bool(res.status > 0)
        starts.append(
            {
                "start": k,
                "J": J,
                "evaluations": len(evaluations) - before,
                "status": int(res.status),
                "message": str(res.message),
                "converged": converged,
                "values": box.to_value(res.x),
            }  # fmt: skip
        )
        if best is None or J < best[0]:
            best = (J, res.x, converged)
    assert best is not None
    values = box.to_value(best[1])
    profile, gains = apply(study, start, gains0, plan.controller, params, values)
    entries = column(study, plan.controller, profile, gains, scaling, None, tests)
    return Fit(
        scaling,
        {p.label: v for p, v in zip(params, values)},
        best[0],
        entries,
        evaluations,
        method="least_squares",
        converged=best[2],
        starts=starts,
        bounds={p.label: (p.lower, p.upper) for p in params},
        at_bound=_at_bound(params, values),
    )


@dataclass
class Prediction:
    time_scaling: str
    entries: dict[str, list[Entry]]  # controller -> entries (the calibrated controller's included)
    orderings: list[Ordering]  # of every measured number, on the robot and in the prediction
    footing: str = "own"  # "shared": every law at the calibrated bandwidth; "own": each at its own gains
    bandwidths: dict[str, float | None] = field(default_factory=dict)  # rad/s, per controller

    def to_dict(self) -> dict[str, Any]:
        return {
            "time_scaling": self.time_scaling,
            "footing": self.footing,
            "bandwidth_rad_s": self.bandwidths,
            "entries": {c: [e.__dict__ | {"ratio": e.ratio} for e in es] for c, es in self.entries.items()},
            "orderings": [
                {"claim": o.label, "thesis": o.thesis_below, "prediction": o.simulated_below} for o in self.orderings
            ],
            "ordering_counts": {
                label: {"kept": k, "compared": n} for label, (k, n) in ordering_counts(self.orderings).items()
            },
        }


@dataclass(frozen=True)
class Ordering:
    """Whether controller ``a`` is below ``b`` on one measured number, on the robot and in simulation."""

    test: str
    metric: str
    motor: int | None
    a: str
    b: str
    thesis_below: bool
    simulated_below: bool

    @property
    def kept(self) -> bool:
        return self.thesis_below == self.simulated_below

    @property
    def label(self) -> str:
        return (
            f"{self.test} {self.metric}"
            + ("" if self.motor is None else f" q{self.motor + 1}")
            + f": {self.a} < {self.b}"
        )


def orderings(
    entries: dict[str, list[Entry]], metrics: tuple[str, ...] = ("max", "integral", "cartesian")
) -> list[Ordering]:
    """Every pair of controllers on every entry of ``metrics`` both have, test by test."""
    by = {c: {(e.test, e.metric, e.motor): e for e in es} for c, es in entries.items()}
    keys = list(dict.fromkeys(k for es in by.values() for k in es if k[1] in metrics))
    out = []
    for test in dict.fromkeys(k[0] for k in keys):
        for a in entries:
            for b in entries:
                if a >= b:
                    continue
                for key in (k for k in keys if k[0] == test and k in by[a] and k in by[b]):
                    ea, eb = by[a][key], by[b][key]
                    out.append(Ordering(*key, a, b, ea.measured < eb.measured, ea.simulated < eb.simulated))
    return out


ORDERING_METRICS = {"max": "|E|max", "integral": "integral |E|", "cartesian": "Cartesian deviation"}


def ordering_counts(pairs: list[Ordering]) -> dict[str, tuple[int, int]]:
    """Per measure (|E|max, integral |E|, Cartesian): (orderings kept, orderings compared)."""
    out = {}
    for metric, label in ORDERING_METRICS.items():
        of = [o for o in pairs if o.metric == metric]
        if of:
            out[label] = (sum(o.kept for o in of), len(of))
    return out


def ordering_text(pairs: list[Ordering]) -> str:
    """ "|E|max 22 of 27, integral |E| 20 of 27, Cartesian deviation 8 of 9" (kept of compared)."""
    return ", ".join(f"{label} {k} of {n}" for label, (k, n) in ordering_counts(pairs).items())


def entries_from_rows(rows: Sequence[Mapping[str, Any]]) -> dict[str, list[Entry]]:
    """A comparison's measured rows (:meth:`Study.comparison`) as entries per controller."""
    out: dict[str, list[Entry]] = {}
    for r in rows:
        if not r["thesis"]:
            continue
        m, t = r["metrics"], r["thesis"]
        es = out.setdefault(r["controller"], [])
        es += [
            Entry(r["test"], "max", i, float(s), float(x))
            for i, (s, x) in enumerate(zip(m["abs_error_max_counts"], t["max"]))
        ]
        es += [
            Entry(r["test"], "integral", i, float(s), float(x))
            for i, (s, x) in enumerate(zip(m["abs_error_integral_counts_s"], t["integral"]))
        ]
        es.append(Entry(r["test"], "cartesian", None, float(m["cartesian_deviation_max_mm"]), float(t["cartesian"])))
    return out


def shared_bandwidth(calibration: Calibration) -> float:
    """The calibrated controller's feedback bandwidth (rad/s), read back through its tuning rule: the
    bandwidth every law runs at in the equal-footing prediction."""
    name = calibration.plan.controller
    w = spec(name).tuning.bandwidth(calibration.gains.table(name))
    if w is None:
        raise ModelgenError(f"calibration: the {name} table has no bandwidth to share")
    return w


def predict(
    study: Study,
    calibration: Calibration,
    controllers: tuple[str, ...] | None = None,
    tests: tuple[str, ...] | None = None,
    footing: Footing = "shared",
) -> Prediction:
    """Run the plan's other controllers (simplified model) on the calibrated plant, without refitting:
    with footing "shared", each at the calibrated controller's bandwidth by its own tuning rule (the
    data file's other fields kept); with "own", at the data file's gains."""
    plan = calibration.plan
    names = controllers or plan.predict
    entries = {plan.controller: calibration.best.entries}
    gains = calibration.gains
    w = shared_bandwidth(calibration)
    if footing == "shared":
        gains = study.shared_gains(gains, w, list(names))
    bandwidths = {c: spec(c).tuning.bandwidth(gains.table(c)) for c in (plan.controller, *names)}
    for c in names:
        entries[c] = column(study, c, calibration.profile, gains, calibration.best.time_scaling, "simplified", tests)
    return Prediction(calibration.best.time_scaling, entries, orderings(entries), footing, bandwidths)


def footing_changes(a: Prediction, b: Prediction) -> list[str]:
    """The orderings whose simulated direction differs between two predictions (two footings)."""
    other = {o.label: o.simulated_below for o in b.orderings}
    return [o.label for o in a.orderings if o.label in other and other[o.label] != o.simulated_below]


def fitted_values(study: Study, plan: CalibrationPlan, profile: PlantProfile, gains: Gains) -> list[float]:
    """The plan's parameters as a calibrated profile and gains hold them (the inverse of :func:`apply`)."""
    start = study.plant_file.profile(plan.start_profile)
    out = []
    for p in plan.parameters:
        read = FITTERS[p.kind].read
        assert read is not None, f"every fit kind reads its value back ({p.kind})"
        out.append(read(p, profile, start, gains, plan.controller, study))
    return out


def residual_function(
    study: Study, plan: CalibrationPlan, time_scaling: str, tests: tuple[str, ...] | None = None
) -> Callable[[np.ndarray], np.ndarray]:
    """u (the search's unit box) -> the log errors log(simulated / measured) of the plan's column, one
    point at a time (:func:`column_residuals`, from the plan's start profile and the study's gains)."""
    many = column_residuals(
        study, plan.controller, plan.parameters, study.plant_file.profile(plan.start_profile), study.default_gains,
        time_scaling, tests,
    )  # fmt: skip
    return lambda u: many([np.asarray(u, dtype=float)])[0]


def prediction_function(
    study: Study,
    plan: CalibrationPlan,
    time_scaling: str,
    controllers: tuple[str, ...],
    footing: Footing,
    tests: tuple[str, ...] | None = None,
) -> tuple[Callable[[list[np.ndarray]], list[np.ndarray]], list[str]]:
    """unit-box points -> every predicted entry of ``controllers`` (simplified model) on the plant and
    gains at each point, under ``footing`` (shared: each at the calibrated controller's bandwidth the
    point gives), the points' runs in parallel (Study.prefetch); and the labels."""
    start = study.plant_file.profile(plan.start_profile)
    box = _Box(plan.parameters)
    labels: list[str] = []

    def setup(u: np.ndarray) -> tuple[PlantProfile, Gains]:
        profile, gains = apply(study, start, study.default_gains, plan.controller, plan.parameters, box.to_value(u))
        if footing == "shared":
            w = spec(plan.controller).tuning.bandwidth(gains.table(plan.controller))
            assert w is not None
            gains = study.shared_gains(gains, w, list(controllers))
        return profile, gains

    def predictions(points: list[np.ndarray]) -> list[np.ndarray]:
        setups = [setup(u) for u in points]
        requests = [
            r
            for profile, gains in setups
            for c in controllers
            for r in column_requests(study, c, profile, gains, time_scaling, "simplified", tests)
        ]
        study.prefetch(requests)
        rows = []
        try:
            for profile, gains in setups:
                out = []
                labels.clear()
                for c in controllers:
                    for e in column(study, c, profile, gains, time_scaling, "simplified", tests):
                        out.append(e.simulated)
                        labels.append(f"{c} {e.label}")
                rows.append(np.array(out))
        finally:
            study.forget(requests)
        return rows

    return predictions, labels


@dataclass
class CalibrationUncertainty:
    """A calibrated plant's parameter intervals and its predictions' intervals (profile or
    linearised; see :mod:`modelgen.analysis.uncertainty`), and which of the thesis's orderings the intervals decide."""

    fit: Any  # FitUncertainty
    footing: str
    predictions: list[Any]  # PredictionInterval
    orderings: list[dict[str, Any]]  # label, thesis_below, predicted_below, decided, kept
    evaluations: int
    method: str = "linearised"
    controllers: tuple[str, ...] = ()  # the fitted one first, then the predicted ones

    def to_dict(self) -> dict[str, Any]:
        """The study record's body (kind "uncertainty"): ``rows`` are the predicted entries' intervals."""
        return {
            "method": self.method,
            "fit": self.fit.to_dict(),
            "undetermined": self.fit.undetermined,
            "footing": self.footing,
            "controllers": list(self.controllers),
            "rows": [p.to_dict() for p in self.predictions],
            "orderings": self.orderings,
            "evaluations": self.evaluations,
        }


def calibration_uncertainty(
    study: Study,
    plan: CalibrationPlan,
    profile: PlantProfile,
    gains: Gains,
    time_scaling: str,
    footing: Footing = "shared",
    step: float | None = None,
    tests: tuple[str, ...] | None = None,
    method: UncertaintyMethod = "profile",
    progress: Callable[[str], None] | None = None,
) -> CalibrationUncertainty:
    """The 95 % intervals of the plan's parameters at a calibrated ``profile`` and ``gains``, and of
    the predicted controllers' entries propagated from them, in the calibration's search box (the
    viscous scale's physical bound included), by ``method``: ``profile`` (each
    parameter held on a grid of ``step`` of its box and the others refitted; predictions enveloped
    over the profile points inside) or ``linearised`` (central differences of ``step``; the delta
    method). An ordering of two controllers on an entry counts as decided when it holds across the
    intervals (see :mod:`modelgen.analysis.uncertainty`)."""
    from modelgen.analysis import uncertainty as unc

    # the search box the calibration fitted in: the viscous scale bounded physically as there
    start = study.plant_file.profile(plan.start_profile)
    plan = dataclasses.replace(
        plan, parameters=viscous_bounded(study, plan, plan.parameters, start, time_scaling, tests)
    )
    box = _Box(plan.parameters)
    u = box.to_unit(fitted_values(study, plan, profile, gains))
    labels_p = [p.label for p in plan.parameters]
    controllers = (plan.controller, *plan.predict)
    f, labels = prediction_function(study, plan, time_scaling, controllers, footing, tests)
    fit: Any
    if method == "profile":
        residuals_many = column_residuals(
            study, plan.controller, plan.parameters, start, study.default_gains, time_scaling, tests
        )
        fit = unc.profile_intervals(residuals_many, u, labels_p, box.to_value, step or 0.1, progress=progress)
        intervals, Y, spent = unc.profile_predictions(f, labels, fit)
        y = Y[0]
        decided = lambda ka, kb: unc.profile_ordering_decided(Y, ka, kb)  # noqa: E731
    else:
        fit = unc.fit_uncertainty(
            residual_function(study, plan, time_scaling, tests), u, labels_p, box.to_value, step or 0.02
        )
        intervals, G, y, spent = unc.prediction_intervals(lambda x: f([x])[0], labels, fit, step or 0.02)
        decided = lambda ka, kb: unc.ordering_decided(G[ka], G[kb], float(y[ka]), float(y[kb]), fit.covariance)  # noqa: E731
    measured = {}
    plan_s = study.study_plan
    for test in tests or plan_s.tests:
        m = plan_s.measured[test]
        for c in controllers:
            for i, x in enumerate(m["max"][c]):
                measured[f"{c} {test} max q{i + 1}"] = float(x)
            for i, x in enumerate(m["integral"][c]):
                measured[f"{c} {test} integral q{i + 1}"] = float(x)
            measured[f"{c} {test} cartesian"] = float(m["cartesian"][c])
    index = {label: k for k, label in enumerate(labels)}
    pairs = []
    for a_i, a in enumerate(controllers):
        for b in controllers[a_i + 1 :]:
            for label in labels:
                if not label.startswith(a + " "):
                    continue
                entry = label[len(a) + 1 :]
                ka, kb = index[label], index.get(f"{b} {entry}")
                if kb is None:
                    continue
                thesis = measured[f"{a} {entry}"] < measured[f"{b} {entry}"]
                predicted = bool(y[ka] < y[kb])
                pairs.append(
                    {
                        "label": f"{entry}: {a} < {b}",
                        "thesis_below": thesis,
                        "predicted_below": predicted,
                        "kept": thesis == predicted,
                        "decided": decided(ka, kb),
                    }
                )
    return CalibrationUncertainty(fit, footing, intervals, pairs, fit.evaluations + spent, method, controllers)


__all__ = [
    "Calibration",
    "Entry",
    "Fit",
    "Ordering",
    "Prediction",
    "apply",
    "calibrate",
    "calibration_uncertainty",
    "fitted_values",
    "column",
    "entries_from_rows",
    "footing_changes",
    "log_errors",
    "misfit",
    "ordering_counts",
    "ordering_text",
    "orderings",
    "predict",
    "prediction_function",
    "residual_function",
    "shared_bandwidth",
]
