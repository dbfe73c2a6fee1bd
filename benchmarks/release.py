"""This tree against the previous release, in one run (issue 26): `modelgen build ROBOT` cold (an
empty output folder and an empty MODELGEN_CACHE, so no stage is reused) and `modelgen report
ROBOT`, wall time on this machine, each version run in turn, ratio this / previous; and each
report's HTML size and the time headless Chromium takes to draw all its figures (benchmarks/report.py).

The previous release is a commit of benchmarks/releases.toml (the last by default: the project has
no tags; each entry landed and passed CI). It is exported with `git archive` and installed, not
editable and without its dependencies, into a venv that sees this Python's packages, so both
versions use the same CasADi, SymPy, compilers and QEMU.

Usage: python benchmarks/release.py [ROBOT] [--against COMMIT] [--repeat 1] [--no-browser]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))


def previous_release() -> dict[str, str]:
    releases = tomllib.loads((ROOT / "benchmarks" / "releases.toml").read_text())["release"]
    return releases[-1]


def install(commit: str, where: Path) -> Path:
    """The Python of a venv holding modelgen at ``commit`` (exported from this repository)."""
    tree = where / "tree"
    tree.mkdir()
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", commit], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
    venv = where / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)], check=True)
    python = venv / "bin" / "python"
    subprocess.run([str(python), "-m", "pip", "install", "-q", "--no-deps", str(tree)], check=True, capture_output=True)
    return python


def timed(python: str, args: list[str], cwd: Path, cache: Path) -> float:
    env = {**os.environ, "MODELGEN_CACHE": str(cache)}
    t0 = time.perf_counter()
    proc = subprocess.run([python, "-m", "modelgen.cli", *args], cwd=cwd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{python} modelgen {' '.join(args)}: exit {proc.returncode}\n{proc.stderr[-2000:]}")
    return wall


MEASURES = {
    "build_cold_s": ("modelgen build {robot}, cold", "s"),
    "report_s": ("modelgen report {robot}", "s"),
    "html_mb": ("report.html size", "MB"),
    "plots_drawn_ms": ("report.html in headless Chromium, every figure drawn (best of 3 loads)", "ms"),
}


def measure(robot: str, against: str, repeat: int, browser: bool) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        (work / "previous").mkdir()
        versions = {"this": sys.executable, "previous": str(install(against, work / "previous"))}
        rows: dict[str, dict[str, list[float]]] = {v: {m: [] for m in MEASURES} for v in versions}
        for k in range(repeat):
            for v, python in versions.items():
                run = work / f"{v}{k}"
                run.mkdir()
                rows[v]["build_cold_s"].append(
                    timed(python, ["build", robot, "--out", str(run / "build")], run, run / "cache")
                )
                rows[v]["report_s"].append(
                    timed(python, ["report", robot, "--out", str(run / "report")], run, run / "cache")
                )
                html = run / "report" / "report.html"
                rows[v]["html_mb"].append(html.stat().st_size / 1e6)
                if browser:
                    from report import first_render  # benchmarks/report.py: headless Chromium

                    rows[v]["plots_drawn_ms"].append(first_render(html)["plots_drawn_ms"])
    best = {v: {m: min(x) for m, x in r.items() if x} for v, r in rows.items()}
    return {
        "robot": robot,
        "previous": against,
        "repeat": repeat,
        "runs": rows,
        "best": best,
        "ratio": {m: best["this"][m] / best["previous"][m] for m in best["this"]},
    }


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("robot", nargs="?", default="sprinta")
    ap.add_argument("--against", default=None, help="a commit (default: the last of benchmarks/releases.toml)")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--no-browser", action="store_true", help="leave out the first render in Chromium")
    a = ap.parse_args(argv[1:])
    release = {"commit": a.against, "landed": "given"} if a.against else previous_release()
    res = measure(a.robot, release["commit"], a.repeat, not a.no_browser)
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    print(
        f"this tree ({head.stdout.strip()}, uncommitted changes included) against {release['commit'][:10]} ({release['landed']})"
    )
    for m in res["best"]["this"]:
        label, unit = MEASURES[m]
        print(
            f"  {label.format(robot=a.robot)}: {res['best']['this'][m]:.1f} {unit} against "
            f"{res['best']['previous'][m]:.1f} {unit} (x{res['ratio'][m]:.2f}, best of {a.repeat})"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
