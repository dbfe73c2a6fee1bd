"""Property tests: the built-in data files mutated at random (a field dropped, retyped, scaled, made
NaN, infinite, huge or negative, a key renamed, a value nested) are either accepted or refused with
one line naming the file; no other exception escapes. 500 examples per file kind."""

from __future__ import annotations

import copy
import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import pytest
import tomli_w
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from modelgen.cli import main
from modelgen.control import check_gains
from modelgen.description import load_budgets, load_robot, parse_gains, parse_robot, parse_study
from modelgen.errors import ModelgenError
from modelgen.model.transmission import Transmissions

TRIED: dict[str, int] = {}  # reported at the session's end (conftest.measured_lines), not by a test
MUTATIONS = (
    "drop",
    "string",
    "bool",
    "list",
    "table",
    "scale_up",
    "scale_down",
    "nan",
    "inf",
    "-inf",
    "huge",
    "negative",
    "zero",
    "rename",
    "nest",
)


def _raw(name: str) -> dict:
    return tomllib.loads((resources.files("modelgen.description") / "robots" / name).read_text())


def _paths(node: Any, prefix: tuple = ()) -> list[tuple]:
    out = []
    if isinstance(node, dict):
        for k, v in node.items():
            out.append(prefix + (k,))
            out += _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out.append(prefix + (i,))
            out += _paths(v, prefix + (i,))
    return out


def _mutate(raw: dict, path: tuple, how: str) -> dict:
    doc = copy.deepcopy(raw)
    parent = doc
    for p in path[:-1]:
        parent = parent[p]
    key = path[-1]
    value = parent[key]
    numeric = isinstance(value, (int, float)) and not isinstance(value, bool)
    if how == "drop":
        del parent[key]
    elif how == "rename" and isinstance(parent, dict):
        parent[f"{key}x"] = parent.pop(key)
    elif how == "nest":
        parent[key] = [value] if not isinstance(value, list) else {"value": value}
    elif how in ("string", "bool", "list", "table"):
        parent[key] = {"string": "fast", "bool": True, "list": [1, 2], "table": {"a": 1}}[how]
    elif numeric:
        parent[key] = {
            "scale_up": value * 1000,
            "scale_down": value / 1000,
            "nan": math.nan,
            "inf": math.inf,
            "-inf": -math.inf,
            "huge": 1e300,
            "negative": -abs(value) - 1,
            "zero": 0,
            "rename": value,
            "nest": value,
        }.get(how, value)
        if isinstance(value, int) and how in ("scale_up", "negative", "zero"):
            parent[key] = int(parent[key])
    else:
        parent[key] = {"nan": math.nan, "inf": math.inf, "huge": 1e300, "negative": -1, "zero": 0}.get(how, "x")
    return doc


def _mutants(name: str):
    raw = _raw(name)
    return st.tuples(st.sampled_from(_paths(raw)), st.sampled_from(MUTATIONS)).map(lambda pm: _mutate(raw, *pm))


def _one_line(exc: ModelgenError, file: str) -> None:
    msg = str(exc)
    assert "\n" not in msg, msg
    assert msg.startswith(file), msg


def _count(kind: str) -> None:
    TRIED[kind] = TRIED.get(kind, 0) + 1


SETTINGS = settings(max_examples=500, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(st.sampled_from(["sprinta.toml", "planar2.toml"]).flatmap(lambda n: _mutants(n)))
def test_mutated_descriptions_are_accepted_or_one_line_errors(doc):
    _count("description")
    try:
        robot = parse_robot(tomli_w.dumps(doc).encode(), "mutant.toml")
        Transmissions(robot).motor_angles(robot.joint_ranges.mean(axis=1))
    except ModelgenError as exc:
        _one_line(exc, "mutant.toml")


@pytest.fixture(scope="module")
def sprinta():
    return load_robot("sprinta")


@SETTINGS
@given(doc=_mutants("sprinta.controllers.toml"))
def test_mutated_gains_are_accepted_or_one_line_errors(sprinta, doc):
    _count("controller data")
    try:
        check_gains(sprinta, parse_gains(tomli_w.dumps(doc), "mutant.controllers.toml"))
    except ModelgenError as exc:
        _one_line(exc, "mutant.controllers.toml")


@SETTINGS
@given(doc=_mutants("sprinta.budgets.toml"))
def test_mutated_budget_files_are_accepted_or_one_line_errors(sprinta, tmp_path_factory, doc):
    _count("budgets")
    path = Path(tmp_path_factory.mktemp("b")) / "mutant.budgets.toml"
    path.write_text(tomli_w.dumps(doc))
    try:
        b = load_budgets(sprinta, path)
        assert b.target.clock_hz > 0 and b.target.flash_wait_states >= 0 and b.target.sweep_count > 0
    except ModelgenError as exc:
        _one_line(exc, str(path))


@SETTINGS
@given(doc=_mutants("sprinta.study.toml"))
def test_mutated_study_files_are_accepted_or_one_line_errors(doc):
    _count("study")
    try:
        parse_study(tomli_w.dumps(doc), "mutant.study.toml")
    except ModelgenError as exc:
        _one_line(exc, "mutant.study.toml")


@settings(
    max_examples=25,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(doc=_mutants("planar2.toml"))
def test_the_cli_on_a_mutated_description_exits_0_or_2_with_one_line(tmp_path_factory, doc):
    _count("description through the CLI")
    path = Path(tmp_path_factory.mktemp("cli")) / "mutant.toml"
    path.write_text(tomli_w.dumps(doc))
    result = CliRunner().invoke(main, ["derive", str(path), "--json"])
    assert result.exit_code in (0, 2), (result.exit_code, result.output[-2000:])
    if result.exit_code == 2:
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and str(path) in lines[0], lines
