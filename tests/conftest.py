"""Shared, session-scoped fixtures: derivations are deterministic and take seconds, so each is done once."""

from __future__ import annotations

import pytest

from modelgen.description import load_robot
from modelgen.model.dynamics import derive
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


def pytest_terminal_summary(terminalreporter):
    from codegen_support import MEASURED

    if MEASURED:
        terminalreporter.section("measured counts (budget tests)")
        for line in MEASURED:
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
    proc = subprocess.run([sys.executable, "-m", "modelgen.cli", "build", "sprinta"], cwd=cwd, capture_output=True,
                          text=True, timeout=1800)
    return {"proc": proc, "out": cwd / "build" / "sprinta", "cwd": cwd}
