"""`modelgen init`: starter data files for a robot of one's own, from its own model (issue 22).

The belt arm is written from the README's formats only (tests/robots/beltarm.toml); nothing here
reads a file of the SPRINTA or planar2.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from modelgen.cli import main
from modelgen.control import check_gains, registry
from modelgen.description import load_budgets, load_gains, load_robot, load_study
from modelgen.description.budget_file import generic_target
from modelgen.description.citations import CITATION, without_citations
from modelgen.description.plant_file import load_plant
from modelgen.model.sampling import random_motor_states
from modelgen.starter import INERTIA_SAMPLES, WRITTEN_BY, StarterOptions, init

ROBOTS = Path(__file__).parent / "robots"


@pytest.fixture
def beltarm(tmp_path):
    shutil.copy(ROBOTS / "beltarm.toml", tmp_path / "beltarm.toml")
    return tmp_path / "beltarm.toml"


def _closed_form_motor_inertia(robot, q):
    """The belt arm's motor-space diag(M) by hand: the two-link joint-space M (bodies' zz inertia at
    the COG, parallel axes) carried through theta = u / r, so M_motor = M_joint / r^2."""
    m1, c1, i1, m2, c2, i2, l1 = 3.0, 0.2, 0.045, 1.5, 0.15, 0.012, 0.4
    r = np.array([10.0, 6.0])
    theta2 = q[:, 1] / r[1]
    m11 = i1 + m1 * c1**2 + i2 + m2 * (l1**2 + c2**2 + 2 * l1 * c2 * np.cos(theta2))
    m22 = np.full_like(m11, i2 + m2 * c2**2)
    return np.stack([m11, m22], axis=1) / r**2


def test_starter_writes_working_files_from_the_robots_own_inertia(beltarm):
    robot = load_robot(beltarm)
    result = init(robot, StarterOptions(bandwidth=25.0, budgets=False))
    assert sorted(p.name for p in result.written) == [
        "beltarm.controllers.toml",
        "beltarm.plant.toml",
        "beltarm.study.toml",
    ]
    assert any("no budget file" in n for n in result.notes)
    # every file loads and checks as the build would read it
    gains = load_gains(robot)
    check_gains(robot, gains)
    assert set(gains.controllers) == set(registry())  # it has [simplified] and two motors: every law
    assert load_study(robot).tests == ("joint_sweep",)
    assert load_plant(robot).study_profile == "realistic"
    # the rule on this robot's inertia, recomputed by hand on the same states
    q, _, _ = random_motor_states(robot, INERTIA_SAMPLES, seed=11)
    inertia = _closed_form_motor_inertia(robot, q).mean(axis=0)
    pid = gains.table("pid")
    np.testing.assert_allclose(pid["kp"], inertia * 25.0**2, rtol=1e-5)
    np.testing.assert_allclose(pid["kd"], 2 * inertia * 25.0, rtol=1e-5)
    np.testing.assert_allclose(gains.table("vsc_fixed")["k"], 0.05 * robot.torque_limits, rtol=1e-6)
    assert "w = 25 rad/s" in (beltarm.parent / "beltarm.controllers.toml").read_text()
    # a robot of one's own: no law's doc cites the thesis
    for name in gains.controllers:
        assert not CITATION.search(gains.table(name)["doc"]), gains.table(name)["doc"]


def test_starter_never_overwrites_what_it_did_not_write(beltarm):
    robot = load_robot(beltarm)
    mine = beltarm.parent / "beltarm.study.toml"
    mine.write_text('tests = ["joint_sweep"]\n')
    first = init(robot, StarterOptions(budgets=False))
    assert mine.read_text() == 'tests = ["joint_sweep"]\n'
    assert any(p == mine and "did not write" in why for p, why in first.kept)
    again = init(robot, StarterOptions(budgets=False))
    assert again.written == [] and len(again.kept) == 3  # budgets: absent, not asked for
    gains = beltarm.parent / "beltarm.controllers.toml"
    before = gains.read_text()
    forced = init(robot, StarterOptions(bandwidth=30.0, budgets=False, force=True))
    assert gains in forced.written and mine not in forced.written
    assert gains.read_text() != before and gains.read_text().startswith(WRITTEN_BY)
    assert mine.read_text() == 'tests = ["joint_sweep"]\n'


def test_starter_without_simplified_writes_the_model_free_laws_only(tmp_path):
    text = (ROBOTS / "beltarm.toml").read_text()
    text = text[: text.index("[simplified]")]
    (tmp_path / "arm.toml").write_text(text)
    robot = load_robot(tmp_path / "arm.toml")
    result = init(robot, StarterOptions(budgets=False))
    gains = load_gains(robot)
    assert gains.controllers == [n for n, law in registry().items() if not law.feedforward]
    assert any("[simplified]" in n for n in result.notes)
    assert [r.controller for r in load_study(robot).runs] == ["pid"]


def test_starter_cli_refuses_bad_input_in_one_line(beltarm, tmp_path):
    runner = CliRunner()
    out = runner.invoke(main, ["init", "sprinta"])
    assert out.exit_code == 2 and "built-in robot" in out.output and len(out.output.strip().splitlines()) == 1
    out = runner.invoke(main, ["init", str(beltarm), "--bandwidth", "500", "--no-budgets"])
    assert out.exit_code == 2 and "w Ts" in out.output
    assert not (beltarm.parent / "beltarm.controllers.toml").exists()
    no_encoder = tmp_path / "enc" / "arm.toml"
    no_encoder.parent.mkdir()
    no_encoder.write_text(beltarm.read_text().replace("encoder_counts_per_rev = 4096\n", ""))
    out = runner.invoke(main, ["init", str(no_encoder), "--no-budgets"])
    assert out.exit_code == 2 and "robot.encoder_counts_per_rev: missing" in out.output
    assert list(no_encoder.parent.iterdir()) == [no_encoder]


def test_a_robot_without_a_budget_file_gets_the_generic_target_stated(beltarm):
    robot = load_robot(beltarm)
    budgets = load_budgets(robot)
    t = generic_target()
    assert budgets.target == t and budgets.limits == {}
    assert "generic Cortex-M4F" in budgets.source and "nothing gated" in budgets.source
    assert t.clock_hz != load_budgets(load_robot("sprinta")).target.clock_hz  # never the SPRINTA's board


def test_citations_filter():
    assert without_citations("independent-joint PID (eq. 33)") == "independent-joint PID"
    assert without_citations("`eq96`: thesis eq. 96: sparse constant M") == "`eq96`: sparse constant M"
    assert without_citations("counts (614400 per revolution for the SPRINTA) to rad") == "counts to rad"
    assert without_citations("eq. 96 plus G") == "eq96 plus G"
    assert not CITATION.search(without_citations("zones (the SPRINTA's Controller 1, eq. 97-98)"))
    assert CITATION.search("see eq. 12")  # what the tests look for is found
