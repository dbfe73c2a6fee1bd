"""The calibration's linearised intervals (issue 23): the covariance against the closed form of linear
least squares, coverage of known truths over random draws, a parameter the data cannot see, and the
SPRINTA's calibrated profile read back into the fitted parameters."""

import json
import math

import numpy as np
import pytest

from modelgen.analysis.uncertainty import fit_uncertainty, ordering_decided, paired_difference
from modelgen.errors import ModelgenError


def _linear_problem(rng, n=21, p=3, sigma=0.02):
    X = rng.normal(size=(n, p))
    truth = rng.uniform(0.35, 0.65, p)
    y = X @ truth + sigma * rng.normal(size=n)
    fit = np.linalg.lstsq(X, y, rcond=None)[0]
    return X, y, truth, fit


def test_covariance_is_linear_least_squares_closed_form():
    rng = np.random.default_rng(0)
    X, y, truth, fit = _linear_problem(rng)
    res = fit_uncertainty(lambda u: X @ u - y, fit, ["a", "b", "c"], lambda u: list(u))
    r = X @ fit - y
    s2 = r @ r / (len(y) - 3)
    np.testing.assert_allclose(res.covariance, s2 * np.linalg.inv(X.T @ X), rtol=1e-8)
    assert res.gradient_norm < 1e-10  # the least-squares solution is stationary
    assert res.residual_sd == pytest.approx(math.sqrt(s2))


def test_intervals_cover_known_truths_in_at_least_90_percent_of_draws():
    """Coverage measured over 200 draws of a 3-parameter problem with 21 noisy numbers (the
    calibration's shape): each 95 % interval should hold its truth about 95 % of the time."""
    rng = np.random.default_rng(1)
    hits, total = 0, 0
    for _ in range(200):
        X, y, truth, fit = _linear_problem(rng)
        res = fit_uncertainty(lambda u, X=X, y=y: X @ u - y, fit, ["a", "b", "c"], lambda u: list(u))
        for p, t in zip(res.parameters, truth):
            hits += p.low <= t <= p.high
            total += 1
    assert hits / total >= 0.90, hits / total


def test_a_parameter_the_residuals_do_not_see_is_not_determined():
    rng = np.random.default_rng(2)
    X, y, truth, fit = _linear_problem(rng, p=2)
    f = lambda u: X @ u[:2] - y  # noqa: E731  (u[2] moves nothing)
    res = fit_uncertainty(f, np.array([*fit, 0.5]), ["a", "b", "blind"], lambda u: list(u))
    assert [p.determined for p in res.parameters] == [True, True, False]
    assert res.undetermined == ["blind"]
    assert res.parameters[2].low == 0.0 and res.parameters[2].high == 1.0


def test_ordering_and_paired_difference_closed_forms():
    cov = np.diag([0.01, 0.04])
    ga, gb = np.array([1.0, 0.0]), np.array([0.0, 1.0])
    # log(a / b) = log(1 / 2) = -0.693, sd sqrt(0.05) = 0.224: decided
    assert ordering_decided(ga, gb, 1.0, 2.0, cov)
    assert not ordering_decided(ga, gb, 1.0, 1.2, cov)  # log 1/1.2 = -0.18 < 1.96 * 0.224
    d, se = paired_difference([1.0, 2.0, 3.0], [1.0, 1.0, 1.0])
    assert d == pytest.approx((0 + 3 + 8) / 3) and se == pytest.approx(np.std([0, 3, 8], ddof=1) / math.sqrt(3))


def test_the_calibrated_profile_reads_back_into_its_fitted_values(sprinta_study):
    """fitted_values inverts apply: applying the values read from the SPRINTA's calibrated profile and
    experiment gains to the start profile gives that profile and the experiment's PID table."""
    from modelgen.analysis.calibration import apply, fitted_values

    study = sprinta_study
    plan = study.plant_file.calibration
    calibrated = study.plant_file.profile("calibrated")
    gains = study.experiment_gains(calibrated, "own")
    values = fitted_values(study, plan, calibrated, gains)
    start = study.plant_file.profile(plan.start_profile)
    profile, fitted_gains = apply(study, start, study.default_gains, plan.controller, plan.parameters, values)
    assert profile.friction == calibrated.friction
    assert profile.amplifier_bandwidth_hz == pytest.approx(calibrated.amplifier_bandwidth_hz, rel=1e-12)
    assert profile.delay_fraction == calibrated.delay_fraction
    for k, v in study.study_plan.experiment.gains["pid"].items():
        np.testing.assert_allclose(fitted_gains.table("pid")[k], v, rtol=1e-12)


def _batch(f):
    return lambda points: [f(u) for u in points]


def test_profile_interval_of_linear_least_squares_is_the_t_interval():
    """For a linear model the profile is a parabola and the F-threshold interval is exactly
    t-hat +- t(0.975; N - p) sd: a closed form the profile (refits, threshold, interpolation) must hit."""
    from scipy.stats import t as student

    from modelgen.analysis.uncertainty import profile_intervals

    rng = np.random.default_rng(3)
    X, y, truth, fit = _linear_problem(rng)
    f = lambda u: X @ u - y  # noqa: E731
    lin = fit_uncertainty(f, fit, ["a", "b", "c"], lambda u: list(u))
    prof = profile_intervals(_batch(f), fit, ["a", "b", "c"], lambda u: list(u), step=0.02, iterations=20)
    q = student.ppf(0.975, len(y) - 3)
    for k, p in enumerate(prof.parameters):
        sd = math.sqrt(lin.covariance[k, k])
        assert p.low == pytest.approx(fit[k] - q * sd, abs=1e-6)
        assert p.high == pytest.approx(fit[k] + q * sd, abs=1e-6)
    assert not prof.better_fit_found and prof.rss_min == pytest.approx(prof.rss_fit)


def test_profile_intervals_cover_a_nonlinear_models_truth_in_at_least_90_percent_of_draws():
    """y = a exp(-b x) with log-normal noise, fitted in log space (the calibration's form): 200 draws,
    each 95 % profile interval should hold its truth about 95 % of the time."""
    from scipy.optimize import least_squares

    from modelgen.analysis.uncertainty import profile_intervals

    rng = np.random.default_rng(4)
    x = np.linspace(0.0, 3.0, 7)  # seven numbers, as the coverage benchmark's circle column
    hits, total = 0, 0
    for _ in range(200):
        truth = rng.uniform(0.3, 0.7, 2)
        measured = np.exp(np.log(1 + truth[0]) - 2 * truth[1] * x + 0.1 * rng.standard_normal(len(x)))
        f = lambda u, m=measured: np.log(1 + u[0]) - 2 * u[1] * x - np.log(m)  # noqa: E731
        fit = least_squares(f, [0.5, 0.5], bounds=(0, 1)).x
        prof = profile_intervals(_batch(f), fit, ["a", "b"], lambda u: list(u), step=0.05)
        for p, t in zip(prof.parameters, truth):
            hits += p.low <= t <= p.high
            total += 1
    assert hits / total >= 0.90, hits / total


def test_profile_of_a_parameter_the_residuals_do_not_see_spans_its_box_and_finds_a_better_fit():
    from modelgen.analysis.uncertainty import profile_intervals

    rng = np.random.default_rng(5)
    X, y, truth, fit = _linear_problem(rng, p=2)
    f = lambda u: X @ u[:2] - y  # noqa: E731
    start = np.array([fit[0] + 0.05, fit[1], 0.5])  # off the optimum in a: the profile of the others finds it
    prof = profile_intervals(_batch(f), start, ["a", "b", "blind"], lambda u: list(u), step=0.1)
    assert [p.determined for p in prof.parameters] == [True, True, False]
    assert prof.parameters[2].low == 0.0 and prof.parameters[2].high == 1.0
    assert prof.better_fit_found and prof.rss_min < prof.rss_fit


def test_profile_predictions_are_envelopes_over_the_accepted_points():
    from modelgen.analysis.uncertainty import profile_intervals, profile_ordering_decided, profile_predictions

    rng = np.random.default_rng(6)
    X, y, truth, fit = _linear_problem(rng, p=2)
    f = lambda u: X @ u - y  # noqa: E731
    prof = profile_intervals(_batch(f), fit, ["a", "b"], lambda u: list(u), step=0.05)
    pred = lambda u: np.array([u[0], u[0] + 10.0, u[1]])  # noqa: E731
    out, Y, spent = profile_predictions(_batch(pred), ["a", "a+10", "b"], prof)
    assert spent == len(Y) == 1 + sum(q.parameter >= 0 for q in prof.accepted)
    assert out[0].value == pytest.approx(fit[0])
    # a's envelope lies inside its own profile interval (the accepted points' hull, before interpolation)
    assert prof.parameters[0].low <= out[0].low <= out[0].value <= out[0].high <= prof.parameters[0].high
    assert profile_ordering_decided(Y, 0, 1)  # a < a + 10 everywhere
    assert not profile_ordering_decided(Y, 0, 0)


def test_the_report_shows_a_stored_uncertainty_study(sprinta, sprinta_study, tmp_path):
    """The record is written, read back checked, and the report's section tabulates each parameter's
    interval and each entry's per controller, and counts the orderings the intervals decide."""
    from modelgen.analysis.calibration import CalibrationUncertainty
    from modelgen.analysis.records import read_records, record, write_record
    from modelgen.analysis.uncertainty import PredictionInterval, profile_intervals
    from modelgen.report.document import _study_sections

    rng = np.random.default_rng(7)
    X, y, truth, fit = _linear_problem(rng, p=2)
    prof = profile_intervals(_batch(lambda u: X @ u - y), fit, ["coulomb[1]", "viscous_scale"], lambda u: list(u))
    rows = [
        PredictionInterval(f"{c} circle max q1", v, v / 2, v * 2, math.nan)
        for c, v in (("pid", 100.0), ("controller1", 80.0), ("controller2", 90.0))
    ]
    pairs = [
        {"label": "circle max q1: pid < controller1", "thesis_below": False, "predicted_below": False,
         "kept": True, "decided": True},
        {"label": "circle max q1: controller1 < controller2", "thesis_below": False, "predicted_below": True,
         "kept": False, "decided": False},
    ]  # fmt: skip
    res = CalibrationUncertainty(prof, "shared", rows, pairs, 12, "profile", ("pid", "controller1", "controller2"))
    write_record(record("uncertainty", sprinta_study, "calibrated", res.to_dict()), tmp_path / "uncertainty.json")
    records, notes = read_records(tmp_path, sprinta.hash)
    (sec,) = _study_sections(sprinta, records, notes)
    params, entries = sec.tables
    assert [r[0] for r in params.rows] == ["coulomb[1]", "viscous_scale"]
    assert params.rows[0][2] == f"{prof.parameters[0].low:.4g} to {prof.parameters[0].high:.4g}"
    assert entries.header == ["entry", "pid", "controller1", "controller2"]
    assert entries.rows == [["circle max q1", "100 (50 to 200)", "80 (40 to 160)", "90 (45 to 180)"]]
    assert "profile intervals" in sec.text[0] and "12 column evaluations" in sec.text[0]
    assert "the intervals decide 1, of which 1 are as on the robot" in sec.text[1]
    # a record missing what the section reads is refused when read, naming the field
    bad = json.loads((tmp_path / "uncertainty.json").read_text())
    del bad["fit"]["parameters"]
    (tmp_path / "uncertainty.json").write_text(json.dumps(bad))
    with pytest.raises(ModelgenError, match="fit.parameters"):
        read_records(tmp_path, sprinta.hash)
