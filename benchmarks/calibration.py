"""The calibration benchmark (issue 23): wall time on the machine's workers, evaluations to
convergence, the final J with its uncertainty, and the prediction's orderings kept under the shared
and the own-best footings.

It copies the built-in SPRINTA's files to a temporary folder, sets the plant file's [calibration]
to the converging search (SciPy's bounded least squares on the 21 log errors, restarted, to a
tolerance, viscous friction bounded by a share of the torque limits) with the given settings, and
runs `modelgen calibrate` on the copy. The committed plant file is not touched.

J's uncertainty is the standard error of the mean of the squared log errors over the fitted
entries: what J would move by with another draw of entries like these, not a parameter interval
(`modelgen uncertainty` gives those).

Usage: python benchmarks/calibration.py [--budget 240] [--starts 2] [--scaling trapezoidal]
       [--viscous-share 0.3] [--tolerance 1e-3]
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from importlib import resources
from pathlib import Path

import tomli_w


def run(budget: int, starts: int, scaling: str, viscous_share: float, tolerance: float) -> dict:
    robots = resources.files("modelgen.description") / "robots"
    with tempfile.TemporaryDirectory(prefix="modelgen-calibration-") as tmp:
        folder = Path(tmp)
        for entry in robots.iterdir():
            if entry.name.startswith("sprinta."):
                shutil.copyfile(str(entry), folder / entry.name)
        plant_path = folder / "sprinta.plant.toml"
        plant = tomllib.loads(plant_path.read_text())
        plant["calibration"].update(
            budget=budget,
            time_scalings=[scaling],
            method="least_squares",
            starts=starts,
            tolerance=tolerance,
            viscous_share=viscous_share,
        )
        plant_path.write_text(tomli_w.dumps(plant))
        out = folder / "calibration.json"
        t0 = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-m", "modelgen.cli", "calibrate", str(folder / "sprinta.toml"), "--json", str(out)],
            capture_output=True,
            text=True,
        )
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            raise SystemExit(f"modelgen calibrate failed: {proc.stderr[-2000:]}")
        data = json.loads(out.read_text())
    fit = data["calibration"]["fits"][0]
    r2 = [math.log(e["ratio"]) ** 2 for e in fit["entries"]]
    n = len(r2)
    mean = sum(r2) / n
    se = math.sqrt(sum((x - mean) ** 2 for x in r2) / (n - 1) / n)
    return {
        "settings": {
            "budget": budget,
            "starts": starts,
            "time_scaling": scaling,
            "viscous_share": viscous_share,
            "tolerance": tolerance,
        },
        "wall_s": round(wall, 1),
        "evaluations": len(fit["evaluations"]) if isinstance(fit["evaluations"], list) else fit["evaluations"],
        "converged": fit["converged"],
        "starts": [{k: s[k] for k in ("J", "evaluations", "converged", "message")} for s in fit["starts"]],
        "J": fit["cost"],
        "J_standard_error": se,
        "values": fit["values"],
        "at_bound": fit["at_bound"],
        "orderings": {footing: data["prediction"][footing]["ordering_counts"] for footing in ("shared", "own")},
        "bandwidth_rad_s": {footing: data["prediction"][footing]["bandwidth_rad_s"] for footing in ("shared", "own")},
    }


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--budget", type=int, default=240)
    ap.add_argument("--starts", type=int, default=2)
    ap.add_argument("--scaling", default="trapezoidal")
    ap.add_argument("--viscous-share", type=float, default=0.3)
    ap.add_argument("--tolerance", type=float, default=1e-3)
    a = ap.parse_args(argv[1:])
    res = run(a.budget, a.starts, a.scaling, a.viscous_share, a.tolerance)
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
