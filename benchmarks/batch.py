"""Runs per second of a batch of closed-loop runs on the calibrated plant: serial, and on a Dask
LocalCluster of 1 and 2 workers, in one run; and the projected time of the Monte Carlo study
(1,000 draws x PID, Controller 1, Controller 2 x 3 tests) on 1, 8 and 64 workers from the measured
per-run cost and the measured per-task overhead of the cluster.

Usage: python benchmarks/batch.py [--runs N]
"""

from __future__ import annotations

import argparse
import tempfile
import time


def measure(runs: int = 12, engine: str = "c", plant_dt: float | None = None) -> dict:
    from modelgen.analysis.batch import ResultStore, local_client, run_batch
    from modelgen.analysis.montecarlo import Draws, plan_runs
    from modelgen.analysis.study import Study
    from modelgen.description import load_robot

    study = Study(load_robot("sprinta"))
    controllers = [("pid", "simplified"), ("controller1", "simplified"), ("controller2", "simplified")]
    out: dict = {"engine": engine, "plant_dt": plant_dt or 1e-5}
    # every measurement has fresh draws (new keys: nothing reused); the first warms the compiled plant
    seeds = iter(range(1000, 2000))

    def specs():
        draws = Draws(max(1, -(-runs // 9)), seed=next(seeds))  # whole draws of 3 controllers x 3 tests
        return [s for _, s in plan_runs(study, controllers, draws, engine=engine, plant_dt=plant_dt)][:runs]

    def one_per_controller():  # warms the compiled plant and, for the C engine, each law's package
        return list({s.controller: s for s in specs()}.values())

    with tempfile.TemporaryDirectory() as tmp:
        run_batch(one_per_controller(), ResultStore(f"{tmp}/warm"))
        batch = specs()
        out["runs"] = runs = len(batch)
        t0 = time.perf_counter()
        run_batch(batch, ResultStore(f"{tmp}/serial"))
        out["serial_s"] = time.perf_counter() - t0
        for workers in (1, 2):
            client = local_client(workers)
            try:
                # the workers derive once (the compiled plant and packages are on disk since the serial run)
                run_batch(one_per_controller(), ResultStore(f"{tmp}/warm{workers}"), client)
                batch = specs()
                t0 = time.perf_counter()
                run_batch(batch, ResultStore(f"{tmp}/w{workers}"), client)
                out[f"cluster{workers}_s"] = time.perf_counter() - t0
            finally:
                client.close()
    per_run = out["serial_s"] / runs
    overhead = max(0.0, out["cluster1_s"] / runs - per_run)
    total = 1000 * len(controllers) * 3
    out["per_run_s"] = per_run
    out["overhead_per_task_s"] = overhead
    out["projected_s"] = {w: total * (per_run + overhead) / w for w in (1, 8, 64)}
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=12)
    ap.add_argument(
        "--engine",
        choices=["c", "python", "both"],
        default="both",
        help="the controller step: the generated C, the CasADi function, or each in turn",
    )
    ap.add_argument(
        "--plant-dt",
        type=float,
        default=None,
        help="also measure the C engine with this plant step (modelgen montecarlo --plant-dt)",
    )
    args = ap.parse_args()
    for engine in ("c", "python") if args.engine == "both" else (args.engine,):
        report(measure(args.runs, engine))
    if args.plant_dt:
        report(measure(args.runs, "c", args.plant_dt))


def report(r: dict) -> None:
    n = r["runs"]
    print(
        f"engine {r['engine']}, plant step {r['plant_dt']:g} s: {n} runs: serial {r['serial_s']:.1f} s ({n / r['serial_s']:.2f} runs/s), LocalCluster 1 worker "
        f"{r['cluster1_s']:.1f} s ({n / r['cluster1_s']:.2f} runs/s), 2 workers {r['cluster2_s']:.1f} s "
        f"({n / r['cluster2_s']:.2f} runs/s)"
    )
    print(f"per run {r['per_run_s']:.2f} s, cluster overhead per task {r['overhead_per_task_s']:.3f} s")
    for w, s in r["projected_s"].items():
        print(f"Monte Carlo 1,000 draws x 3 controllers x 3 tests on {w} workers: {s / 60:.1f} min (projected)")


if __name__ == "__main__":
    main()
