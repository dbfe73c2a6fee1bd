"""The calibration recovers a plant it is given: parameters drawn at random, the PID column of the
circle simulated on that plant and taken as the "measurement", the fit started elsewhere."""

import copy
import dataclasses

import numpy as np
import pytest

from modelgen.analysis.calibration import calibrate, column, misfit
from modelgen.analysis.study import RunRequest, Study
from modelgen.description.plant_file import CalibrationPlan, FitParameter
from modelgen.sim.engines import Engine


@pytest.fixture(scope="module")
def sprinta_study(sprinta, sprinta_study):
    """The SPRINTA's study on the C engine (the generated double step in the loop in C: a circle on
    the realistic plant in 0.4 s against 1.3 s and more in the Python loop). The engines compute the
    same numbers to rounding (tests/test_batch.py); what these tests check is the search."""
    return Study(sprinta, derived=sprinta_study.derived, engine=Engine.C)


def _measured_on(sprinta, sprinta_study, given):
    """A study whose "measurements" are the PID column of the circle simulated on the plant ``given``."""
    entries = column(sprinta_study, "pid", given, sprinta_study.default_gains, "constant_speed", None, ("circle",))
    measured = {
        "circle": {
            "max": {"pid": [e.simulated for e in entries if e.metric == "max"]},
            "integral": {"pid": [e.simulated for e in entries if e.metric == "integral"]},
            "cartesian": {"pid": next(e.simulated for e in entries if e.metric == "cartesian")},
        }
    }
    plan = dataclasses.replace(sprinta_study.study_plan, tests=("circle",), measured=measured)
    return Study(sprinta, plan=plan, derived=sprinta_study.derived, engine=Engine.C)


def test_calibration_recovers_a_given_plant(sprinta, sprinta_study):
    rng = np.random.default_rng(12)
    start = sprinta_study.plant_file.profile("realistic")
    truth = {"coulomb": float(rng.uniform(0.2, 2.0)), "delay": float(rng.uniform(0.1, 0.9))}
    c = list(start.friction.coulomb)
    c[1] = truth["coulomb"]
    given = start.with_values(
        friction=dataclasses.replace(start.friction, coulomb=tuple(c)), delay_fraction=truth["delay"]
    )
    study = _measured_on(sprinta, sprinta_study, given)
    fit_plan = CalibrationPlan(
        "realistic",
        (FitParameter("coulomb", 0.05, 5.0, motor=1), FitParameter("delay_fraction", 0.0, 1.0)),
        budget=30,
        controller="pid",
        time_scalings=("constant_speed",),
    )
    cal = calibrate(study, fit_plan, tests=("circle",))
    assert cal.numbers == 7
    got = cal.best.values
    # stated tolerance: 10 % on the friction, 0.05 of a sample on the delay (from a start of 1.0 N m, 0.5);
    # measured: 0.644 for 0.651 N m, 0.846 for 0.857 (the delay acts in whole plant steps, 0.01 of a sample)
    assert got["coulomb[1]"] == pytest.approx(truth["coulomb"], rel=0.1), (got, truth)
    assert got["delay_fraction"] == pytest.approx(truth["delay"], abs=0.05), (got, truth)
    assert cal.best.cost < 1e-3
    assert misfit(cal.best.entries) == pytest.approx(cal.best.cost)


def test_fair_tuning_picks_the_best_feasible_bandwidth(sprinta, sprinta_study, tmp_path):
    """The grid's choice against runs made directly with the same gains, plant and time scaling: the
    feasible bandwidth with the smallest summed integral |E|; an excluded one truly breaks a limit."""
    from modelgen.analysis.batch import ResultStore
    from modelgen.analysis.tuning import fair_tuning, rule_table

    plant = sprinta_study.plant_file.profile("realistic")
    grid = (20.0, 76.54)
    (row,) = fair_tuning(
        sprinta_study, [("pid", "simplified")], plant, ResultStore(tmp_path), grid=grid, second_factors=()
    )
    scaling = sprinta_study.experiment_scaling(plant)
    J, feasible = {}, {}
    limits = sprinta.torque_limits
    for w in grid:
        gains = sprinta_study.default_gains
        g = gains.with_table("pid", rule_table(sprinta_study, "pid", w, 1.0, gains.table("pid")))
        ms = [
            sprinta_study.run(RunRequest("pid", t, gains=g, plant=plant, time_scaling=scaling), keep=False).metrics
            for t in sprinta_study.study_plan.tests
        ]
        J[w] = sum(sum(m["abs_error_integral_counts_s"]) for m in ms)
        feasible[w] = all(
            max(m["abs_error_max_counts"]) <= 20_000 and np.all(np.array(m["chattering_Nm_per_s"]) <= 50.0 * limits)
            for m in ms
        )
        # every candidate's recorded chattering, the score the rankings under other limits read
        (cand,) = [c for c in row["all_candidates"] if c["omega"] == w]
        ratio = max(float(np.max(np.array(m["chattering_Nm_per_s"]) / limits)) for m in ms)
        assert cand["chatter_ratio"] == pytest.approx(ratio, abs=0.006) and cand["J"] == pytest.approx(J[w], abs=0.06)
    assert row["feasible_omegas"] == [w for w in grid if feasible[w]]
    assert row["omega"] == min((w for w in grid if feasible[w]), key=J.get)
    assert row["J"] == pytest.approx(J[row["omega"]], abs=0.5)


def test_fair_tuning_refines_between_grid_neighbours():
    from modelgen.analysis.tuning import _refined

    grid = (10.0, 20.0, 40.0, 80.0)
    inner = _refined(grid, 20.0, 4)
    assert all(10.0 < w < 40.0 and w not in grid for w in inner) and len(set(inner)) == 4
    top = _refined(grid, 80.0, 4)  # the cap: every candidate below it, above its lower neighbour
    assert all(40.0 < w < 80.0 for w in top) and len(set(top)) == 4


def test_fair_tuning_searches_the_zone_sizes(sprinta, sprinta_study, tmp_path):
    """Controller 2's second axis scales Gamma, Delta and the Psi circles together; the chosen
    candidate's J is that of a run made directly with its table."""
    from modelgen.analysis.batch import ResultStore
    from modelgen.analysis.tuning import fair_tuning

    plant = sprinta_study.plant_file.profile("realistic")
    (row,) = fair_tuning(
        sprinta_study,
        [("controller2", "simplified")],
        plant,
        ResultStore(tmp_path),
        grid=(62.5,),
        second_factors=(0.5, 2.0),
    )
    assert row["candidates"] == 3 and row["second_axis"][:3] == ["gamma", "delta", "psi_radius"]
    base = sprinta_study.default_gains.table("controller2")
    table = row["table"]
    for field in row["second_axis"]:
        np.testing.assert_allclose(np.ravel(table[field]), np.ravel(base[field]) * row["factor"])
    gains = sprinta_study.default_gains.with_table("controller2", table)
    scaling = sprinta_study.experiment_scaling(plant)
    J = sum(
        sum(
            sprinta_study.run(
                RunRequest("controller2", t, gains=gains, plant=plant, time_scaling=scaling), keep=False
            ).metrics["abs_error_integral_counts_s"]
        )
        for t in sprinta_study.study_plan.tests
    )
    assert row["J"] == pytest.approx(J, abs=0.5)


def test_every_fit_kind_of_the_plant_file_has_one_fitter():
    """The calibration dispatches by a registry: a kind the plant file accepts and no fitter applies
    (or the reverse) would be a parameter the search moves without effect."""
    from modelgen.analysis.calibration import FITTERS
    from modelgen.description.plant_file import FIT_KINDS

    assert set(FITTERS) == set(FIT_KINDS)


def test_held_out_measurements_change_nothing_the_calibration_chooses(sprinta, sprinta_study):
    """Issue 23: the calibration fits the PID column and predicts Controllers 1 and 2; their measured
    numbers are held out. With every one of them perturbed (x1.7, +500) in a copy of the study file,
    the fitted values, each evaluation, the chosen time scaling, the calibrated profile and gains come
    out identical."""
    plan = sprinta_study.study_plan
    perturbed = copy.deepcopy(plan.measured)
    changed = 0
    for table in perturbed.values():
        for kind in ("max", "integral"):
            for name in ("controller1", "controller2"):
                table[kind][name] = [1.7 * v + 500.0 for v in table[kind][name]]
                changed += len(table[kind][name])
        for name in ("controller1", "controller2"):
            table["cartesian"][name] = 1.7 * table["cartesian"][name] + 5.0
            changed += 1
    assert changed > 30
    fit_plan = CalibrationPlan(
        "realistic",
        (FitParameter("coulomb", 0.05, 5.0, motor=1), FitParameter("delay_fraction", 0.0, 1.0)),
        budget=5,
        controller="pid",
        time_scalings=("constant_speed", "trapezoidal"),
    )
    runs = []
    for measured in (plan.measured, perturbed):
        study = Study(
            sprinta, plan=dataclasses.replace(plan, measured=measured), derived=sprinta_study.derived, engine=Engine.C
        )
        runs.append(calibrate(study, fit_plan, tests=("circle",)))
    a, b = runs
    assert a.best.time_scaling == b.best.time_scaling
    assert a.best.values == b.best.values and a.best.cost == b.best.cost
    assert [f.evaluations for f in a.fits] == [f.evaluations for f in b.fits]
    assert a.profile == b.profile and a.gains == b.gains
    assert a.to_dict() == b.to_dict()


def test_every_ordering_is_counted_per_measure():
    """|E|max, integral |E| and the Cartesian deviation each counted, kept and compared (issue 23)."""
    from modelgen.analysis.calibration import Entry, ordering_counts, ordering_text, orderings

    # (simulated, measured): a < b measured everywhere; simulated keeps max q1, reverses max q2,
    # keeps both integrals, reverses the Cartesian deviation
    a = [Entry("t", "max", 0, 1.0, 1.0), Entry("t", "max", 1, 5.0, 1.0), Entry("t", "integral", 0, 1.0, 1.0),
         Entry("t", "integral", 1, 1.0, 1.0), Entry("t", "cartesian", None, 9.0, 1.0)]  # fmt: skip
    b = [Entry("t", "max", 0, 2.0, 2.0), Entry("t", "max", 1, 2.0, 2.0), Entry("t", "integral", 0, 2.0, 2.0),
         Entry("t", "integral", 1, 2.0, 2.0), Entry("t", "cartesian", None, 2.0, 2.0)]  # fmt: skip
    pairs = orderings({"a": a, "b": b})
    assert ordering_counts(pairs) == {"|E|max": (1, 2), "integral |E|": (2, 2), "Cartesian deviation": (0, 1)}
    assert ordering_text(pairs) == "|E|max 1 of 2, integral |E| 2 of 2, Cartesian deviation 0 of 1"


def test_rankings_under_other_chattering_limits_read_the_same_candidates():
    """Issue 23: the choice under x0.5, x1, x2 and no chattering limit, and the excluded candidates, from
    recorded scores (hand-checked on three laws)."""
    from modelgen.analysis.tuning import excluded_by_limit, ranking_under

    def cand(w, J, ratio, err=1000.0):
        return {"omega": w, "factor": 1.0, "J": J, "chatter_ratio": ratio, "error_max": err}

    rows = [
        {"controller": "pid", "model": "simplified", "all_candidates": [cand(40, 500, 51.0), cand(20, 900, 10.0)]},
        {"controller": "c1", "model": "simplified", "all_candidates": [cand(40, 600, 30.0), cand(80, 550, 120.0)]},
        {"controller": "c2", "model": "simplified", "all_candidates": [cand(40, 100, 200.0, err=30_000)]},
    ]
    order = lambda limit: [
        (x["controller"], x["candidate"] and x["candidate"]["J"]) for x in ranking_under(rows, limit)
    ]  # noqa: E731
    assert order(50.0) == [("c1", 600), ("pid", 900), ("c2", None)]
    assert order(25.0) == [("pid", 900), ("c1", None), ("c2", None)]
    assert order(100.0) == [("pid", 500), ("c1", 600), ("c2", None)]
    assert order(None) == [("pid", 500), ("c1", 550), ("c2", None)]  # |E| beyond 20 000 stays out
    excluded = excluded_by_limit(rows, 50.0)
    assert sorted((c["controller"], c["J"]) for c in excluded) == [("c1", 550), ("pid", 500)]


def test_least_squares_calibration_converges_to_a_given_plant_inside_its_physical_bounds(sprinta, sprinta_study):
    """Issue 23: the bounded, restarted least-squares search recovers a plant it is given (the circle's
    PID column simulated there), says it converged, keeps the viscous scale inside the physical bound
    (viscous torque at the circle's peak speeds at most 30 % of each limit) and records its trace."""
    from modelgen.analysis.calibration import viscous_bounded

    start = sprinta_study.plant_file.profile("realistic")
    truth = {"coulomb": 1.6, "scale": 2.5}
    c = list(start.friction.coulomb)
    c[1] = truth["coulomb"]
    given = start.with_values(
        friction=dataclasses.replace(
            start.friction, coulomb=tuple(c), viscous=tuple(truth["scale"] * v for v in start.friction.viscous)
        )
    )
    study = _measured_on(sprinta, sprinta_study, given)
    fit_plan = CalibrationPlan(
        "realistic",
        (FitParameter("coulomb", 0.05, 5.0, motor=1), FitParameter("viscous_scale", 0.1, 100.0)),
        budget=60,
        controller="pid",
        time_scalings=("constant_speed",),
        method="least_squares",
        starts=1,
        tolerance=1e-4,
        viscous_share=0.3,
    )
    (_, viscous) = viscous_bounded(study, fit_plan, fit_plan.parameters, start, "constant_speed", ("circle",))
    assert truth["scale"] < viscous.upper < 100.0  # the physical bound binds the range, not the truth
    cal = calibrate(study, fit_plan, tests=("circle",))
    fit = cal.best
    assert fit.method == "least_squares" and fit.converged, fit.starts
    assert fit.bounds["viscous_scale"][1] == pytest.approx(viscous.upper)
    assert fit.values["coulomb[1]"] == pytest.approx(truth["coulomb"], rel=0.05), fit.values
    assert fit.values["viscous_scale"] == pytest.approx(truth["scale"], rel=0.05), fit.values
    assert fit.cost < 1e-3 and len(fit.evaluations) == sum(s["evaluations"] for s in fit.starts)
    trace = cal.to_dict()["fits"][0]["trace"]  # every evaluation's J, the chosen point's among them
    assert len(trace) == len(fit.evaluations) and any(abs(t - fit.cost) < 1e-12 for t in trace)
    assert trace[0] > 100 * fit.cost  # it started far from the truth


def test_the_time_scaling_is_the_study_files_unless_the_data_decide():
    """Issue 23: a lower J chooses another time scaling only when the paired difference over the entries
    exceeds two standard errors; otherwise the study file's stands, and the reason says which."""
    from modelgen.analysis.calibration import Entry, Fit, choose_time_scaling

    def fit(scaling, ratios):
        entries = [Entry("t", "max", i, r, 1.0) for i, r in enumerate(ratios)]
        return Fit(scaling, {}, float(np.mean(np.log(ratios) ** 2)), entries)

    home = fit("constant_speed", [2.0, 0.5, 1.5, 0.7, 1.8, 0.6])
    slightly = fit("quintic", [1.9, 0.55, 1.7, 0.8, 1.6, 0.6])  # lower J, but not everywhere
    clearly = fit("trapezoidal", [1.1, 0.9, 1.05, 0.95, 1.1, 0.92])  # lower on every entry
    assert slightly.cost < home.cost and clearly.cost < slightly.cost
    chosen, why = choose_time_scaling([home, slightly], "constant_speed")
    assert chosen is home and "do not decide" in why
    chosen, why = choose_time_scaling([home, slightly, clearly], "constant_speed")
    assert chosen is clearly and "more than two standard errors" in why
    chosen, why = choose_time_scaling([slightly, clearly], "constant_speed")
    assert chosen is clearly and "not fitted" in why


def test_profile_uncertainty_of_the_measured_column_is_consistent_with_direct_runs(sprinta_study):
    """The profile method wired to the closed loop: one parameter (the shoulder's Coulomb friction)
    profiled on the real circle column at the calibrated plant. Its RSS at the fit is 7 x the column's
    J there, every profile point's RSS is the misfit of a direct run at that point, and the predicted
    entries at a profile point are those of Controllers 1 and 2 run directly on that point's plant."""
    from modelgen.analysis.calibration import (
        _Box,
        apply,
        calibration_uncertainty,
        fitted_values,
        log_errors,
    )
    from modelgen.control import spec

    study = sprinta_study
    plan = dataclasses.replace(study.plant_file.calibration, parameters=(FitParameter("coulomb", 0.0, 10.0, motor=1),))
    profile = study.plant_file.profile("calibrated")
    gains = study.experiment_gains(profile, "own")
    res = calibration_uncertainty(study, plan, profile, gains, "constant_speed", step=0.3, tests=("circle",))
    fit = res.fit
    assert res.method == "profile" and fit.numbers == 7
    start = study.plant_file.profile(plan.start_profile)

    def direct(u):
        p, g = apply(study, start, study.default_gains, "pid", plan.parameters, _Box(plan.parameters).to_value(u))
        return log_errors(column(study, "pid", p, g, "constant_speed", None, ("circle",)))

    for q in fit.points:
        r = direct(q.unit)
        assert q.rss == pytest.approx(float(r @ r), rel=1e-12)
    assert fit.points[0].unit == pytest.approx(
        _Box(plan.parameters).to_unit(fitted_values(study, plan, profile, gains))
    )
    (p,) = fit.parameters
    assert p.low <= p.value <= p.high
    assert len(fit.points) >= 3  # both directions explored
    inside = [q for q in fit.accepted if q.parameter == 0]
    assert inside, "the shoulder's Coulomb friction is not determined by the circle alone: points pass"
    p_in, g_in = apply(
        study, start, study.default_gains, "pid", plan.parameters, _Box(plan.parameters).to_value(inside[-1].unit)
    )
    w = spec("pid").tuning.bandwidth(g_in.table("pid"))
    shared = study.shared_gains(g_in, w, ["pid", *plan.predict])
    direct_y = [
        e.simulated
        for c in ("pid", *plan.predict)
        for e in column(study, c, p_in, shared, "constant_speed", "simplified", ("circle",))
    ]
    assert len(direct_y) == len(res.predictions)
    for q, y in zip(res.predictions, direct_y):
        assert q.low <= y <= q.high
    for q in res.predictions:
        assert q.low <= q.value <= q.high


def test_the_uncertainty_searches_the_calibrations_box(sprinta_study):
    """The viscous scale's physical bound (the plan's viscous_share, here from the circle's peak
    speeds) bounds its interval as it bounds the fit: the plan's own box reaches 100, the interval
    stays inside the bound (on the old, unbounded box it ran to 100)."""
    from modelgen.analysis.calibration import calibration_uncertainty, viscous_bounded

    study = sprinta_study
    full = study.plant_file.calibration
    plan = dataclasses.replace(full, parameters=tuple(p for p in full.parameters if p.kind == "viscous_scale"))
    start = study.plant_file.profile(plan.start_profile)
    (bounded,) = viscous_bounded(study, plan, plan.parameters, start, "constant_speed", ("circle",))
    assert bounded.upper < 0.1 * plan.parameters[0].upper
    profile = study.plant_file.profile("calibrated")
    gains = study.experiment_gains(profile, "own")
    res = calibration_uncertainty(study, plan, profile, gains, "constant_speed", tests=("circle",), method="linearised")
    (p,) = res.fit.parameters
    assert p.value == pytest.approx(4.0823, rel=1e-4)  # the calibrated profile's
    assert bounded.lower <= p.low <= p.value <= p.high <= bounded.upper * (1 + 1e-9)
