"""The tuning procedure: same budget for every controller, golden-section search, constraints."""

from __future__ import annotations

import math

import numpy as np
import pytest

from modelgen.analysis.study import RunRequest, Study
from modelgen.analysis.tuning import _golden, rule_table, tune


def test_golden_section_uses_exactly_the_budget_and_finds_the_minimum():
    calls = []

    def f(x):
        calls.append(x)
        return (math.log(x) - math.log(23.0)) ** 2

    x, fx = _golden(f, 10.0, 80.0, 20)
    assert len(calls) == 20
    assert x == pytest.approx(23.0, rel=1e-3)


@pytest.fixture(scope="module")
def study(sprinta):
    return Study(sprinta)


def test_rule_follows_the_stated_formulas(study):
    M = np.diag(study.family["eq96"].mass)
    base = {"kp": [0, 0, 0], "kd": [0, 0, 0], "ki": [0, 0, 0], "windup": [1, 2, 3], "sample_period": 1e-3}
    t = rule_table(study, "pid", 40.0, 1.0, base)
    np.testing.assert_allclose(t["kp"], M * 1600)
    np.testing.assert_allclose(t["kd"], 2 * M * 40)
    np.testing.assert_allclose(t["ki"], M * 40**3 / 4)
    assert t["windup"] == [1.0, 2.0, 3.0] and t["sample_period"] == 1e-3


def test_tuning_is_consistent_and_budget_equal(study):
    results = [tune(study, name, "simplified", tests=("circle",), budget=3) for name in ("pid", "vsc_fixed")]
    for res in results:
        assert len(res.evaluations) == 3  # the same search budget for every controller
        assert res.feasible
        assert res.cost == min(j for _, _, j in res.evaluations)
        assert 10.0 <= res.omega <= 80.0
    # the reported cost is what the returned gains give when simulated again, from a data file
    import tempfile
    from pathlib import Path

    import tomli_w

    from modelgen.description import load_gains
    from modelgen.sim.simulation import SimulationConfig

    res = results[0]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "g.toml"
        path.write_text(tomli_w.dumps({**load_gains(study.robot).tables, "pid": res.table}))
        m = study.run(
            RunRequest("pid", "circle", "simplified", 1.0, SimulationConfig(), load_gains(study.robot, path))
        ).metrics
    assert float(np.sum(m["abs_error_integral_counts_s"])) == pytest.approx(res.cost, rel=1e-12)


def test_infeasible_search_keeps_data_file_gains(study):
    from modelgen.description import load_gains

    res = tune(study, "pid", "simplified", tests=("circle",), budget=2, chatter_limit=1e-6)
    assert not res.feasible and res.table == load_gains(study.robot).table("pid")
