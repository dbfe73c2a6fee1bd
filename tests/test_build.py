"""`modelgen build`: the whole chain in one command, its outputs, and its behaviour on bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import tomli_w
from click.testing import CliRunner
from codegen_support import GENERATED, tree
from test_description import CASES, sprinta_dict

from modelgen.cli import main

STAGES = (
    "derive the symbolic model",
    "generate C",
    "verify the C",
    "simulate the tests",
    "model accuracy",
    "timing budgets",
    "write the report",
)


def test_build_sprinta_succeeds_and_writes_c_budgets_and_report(sprinta_build):
    proc, out = sprinta_build["proc"], sprinta_build["out"]
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr
    for rel in (
        "c/sprinta.h",
        "c/sprinta.c",
        "c/sprinta_f32.c",
        "c/sprinta_controllers.h",
        "c/manifest.json",
        "c/Makefile",
        "budgets.json",
        "accuracy.json",
        "summary.json",
        "report/report.html",
        "report/report.md",
        "report/report.json",
    ):
        assert (out / rel).is_file() and (out / rel).stat().st_size > 0, rel
    assert len(list((out / "simulations").glob("*.json"))) == 15
    assert len(list((out / "report" / "figures").glob("*.png"))) >= 20
    summary = json.loads((out / "summary.json").read_text())
    assert summary["passed"] is True
    assert all(c["passed"] for c in summary["checks"]), summary["checks"]
    assert json.loads((out / "budgets.json").read_text())["passed"] is True
    # nothing is left beside the output folder
    assert sorted(p.name for p in out.parent.iterdir()) == ["sprinta"]


def test_build_shows_each_stage_and_a_summary(sprinta_build):
    proc = sprinta_build["proc"]
    for stage in STAGES:
        assert stage in proc.stderr, stage
    summary = json.loads((sprinta_build["out"] / "summary.json").read_text())
    for c in summary["checks"]:
        assert c["name"] in proc.stdout
    assert "build passed" in proc.stdout
    assert "inverse dynamics on Cortex-M4F" in proc.stdout and "instructions worst case" in proc.stdout
    assert "wrote build/sprinta/" in proc.stdout


def test_build_package_is_the_committed_generated_one(sprinta_build):
    c = sprinta_build["out"] / "c"
    committed, built = tree(GENERATED / "sprinta"), tree(c)
    assert sorted(built) == sorted(committed)
    assert [name for name in committed if built[name] != committed[name]] == []


def _bad_file(tmp_path, case, mutate):
    d = sprinta_dict()
    mutate(d)
    path = tmp_path / f"{case}.toml"
    path.write_text(tomli_w.dumps(d))
    return path


@pytest.mark.parametrize("case,mutate,field,problem", CASES, ids=[c[0] for c in CASES])
def test_build_fails_cleanly_on_each_invalid_description(tmp_path, case, mutate, field, problem):
    path = _bad_file(tmp_path, case, mutate)
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("previous build")
    result = CliRunner().invoke(main, ["build", str(path), "--out", str(out)])
    assert result.exit_code == 2, result.output
    assert isinstance(result.exception, SystemExit)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and field in lines[0], lines
    assert problem.lower() in lines[0].lower()
    # nothing written, nothing replaced
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([path.name, "out"])


@pytest.mark.parametrize("content", [b"[robot\nname = ", b"\xff\xfe\x00binary"], ids=["not-toml", "not-utf8"])
def test_build_fails_cleanly_on_unreadable_descriptions(tmp_path, content):
    path = tmp_path / "robot.toml"
    path.write_bytes(content)
    result = CliRunner().invoke(main, ["build", str(path), "--out", str(tmp_path / "out")])
    assert result.exit_code == 2 and str(path) in result.stderr
    assert not (tmp_path / "out").exists()


def test_build_in_a_fresh_process_is_one_line_no_traceback(tmp_path):
    d = sprinta_dict()
    next(b for b in d["bodies"] if b["name"] == "forearm")["mass"] = -0.5
    path = tmp_path / "bad.toml"
    path.write_text(tomli_w.dumps(d))
    proc = subprocess.run(
        [sys.executable, "-m", "modelgen.cli", "build", str(path)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert "bodies[0] (forearm).mass" in proc.stderr
    assert not (tmp_path / "build").exists()


@pytest.mark.parametrize(
    "command",
    ["build", "budget", "report", "accuracy", "generate", "derive", "simulate", "tables", "tune", "trajectory"],
)
def test_every_command_explains_itself(command):
    result = CliRunner().invoke(main, [command, "--help"])
    assert result.exit_code == 0
    assert len(result.output.splitlines()) > 5 and "Usage:" in result.output


def test_build_refuses_an_output_it_cannot_write_before_working(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    result = CliRunner().invoke(main, ["build", "sprinta", "--out", str(blocker)])
    assert result.exit_code == 2 and "is a file" in result.stderr  # click's own check of --out
    result = CliRunner().invoke(main, ["build", "sprinta", "--out", str(blocker / "sub" / "out")])
    assert result.exit_code == 2 and "cannot write there" in result.stderr
    assert blocker.read_text() == "not a folder"
