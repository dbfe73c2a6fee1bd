"""The adaptive controller (eq. 35-38): its regressor is the model, and adaptation pays."""

from __future__ import annotations

import numpy as np
import pytest

from modelgen.analysis.study import RunRequest, Study
from modelgen.control import regressor_full, regressor_simplified
from modelgen.description import load_gains
from modelgen.model.sampling import random_motor_states
from modelgen.model.simplified import fit_family
from modelgen.sim.simulation import SimulationConfig


def test_full_regressor_is_m_a_plus_c_v_plus_g(sprinta, sprinta_model, sprinta_ref):
    """Y(q, qd, v, a) delta = M(q) a + C(q, qd) v + G(q), with v != qd (two-velocity form)."""
    Yf, delta0, names = regressor_full(sprinta_model)
    q, qd, a = random_motor_states(sprinta, 200, seed=61, near_dead_points=0.1)
    v = np.random.default_rng(62).normal(size=q.shape)
    M, C, G = sprinta_ref.mass_matrix(q), sprinta_ref.coriolis_matrix(q, qd), sprinta_ref.gravity(q)
    expected = np.einsum("nij,nj->ni", M, a) + np.einsum("nij,nj->ni", C, v) + G
    got = np.array([np.array(Yf(q[k], qd[k], v[k], a[k])) @ delta0 for k in range(len(q))])
    np.testing.assert_allclose(got, expected, rtol=1e-10, atol=1e-10)
    assert len(names) < 50  # parameters that cannot act on the motors are dropped


def test_simplified_regressor_is_the_eq96_model(sprinta, sprinta_model, sprinta_ref):
    fam = fit_family(sprinta_model, ref=sprinta_ref)
    Yf, delta0, _ = regressor_simplified(fam["eq96"], 3)
    q, qd, a = random_motor_states(sprinta, 50, seed=63)
    for k in range(len(q)):
        np.testing.assert_allclose(
            np.array(Yf(q[k], qd[k], qd[k], a[k])) @ delta0,
            fam["eq96"].inverse_dynamics(q[k], qd[k], a[k]),
            rtol=1e-12,
            atol=1e-12,
        )


def test_adaptation_removes_most_of_a_20_percent_parameter_error(planar2):
    """Chapter 5 demand, all parameters 20 % off: measured integral |E| 469 / 759 counts s with the
    estimates frozen (gamma = 0) against 21 / 25 with gamma = 0.5."""
    st = Study(planar2)
    cfg = SimulationConfig(quantise_encoder=False, quantise_command=False, decimation=20)
    gains = load_gains(planar2)
    out = {}
    for gamma in (0.0, 0.5):
        candidate = gains.with_table("adaptive", dict(gains.table("adaptive"), gamma=gamma))
        out[gamma] = np.array(
            st.run(RunRequest("adaptive", "chapter5", "full", 1.2, cfg, candidate)).metrics[
                "abs_error_integral_counts_s"
            ]
        )
    assert np.all(out[0.5] < out[0.0] / 10)


@pytest.mark.parametrize("model", ["simplified", "full"])
def test_adaptive_state_starts_at_the_scaled_model(sprinta, model):
    st = Study(sprinta)
    from modelgen.control import build_controller

    c1 = build_controller(
        sprinta, "adaptive", st.specs, st.family, load_gains(sprinta), model=model, symbolic_model=st.model
    )
    c2 = build_controller(
        sprinta,
        "adaptive",
        st.specs,
        st.family,
        load_gains(sprinta),
        model=model,
        model_scale=1.2,
        symbolic_model=st.model,
    )
    np.testing.assert_allclose(c2.initial_state(), 1.2 * c1.initial_state())
    assert c1.n_state == len(c1.initial_state())
