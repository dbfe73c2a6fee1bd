"""Simplified models: sparsity of eq. 96, constants as averages and least-squares fits of the full model."""

from __future__ import annotations

import numpy as np
import pytest

from modelgen.model.sampling import random_motor_states, workspace_grid
from modelgen.model.simplified import FAMILY, SIGNIFICANT_DIGITS, Sample, default_sample, fit_family

# constants are stored rounded to SIGNIFICANT_DIGITS: half a unit in the last kept digit
ROUNDING = 0.5 * 10.0 ** (1 - SIGNIFICANT_DIGITS)


@pytest.fixture(scope="module")
def family(sprinta_model, sprinta_ref):
    return fit_family(sprinta_model, ref=sprinta_ref)


def test_family_members(family):
    assert tuple(family) == FAMILY


def test_eq96_sparsity(family):
    M = family["eq96"].mass
    zero = [(0, 2), (2, 0), (1, 2), (2, 1)]
    assert all(M[i, j] == 0.0 for i, j in zero)
    assert all(M[i, i] > 0 for i in range(3))
    assert M[0, 1] == M[1, 0]
    rows = sorted((r, j, k) for r, j, k in family["eq96"].monomials)
    assert rows == [(0, 0, 0), (0, 1, 1), (1, 0, 0), (1, 1, 1), (2, 2, 2)]


def test_constant_mass_is_the_average_over_the_stated_sample(sprinta, sprinta_model, family, sprinta_direct_model):
    """Recomputed by the direct motor-coordinate Lagrangian on the same grid (independent route)."""
    q = workspace_grid(sprinta, sprinta.data.simplified.grid_points)
    M_direct = np.mean(sprinta_direct_model.evaluate(q, np.zeros_like(q), np.zeros_like(q))[0], axis=0)
    np.testing.assert_allclose(family["constant_m"].mass, M_direct, rtol=ROUNDING + 1e-13)
    mask = np.array([[1, 1, 0], [1, 1, 0], [0, 0, 1]])
    np.testing.assert_allclose(family["eq96"].mass, M_direct * mask, rtol=ROUNDING + 1e-13)


def test_coriolis_coefficients_are_least_squares_optimal(sprinta, sprinta_model, sprinta_ref, family):
    """Residuals of the fit are orthogonal to every fitted velocity product (normal equations)."""
    sample = default_sample(sprinta_model)
    c = sprinta_ref.coriolis(sample.q, sample.qd)
    s = family["eq96"]
    for row in range(3):
        idx = [t for t, (r, _, _) in enumerate(s.monomials) if r == row]
        A = np.stack([sample.qd[:, s.monomials[t][1]] * sample.qd[:, s.monomials[t][2]] for t in idx], axis=1)
        resid = c[:, row] - A @ s.coefficients[idx]
        # stationarity up to the coefficients' rounding: |A^T r| <= |A^T A| |delta c|
        slack = np.abs(A.T @ A) @ (np.abs(s.coefficients[idx]) * ROUNDING)
        assert np.all(np.abs(A.T @ resid) <= slack + 1e-9 * np.linalg.norm(A) * np.linalg.norm(c[:, row]))
        # and perturbing any coefficient makes the fit worse
        for t in range(len(idx)):
            for eps in (1e-4, -1e-4):
                coef = s.coefficients[idx].copy()
                coef[t] += eps
                assert np.sum((c[:, row] - A @ coef) ** 2) > np.sum(resid**2)


def test_richer_models_fit_better_on_the_sample(sprinta_model, family):
    rms = {k: family[k].fit_rms for k in ("eq96", "constant_mc", "constant_m")}
    assert np.all(rms["constant_mc"] <= rms["eq96"] + 1e-12)
    assert np.all(rms["eq96"] <= rms["constant_m"] + 1e-12)


def test_full_m_no_gravity_is_full_model_minus_gravity(sprinta, sprinta_ref, family):
    q, qd, qdd = random_motor_states(sprinta, 100, seed=12)
    np.testing.assert_allclose(
        family["full_m_no_gravity"].inverse_dynamics(q, qd, qdd),
        sprinta_ref.inverse_dynamics(q, qd, qdd) - sprinta_ref.gravity(q),
        rtol=1e-11,
        atol=1e-11,
    )


def test_sample_and_pattern_are_selectable(sprinta, sprinta_model, sprinta_ref, family):
    q, qd, _ = random_motor_states(sprinta, 300, seed=13)
    custom = fit_family(
        sprinta_model,
        Sample(q, qd, "custom"),
        mass_pattern=[[1, 1], [2, 2], [3, 3]],
        coriolis_monomials=[[1, 1, 2], [2, 1, 1]],
        ref=sprinta_ref,
    )
    M = custom["eq96"].mass
    assert np.count_nonzero(M - np.diag(np.diag(M))) == 0
    assert not np.allclose(np.diag(M), np.diag(family["eq96"].mass))
    assert custom["eq96"].monomials == [(0, 0, 1), (1, 0, 0)]


def test_constants_are_reproducible(sprinta_model, sprinta_ref, family):
    again = fit_family(sprinta_model, ref=sprinta_ref)
    assert np.array_equal(again["eq96"].mass, family["eq96"].mass)
    assert np.array_equal(again["eq96"].coefficients, family["eq96"].coefficients)
