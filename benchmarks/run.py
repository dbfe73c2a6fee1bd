"""Every benchmark, one table: each speed or size measure beside its baseline in the same run.

Usage: python benchmarks/run.py [--quick] [--suite]

Rows come from benchmarks/derive.py, codegen.py, simulate.py and m4_peers.py (each also runnable
alone for its detail), the deterministic counts of `modelgen budget`, a `modelgen build sprinta`
into an empty folder and again into the same folder. Wall-clock figures are this machine's and
vary from run to run; instruction counts do not.
--quick leaves out the two builds (about two minutes); --suite adds the test suite's wall time
(`pytest -q -n auto`, about half an hour on 2 cores).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT))

import codegen as codegen_bench  # noqa: E402
import derive as derive_bench  # noqa: E402
import m4_peers  # noqa: E402
import report as report_bench  # noqa: E402
import simulate as simulate_bench  # noqa: E402


def rows(quick: bool, suite: bool = False) -> list[tuple]:
    """(benchmark, measure, value, unit, baseline or None, target or None)."""
    out = []
    for robot in ("sprinta", "planar2"):
        s = derive_bench.run(robot)
        t = s["timings_s"]
        out.append(
            (
                "derive",
                f"{robot}: derivation incl. simplified fit and regressor",
                t["total"],
                "s",
                None,
                "< 3 s" if robot == "sprinta" else None,
            )
        )
        out.append(("derive", f"{robot}: cold process (import + derive)", s["wall_s"], "s", None, None))
    cg = codegen_bench.measure("sprinta")
    ns_d, ns_f = cg["ns"]["sprinta_inverse_dynamics"]
    out.append(
        (
            "codegen",
            "sprinta inverse dynamics, C double",
            ns_d,
            "ns/call",
            ("Python reference", cg["python_ns"]),
            "< 100 ns",
        )
    )
    out.append(
        (
            "codegen",
            "sprinta inverse dynamics, C float32",
            ns_f,
            "ns/call",
            ("Python reference", cg["python_ns"]),
            "< 100 ns",
        )
    )
    out.append(
        (
            "codegen",
            "sprinta inverse dynamics, CasADi's own C generator (peer)",
            cg["casadi_ns"],
            "ns/call",
            ("ours, C double", ns_d),
            None,
        )
    )
    peer = cg["pinocchio"]
    if "error" not in peer:
        out.append(
            (
                "codegen",
                "sprinta inverse dynamics, C double, vs Pinocchio C++ RNEA",
                ns_d,
                "ns/call",
                ("RNEA, joint-space chain", peer["rnea_ns"]),
                ">= 6.7x",
            )
        )
        out.append(
            (
                "codegen",
                "sprinta forward dynamics, C double, vs Pinocchio C++ ABA",
                cg["ns"]["sprinta_forward_dynamics"][0],
                "ns/call",
                ("ABA, joint-space chain", peer["aba_ns"]),
                None,
            )
        )
    out.append(
        (
            "codegen",
            f"sprinta generate (a cold process: derive, controllers) + make -j{cg['jobs']}",
            cg["t_cold"],
            "s",
            None,
            "<= 5 s",
        )
    )
    sim = simulate_bench.measure("simplified", 3)
    out.append(
        (
            "simulate",
            "circle, Controller 2: the C loop's call (one sample loop, rigid plant)",
            sim["c_loop"],
            "s per simulated s",
            ("Python loop", sim["python"]),
            "< 0.05",
        )
    )

    from modelgen.description import load_robot
    from modelgen.verify.budgets import measure

    robot = load_robot("sprinta")
    rep = measure(robot, ROOT.parent / "generated" / "sprinta", with_ns=False)
    for name, target in (
        ("inverse_dynamics", "<= 450"),
        ("simplified_eq96_inverse_dynamics", None),
        ("controller2_simplified", "< 600"),
        ("controller2_full", "<= 1000"),
    ):
        r = rep.row(name)
        base = ("full inverse dynamics", rep.row("inverse_dynamics").m4_max) if name.startswith("simplified") else None
        out.append(("budget", f"{name}: Cortex-M4F instructions, worst", r.m4_max, "instructions", base, target))
    for name, target in (("inverse_dynamics", "<= 600"), ("controller2_full", "<= 1400")):
        out.append(
            ("budget", f"{name}: Cortex-M4F est. cycles, worst", rep.row(name).m4_cycles, "cycles", None, target)
        )
    r = rep.row("inverse_dynamics")
    out.append(
        ("budget", "inverse_dynamics: host instructions (callgrind)", r.host_instructions, "instructions", None, None)
    )
    peers = m4_peers.measure("sprinta")["counts"]
    for name in ("inverse_dynamics", "forward_dynamics"):
        ours_insn, ours_cyc = peers["modelgen"][name]
        for peer, label in (("casadi_float", "CasADi float C"), ("sympy_rewritten", "SymPy cse + C99")):
            insn, cyc = peers[peer][name]
            out.append(
                (
                    "m4 peers",
                    f"{name}: M4F instructions, ours vs {label}",
                    ours_insn,
                    "instructions",
                    (label, insn),
                    None,
                )
            )
            out.append(
                ("m4 peers", f"{name}: M4F est. cycles, ours vs {label}", ours_cyc, "cycles", (label, cyc), None)
            )
    if not quick:
        with tempfile.TemporaryDirectory() as tmp:
            for what in ("into an empty folder", "again, nothing changed"):
                t0 = time.perf_counter()
                subprocess.run(
                    [sys.executable, "-m", "modelgen.cli", "build", "sprinta", "--out", str(Path(tmp) / "b")],
                    check=True,
                    capture_output=True,
                )
                out.append(("build", f"modelgen build sprinta, {what}", time.perf_counter() - t0, "s", None, None))
    if not quick:
        rep = report_bench.measure("sprinta")
        out.append(("report", "modelgen report sprinta", rep["report_s"], "s", None, None))
        out.append(
            (
                "report",
                "report.html size (27 PNG figures, plotly.js, 3 interactive plots)",
                rep["html_mb"],
                "MB",
                None,
                None,
            )
        )
        out.append(("report", "Chromium: first contentful paint", rep["first_contentful_paint_ms"], "ms", None, None))
        out.append(("report", "Chromium: every Plotly figure drawn", rep["plots_drawn_ms"], "ms", None, None))
    if suite:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "pytest", "-q", "-n", "auto"], cwd=ROOT.parent, check=False)
        out.append(("suite", "pytest -q -n auto, whole suite", time.perf_counter() - t0, "s", None, "<= 720 s"))
    return out


def main(argv):
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="leave out the two builds")
    ap.add_argument("--suite", action="store_true", help="add the whole test suite's wall time")
    args = ap.parse_args(argv)
    table = rows(args.quick, args.suite)
    head = (
        f"| {'benchmark':9s} | {'measure':60s} | {'value':>12s} | {'unit':18s} | {'baseline (same run)':32s} | "
        f"{'ratio':>7s} | {'target':8s} |"
    )
    print(head)
    print("|" + "|".join("-" * (len(c)) for c in head.split("|")[1:-1]) + "|")
    for bench, what, value, unit, base, target in table:
        v = f"{value:,}" if isinstance(value, int) else (f"{value:,.0f}" if value >= 100 else f"{value:.3f}")
        b = f"{base[0]}: {base[1]:,.0f}" if base and base[1] >= 100 else (f"{base[0]}: {base[1]:.3f}" if base else "")
        ratio = (f"{base[1] / value:,.0f}x" if base[1] / value >= 100 else f"{base[1] / value:.2f}x") if base else ""
        print(f"| {bench:9s} | {what:60s} | {v:>12s} | {unit:18s} | {b:32s} | {ratio:>7s} | {target or '':8s} |")


if __name__ == "__main__":
    main(sys.argv[1:])
