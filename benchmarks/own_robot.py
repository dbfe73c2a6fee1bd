"""A new user's first robot (issue 22): wall-clock from an empty folder holding only a new 4-joint
description (the SCARA of tests/robots: a URDF chain, a TOML of drives) to a built, verified
package and a report (`modelgen init` + `modelgen build`), beside `modelgen build planar2` (the
built-in 2-joint robot) in the same run, as a ratio; and the UR5's end-frame kinematics on the
Cortex-M4F (float32 instructions under QEMU, `modelgen budget`'s harness) beside Pinocchio's C++
computeJointJacobian ns on this host (same run), with the generated double C's own ns.

Usage: python benchmarks/own_robot.py
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from pinocchio_peer import pinocchio_jacobian_ns, robot_data  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
ROBOTS = ROOT / "tests" / "robots"


def _timed(args: list[str], cwd: Path) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "modelgen.cli", *args], cwd=cwd, check=True, capture_output=True)
    return time.perf_counter() - t0


def starter_and_build() -> dict[str, float]:
    with tempfile.TemporaryDirectory(prefix="modelgen-bench-") as tmp:
        folder = Path(tmp)
        for f in ("scara.toml", "scara.urdf"):
            shutil.copy(ROBOTS / f, folder / f)
        init = _timed(["init", "scara.toml"], folder)
        build = _timed(["build", "scara.toml", "--out", "out"], folder)
        peer = _timed(["build", "planar2", "--out", "planar2_out"], folder)
    return {"init": init, "build": build, "planar2_build": peer}


def ur5_end_kinematics() -> dict[str, float]:
    import numpy as np

    from modelgen.codegen import package_files
    from modelgen.description import load_robot
    from modelgen.description.urdf import load_chain
    from modelgen.model.bundle import DerivedModel
    from modelgen.verify.budgets import measure

    urdf = robot_data() / "share" / "example-robot-data" / "robots" / "ur_description" / "urdf" / "ur5_robot.urdf"
    with tempfile.TemporaryDirectory(prefix="modelgen-bench-") as tmp:
        folder = Path(tmp)
        shutil.copy(urdf, folder / "ur5_robot.urdf")
        (folder / "ur5.toml").write_text(
            '[robot]\nname = "ur5"\ngravity = 9.81\n\n[urdf]\nfile = "ur5_robot.urdf"\ntip = "tool0"\nsnap = false\n'
        )
        robot = load_robot(folder / "ur5.toml")
        derived = DerivedModel(robot)
        pkg = folder / "pkg"
        for name, blob in package_files(robot, derived.specs).items():
            (pkg / name).parent.mkdir(parents=True, exist_ok=True)
            (pkg / name).write_bytes(blob)
        report = measure(robot, pkg, with_ns=True)
        chain = load_chain(folder / "ur5_robot.urdf", tip="tool0", snap_rad=0.0)
    rows = {r.name: r for r in report.rows}
    rng = np.random.default_rng(1)
    pin_ns = pinocchio_jacobian_ns(chain, rng.uniform(-1, 1, 6), rng.uniform(-1, 1, 6), rng.uniform(-1, 1, 6))
    return {
        "pose_m4": rows["end_pose"].m4_max,
        "jacobian_m4": rows["end_jacobian"].m4_max,
        "jdot_m4": rows["end_jacobian_dot_qd"].m4_max,
        "pose_ns": rows["end_pose"].ns_double,
        "jacobian_ns": rows["end_jacobian"].ns_double,
        "pinocchio_jacobian_ns": pin_ns,
        "jacobian_ops": rows["end_jacobian"].arithmetic,
    }


def main() -> None:
    t = starter_and_build()
    total = t["init"] + t["build"]
    print("| measure | value |")
    print("|---|---|", flush=True)
    print(f"| SCARA (4 joints): `modelgen init` | {t['init']:.1f} s |")
    print(f"| SCARA: `modelgen build` (derive, C, verify, 6 runs, accuracy, budgets, report) | {t['build']:.1f} s |")
    print(f"| SCARA: init + build (goal 90 s) | {total:.1f} s |")
    print(
        f"| peer, same run: `modelgen build planar2` | {t['planar2_build']:.1f} s (ratio {total / t['planar2_build']:.2f}) |"
    )
    k = ur5_end_kinematics()
    print(
        f"| UR5 end_pose + end_jacobian, Cortex-M4F float32 instructions (worst of 256) | {k['pose_m4']} + {k['jacobian_m4']} |"
    )
    print(f"| UR5 end_jacobian_dot_qd, Cortex-M4F instructions | {k['jdot_m4']} |")
    print(
        f"| UR5 end_jacobian, generated double C on this host | {k['jacobian_ns']:.0f} ns ({k['jacobian_ops']} operations) |"
    )
    print(f"| peer, same run: Pinocchio computeJointJacobian (C++, -O3 -march=native) | {k['pinocchio_jacobian_ns']:.0f} ns "
          f"(generated / Pinocchio {k['jacobian_ns'] / k['pinocchio_jacobian_ns']:.2f}) |")  # fmt: skip


if __name__ == "__main__":
    main()
