"""Issue 24: a package that validates builds. Hypothesis varies planar2's description and gains where
the generated C is sensitive — the names (case, length, C and CMake reserved words), the magnitudes of
masses, lengths, limits and gains (1e-40 to 1e300) — and every input modelgen accepts must generate
a package that its own Makefile and CMakeLists build with strict warnings as errors, double and
float32; every input it refuses is one line naming the file."""

from __future__ import annotations

import math
import shutil
import subprocess
import tomllib
from importlib import resources
from typing import Any

import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from modelgen import api
from modelgen.control import check_gains
from modelgen.description import parse_gains, parse_robot
from modelgen.errors import ModelgenError

ROBOTS = resources.files("modelgen.description") / "robots"
RESERVED = ["int", "float", "main", "test", "all", "m", "cmake_x", "INT", "Q1", "THETA1", "if", "NAN", "inline"]
NAME = st.one_of(st.sampled_from(RESERVED), st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,40}", fullmatch=True))


def _rename(node: Any, old: str, new: str) -> Any:
    """Every string and table key equal to ``old`` in ``node`` made ``new`` (a name and its references)."""
    if isinstance(node, dict):
        return {(new if k == old else k): _rename(v, old, new) for k, v in node.items()}
    if isinstance(node, list):
        return [_rename(v, old, new) for v in node]
    return new if node == old else node


def _numbers(node: Any, path: tuple = ()) -> list[tuple]:
    if isinstance(node, dict):
        return [p for k, v in node.items() for p in _numbers(v, (*path, k))]
    if isinstance(node, list):
        return [p for i, v in enumerate(node) for p in _numbers(v, (*path, i))]
    return [path] if isinstance(node, float) and node != 0.0 else []


def _scale(doc: dict, path: tuple, exponent: int) -> None:
    node = doc
    for k in path[:-1]:
        node = node[k]
    with_exponent = node[path[-1]] * 10.0**exponent
    node[path[-1]] = with_exponent if math.isfinite(with_exponent) else node[path[-1]]


@st.composite
def inputs(draw: Any) -> tuple[dict, dict]:
    robot = tomllib.loads((ROBOTS / "planar2.toml").read_text())
    gains = tomllib.loads((ROBOTS / "planar2.controllers.toml").read_text())
    for old in draw(st.lists(st.sampled_from(["theta1", "theta2", "q1", "q2", "link1", "link2"]), unique=True)):
        new = draw(NAME)
        robot, gains = _rename(robot, old, new), _rename(gains, old, new)
    if draw(st.booleans()):
        robot["robot"]["name"] = draw(
            st.one_of(st.sampled_from(RESERVED), st.from_regex(r"[a-z][a-z0-9_]{0,34}", fullmatch=True))
        )
    for doc, most in ((robot, 40), (gains, 300)):
        numbers = _numbers(doc)
        for path in draw(st.lists(st.sampled_from(numbers), max_size=3, unique=True)):
            _scale(doc, path, draw(st.one_of(st.integers(-3, 3), st.integers(-40, most))))
    return robot, gains


TRIED = {"accepted and built": 0, "refused in one line": 0}


@pytest.mark.skipif(shutil.which("cmake") is None or shutil.which("make") is None, reason="make and cmake needed")
@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(doc=inputs())
def test_every_accepted_input_builds_with_its_own_makefile_and_cmake(doc, tmp_path_factory):
    robot_doc, gains_doc = doc
    try:
        robot = parse_robot(tomli_w.dumps(robot_doc).encode(), "arm.toml")
        gains = parse_gains(tomli_w.dumps(gains_doc), "arm.controllers.toml")
        check_gains(robot, gains)
        files = api.generate(api.derive(robot), gains)
    except ModelgenError as exc:
        message = str(exc)
        assert "\n" not in message and ("arm.toml" in message or "arm.controllers.toml" in message), message
        TRIED["refused in one line"] += 1
        return
    folder = tmp_path_factory.mktemp("accepted")
    pkg = api.write_package(files, folder / "pkg")
    make = subprocess.run(["make", "-C", str(pkg)], capture_output=True, text=True, timeout=300)
    assert make.returncode == 0, (robot.name, robot.joint_names, make.stdout[-1500:] + make.stderr[-3000:])
    build = folder / "cmake-build"
    for cmd in (
        ["cmake", "-S", str(pkg), "-B", str(build), "-DCMAKE_C_FLAGS=-Werror"],
        ["cmake", "--build", str(build)],
    ):
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, (robot.name, cmd, proc.stdout[-1500:] + proc.stderr[-3000:])
    TRIED["accepted and built"] += 1


def test_the_property_test_saw_both_outcomes():
    """Not a check of modelgen: that the strategy above reaches accepted and refused inputs (run after it)."""
    if not any(TRIED.values()):
        pytest.skip("the property test did not run in this process (another xdist worker ran it)")
    assert TRIED["accepted and built"] >= 2 and TRIED["refused in one line"] >= 2, TRIED


def test_mixed_case_names_are_referenced_exactly():
    """Found by the property test: a motor named in mixed case was refused as unknown by the
    transmission that names it (the names were compared case-folded)."""
    robot = _rename(tomllib.loads((ROBOTS / "planar2.toml").read_text()), "q1", "jBLeujaB5UE")
    parsed = parse_robot(tomli_w.dumps(robot).encode(), "arm.toml")
    assert parsed.motor_names[0] == "jBLeujaB5UE"
