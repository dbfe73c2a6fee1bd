"""Implausible but valid data (grams entered as kg, millimetres as metres) is warned about, naming
the field and the likely unit mistake; --strict makes the warnings errors."""

from __future__ import annotations

import tomllib
from importlib import resources

import pytest
import tomli_w
from click.testing import CliRunner

from modelgen.cli import main
from modelgen.description import load_robot, plausibility_warnings


def _sprinta():
    return tomllib.loads((resources.files("modelgen.description") / "robots" / "sprinta.toml").read_text())


def _humerus(d):
    return next(b for b in d["bodies"] if b["name"] == "humerus")


CASES = [
    ("grams", lambda d: _humerus(d).update(mass=4770.0), "bodies[1] (humerus).mass", "grams entered as kg"),
    ("cog", lambda d: _humerus(d).update(cog=[15.0, 0.0, 0.0]), "bodies[1] (humerus).cog", "millimetres"),
    (
        "inertia",
        lambda d: _humerus(d).update(inertia=[[500.0, 0, 0], [0, 500.0, 0], [0, 0, 500.0]]),
        "bodies[1] (humerus).inertia",
        "kg mm^2",
    ),
    ("torque", lambda d: d["motors"][0].update(torque_limit=390_000.0), "motors[0] (q1).torque_limit", "N mm"),
    ("speed", lambda d: d["motors"][0].update(velocity_limit=3000.0), "motors[0] (q1).velocity_limit", "rpm"),
]


def test_the_built_in_robots_are_plausible():
    for name in ("sprinta", "planar2"):
        assert plausibility_warnings(load_robot(name)) == []


@pytest.mark.parametrize("case,mutate,field,hint", CASES, ids=[c[0] for c in CASES])
def test_a_likely_unit_mistake_is_a_warning_and_with_strict_an_error(tmp_path, case, mutate, field, hint):
    d = _sprinta()
    assert _humerus(d) is d["bodies"][1]
    mutate(d)
    path = tmp_path / f"{case}.toml"
    path.write_text(tomli_w.dumps(d))
    warnings = plausibility_warnings(load_robot(path))
    assert len(warnings) == 1 and f"{path}: {field}:" in warnings[0] and hint in warnings[0], warnings
    result = CliRunner().invoke(main, ["trajectory", str(path), "straight_line", "--out", str(tmp_path / "t.csv")])
    assert result.exit_code == 0 and f"modelgen: warning: {path}: {field}" in result.stderr
    strict = CliRunner().invoke(
        main, ["--strict", "trajectory", str(path), "straight_line", "--out", str(tmp_path / "s.csv")]
    )
    assert strict.exit_code == 2
    lines = strict.stderr.strip().splitlines()
    assert len(lines) == 1 and field in lines[0] and "(--strict)" in lines[0], lines
    assert not (tmp_path / "s.csv").exists()


def test_an_arm_the_motors_cannot_hold_is_a_warning(tmp_path):
    d = tomllib.loads((resources.files("modelgen.description") / "robots" / "planar2.toml").read_text())
    for b in d["bodies"]:
        b["mass"] *= 20.0  # under the per-body warning (500 kg), over what the motors hold
        b["inertia"] = [[v * 20.0 for v in row] for row in b["inertia"]]
    path = tmp_path / "heavy.toml"
    path.write_text(tomli_w.dumps(d))
    result = CliRunner().invoke(main, ["generate", str(path), "--out", str(tmp_path / "pkg")])
    assert result.exit_code == 0, result.output
    assert "modelgen: warning:" in result.stderr and "against gravity" in result.stderr
    strict = CliRunner().invoke(main, ["--strict", "generate", str(path), "--out", str(tmp_path / "pkg2")])
    assert strict.exit_code == 2 and "against gravity" in strict.stderr and not (tmp_path / "pkg2").exists()
    # derive is the first command that can see it (issue 22)
    derived = CliRunner().invoke(main, ["derive", str(path)])
    assert derived.exit_code == 0 and "against gravity" in derived.stderr, derived.output
