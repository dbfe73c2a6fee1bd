"""Identification (issue 28) on the SPRINTA and planar2: excitation design time and condition number
(beside random Fourier trajectories of the same limits), identification time for a 60 s simulated
log, and held-out torque errors against the CAD model's.

The simulated logs: the reference plant with a physically consistent 20 % error of every body (seed 100),
the SPRINTA's calibrated friction (planar2: 1 % of the limit Coulomb, 2 % viscous at the velocity
limit), encoder quantisation and 0.5 counts of noise, 0.2 % of the limit of torque noise, computed
torque on the CAD model tracking the design (the whole loop in C), a row per controller sample, the
command identified with half a sample of delay; the held-out log tracks another design (3 harmonics,
seed 7).

Usage: python benchmarks/identification.py [--json FILE]
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np

from modelgen import api
from modelgen.analysis.identification import (
    ExcitationOptions,
    FilterOptions,
    SimulatedLogging,
    design_excitation,
    identify,
    perturbed_parameters,
    simulated_log,
    validate,
)
from modelgen.description.plant_file import Friction, PlantProfile
from modelgen.model.base_parameters import identification_regressor


def run(name: str) -> dict:
    robot = api.load_robot(name)
    study = api.study(robot)
    model = study.model
    t0 = time.perf_counter()
    design = design_excitation(model, ExcitationOptions(period_s=10.0, starts=4))
    held = design_excitation(model, ExcitationOptions(period_s=10.0, starts=1, seed=7, harmonics=3))
    if name == "sprinta":
        cal = study.plant_file.profile("calibrated").friction
        friction = Friction(cal.coulomb, cal.viscous, cal.smoothing)
    else:
        friction = Friction(
            tuple(0.01 * robot.torque_limits), tuple(0.02 * robot.torque_limits / robot.velocity_limits)
        )
    profile = PlantProfile("identification", friction=friction, encoder_noise_counts=0.5)
    reg = identification_regressor(model, smoothing=friction.smoothing)
    truth = perturbed_parameters(robot, np.random.default_rng(100))
    logging = SimulatedLogging(periods=6)  # 60 s
    Ts = study.controller("computed_torque", "full").sample_period
    t1 = time.perf_counter()
    log = simulated_log(study, design.trajectory, profile, truth, 0, logging)
    t2 = time.perf_counter()
    ident = identify(model, log, FilterOptions(cutoff_hz=10.0, torque_delay_s=Ts / 2), reg=reg)
    t3 = time.perf_counter()
    check = validate(ident, simulated_log(study, held.trajectory, profile, truth, 1, SimulatedLogging(periods=2)))
    return {
        "robot": name,
        "design_seconds": design.seconds,
        "condition_number": design.condition,
        "random_condition_number_median": design.random_condition,
        "log_rows": len(log.t),
        "log_rate_hz": 1.0 / float(np.mean(np.diff(log.t))),
        "simulate_seconds": t2 - t1,
        "identify_seconds": t3 - t2,
        "identify_parts": ident.seconds,
        "rank": ident.base.rank,
        "columns": len(reg.columns),
        "held_out_rms_Nm": {k: v.tolist() for k, v in check.rms.items()},
        "held_out_percent_of_limit": {k: check.percent(k).tolist() for k in check.rms},
        "total_seconds": time.perf_counter() - t0,
    }


def run_ur5() -> dict:
    """The UR5 through its URDF (example-robot-data): no controller data, so its 60 s, 1 kHz log is
    open loop: the designed motion's positions quantised to a 20-bit encoder (assumed: the URDF states
    none), the torque of the perturbed model plus 0.2 % of the limit of noise."""
    import importlib.metadata
    import tempfile
    from pathlib import Path

    from modelgen.analysis.identification import MotionLog

    dist = importlib.metadata.distribution("example-robot-data")
    urdf = (
        Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))
        / "ur_description/urdf/ur5_robot.urdf"
    )
    folder = Path(tempfile.mkdtemp())
    (folder / "ur5.toml").write_text(
        f'[robot]\nname = "ur5"\ngravity = 9.81\nencoder_counts_per_rev = 1048576\n[urdf]\nfile = "{urdf}"\ntip = "tool0"\n'
    )
    robot = api.load_robot(folder / "ur5.toml")
    model = api.derive(robot).model
    t0 = time.perf_counter()
    design = design_excitation(model, ExcitationOptions(period_s=10.0, starts=1, samples=100))
    reg = identification_regressor(model)
    truth = perturbed_parameters(robot, np.random.default_rng(100))
    delta = np.array([truth.get(c.name, v) for c, v in zip(reg.columns, reg.cad)])
    rng = np.random.default_rng(0)
    t = np.arange(0.0, 60.0, 1e-3)
    q, qd, qdd = design.trajectory.evaluate(t)
    tau = (reg.evaluate(q, qd, qdd) @ delta).reshape(-1, robot.n)
    tau += rng.normal(size=tau.shape) * 0.002 * robot.torque_limits
    cpr = robot.counts_per_unit
    log = MotionLog("open-loop UR5 log", t, np.round(q * cpr) / cpr, tau)
    t1 = time.perf_counter()
    ident = identify(model, log, FilterOptions(cutoff_hz=10.0), reg=reg)
    t2 = time.perf_counter()
    held_q, held_qd, held_qdd = design_excitation(
        model, ExcitationOptions(starts=1, seed=7, harmonics=3)
    ).trajectory.evaluate(t[:20000])
    held_tau = (reg.evaluate(held_q, held_qd, held_qdd) @ delta).reshape(-1, robot.n)
    check = validate(ident, MotionLog("held out", t[:20000], np.round(held_q * cpr) / cpr, held_tau))
    return {
        "robot": "ur5 (URDF, open-loop log)",
        "design_seconds": design.seconds,
        "condition_number": design.condition,
        "random_condition_number_median": design.random_condition,
        "log_rows": len(t),
        "log_rate_hz": 1000.0,
        "identify_seconds": t2 - t1,
        "identify_parts": ident.seconds,
        "rank": ident.base.rank,
        "columns": len(reg.columns),
        "held_out_rms_Nm": {k: v.tolist() for k, v in check.rms.items()},
        "held_out_percent_of_limit": {k: check.percent(k).tolist() for k in check.rms},
        "total_seconds": time.perf_counter() - t0,
    }


if __name__ == "__main__":
    rows = [run(name) for name in ("planar2", "sprinta")] + [run_ur5()]
    for r in rows:
        print(json.dumps(r, indent=1))
    if "--json" in sys.argv:
        with open(sys.argv[sys.argv.index("--json") + 1], "w") as f:
            json.dump(rows, f, indent=1)
