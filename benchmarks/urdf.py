"""URDF chains of 2 to 7 joints through the recursive Newton-Euler route: cold derive, operation
counts, cold generate + compile, and ns per call of the generated inverse dynamics beside
Pinocchio's C++ RNEA on the same chain, in one run.

The chains: the double pendulum (2), the UR5 cut after its 3rd, 4th and 5th joint (the links below
merged at the zero of their joints, as `modelgen urdf --tip` does) and whole (6), and the Panda (7),
all from example-robot-data. Pinocchio's model is built in C++ from the chain's own numbers (joint
placements, axes, merged inertias: the pin wheel ships no URDF parser headers), aligned axes as
Pinocchio's own RX/RY/RZ joints; the bench checks that it computes the same torques as the
generated C before timing either. Needs the pin, example-robot-data and cmeel-eigen wheels.

Usage: python benchmarks/urdf.py
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from pinocchio_peer import pinocchio_ns, robot_data  # noqa: E402

CHAINS = [
    ("double pendulum", "double_pendulum_description/urdf/double_pendulum.urdf", None),
    ("UR5 to joint 3", "ur_description/urdf/ur5_robot.urdf", "forearm_link"),
    ("UR5 to joint 4", "ur_description/urdf/ur5_robot.urdf", "wrist_1_link"),
    ("UR5 to joint 5", "ur_description/urdf/ur5_robot.urdf", "wrist_2_link"),
    ("UR5", "ur_description/urdf/ur5_robot.urdf", "tool0"),
    ("Panda", "panda_description/urdf/panda.urdf", "panda_hand"),
]


def generated_ns(pkg: Path) -> float:
    """The package's own bench main: best ns per call of the double inverse dynamics."""
    subprocess.run(["make", "-s", "-C", str(pkg), "bench"], check=True, capture_output=True)
    text = subprocess.run([str(pkg / "bench")], check=True, capture_output=True, text=True).stdout
    m = re.search(r"_inverse_dynamics\s+([0-9.]+)", text)
    assert m, text
    return float(m.group(1))


def m4_instructions(chain, pkg: Path, files: dict, count: int = 64) -> dict:
    """Cortex-M4F float32 instructions per call (worst and mean over random states within the
    joint limits), under QEMU with the budget harness of `modelgen budget`."""
    import numpy as np

    from modelgen.verify.budgets import harness_source, measure_m4

    rng = np.random.default_rng(5)
    lo = np.array([j.lower if j.lower is not None else -np.pi for j in chain.joints])
    hi = np.array([j.upper if j.upper is not None else np.pi for j in chain.joints])
    sweep = {
        "q": rng.uniform(lo, hi, (count, chain.n)),
        "qd": rng.uniform(-2, 2, (count, chain.n)),
        "qdd": rng.uniform(-5, 5, (count, chain.n)),
    }
    manifest = json.loads(files["manifest.json"])
    harness = harness_source(manifest["robot"], manifest, {k: v.astype(np.float32) for k, v in sweep.items()}, count)
    results, _, _, problems = measure_m4(pkg, harness, pkg / "m4")
    assert not problems, problems
    return results


def measure() -> list[dict]:
    import ctypes

    import numpy as np

    from modelgen.codegen import PRECISIONS
    from modelgen.codegen.package import PackageConfig, chain_subject, render_model_package
    from modelgen.description.urdf import load_chain
    from modelgen.model.rnea import chain_functions

    robots = robot_data() / "share" / "example-robot-data" / "robots"
    rows = []
    for label, path, tip in CHAINS:
        t0 = time.perf_counter()
        chain = load_chain(robots / path, tip=tip)
        specs = chain_functions(chain)
        t_derive = time.perf_counter() - t0
        with tempfile.TemporaryDirectory() as tmp:
            pkg = Path(tmp) / "pkg"
            t0 = time.perf_counter()
            files = render_model_package(chain_subject(chain, "benchmark"), specs, PackageConfig(PRECISIONS["both"]))
            pkg.mkdir()
            for name, data in files.items():
                (pkg / name).write_bytes(data)
            subprocess.run(["make", "-s", "-C", str(pkg)], check=True, capture_output=True)
            t_generate = time.perf_counter() - t0
            ns = generated_ns(pkg)
            # the peer must compute the same torques: one state through both
            rng = np.random.default_rng(0)
            q, qd, qdd = rng.uniform(-1, 1, (3, chain.n))
            tau = np.array(specs[0].function(q, qd, qdd)).ravel()
            prefix = json.loads(files["manifest.json"])["robot"]
            so = pkg / "lib.so"
            subprocess.run(
                ["cc", "-O2", "-shared", "-fPIC", "-o", str(so), str(pkg / f"{prefix}.c"), "-lm"],
                check=True,
                capture_output=True,
            )
            lib = ctypes.CDLL(str(so))
            out = np.zeros(chain.n)
            arrays = [np.ascontiguousarray(x, dtype=float) for x in (q, qd, qdd, out)]
            ptr = ctypes.POINTER(ctypes.c_double)
            status = getattr(lib, f"{prefix}_inverse_dynamics")(*[a.ctypes.data_as(ptr) for a in arrays])
            out = arrays[3]
            assert status == 0
            pin_tau, pin_ns, _, _ = pinocchio_ns(chain, q, qd, qdd)
            agree = float(np.max(np.abs(np.array(pin_tau) - out)) / np.max(np.abs(out)))
            assert agree < 1e-12 and np.allclose(out, tau, rtol=1e-12), (label, agree)
            m4 = m4_instructions(chain, pkg, files) if chain.n >= 6 else None
        ops = {f["name"]: f["operations"]["arithmetic"] for f in json.loads(files["manifest.json"])["functions"]}
        rows.append(
            {
                "chain": label,
                "joints": chain.n,
                "derive_s": t_derive,
                "generate_compile_s": t_generate,
                "ops": ops,
                "c_ns": ns,
                "pinocchio_ns": pin_ns,
                "ratio": ns / pin_ns,
                "agreement": agree,
                "m4": m4,
            }
        )
    return rows


def measure_toml() -> list[dict]:
    """The same chains as TOML descriptions (modelgen import-urdf), through `modelgen generate`'s
    route in motor coordinates: the description's route (auto: Lagrange up to 3 joints,
    Newton-Euler beyond; the UR5 to joint 4 also forced through Lagrange), cold derive (model,
    simplified family, CasADi functions) and cold generate + compile of the whole package."""
    import tomllib

    import tomli_w

    from modelgen.codegen import package_files
    from modelgen.description import parse_robot
    from modelgen.description.urdf import load_chain
    from modelgen.description.urdf_toml import description_toml
    from modelgen.model.bundle import DerivedModel
    from modelgen.model.routes import route_name

    robots = robot_data() / "share" / "example-robot-data" / "robots"
    cases = [(label, path, tip, None) for label, path, tip in CHAINS]
    cases.insert(3, ("UR5 to joint 4", CHAINS[2][1], CHAINS[2][2], "lagrange"))
    rows = []
    for label, path, tip, forced in cases:
        chain = load_chain(robots / path, tip=tip)
        data = tomllib.loads(description_toml(chain, "arm", "benchmark"))
        if forced:
            data["robot"]["derivation"] = forced
        robot = parse_robot(tomli_w.dumps(data).encode(), "arm.toml")
        t0 = time.perf_counter()
        derived = DerivedModel(robot)
        specs = derived.specs
        t_derive = time.perf_counter() - t0
        with tempfile.TemporaryDirectory() as tmp:
            pkg = Path(tmp) / "pkg"
            t0 = time.perf_counter()
            files = package_files(robot, specs)
            pkg.mkdir()
            for name, blob in files.items():
                (pkg / name).write_bytes(blob)
            subprocess.run(["make", "-s", "-j2", "-C", str(pkg)], check=True, capture_output=True)
            t_generate = time.perf_counter() - t0
        ops = {f["name"]: f["operations"]["arithmetic"] for f in json.loads(files["manifest.json"])["functions"]}
        rows.append(
            {
                "chain": label,
                "joints": chain.n,
                "route": route_name(robot),
                "derive_s": t_derive,
                "generate_compile_s": t_generate,
                "ops": {k: ops[f"arm_{k}"] for k in ("inverse_dynamics", "mass_matrix", "coriolis_matrix", "gravity")},
            }
        )
    return rows


def main() -> None:
    toml_rows = measure_toml()
    rows = measure()
    print(
        "| chain | joints | derive (s) | generate + compile (s) | ops: inverse dynamics / M / C / G | C ns | Pinocchio C++ ns | ratio |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        ops = " / ".join(str(v) for v in r["ops"].values())
        print(
            f"| {r['chain']} | {r['joints']} | {r['derive_s']:.2f} | {r['generate_compile_s']:.2f} | {ops} | "
            f"{r['c_ns']:.0f} | {r['pinocchio_ns']:.0f} | {r['ratio']:.2f} |"
        )
    for r in rows:
        if r["m4"]:
            print(
                f"{r['chain']}: Cortex-M4F float32 instructions per call, worst / mean: "
                + "; ".join(f"{k.split('_', 1)[1]} {v['max']} / {v['mean']:.0f}" for k, v in r["m4"].items())
            )
    print(
        "agreement with Pinocchio at one state (largest relative difference):",
        ", ".join(f"{r['chain']} {r['agreement']:.1e}" for r in rows),
    )
    print("\nThe TOML route (import-urdf, motor coordinates, the whole package with the simplified models):")
    print("| chain | joints | route | derive (s) | generate + compile (s) | ops: inverse dynamics / M / C / G |")
    print("|---|---|---|---|---|---|")
    for r in toml_rows:
        ops = " / ".join(str(v) for v in r["ops"].values())
        print(
            f"| {r['chain']} | {r['joints']} | {r['route']} | {r['derive_s']:.2f} | {r['generate_compile_s']:.2f} | "
            f"{ops} |"
        )


if __name__ == "__main__":
    sys.exit(main())
