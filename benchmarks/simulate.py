"""Seconds to simulate 1 s of the circle test with Controller 2: the C closed loop against the
Python reference loop, in the same run. Target (issue 4): the C loop under 50 ms per simulated second.

Usage: python benchmarks/simulate.py [--model simplified|full] [--repeat N]
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def measure(model: str = "simplified", repeat: int = 5) -> dict:
    """Seconds per simulated second, C loop and Python loop, medians (benchmarks/run.py tabulates it):
    both on the rigid plant, the C loop with the generated double step, the Python loop with the
    CasADi step; the C loop's time includes its Python demand sampling and metrics."""
    from modelgen.analysis.c_engine import step_package
    from modelgen.analysis.study import Study
    from modelgen.description import load_robot
    from modelgen.sim.profile_loop import loop_library, run_profile_loop
    from modelgen.sim.simulation import SimulationConfig, simulate
    from modelgen.sim.trajectory import make_trajectory

    robot = load_robot("sprinta")
    st = Study(robot)
    ctl = st.controller("controller2", model)
    traj = make_trajectory(robot, "circle")
    seconds = traj.t[-1]
    plant = st.plant(None)
    config = SimulationConfig()
    run = loop_library(step_package(st, ctl), robot.name, ctl, plant)
    c_times: list[float] = []
    py_times: list[float] = []
    loop_times: list[float] = []

    def timed(*args):  # the C loop's call alone, as the loop before one sample loop was timed
        t0 = time.perf_counter()
        rows = run(*args)
        loop_times.append(time.perf_counter() - t0)
        return rows

    for _ in range(repeat):
        t0 = time.perf_counter()
        run_profile_loop(timed, robot, ctl, traj, config, plant, None, 0, st.chain)
        c_times.append(time.perf_counter() - t0)
    for _ in range(max(1, repeat // 2)):
        t0 = time.perf_counter()
        simulate(robot, st.specs, ctl, traj, config, st.chain, plant)
        py_times.append(time.perf_counter() - t0)
    return {
        "c_loop": float(np.median(loop_times)) / seconds,
        "c": float(np.median(c_times)) / seconds,
        "python": float(np.median(py_times)) / seconds,
        "seconds": seconds,
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", default="simplified")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    m = measure(args.model, args.repeat)
    c, p, seconds = m["c"], m["python"], m["seconds"]
    print(f"{'loop':28s} {'s per simulated s':>18s}")
    print(f"{'C loop call alone':28s} {m['c_loop']:18.4f}")
    print(f"{'C, with demand and metrics':28s} {c:18.4f}")
    print(f"{'Python reference':28s} {p:18.4f}")
    print(
        f"ratio Python / C: {p / c:.1f}x; target: the C loop call < 0.050 s per simulated second "
        f"({seconds:.2f} s circle test, Controller 2 with the {args.model} model, RK4 1e-5 s, median of "
        f"{args.repeat})"
    )


if __name__ == "__main__":
    main()
