"""Seconds to simulate 1 s of the circle test with Controller 2: the C closed loop against the
Python reference loop, in the same run. Target (issue 4): the C loop under 50 ms per simulated second.

Usage: python benchmarks/simulate.py [--model simplified|full] [--repeat N]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np


def measure(model: str = "simplified", repeat: int = 5) -> dict:
    """Seconds per simulated second, C loop and Python loop, medians (benchmarks/run.py tabulates it)."""
    from modelgen.analysis.study import Study
    from modelgen.control import build_controller
    from modelgen.description import load_gains, load_robot
    from modelgen.sim.closed_loop import CClosedLoop
    from modelgen.sim.simulation import simulate
    from modelgen.sim.trajectory import make_trajectory

    robot = load_robot("sprinta")
    st = Study(robot)
    ctl = build_controller(robot, "controller2", st.specs, st.family, load_gains(robot), model=model)
    traj = make_trajectory(robot, "circle")
    seconds = traj.t[-1]
    root = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as tmp:
        loop = CClosedLoop(robot, root / "generated" / "sprinta", [ctl], Path(tmp))
        c_times, py_times = [], []
        for _ in range(repeat):
            loop.simulate(ctl, traj)
            c_times.append(loop.last_seconds)
        for _ in range(max(1, repeat // 2)):
            t0 = time.perf_counter()
            simulate(robot, st.specs, ctl, traj)
            py_times.append(time.perf_counter() - t0)
    return {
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
    print(f"{'C (generated plant+ctrl)':28s} {c:18.4f}")
    print(f"{'Python reference':28s} {p:18.4f}")
    print(
        f"ratio Python / C: {p / c:.0f}x; target C < 0.050 s per simulated second "
        f"({seconds:.2f} s circle test, Controller 2 with the {args.model} model, RK4 1e-5 s, median of "
        f"{args.repeat})"
    )


if __name__ == "__main__":
    main()
