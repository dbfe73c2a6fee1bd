"""No user text can become C: names that become identifiers are C identifiers, free text printed into
comments cannot close them, and a package made from hostile text compiles strictly and exports
exactly the symbols of the clean package."""

from __future__ import annotations

import subprocess
import tomllib
from importlib import resources

import pytest
import tomli_w
from codegen_support import MEASURED, need
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from modelgen.templates import c_comment_text

from modelgen import api
from modelgen.codegen import package_files
from modelgen.description import Gains, load_gains, parse_robot
from modelgen.description.robot import c_identifier_problem
from modelgen.errors import DescriptionError

# no optimisation: what is checked is that the text stays in comments (the package parses, compiles
# and exports the clean package's symbols); the optimised build's warnings are test_codegen's, on
# the same code with other comments (-O0 halves the compile of the 40 packages this module builds)
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O0"]
NASTY = [
    "evil */\n#error injected\n/*",
    "q3 */ int evil; /*",
    '*/ __attribute__((visibility("default"))) int exported = 1; /*',
    "line one\\\n#define X 1",
    "// trailing\n#include <stdio.h>",
    "\x00\x1b[31m\u2028\u2029 */",
]
HELD: list[str] = []  # attack cases tried and held, counted in the run's summary


def _raw(robot: str) -> dict:
    return tomllib.loads((resources.files("modelgen.description") / "robots" / f"{robot}.toml").read_text())


@settings(max_examples=2000, deadline=None, derandomize=True)
@given(st.text())
def test_comment_text_cannot_leave_a_comment(text):
    safe = c_comment_text(text)
    assert "*/" not in safe and "/*" not in safe and "//" not in safe
    assert "\\" not in safe and all(ch.isprintable() for ch in safe)
    HELD.append("comment text")


@settings(max_examples=400, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(name=st.text(min_size=0, max_size=40))
def test_a_motor_name_is_refused_or_an_identifier(name):
    raw = _raw("planar2")
    old = raw["motors"][1]["name"]
    raw["motors"][1]["name"] = name
    for t in raw["transmissions"]:
        t["input"] = {(name if k == old else k): v for k, v in t["input"].items()}
    for fr in raw["frames"]:
        fr["angle"] = {(name if k == old else k): v for k, v in fr["angle"].items()}
    try:
        robot = parse_robot(tomli_w.dumps(raw).encode(), "hostile.toml")
    except DescriptionError as exc:
        assert str(exc).startswith("hostile.toml: ") and "\n" not in str(exc)
        HELD.append("motor name refused")
        return
    assert c_identifier_problem(robot.motor_names[1]) is None
    HELD.append("motor name accepted as an identifier")


@pytest.mark.parametrize("name", ["int", "__x", "_Q", "q 1", "q1;", "1q", "q" * 32, "é"])
def test_names_that_are_not_identifiers_are_one_line_errors(name):
    raw = _raw("planar2")
    raw["joints"][0]["name"] = name
    with pytest.raises(DescriptionError) as info:
        parse_robot(tomli_w.dumps(raw).encode(), "hostile.toml")
    assert "joints[0].name" in str(info.value)
    HELD.append("joint name refused")


@pytest.fixture(scope="module")
def planar2_parts():
    robot = api.load_robot("planar2")
    derived = api.derive(robot)
    gains = load_gains(robot)
    return robot, derived, gains, api.controllers(derived, gains)


def _symbols(files: dict[str, bytes], tmp_path) -> set[str]:
    for name, data in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_bytes(data)
    symbols = set()
    # the firmware example (main, SysTick handler, weak board hooks) is not the library's API: it
    # must still parse as the C it was generated as, with the hostile text only in its comments
    for src in sorted(n for n in files if n.startswith("firmware/") and n.endswith(".c")):
        proc = subprocess.run(
            ["gcc", *STRICT, "-fsyntax-only", f"-I{tmp_path}", str(tmp_path / src)], capture_output=True, text=True
        )
        assert proc.returncode == 0, proc.stderr[-3000:]
    for src in sorted(n for n in files if n.endswith(".c") and n != "bench_main.c" and not n.startswith("firmware/")):
        obj = tmp_path / (src + ".o")
        proc = subprocess.run(
            ["gcc", *STRICT, "-c", str(tmp_path / src), "-o", str(obj)], capture_output=True, text=True
        )
        assert proc.returncode == 0, proc.stderr[-3000:]
        out = subprocess.run(["nm", "-g", "--defined-only", str(obj)], capture_output=True, text=True, check=True)
        symbols |= {line.split()[-1] for line in out.stdout.splitlines() if line.strip()}
    return symbols


def _hostile_package(parts, text: str) -> dict[str, bytes]:
    robot, derived, gains, controllers = parts
    data = robot.data.model_copy(update={"robot": robot.data.robot.model_copy(update={"title": text})})
    hostile_robot = type(robot)(source=robot.source, data=data, hash=robot.hash)
    for c in controllers:
        c.doc = text
    try:
        return package_files(hostile_robot, derived.specs, controllers, f"{text}.controllers.toml")
    finally:
        for c in controllers:
            c.doc = gains.table(c.name).get("doc", c.name)


@pytest.fixture(scope="module")
def clean_symbols(planar2_parts, tmp_path_factory):
    need("gcc")
    need("nm")
    robot, derived, gains, controllers = planar2_parts
    return _symbols(package_files(robot, derived.specs, controllers, gains.source), tmp_path_factory.mktemp("clean"))


@pytest.mark.parametrize("text", NASTY, ids=[f"nasty{i}" for i in range(len(NASTY))])
def test_hostile_text_compiles_and_exports_exactly_the_api(planar2_parts, clean_symbols, tmp_path, text):
    files = _hostile_package(planar2_parts, text)
    assert _symbols(files, tmp_path) == clean_symbols
    HELD.append("hostile text in the package")


@settings(
    max_examples=25,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(text=st.text(alphabet=st.sampled_from(list("*/\\#\n\r\t\"' ;{}()ab01_") + ["\x00", "\u2028"]), max_size=30))
def test_random_text_compiles_and_exports_exactly_the_api(planar2_parts, clean_symbols, tmp_path_factory, text):
    files = _hostile_package(planar2_parts, text)
    assert _symbols(files, tmp_path_factory.mktemp("fuzz")) == clean_symbols
    HELD.append("random text in the package")


def test_gains_doc_is_printed_safely(planar2_parts):
    robot, derived, gains, _ = planar2_parts
    table = dict(gains.table("pid"), doc="*/ int injected; /*")
    hostile = Gains(gains.source, {**gains.tables, "pid": table})
    files = api.generate(derived, hostile)
    text = files["planar2_controllers.h"].decode()
    assert "int injected;" in text and "*/ int injected" not in text
    MEASURED.append(f"hostile text: {len(HELD)} attack cases tried and held")
