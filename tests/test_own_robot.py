"""A user's own robot end to end (issue 22), as a new user would go: a description written from the
documented formats (tests/robots: a 2-link arm behind belts of 10 and 6, and a SCARA from a URDF
with a linear quill measured in counts per metre), `modelgen init`, `modelgen build`, `modelgen
simulate` on joint_sweep and on a CSV trajectory, the report and the firmware build. No file of the
SPRINTA or planar2 is read. The belt arm is the tutorial docs/tutorials/belt-arm.md, run as written:
its files and its commands are read from the page (issue 26)."""

from __future__ import annotations

import csv
import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest
from cli_support import modelgen_succeeds
from codegen_support import tutorial_page

from modelgen.description.citations import CITATION

ROBOTS = Path(__file__).parent / "robots"
TUTORIAL = Path(__file__).resolve().parents[1] / "docs" / "tutorials" / "belt-arm.md"

# what PID reaches on joint_sweep with the starter's gains on the starter's realistic plant,
# measured when this test was written (2026-12-17), with room for the noise seed: a regression
# in the starter, the plant or the loop shows as a larger error
CASES = {
    "beltarm": {"files": ["beltarm.toml"], "pid_sweep_counts": 600},
    "scara": {"files": ["scara.toml", "scara.urdf"], "pid_sweep_counts": 1500},
}
MOVES = {
    "beltarm": "t,shoulder,elbow\n0,0,0\n0.6,0.4,-0.3\n1.2,0.2,0.2\n1.8,0,0\n",
    "scara": "t,j1,j2,z,roll\n0,0,0,0.05,0\n0.8,0.5,-0.4,0.15,1.0\n1.6,0,0,0.05,0\n",
}


def tutorial() -> tuple[dict[str, str], list[list[str]]]:
    return tutorial_page(TUTORIAL)


def test_tutorial_is_the_belt_arm_of_the_tests():
    """The tutorial's description is tests/robots/beltarm.toml (which test_starter also reads) less
    its header comment, its CSV the move the SCARA's twin uses, and every command is modelgen's."""
    files, commands = tutorial()
    assert files["beltarm.toml"] == (ROBOTS / "beltarm.toml").read_text().split("\n", 3)[3]
    assert files["moves.csv"] == MOVES["beltarm"]
    assert commands and all(c[0] == "modelgen" for c in commands)
    assert [c[1] for c in commands] == ["init", "build", "simulate", "simulate"]


@pytest.mark.parametrize("name", list(CASES))
def test_own_robot_from_description_to_firmware_and_report(name, tmp_path):
    case = CASES[name]
    toml = f"{name}.toml"
    if name == "beltarm":  # the tutorial, as written
        files, commands = tutorial()
        for f, text in files.items():
            (tmp_path / f).write_text(text)
        results = [modelgen_succeeds(*c[1:], cwd=tmp_path) for c in commands]
        init, build = results[0], results[1]
        out = tmp_path / "build" / name
    else:
        for f in case["files"]:
            shutil.copy(ROBOTS / f, tmp_path / f)
        (tmp_path / "moves.csv").write_text(MOVES[name])
        init = modelgen_succeeds("init", toml, "--trajectory", "moves.csv", cwd=tmp_path)
        build = modelgen_succeeds("build", toml, "--out", "out", cwd=tmp_path)
        out = tmp_path / "out"
    assert f"wrote {name}.controllers.toml" in init.stdout and f"wrote {name}.budgets.toml" in init.stdout
    assert "build passed" in build.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert all(c["passed"] is not False for c in summary["checks"]), summary["checks"]
    budget = next(c for c in summary["checks"] if c["name"] == "timing budgets")
    assert budget["passed"] is True and f"{name}.budgets.toml" in budget["detail"]
    # both tests ran: the built-in sweep and the user's CSV
    runs = {json.loads(p.read_text())["trajectory"] for p in (out / "simulations").glob("*.json")}
    assert runs == {"joint_sweep", "moves.csv"}, runs

    # simulate: PID on the sweep and on the CSV, on the starter's realistic plant (the tutorial's
    # last two commands)
    if name != "beltarm":
        for test in ("joint_sweep", "moves.csv"):
            args = ("simulate", toml, "--controller", "pid", "--trajectory", test, "--out", f"sim_{test}")
            modelgen_succeeds(*args, cwd=tmp_path)
    metrics = json.loads((tmp_path / "sim_joint_sweep" / "metrics.json").read_text())
    print(f"{name}: PID on joint_sweep |E|max {metrics['abs_error_max_counts']} counts = "
          f"{metrics['abs_error_max']} {metrics['position_units']}")  # fmt: skip
    assert metrics["plant"] == "realistic"
    assert max(metrics["abs_error_max_counts"]) < case["pid_sweep_counts"], metrics["abs_error_max_counts"]
    with open(tmp_path / "sim_moves.csv" / "timeseries.csv") as f:
        header = next(csv.reader(f))

    if name == "scara":
        # the quill is linear: its error in metres and in its own encoder's counts per metre
        assert metrics["position_units"] == ["rad", "rad", "m", "rad"]
        counts, metres = metrics["abs_error_max_counts"][2], metrics["abs_error_max"][2]
        assert metres == pytest.approx(counts / 100_000, rel=1e-4, abs=1e-9)  # z_motor: 100 000 counts/m
        assert "q3[m]" in header and "tau3[N]" in header and "q1[rad]" in header
        report = (out / "report" / "report.md").read_text()
        assert "z_motor (N)" in report and "m1 (N m)" in report
        header_c = (out / "c" / "scara_controllers.h").read_text()
        assert "counts_to_position" in header_c and "rad, rad, m, rad" in header_c
    else:
        assert "q1[rad]" in header and "tau2[N m]" in header

    # a robot without thesis data: every table of its report has rows, every section has content
    page = (out / "report" / "report.html").read_text()
    empty = [t[:120] for t in re.findall(r"<table.*?</table>", page, re.S) if t.count("<tr>") < 2]
    assert empty == []
    bodies = re.split(r"<h[23] id=", page)[1:]
    assert [b[:80] for b in bodies if not re.search(r"<(p|table|figure)[ >]", b)] == []
    # the report's figures for a robot without thesis data: no label drawn over another
    from modelgen.report.plots import png_overlaps

    figures = sorted((out / "report" / "figures").glob("*.png"))
    assert figures and {p.name: png_overlaps(p.read_bytes()) for p in figures} == {p.name: [] for p in figures}

    # nothing of the thesis or the SPRINTA in this robot's package or report
    for path in [*(out / "c").rglob("*"), out / "report" / "report.md", out / "report" / "report.html"]:
        if path.is_file() and path.suffix in ("", ".c", ".h", ".md", ".html", ".json", ".txt"):
            text = path.read_text(errors="replace")
            hit = CITATION.search(text)
            assert hit is None, (path.name, text[max(0, hit.start() - 80) : hit.end() + 40])

    # the firmware example builds for a Cortex-M4F (CI installs the cross compiler)
    if shutil.which("arm-none-eabi-gcc") is None:
        pytest.skip("arm-none-eabi-gcc not installed (CI installs it): firmware build not checked")
    make = subprocess.run(["make", "-C", str(out / "c"), "firmware"], capture_output=True, text=True, timeout=300)
    assert make.returncode == 0, make.stdout[-2000:] + make.stderr[-2000:]
