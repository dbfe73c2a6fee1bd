"""Cold derivation time of the full and simplified models, in a fresh process each, and sizes after CSE.

Usage: python benchmarks/derive.py [ROBOT ...]        (default: sprinta planar2)
Targets (issue 2): everything under 3 s; full motor-coordinate inverse dynamics under 600 ops.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

from modelgen.model.ops import format_calls

PROBE = r"""
import json, time
t0 = time.perf_counter()
from modelgen.description import load_robot
from modelgen.model.derivation import summarise
t_import = time.perf_counter() - t0
s = summarise(load_robot({robot!r}))
s["timings_s"]["import"] = round(t_import, 3)
print(json.dumps(s))
"""


def run(robot: str) -> dict:
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", PROBE.format(robot=robot)], capture_output=True, text=True, check=True)
    s = json.loads(out.stdout)
    s["wall_s"] = time.perf_counter() - t0
    return s


def main(argv):
    robots = argv or ["sprinta", "planar2"]
    rows = []
    for robot in robots:
        s = run(robot)
        t = s["timings_s"]
        idyn = s["terms"]["inverse_dynamics"]
        trans = format_calls(idyn["transcendental"], empty="")
        rows.append(
            (
                robot,
                t["full_model"],
                t["simplified_fit"],
                t["regressor"],
                t["total"],
                t["import"],
                s["wall_s"],
                idyn["arithmetic"],
                trans,
                s["simplified"]["eq96"]["size"]["arithmetic"],
            )
        )
    head = (
        "robot",
        "full s",
        "simpl s",
        "regr s",
        "derive s",
        "import s",
        "process s",
        "ID ops",
        "ID transc.",
        "eq96 ops",
    )
    print(" | ".join(f"{h:>10s}" for h in head))
    for r in rows:
        print(" | ".join(f"{v:>10.3f}" if isinstance(v, float) else f"{v!s:>10s}" for v in r))
    print("\nfull s: derivation of M, C, G and inverse dynamics (efficient route); simpl s: fitting the four")
    print("simplified models; derive s: everything incl. the regressor and CSE sizes; process s: cold process")
    print("wall time incl. interpreter start and imports. ID ops: arithmetic operations of the motor-coordinate")
    print("inverse dynamics after CSE, transmission closed forms included. Targets: derive < 3 s, ID ops < 600.")


if __name__ == "__main__":
    main(sys.argv[1:])
