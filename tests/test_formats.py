"""Input formats as data (issue 22): one schema per file kind, exported as JSON Schema and reference
pages that cannot drift from the code, validating every shipped data file; a schema-valid random
file is accepted or refused in one line."""

from __future__ import annotations

import copy
import subprocess
import sys
import tomllib
from pathlib import Path

import jsonschema
import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import modelgen.control  # noqa: F401  (registers the controller data file's format)
from modelgen.cli.build_commands import FORMAT_NAMES
from modelgen.control import check_gains
from modelgen.description import Gains, load_budgets, load_robot, parse_robot
from modelgen.description.formats import formats, reference_markdown, schema_text, shipped_schema
from modelgen.description.plant_file import parse_plant
from modelgen.description.study_file import parse_study
from modelgen.errors import ModelgenError

ROOT = Path(__file__).resolve().parent.parent
PACKAGED = ROOT / "modelgen" / "description"


def _kind(path: Path) -> str:
    parts = path.name.split(".")
    return "description" if len(parts) == 2 else parts[-2]


SHIPPED = sorted((PACKAGED / "robots").glob("*.toml")) + sorted((ROOT / "tests" / "robots").glob("*.toml"))


def test_every_format_is_registered_and_named_in_the_cli():
    assert tuple(formats()) == tuple(sorted(FORMAT_NAMES, key=list(formats()).index))
    assert set(formats()) == set(FORMAT_NAMES)


@pytest.mark.parametrize("name", FORMAT_NAMES)
def test_shipped_schema_and_reference_page_are_current(name):
    fmt = formats()[name]
    assert (PACKAGED / "schemas" / f"{name}.schema.json").read_text() == schema_text(fmt), (
        "stale: run scripts/update-formats"
    )
    assert (ROOT / "docs" / "formats" / f"{name}.md").read_text() == reference_markdown(fmt), (
        "stale: run scripts/update-formats"
    )
    jsonschema.Draft202012Validator.check_schema(shipped_schema(name))


def test_the_reference_pages_document_every_field():
    """Every field of every table has a meaning (the docstrings are the documentation)."""
    missing = []
    for name in FORMAT_NAMES:
        schema = shipped_schema(name)
        tables = {"top level": schema, **schema.get("$defs", {})}
        for table, obj in tables.items():
            for field, prop in obj.get("properties", {}).items():
                described = prop.get("description") or "$ref" in prop or "$ref" in prop.get("items", {})
                described = described or any("$ref" in p for p in prop.get("anyOf", []))
                if not described:
                    missing.append(f"{name}: {table}.{field}")
    assert not missing, missing


@pytest.mark.parametrize("path", SHIPPED + [PACKAGED / "targets" / "generic_cortex_m4f.toml"], ids=lambda p: p.name)
def test_every_shipped_data_file_validates_against_its_schema(path):
    kind = "budgets" if path.parent.name == "targets" else _kind(path)
    data = tomllib.loads(path.read_text())
    jsonschema.Draft202012Validator(shipped_schema(kind)).validate(data)


def test_the_schema_refuses_what_modelgen_refuses():
    validator = jsonschema.Draft202012Validator(shipped_schema("description"))
    data = tomllib.loads((PACKAGED / "robots" / "planar2.toml").read_text())
    assert validator.is_valid(data)
    bad = copy.deepcopy(data)
    bad["robot"]["gravty"] = 9.81  # unknown field
    assert not validator.is_valid(bad)
    bad = copy.deepcopy(data)
    bad["urdf"] = {"file": "arm.urdf"}  # a chain listed and taken from a URDF
    assert not validator.is_valid(bad)
    study = jsonschema.Draft202012Validator(shipped_schema("study"))
    assert not study.is_valid({"comparison": {"model_scale": -1.0}})


def test_modelgen_schema_prints_the_shipped_schema():
    out = subprocess.run(
        [sys.executable, "-m", "modelgen.cli", "schema", "plant"], capture_output=True, text=True, check=True
    )
    assert out.stdout == (PACKAGED / "schemas" / "plant.schema.json").read_text()


# ------------------------------------------------------------- schema-valid random files


def _leaves(node, path=()):
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _leaves(v, (*path, k))
    elif isinstance(node, list) and node and not all(isinstance(x, dict) for x in node):
        yield path
        for i, v in enumerate(node):
            yield from _leaves(v, (*path, i))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _leaves(v, (*path, i))
    else:
        yield path


def _set(node, path, value):
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value


_NUMBERS = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-1e3, 1e3), st.integers(-(2**40), 2**40))
_ANY = st.one_of(_NUMBERS, st.text(max_size=12), st.booleans(), st.lists(st.floats(-10, 10), max_size=4))


def _like(old):
    """Mostly a value of the kind the field holds (so that the schema lets much of it through)."""
    if isinstance(old, bool):
        same = st.booleans()
    elif isinstance(old, int):
        same = st.one_of(st.integers(-(2**40), 2**40), st.integers(-3, 3))
    elif isinstance(old, float):
        same = _NUMBERS
    elif isinstance(old, str):
        same = st.one_of(st.text(max_size=12), st.sampled_from(["", "q1", "base", "pid", "full", "x"]))
    elif isinstance(old, list) and old and isinstance(old[0], list):
        same = st.lists(
            st.lists(_NUMBERS, min_size=len(old[0]), max_size=len(old[0])), min_size=len(old), max_size=len(old)
        )
    elif isinstance(old, list) and old:
        same = st.one_of(
            st.lists(_like(old[0]), min_size=len(old), max_size=len(old)), st.lists(_like(old[0]), max_size=6)
        )
    else:
        same = _ANY
    return st.one_of(same, same, same, _ANY)


def _get(node, path):
    for key in path:
        node = node[key]
    return node


_FILES = [p for p in SHIPPED if p.parent.name == "robots" and p.parent.parent.name == "description"]


def _load(kind: str, raw: dict, source: Path, tmp: Path):
    text = tomli_w.dumps(raw)
    robot_name = source.name.split(".")[0]
    if kind == "description":
        return parse_robot(text.encode(), str(source))
    robot = load_robot(robot_name)
    if kind == "controllers":
        return check_gains(robot, Gains(str(source), tomllib.loads(text)))
    if kind == "study":
        return parse_study(text, str(source))
    if kind == "plant":
        return parse_plant(text, str(source), robot.n, len(robot.data.bodies))
    path = tmp / source.name
    path.write_text(text)
    return load_budgets(robot, path)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_a_schema_valid_random_file_is_accepted_or_refused_in_one_line(data, tmp_path):
    source = data.draw(st.sampled_from(_FILES), label="file")
    kind = _kind(source)
    raw = tomllib.loads(source.read_text())
    leaves = list(_leaves(raw))
    for _ in range(data.draw(st.integers(1, 3), label="changes")):
        path = data.draw(st.sampled_from(leaves), label="field")
        _set(raw, path, data.draw(_like(_get(raw, path)), label="value"))
        leaves = list(_leaves(raw))
    if not jsonschema.Draft202012Validator(shipped_schema(kind)).is_valid(raw):
        return  # the schema refuses it; what modelgen says of it is test_bad_gains / test_description's
    try:
        _load(kind, raw, source, tmp_path)
    except ModelgenError as exc:
        message = str(exc)
        assert message and "\n" not in message, message
        assert source.name in message, message  # the file (budgets are read from a copy in tmp_path)
