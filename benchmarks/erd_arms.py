"""example-robot-data's serial arms (and single legs and fingers), each imported both ways modelgen
takes a URDF and compared with Pinocchio reading the same file: one table of joints, route, the worst
relative error of each generated function over 200 random states, and the time to a compiled package.

Routes: `urdf` (modelgen urdf: the joint-space chain by recursive Newton-Euler) and `toml`
(modelgen import-urdf, then modelgen generate on the written description: motor coordinates by the
route the description's `derivation = "auto"` picks). Needs the pin and example-robot-data wheels.

Usage: python benchmarks/erd_arms.py [--states N]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT.parent / "tests"))

from test_import_urdf import compare_through_gears  # noqa: E402
from test_urdf import compare, generated_library, pinocchio_chain, robots_folder  # noqa: E402

from modelgen.description.urdf import load_chain  # noqa: E402
from modelgen.verify.c_library import CLibrary, compile_shared  # noqa: E402

# (name, file under example-robot-data's robots/, base, tip): every serial chain of the issue's
# survey, the arms of the project's own tests, and one leg and one arm of tree-shaped robots
ARMS = [
    ("double pendulum", "double_pendulum_description/urdf/double_pendulum.urdf", None, None),
    ("TwoDofs (vertical axes, zero gravity)", "asr_twodof_description/urdf/TwoDofs.urdf", None, None),
    ("TriFinger finger (finger_edu)", "finger_edu_description/robots/finger_edu.urdf", None, None),
    ("go2 front-left leg", "go2_description/urdf/go2.urdf", None, "FL_calf"),
    ("solo12 front-left leg", "solo_description/robots/solo12.urdf", None, "FL_LOWER_LEG"),
    ("UR3", "ur_description/urdf/ur3_robot.urdf", None, None),
    ("UR5", "ur_description/urdf/ur5_robot.urdf", None, "tool0"),
    ("UR10", "ur_description/urdf/ur10_robot.urdf", None, None),
    ("Kinova (j2s6s200)", "kinova_description/robots/kinova.urdf", None, None),
    ("so100", "so_arm_description/urdf/so100.urdf", None, None),
    ("so101", "so_arm_description/urdf/so101.urdf", None, None),
    ("z1", "z1_description/urdf/z1.urdf", None, None),
    ("xarm7", "xarm_description/urdf/xarm7.urdf", None, None),
    ("Panda", "panda_description/urdf/panda.urdf", None, "panda_hand"),
    ("Talos left arm", "talos_data/robots/talos_left_arm.urdf", None, "gripper_left_motor_double_link"),
    ("Baxter right arm", "baxter_description/urdf/baxter.urdf", None, "r_gripper_l_finger"),
]
FUNCTIONS = ("inverse_dynamics", "mass_matrix", "coriolis_qd", "gravity", "skew")


def _toml_route(urdf: Path, base: str | None, tip: str | None, work: Path, chain, model, states: int) -> tuple:
    toml, pkg = work / "arm.toml", work / "imported"
    args = ["--base", base] if base else []
    args += ["--tip", tip] if tip else []
    for cmd in (
        ["import-urdf", str(urdf), *args, "--name", "arm", "--out", str(toml)],
        ["generate", str(toml), "--out", str(pkg), "--precision", "double"],
    ):
        proc = subprocess.run([sys.executable, "-m", "modelgen", *cmd], capture_output=True, text=True, timeout=3600)
        if proc.returncode != 0:
            return None, proc.stderr.strip().splitlines()[-1][:160]
    lib = CLibrary(compile_shared(pkg, work / "imported_build"), pkg / "manifest.json")
    route = "Lagrange" if lib.manifest["route"].startswith("Lagrange") else "Newton-Euler"
    gears = np.array([r if r is not None else 1.0 for r in chain.reductions] or [1.0] * chain.n)
    if np.all(gears == 1.0):
        return (route, compare(chain, model, lib, states, seed=2)), None
    # SimpleTransmission reductions: motor-space C against Pinocchio carried through the gears
    worst = compare_through_gears(chain, model, lib, "arm", gears, states, seed=2)
    return (f"{route}, behind gears {sorted(set(gears.tolist()))}", {"skew": float("nan"), **worst}), None


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--states", type=int, default=200)
    parser.add_argument("--only", nargs="*", default=None, help="names of the arms to run (default: all)")
    opts = parser.parse_args(argv)
    robots = robots_folder()
    header = "| arm | joints | route | " + " | ".join(FUNCTIONS) + " | time (s) |"
    lines = [header, "|" + "---|" * (len(FUNCTIONS) + 4)]
    for name, rel, base, tip in ARMS:
        if opts.only and not any(o.lower() in name.lower() for o in opts.only):
            continue
        urdf = robots / rel
        with tempfile.TemporaryDirectory(prefix="modelgen-erd-") as tmp:
            work = Path(tmp)
            t0 = time.perf_counter()
            try:
                chain = load_chain(urdf, base, tip)
                model = pinocchio_chain(urdf, chain)
                lib = generated_library(chain, work / "urdf")
            except Exception as exc:  # noqa: BLE001  (a row that says what failed)
                lines.append(f"| {name} | - | urdf | failed: {str(exc).splitlines()[0][:160]} |")
                continue
            worst = compare(chain, model, lib, opts.states, seed=1)
            took = time.perf_counter() - t0
            cells = " | ".join(f"{worst[k]:.1e}" for k in FUNCTIONS)
            lines.append(f"| {name} | {chain.n} | urdf (Newton-Euler, joint space) | {cells} | {took:.1f} |")
            t0 = time.perf_counter()
            result, problem = _toml_route(urdf, base, tip, work, chain, model, opts.states)
            took = time.perf_counter() - t0
            if result is None:
                lines.append(f"| {name} | {chain.n} | toml | failed: {problem} |")
            else:
                route, worst = result
                cells = " | ".join(f"{worst[k]:.1e}" for k in FUNCTIONS)
                lines.append(f"| {name} | {chain.n} | toml ({route}, motor space) | {cells} | {took:.1f} |")
        print(lines[-2] if result is not None else lines[-1], flush=True)
    print()
    print(f"worst relative error per function over {opts.states} random states against Pinocchio "
          "(skew: |S + S^T| of Mdot - 2C relative to Mdot, not computed through gears); time: chain to "
          "compiled package")  # fmt: skip
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
