"""`modelgen derive` prints the terms, their sizes after CSE, and the time taken."""

from __future__ import annotations

import json

from cli_support import run_modelgen


def run(*args):
    return run_modelgen(*args)


def test_derive_json_summary():
    proc = run("derive", "sprinta", "--json")
    assert proc.returncode == 0, proc.stderr
    s = json.loads(proc.stdout)
    assert s["robot"] == "sprinta"
    terms = s["terms"]
    for name in ("inverse_dynamics", "mass_matrix", "coriolis", "coriolis_matrix", "gravity"):
        assert terms[name]["arithmetic"] > 0
    # the dynamics need only sin/cos of the two drive inputs and one sqrt per drive; no atan/tan
    assert terms["inverse_dynamics"]["transcendental"] == {"sin": 2, "cos": 2, "sqrt": 2}
    assert set(s["simplified"]) == {
        "eq96",
        "eq96_gravity",
        "eq96_gravity_fit",
        "gravity_fit",
        "constant_m",
        "constant_mc",
        "full_m_no_gravity",
    }
    assert s["timings_s"]["total"] > 0
    assert s["regressor_shape"] == [3, 50]


def test_derive_text_summary_planar2():
    proc = run("derive", "planar2")
    assert proc.returncode == 0, proc.stderr
    assert "inverse_dynamics" in proc.stdout and "eq. 96 constants" in proc.stdout


def test_unknown_robot_is_one_clear_line():
    proc = run("derive", "no_such_robot")
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "no such file" in proc.stderr
    assert "Traceback" not in proc.stderr
