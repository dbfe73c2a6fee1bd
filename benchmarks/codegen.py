"""Generated C: per-function operations, object size, ns per call (double/float), and the Python
reference in the same run; plus cold generate-and-compile time.

Usage: python benchmarks/codegen.py [ROBOT]     (default: sprinta)
Targets (issue 3), full SPRINTA inverse dynamics: <= 300 arithmetic ops, <= 2 sin + 2 cos + 2 sqrt,
no atan/tan, < 100 ns per call; generate-and-compile of all SPRINTA functions < 10 s cold.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
import timeit
from pathlib import Path

import numpy as np

from modelgen.verify.budgets import measure_ns, symbol_sizes

ROOT = Path(__file__).resolve().parents[1]


def compile_time(folder: Path, src: str, out: Path, extra=()) -> float:
    t0 = time.perf_counter()
    subprocess.run(["gcc", "-std=c99", "-O2", *extra, "-c", str(folder / src), "-o", str(out)], check=True)
    return time.perf_counter() - t0


def measure(robot: str = "sprinta") -> dict:
    """Everything this benchmark measures, as data (benchmarks/run.py tabulates it)."""
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "modelgen.cli", "generate", robot, "--out", str(tmp / robot)], check=True,
                       capture_output=True)
        t_gen = time.perf_counter() - t0
        folder = tmp / robot
        t_cc = {src: compile_time(folder, src, tmp / (src + ".o"), ["-Wfloat-conversion"] if "f32" in src else [])
                for src in (f"{robot}.c", f"{robot}_f32.c")}
        cold = time.perf_counter() - t0
        sizes = {**symbol_sizes(tmp / f"{robot}.c.o"), **{k + "@f32": v for k, v in
                                                           symbol_sizes(tmp / f"{robot}_f32.c.o").items()}}
        ns = measure_ns(folder, tmp)
        if not ns:
            raise SystemExit("the bench main did not build or run")
        manifest = json.loads((folder / "manifest.json").read_text())

    # the Python reference on the same state, in the same run
    from modelgen.description import load_robot
    from modelgen.model.dynamics import derive
    from modelgen.model.reference import ReferenceModel
    from modelgen.model.transmission import Transmissions

    r = load_robot(robot)
    ref = ReferenceModel(derive(r))
    q = Transmissions(r).motor_angles(r.joint_ranges.mean(axis=1))
    qd, qdd = np.full(r.n, 0.5), np.full(r.n, 1.0)
    calls = 2000
    py_ns = timeit.timeit(lambda: ref.inverse_dynamics(q, qd, qdd), number=calls) / calls * 1e9
    return {"robot": robot, "manifest": manifest, "ns": ns, "sizes": sizes, "python_ns": py_ns, "t_generate": t_gen,
            "t_compile": t_cc, "t_cold": cold}


def main(argv):
    m = measure(argv[0] if argv else "sprinta")
    robot, manifest, ns, sizes, py_ns = m["robot"], m["manifest"], m["ns"], m["sizes"], m["python_ns"]
    t_gen, t_cc, cold = m["t_generate"], m["t_compile"], m["t_cold"]
    head = (f"{'function':52s} {'arith':>6s} {'transc.':>16s} {'bytes f64':>9s} {'bytes f32':>9s} "
            f"{'ns f64':>7s} {'ns f32':>7s}")
    print(head)
    print("-" * len(head))
    for f in manifest["functions"]:
        ops = f["operations"]
        tr = ",".join(f"{v}{k}" for k, v in sorted(ops["transcendental"].items())) or "-"
        d, fl = ns.get(f["name"], (float("nan"),) * 2)
        # -O2 inlines each static kernel into its API function: the API symbol holds the code
        print(f"{f['name']:52s} {ops['arithmetic']:6d} {tr:>16s} {sizes.get(f['name'], 0):9d} "
              f"{sizes.get(f['name'] + '_f32@f32', 0):9d} {d:7.1f} {fl:7.1f}")
    c_ns = ns[f"{robot}_inverse_dynamics"][0]
    print(f"\nPython reference inverse dynamics (numpy, one state): {py_ns:,.0f} ns per call; "
          f"generated C is {py_ns / c_ns:,.0f}x faster")
    print(f"generate: {t_gen:.2f} s; compile {', '.join(f'{k} {v:.2f} s' for k, v in t_cc.items())}; "
          f"generate-and-compile cold: {cold:.2f} s")


if __name__ == "__main__":
    main(sys.argv[1:])
