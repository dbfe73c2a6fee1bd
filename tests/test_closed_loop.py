"""Closed-loop reference simulation: chapter 5 reproduced, every controller on every SPRINTA test,
the thesis's tables, and the simulate command's outputs."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest
from cli_support import run_modelgen

from modelgen.analysis.study import RunRequest, Study, format_tables
from modelgen.control import registry
from modelgen.description import TrajectoryOptions, load_robot, load_study
from modelgen.sim.simulation import SimulationConfig, simulate
from modelgen.sim.trajectory import make_trajectory


@pytest.fixture(scope="module")
def chapter5(planar2):
    """Chapter 5: 2-DOF arm, full model with all kinetic parameters 20 % off, 0.2 ms torque update.

    Run on the C engine (the generated double step in the sample loop in C): 20 000 samples a run
    take 13-17 s each in the Python loop and about 1 s in C. The C loop computes what the Python
    loop computes with the same step (tests/test_batch.py); against the CasADi step it agrees to
    rounding: vsc_fixed's chattering equal to the last digit, vsc_integral's 6 946 against 6 928 N m/s
    (the integral accumulates the last-bit differences)."""
    from modelgen.analysis.c_engine import run_in_c, step_package

    st = Study(planar2)
    cfg = SimulationConfig(quantise_encoder=False, quantise_command=False, decimation=20)
    out = {}
    for c in ("vsc_fixed", "vsc_indexed", "vsc_integral", "slotine_boundary", "slotine_yeung"):
        ctl = st.controller(c, "full", 1.2)
        res = run_in_c(st, ctl, step_package(st, ctl), RunRequest(c, "chapter5", "full", 1.2, cfg))
        assert res.metrics["provenance"]["engine"] == "c"
        hold = res.t > 3.5  # the last 0.5 s: regulation at rest
        E = res.q_demand - res.q
        out[c] = {
            "chatter": np.array(res.metrics["chattering_Nm_per_s"]),
            "offset": np.abs(E[hold]).mean(axis=0),
            "final": np.abs(E[-1]),
        }
    return out


def test_chapter5_fixed_bounds_chatter(chapter5):
    # measured: fixed 393 613 / 101 877 N m/s against indexed 3 011 / 5 250 N m/s
    assert np.all(chapter5["vsc_fixed"]["chatter"] > 15 * chapter5["vsc_indexed"]["chatter"])


def test_chapter5_indexed_bounds_leave_an_offset(chapter5):
    # measured: 2.9e-3 / 3.9e-3 rad mean |E| while holding, against 2.4e-5 / 8.0e-5 rad with fixed bounds
    assert np.all(chapter5["vsc_indexed"]["offset"] > 1e-3)
    assert np.all(chapter5["vsc_indexed"]["offset"] > 20 * chapter5["vsc_fixed"]["offset"])


def test_chapter5_integral_removes_offset_without_chattering(chapter5):
    # measured (C engine): final |E| 6.4e-7 / 4.8e-6 rad; chattering 6 946 / 5 227 N m/s (fixed: 393 613 / 101 877)
    assert np.all(chapter5["vsc_integral"]["final"] < 1e-4)
    assert np.all(chapter5["vsc_integral"]["final"] < chapter5["vsc_indexed"]["offset"] / 50)
    assert np.all(chapter5["vsc_integral"]["chatter"] < chapter5["vsc_fixed"]["chatter"] / 15)


def test_boundary_layers_trade_chattering_for_accuracy(chapter5):
    # measured: chattering 278 / 59 N m/s (fixed: 393 613 / 101 877); hold error 0.010 / 0.008 rad
    for c in ("slotine_boundary", "slotine_yeung"):
        assert np.all(chapter5[c]["chatter"] < chapter5["vsc_fixed"]["chatter"] / 100)
        assert np.all(chapter5[c]["offset"] > 20 * chapter5["vsc_integral"]["final"])


THESIS = load_study(load_robot("sprinta")).measured
CASES = [(test, name, m or "simplified") for test in THESIS for name, law in registry().items() for m in law.models]


_SMOOTH: dict = {}


@pytest.mark.parametrize("test,controller,model", CASES, ids=[f"{t}-{c}-{m}" for t, c, m in CASES])
def test_every_controller_tracks_every_sprinta_test(sprinta, sprinta_study, test, controller, model):
    """Within the torque limits; |E|max < 20 000 counts and < 70 mm off the path, on the smooth
    demand (quintic moves, the goalpost's corners blended over 50 ms): a controller that tracks at
    all tracks it.

    Under the default constant-speed demand five runs leave the 20 000 counts on the goalpost
    (computed_torque simplified 28 230 and full 22 142, vsc_fixed 24 799, slotine_boundary 23 665,
    slotine_yeung 23 668, all simplified): the velocity steps of the literal reading, a finding the
    README reports, not a condition of this test.
    """
    smooth = TrajectoryOptions(time_scaling="quintic", blend_corners=True)
    traj = _SMOOTH.setdefault(test, make_trajectory(sprinta, test, smooth))
    ctl = sprinta_study.controller(controller, model)
    m = simulate(sprinta, sprinta_study.specs, ctl, traj, SimulationConfig(), sprinta_study.chain).metrics
    assert np.all(np.array(m["peak_torque_Nm"]) <= sprinta.torque_limits + 1e-9)
    assert max(m["abs_error_max_counts"]) < 20_000
    assert m["cartesian_deviation_max_mm"] < 70.0
    assert all(np.isfinite(v) for v in m["abs_error_integral_counts_s"])


def test_thesis_tables_in_simulation(sprinta_study, capsys):
    rows = sprinta_study.thesis_tables()
    assert len(rows) == 15
    text = format_tables(rows)
    for test in THESIS:
        assert test in text
    with capsys.disabled():
        print("\n" + text)
    # whether the thesis's ordering holds is a finding (README), not a condition: check the table itself
    for r in rows:
        assert r["thesis"]["max"] == THESIS[r["test"]]["max"][r["controller"]]
        assert all(np.isfinite(v) and v >= 0 for v in r["metrics"]["abs_error_max_counts"])
        # the printed row shows exactly the simulated numbers
        assert "/".join(f"{x:.0f}" for x in r["metrics"]["abs_error_max_counts"]) in text


def test_simulate_command_writes_metrics_and_timeseries(tmp_path):
    out = tmp_path / "run"
    proc = run_modelgen("simulate", "sprinta", "--controller", "pid", "--trajectory", "circle", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["controller"] == "pid" and len(metrics["abs_error_max_counts"]) == 3
    assert str(metrics["abs_error_max_counts"]) in proc.stdout
    # what ran, recorded and printed (issue 23): the study's calibrated plant, its chosen scaling, the gains
    from modelgen.analysis.study import Study
    from modelgen.description import load_robot

    study = Study(load_robot("sprinta"))
    plant = study.plant_file.profile(None)
    p = metrics["provenance"]
    assert p["plant"] == plant.name == "calibrated" and p["engine"] == "python"
    assert p["time_scaling"] == study.experiment_scaling(plant)
    assert p["gains_sha256"] == study.experiment_gains(plant).key and p["model_scale"] == 1.0
    assert f"plant {p['plant']}, time scaling {p['time_scaling']}, engine python" in proc.stdout
    with open(out / "timeseries.csv") as f:
        rows = list(csv.reader(f))
    assert rows[0][:4] == ["t[s]", "q_d1[rad]", "q_d2[rad]", "q_d3[rad]"] and len(rows[0]) == 1 + 7 * 3
    assert rows[0][-1] == "tau3[N m]"
    assert len(rows) > 1000
    t = np.array([float(r[0]) for r in rows[1:]])
    assert np.all(np.diff(t) > 0)


def test_simulate_bad_controller_is_one_line(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "modelgen.cli", "simulate", "sprinta", "--controller", "lqr", "--trajectory", "circle"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "unknown controller 'lqr'" in proc.stderr and "Traceback" not in proc.stderr


def test_parallel_prefetch_gives_the_serial_loop_bit_for_bit(sprinta, sprinta_study):
    """Issue 25: the build's runs in forked processes (Study.prefetch) are the serial loop's runs,
    arrays and metrics bit for bit, memoised as run() memoises them (a second prefetch runs none)."""
    plant = sprinta_study.study_plant
    requests = [
        RunRequest("pid", "circle", plant=plant, time_scaling="trapezoidal"),
        RunRequest("controller2", "straight_line", plant=plant),
        RunRequest("pid", "straight_line"),  # the ideal plant
    ]
    serial = [sprinta_study.run(r, keep=False) for r in requests]
    study = Study(sprinta, derived=sprinta_study.derived, engine=sprinta_study.engine)
    assert study.prefetch(requests, workers=2) == 3
    assert study.prefetch(requests, workers=2) == 0
    for r, s in zip(requests, serial):
        p = study.run(r)
        for name in ("t", "q", "qd", "tau", "q_measured"):
            np.testing.assert_array_equal(getattr(p, name), getattr(s, name))
        assert json.dumps(p.metrics, sort_keys=True) == json.dumps(s.metrics, sort_keys=True)


FTZ_DAZ_SCRIPT = r"""
import ctypes, sys
import numpy as np
from modelgen.sim.simulation import nearest_distances

# the straight line's shape: 1,000 points along x and y, then its end point held 1,001 times, at x = 0
line = np.linspace([0.65, 0.0, -0.1], [0.0, 0.55, -0.1], 1000)
path = np.vstack([line, np.repeat(line[-1:], 1001, axis=0)])
points = path[::3] + np.random.default_rng(5).normal(0.0, 1e-3, (len(path[::3]), 3))
tree = nearest_distances(points, path)
ctypes.CDLL(sys.argv[1])
assert not np.array([5e-324])[0] > 0, "the library did not set denormals-are-zero"
print(np.array_equal(nearest_distances(points, path), tree))
"""


def test_cartesian_deviation_in_a_process_with_denormals_are_zero(tmp_path):
    """A process that loaded a library built with -ffast-math (denormals-are-zero and flush-to-zero
    set for it) still gets the Cartesian deviation, bit for bit the k-d tree's: on the straight
    line's path, whose held end point has x = 0 exactly, scipy's tree build split at nextafter(0)
    and recursed until the stack overflowed (how a CI worker died)."""
    from codegen_support import need

    (tmp_path / "fast.c").write_text("double twice(double x) { return 2 * x; }\n")
    lib = tmp_path / "libfast.so"
    cmd = [need("gcc"), "-O2", "-ffast-math", "-shared", "-fPIC", str(tmp_path / "fast.c"), "-o", str(lib)]
    subprocess.run(cmd, check=True)
    proc = subprocess.run([sys.executable, "-c", FTZ_DAZ_SCRIPT, str(lib)], capture_output=True, text=True)
    assert proc.returncode == 0, (proc.returncode, proc.stderr[-2000:])
    assert proc.stdout.split() == ["True"], proc.stdout
