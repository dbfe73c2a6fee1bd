"""Generated C: per-function operations, object size, ns per call (double/float), and the Python
reference in the same run; plus cold generate-and-compile time.

Usage: python benchmarks/codegen.py [ROBOT]     (default: sprinta)
Targets (issue 3), full SPRINTA inverse dynamics: <= 300 arithmetic ops, <= 2 sin + 2 cos + 2 sqrt,
no atan/tan, < 100 ns per call; (issue 14) cold derive + generate + compile of the whole package
<= 5 s, inverse dynamics <= 0.15 x Pinocchio's C++ RNEA on the joint-space chain.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
import timeit
from pathlib import Path

import numpy as np

from modelgen.verify.budgets import measure_ns, symbol_sizes

ROOT = Path(__file__).resolve().parents[1]
# the flags the Pinocchio peer is built with, for a same-flags comparison beside the package's own -O2
PEER_CFLAGS = "-std=c99 -O3 -march=native -fno-math-errno"


def compile_time(folder: Path, src: str, out: Path, extra=()) -> float:
    t0 = time.perf_counter()
    subprocess.run(["gcc", "-std=c99", "-O2", *extra, "-c", str(folder / src), "-o", str(out)], check=True)
    return time.perf_counter() - t0


CASADI_BENCH = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>
#include "casadi_id.h"
#define CALLS 200000
static double now_ns(void) { struct timespec ts; clock_gettime(CLOCK_MONOTONIC, &ts); return ts.tv_sec * 1e9 + ts.tv_nsec; }
int main(void)
{
  static double q[%(n)d] = {%(q)s}, qd[%(n)d] = {%(qd)s}, qdd[%(n)d] = {%(qdd)s}, tau[%(n)d];
  static casadi_real w[100000];
  static casadi_int iw[1000];
  const casadi_real *arg[3] = {q, qd, qdd};
  casadi_real *res[1] = {tau};
  volatile double sink = 0.0;
  double t0, t1;
  int i;
  t0 = now_ns();
  for (i = 0; i < CALLS; ++i) {
    q[0] = %(q0)s + 1e-9 * (double)(i & 7);
    inverse_dynamics(arg, res, iw, w, 0);
    sink += tau[0];
  }
  t1 = now_ns();
  printf("%%.1f\n", (t1 - t0) / CALLS);
  return sink == 12345.0;
}
"""


def casadi_own_ns(robot: str, tmp: Path) -> float:
    """ns per call of CasADi's own C generator for the same inverse-dynamics function, built and
    timed like the package's bench main (-O2, the bench's state, 200 000 calls)."""
    import casadi as ca

    from modelgen import api
    from modelgen.codegen.package import bench_state

    r = api.load_robot(robot)
    spec = next(s for s in api.derive(r).specs if s.name == "inverse_dynamics")
    f = ca.Function("inverse_dynamics", spec.function.sx_in(), spec.function.call(spec.function.sx_in()))
    gen = ca.CodeGenerator("casadi_id.c", {"with_header": True})
    gen.add(f)
    gen.generate(str(tmp) + "/")
    q, qd, qdd = bench_state(r)
    (tmp / "casadi_bench.c").write_text(
        CASADI_BENCH % {"n": r.n, "q": ", ".join(q), "qd": ", ".join(qd), "qdd": ", ".join(qdd), "q0": q[0]}
    )
    subprocess.run(
        [
            "gcc",
            "-std=c99",
            "-O2",
            "-I",
            str(tmp),
            str(tmp / "casadi_id.c"),
            str(tmp / "casadi_bench.c"),
            "-lm",
            "-o",
            str(tmp / "casadi_bench"),
        ],
        check=True,
        capture_output=True,
    )
    return min(
        float(subprocess.run([str(tmp / "casadi_bench")], check=True, capture_output=True, text=True).stdout)
        for _ in range(3)
    )


def pinocchio_peer(robot: str) -> dict:
    """Pinocchio's C++ RNEA and ABA on the robot's joint-space link chain (no transmissions, no
    drive bodies: less than the generated motor-space functions compute). The peer is checked to
    compute the chain's torques (the RNEA route's CasADi function of the same chain) first."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from pinocchio_peer import pinocchio_ns

    from modelgen.codegen.package import bench_state
    from modelgen.description import load_robot
    from modelgen.description.link_chain import link_chain
    from modelgen.model.rnea import chain_functions
    from modelgen.model.transmission import Transmissions

    r = load_robot(robot)
    links = link_chain(r)
    # the generated bench main's state, in joint space (mid-range angles; its motor rates and
    # accelerations taken as joint ones: the timing hardly depends on them)
    qm, qdm, qddm = (np.array([float(x) for x in v]) for v in bench_state(r))
    q, qd, qdd = links.chain_state(Transmissions(r).joint_angles(qm), qdm, qddm)
    tau, rnea_ns, aba_ns, (rnea_same, aba_same) = pinocchio_ns(links.chain, q, qd, qdd)
    ours = np.array(chain_functions(links.chain)[0].function(q, qd, qdd)).ravel()
    agree = float(np.max(np.abs(np.array(tau) - ours)) / np.max(np.abs(ours)))
    assert agree < 1e-12, agree
    return {
        "rnea_best_ns": rnea_ns,
        "aba_best_ns": aba_ns,
        "rnea_ns": rnea_same,
        "aba_ns": aba_same,
        "agreement": agree,
    }


def measure(robot: str = "sprinta") -> dict:
    """Everything this benchmark measures, as data (benchmarks/run.py tabulates it)."""
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "modelgen.cli", "generate", robot, "--out", str(tmp / robot)],
            check=True,
            capture_output=True,
        )
        t_gen = time.perf_counter() - t0
        folder = tmp / robot
        # the package's own build of its whole library (model and controllers, both precisions),
        # with one job per core as a firmware engineer would run it
        jobs = os.cpu_count() or 1
        t1 = time.perf_counter()
        subprocess.run(["make", "-s", f"-j{jobs}", f"lib{robot}.a"], cwd=folder, check=True, capture_output=True)
        t_make = time.perf_counter() - t1
        cold = time.perf_counter() - t0
        t_cc = {
            src: compile_time(folder, src, tmp / (src + ".o"), ["-Wfloat-conversion"] if "f32" in src else [])
            for src in (f"{robot}.c", f"{robot}_f32.c")
        }
        sizes = {
            **symbol_sizes(tmp / f"{robot}.c.o"),
            **{k + "@f32": v for k, v in symbol_sizes(tmp / f"{robot}_f32.c.o").items()},
        }
        ns = measure_ns(folder, tmp)
        ns_native = measure_ns(folder, tmp, PEER_CFLAGS)
        if not ns or not ns_native:
            raise SystemExit("the bench main did not build or run")
        casadi_ns = casadi_own_ns(robot, tmp)
        try:
            peer = pinocchio_peer(robot)
        except (ImportError, SystemExit, subprocess.CalledProcessError) as exc:  # pin or Eigen headers absent
            peer = {"error": str(exc) or type(exc).__name__}
        manifest = json.loads((folder / "manifest.json").read_text())

    # the Python reference on the same state, in the same run
    from modelgen.description import load_robot
    from modelgen.model.lagrange import derive
    from modelgen.model.reference import ReferenceModel
    from modelgen.model.transmission import Transmissions

    r = load_robot(robot)
    ref = ReferenceModel(derive(r))
    q = Transmissions(r).motor_angles(r.joint_ranges.mean(axis=1))
    qd, qdd = np.full(r.n, 0.5), np.full(r.n, 1.0)
    calls = 2000
    py_ns = timeit.timeit(lambda: ref.inverse_dynamics(q, qd, qdd), number=calls) / calls * 1e9
    return {
        "robot": robot,
        "manifest": manifest,
        "ns": ns,
        "sizes": sizes,
        "python_ns": py_ns,
        "casadi_ns": casadi_ns,
        "pinocchio": peer,
        "ns_native": ns_native,
        "t_generate": t_gen,
        "t_compile": t_cc,
        "t_make": t_make,
        "jobs": jobs,
        "t_cold": cold,
    }


def main(argv):
    m = measure(argv[0] if argv else "sprinta")
    robot, manifest, ns, sizes, py_ns = m["robot"], m["manifest"], m["ns"], m["sizes"], m["python_ns"]
    t_gen, t_cc, cold = m["t_generate"], m["t_compile"], m["t_cold"]
    head = (
        f"{'function':52s} {'arith':>6s} {'transc.':>16s} {'bytes f64':>9s} {'bytes f32':>9s} "
        f"{'ns f64':>7s} {'ns f32':>7s}"
    )
    print(head)
    print("-" * len(head))
    for f in manifest["functions"]:
        ops = f["operations"]
        tr = ",".join(f"{v}{k}" for k, v in sorted(ops["transcendental"].items())) or "-"
        d, fl = ns.get(f["name"], (float("nan"),) * 2)
        # -O2 inlines each static kernel into its API function: the API symbol holds the code
        print(
            f"{f['name']:52s} {ops['arithmetic']:6d} {tr:>16s} {sizes.get(f['name'], 0):9d} "
            f"{sizes.get(f['name'] + '_f32@f32', 0):9d} {d:7.1f} {fl:7.1f}"
        )
    c_ns = ns[f"{robot}_inverse_dynamics"][0]
    print(
        f"\nPython reference inverse dynamics (numpy, one state): {py_ns:,.0f} ns per call; "
        f"generated C is {py_ns / c_ns:,.0f}x faster"
    )
    print(
        f"CasADi's own C generator, same function: {m['casadi_ns']:.1f} ns per call; ours is "
        f"{c_ns / m['casadi_ns']:.2f}x its time"
    )
    peer = m["pinocchio"]
    if "error" in peer:
        print(f"Pinocchio peer not run: {peer['error']}")
    else:
        fd = ns[f"{robot}_forward_dynamics"][0]
        print(
            f"Pinocchio 4 C++ (-O3 -march=native) on the joint-space link chain (no transmissions, no drives), "
            f"the bench main's protocol (one state, mean of 200,000 calls): RNEA {peer['rnea_ns']:.1f} ns, ABA "
            f"{peer['aba_ns']:.1f} ns; best of 200 passes over 256 random states: RNEA {peer['rnea_best_ns']:.1f} ns,"
            f" ABA {peer['aba_best_ns']:.1f} ns. Generated motor-space inverse dynamics (-O2): "
            f"{c_ns / peer['rnea_ns']:.3f}x RNEA's time ({c_ns / peer['rnea_best_ns']:.3f}x the best-of), forward "
            f"dynamics {fd / peer['aba_ns']:.3f}x ABA's ({fd / peer['aba_best_ns']:.3f}x); agreement with the "
            f"chain's RNEA route {peer['agreement']:.1e}"
        )
        nat_id, nat_fd = (m["ns_native"][f"{robot}_{k}"][0] for k in ("inverse_dynamics", "forward_dynamics"))
        print(
            f"the same with the peer's flags ({PEER_CFLAGS}): inverse dynamics {nat_id:.1f} ns, "
            f"{nat_id / peer['rnea_ns']:.3f}x RNEA's time; forward dynamics {nat_fd:.1f} ns, "
            f"{nat_fd / peer['aba_ns']:.3f}x ABA's"
        )
    print(
        f"cold derive + generate (a fresh `modelgen generate` process): {t_gen:.2f} s; `make -j{m['jobs']}` of the "
        f"library (model and controllers, double and float32): {m['t_make']:.2f} s; total {cold:.2f} s "
        f"(each model source alone: {', '.join(f'{k} {v:.2f} s' for k, v in t_cc.items())})"
    )


if __name__ == "__main__":
    main(sys.argv[1:])
