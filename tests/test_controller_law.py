"""A law of one's own (issue 26's tutorial "adding a controller law"): docs/tutorials/controller-law.md
run as written. Its files and commands are read from the page; the one change is where the plugin
is installed: `pip install` goes to a folder of the test's (offline: no build isolation), put on
the commands' PYTHONPATH, so the suite's environment does not gain the law."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from codegen_support import tutorial_page

from modelgen.control.registry import ControllerSpec, Parameter, register
from modelgen.errors import ModelgenError

TUTORIAL = Path(__file__).resolve().parents[1] / "docs" / "tutorials" / "controller-law.md"


def tutorial() -> tuple[dict[str, str], list[list[str]]]:
    return tutorial_page(TUTORIAL)


def _run(args: list[str], cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess:
    proc = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, f"{args}:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc


def _counts(text: str, law: str) -> list[float]:
    return json.loads(re.search(rf"^{law}: \|E\|max (\[.*\]) counts$", text, re.M).group(1))


def test_the_tutorial_law_is_generated_verified_and_run_by_the_api_and_every_command(tmp_path):
    files, commands = tutorial()
    assert set(files) == {"my_law.py", "planar2_ff.controllers.toml", "run_law.py", "pyproject.toml"}
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    plugins = tmp_path / "plugins"
    env = {**os.environ, "PYTHONPATH": str(plugins)}
    assert [c[:3] for c in commands] == [
        ["python", "run_law.py"],
        ["python", "-m", "pip"],
        ["modelgen", "build", "planar2"],
        ["modelgen", "simulate", "planar2"],
    ]
    out: list[subprocess.CompletedProcess] = []
    for c in commands:
        if c[0] == "modelgen":
            out.append(_run([sys.executable, "-m", "modelgen.cli", *c[1:]], tmp_path, env))
        elif c[:3] == ["python", "-m", "pip"]:
            assert c[3:] == ["install", "--no-deps", "."]
            args = [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation"]
            out.append(_run([*args, "--target", str(plugins), "."], tmp_path, env))
        else:
            out.append(_run([sys.executable, *c[1:]], tmp_path, {**os.environ}))  # imports my_law from here
    api_run, _, build, simulate = out

    # the API: every check passes, the new law's four steps (two models, double) among them
    checks = re.findall(r"^(.*?): (pass|FAIL) \((.*)\)$", api_run.stdout, re.M)
    assert checks and all(v == "pass" for _, v, _ in checks), api_run.stdout
    steps = next(d for n, _, d in checks if n == "C controller steps = CasADi controllers")
    assert steps.startswith("4 controllers"), steps
    ff, pd = _counts(api_run.stdout, "pd_feedforward"), _counts(api_run.stdout, "pd_gravity")
    print("joint sweep |E|max (counts): PD + feedforward", ff, "PD + gravity", pd)
    assert max(ff) < 0.05 * min(pd)  # the page says 1.2, 2.5 against 330, 654

    # the CLI, through the installed entry point: the build checks its C and says what it left out
    assert "build passed" in build.stdout
    summary = json.loads((tmp_path / "build_ff" / "summary.json").read_text())
    by_name = {c["name"]: c for c in summary["checks"]}
    assert by_name["C controller steps = CasADi controllers"]["passed"] is True
    assert by_name["C controller steps = CasADi controllers"]["detail"].startswith("4 controllers")
    assert "has no gains for: left out" in by_name["reference simulations"]["detail"]
    manifest = json.loads((tmp_path / "build_ff" / "c" / "manifest.json").read_text())
    names = {c["name"] for c in manifest["controllers"]}
    assert {"planar2_pd_feedforward_full", "planar2_pd_feedforward_simplified"} <= names, names
    header = (tmp_path / "build_ff" / "c" / "planar2_controllers.h").read_text()
    assert "planar2_pd_feedforward_full_step_f32" in header
    # simulate: the API's run, number for number (the same defaults)
    metrics = json.loads((tmp_path / "sim_ff" / "metrics.json").read_text())
    assert metrics["abs_error_max_counts"] == ff and metrics["controller"] == "pd_feedforward"
    helped = _run([sys.executable, "-m", "modelgen.cli", "simulate", "--help"], tmp_path, env)
    assert "pd_feedforward: PD plus the model's torque along the demand" in " ".join(helped.stdout.split())


def test_a_broken_law_plugin_is_one_line_naming_it(tmp_path):
    """An installed entry point whose module raises: every command stops with one line naming the
    plugin, exit 2, no traceback."""
    (tmp_path / "broken_law.py").write_text("raise RuntimeError('half-written law')\n")
    info = tmp_path / "broken_law-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: broken-law\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[modelgen.laws]\nbroken = broken_law\n")
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    proc = subprocess.run(
        [sys.executable, "-m", "modelgen.cli", "simulate", "--help"], cwd=tmp_path, env=env, capture_output=True,
        text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "modelgen: error: law plugin broken (broken_law) failed to import: RuntimeError('half-written law')"
    ]


@pytest.mark.parametrize(
    "name, params, problem",
    [
        ("Bad-Name", ("kp",), "not a lower-case identifier"),
        ("ok_law", ("kp", "k p"), "not a lower-case identifier"),
        ("ok_law", ("kp", "kp"), "parameter names repeat"),
        ("ok_law", ("sample_period",), "parameter names repeat or take doc/sample_period"),
        ("ok_law", ("kp", "derived"), "take doc/sample_period/derived"),
        ("pid", ("kp",), "registered twice"),
        ("controller2_full", ("kp",), "its C name controller2_full is controller2's"),
    ],
)
def test_a_law_name_that_cannot_be_c_or_a_data_key_is_refused(name, params, problem):
    from modelgen.control.registry import registry

    registry()  # the thesis's laws first, as every command has them
    law = ControllerSpec(name, "a law", tuple(Parameter(p, "N m/rad") for p in params), lambda ctx: None)
    with pytest.raises(ModelgenError, match=problem):
        register(law)
