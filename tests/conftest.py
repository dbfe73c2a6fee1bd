"""Shared, session-scoped fixtures: derivations are deterministic and take seconds, so each is done once."""

from __future__ import annotations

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
def sprinta_build(tmp_path_factory):
    """`modelgen build sprinta` run once, as a user runs it (a fresh process in an empty folder)."""
    import subprocess
    import sys

    from codegen_support import need

    for tool in ("arm-none-eabi-gcc", "qemu-system-arm", "valgrind"):
        need(tool)
    cwd = tmp_path_factory.mktemp("user")
    proc = subprocess.run(
        [sys.executable, "-m", "modelgen.cli", "build", "sprinta"],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=1800,
    )
    return {"proc": proc, "out": cwd / "build" / "sprinta", "cwd": cwd}
