"""Per firmware target: instructions (and cycles where modelled) of the SPRINTA's inverse dynamics,
Controller 2 simplified and full, and PID, worst case over the budget sweep, with the share of the
1.5 ms sample period at the target's typical clock (stated in its file).

Where a target has no cycle model the share is a lower bound, instructions / issue width (one cycle
per instruction on a single-issue core, half a cycle on the dual-issue M7), and labelled so; the M4F's comes from its cycle
model at zero wait states.

Usage: python benchmarks/targets.py [ROBOT]
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from modelgen import api
from modelgen.description import load_robot, targets
from modelgen.verify.target_budgets import measure_targets

ENTRIES = ("inverse_dynamics", "controller2_simplified", "controller2_full", "pid")
PERIOD_S = 1.5e-3  # the controllers' sample period the issue states the share against


def measure(robot_name: str = "sprinta") -> list[dict]:
    robot = load_robot(robot_name)
    with tempfile.TemporaryDirectory() as tmp:
        package = api.write_package(api.generate(api.derive(robot), api.load_gains(robot)), Path(tmp) / robot.name)
        reports = measure_targets(robot, package, list(targets()))
    out = []
    for rep in reports:
        for r in rep.rows:
            if r.name not in ENTRIES:
                continue
            if r.cycles is not None:
                share, basis = r.cycles / rep.clock_hz / PERIOD_S, "cycle model, 0 wait states"
            else:
                width = targets()[rep.target].table.issue_width
                share = r.instructions_max / width / rep.clock_hz / PERIOD_S
                basis = f"lower bound, {1 / width:g} cycle per instruction"
            out.append(
                {
                    "target": rep.target,
                    "entry": r.name,
                    "build": r.precision,
                    "instructions": r.instructions_max,
                    "cycles": r.cycles,
                    "clock_mhz": rep.clock_hz / 1e6,
                    "share_of_1_5_ms": share,
                    "basis": basis,
                    "self_check": rep.calibration.get(r.precision),
                }
            )
    return out


def main(argv: list[str]) -> int:
    rows = measure(argv[1] if len(argv) > 1 else "sprinta")
    print(
        f"{'target':14s} {'entry':24s} {'build':6s} {'instr':>7s} {'cycles':>7s} {'MHz':>5s} {'% of 1.5 ms':>11s}  basis"
    )
    for r in rows:
        cycles = "-" if r["cycles"] is None else str(r["cycles"])
        print(
            f"{r['target']:14s} {r['entry']:24s} {r['build']:6s} {r['instructions']:7d} {cycles:>7s} "
            f"{r['clock_mhz']:5.0f} {100 * r['share_of_1_5_ms']:10.2f}%  {r['basis']}"
        )
    return 0 if all(r["self_check"] == 1000 for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv))
