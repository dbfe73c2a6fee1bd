"""Shared, session-scoped fixtures: derivations are deterministic and take seconds, so each is done once."""

from __future__ import annotations

import json

import pytest

from modelgen.description import load_robot
from modelgen.model.lagrange import derive
from modelgen.model.reference import ReferenceModel


@pytest.fixture(scope="session")
def sprinta():
    return load_robot("sprinta")


@pytest.fixture(scope="session")
def planar2():
    return load_robot("planar2")


@pytest.fixture(scope="session")
def sprinta_model(sprinta):
    return derive(sprinta)


@pytest.fixture(scope="session")
def planar2_model(planar2):
    return derive(planar2)


@pytest.fixture(scope="session")
def sprinta_ref(sprinta_model):
    return ReferenceModel(sprinta_model)


@pytest.fixture(scope="session")
def planar2_ref(planar2_model):
    return ReferenceModel(planar2_model)


@pytest.fixture(scope="session")
def sprinta_study(sprinta):
    """The SPRINTA's study: its model stages derived once, its runs memoised, shared by every module."""
    from modelgen.analysis.study import Study

    return Study(sprinta)


def measured_lines() -> list[str]:
    """What this process's tests measured (budget counts, attack and mutation counts)."""
    import sys

    from codegen_support import MEASURED

    lines = list(MEASURED)
    tried = getattr(sys.modules.get("test_mutations"), "TRIED", None)
    if tried:
        lines.append(
            "mutation tests: "
            + ", ".join(f"{v} {k}" for k, v in sorted(tried.items()))
            + " mutated files tried; every one accepted or refused in one line (the tests fail otherwise)"
        )
    return lines


def pytest_sessionfinish(session):
    # an xdist worker hands its lines to the controller through a file beside its own temporary folder
    if hasattr(session.config, "workerinput"):
        lines = measured_lines()
        if lines:
            base = session.config._tmp_path_factory.getbasetemp()
            (base / "measured.txt").write_text("\n".join(lines) + "\n")


def pytest_terminal_summary(terminalreporter, config):
    lines = measured_lines()
    if not hasattr(config, "workerinput"):
        base = config._tmp_path_factory.getbasetemp()
        for f in sorted(base.glob("*/measured.txt")):
            lines += f.read_text().splitlines()
    if lines:
        terminalreporter.section("measured counts (budget tests)")
        for line in lines:
            terminalreporter.write_line(line)


@pytest.fixture(scope="session")
def sprinta_build(tmp_path_factory, worker_id):
    """`modelgen build sprinta` run once per test run, as a user runs it (a fresh process in an empty
    folder). Under pytest-xdist the first worker that needs it builds it, under a lock in the run's
    shared temporary folder, and the others read the same folder (its tests only read it)."""
    import fcntl
    import subprocess
    import sys

    from codegen_support import need

    for tool in ("arm-none-eabi-gcc", "qemu-system-arm", "valgrind"):
        need(tool)

    def build(cwd):
        return subprocess.run(
            [sys.executable, "-m", "modelgen.cli", "build", "sprinta"],
            cwd=cwd,
            capture_output=True,
            text=True,
            timeout=1800,
        )

    if worker_id == "master":  # not under xdist
        cwd = tmp_path_factory.mktemp("user")
        return {"proc": build(cwd), "out": cwd / "build" / "sprinta", "cwd": cwd}
    shared = tmp_path_factory.getbasetemp().parent  # one folder for every worker of this run
    cwd = shared / "sprinta_build"
    record = shared / "sprinta_build.json"
    with open(shared / "sprinta_build.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not record.exists():
            cwd.mkdir(exist_ok=True)
            proc = build(cwd)
            record.write_text(json.dumps({"args": proc.args, "returncode": proc.returncode, "stdout": proc.stdout,
                                          "stderr": proc.stderr}))  # fmt: skip
        data = json.loads(record.read_text())
    proc = subprocess.CompletedProcess(data["args"], data["returncode"], data["stdout"], data["stderr"])
    return {"proc": proc, "out": cwd / "build" / "sprinta", "cwd": cwd}
