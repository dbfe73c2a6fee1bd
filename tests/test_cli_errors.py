"""An unexpected exception is one line with a pointer to --debug and exit 3; --debug shows it."""

from __future__ import annotations

from pathlib import Path

import pytest
from click.testing import CliRunner

import modelgen.model.derivation
from modelgen.cli import main


def _boom(*args, **kwargs):
    raise RuntimeError("a bug\nwith a second line")


def test_unexpected_error_is_one_line_and_exit_3(monkeypatch):
    monkeypatch.setattr(modelgen.model.derivation, "summarise", _boom)
    result = CliRunner().invoke(main, ["derive", "planar2"])
    assert result.exit_code == 3
    lines = result.stderr.strip().splitlines()
    assert lines == ["modelgen: internal error: RuntimeError: a bug (run `modelgen --debug ...` for the traceback)"]
    assert "Traceback" not in result.output


def test_debug_shows_the_exception(monkeypatch):
    monkeypatch.setattr(modelgen.model.derivation, "summarise", _boom)
    result = CliRunner().invoke(main, ["--debug", "derive", "planar2"])
    assert result.exit_code != 0 and isinstance(result.exception, RuntimeError)


def test_cli_time_scalings_are_the_study_files():
    from modelgen.cli import common
    from modelgen.description import TIME_SCALINGS

    assert common._TIME_SCALINGS == TIME_SCALINGS


@pytest.mark.parametrize(
    "args,words",
    [
        (["simulate", "sprinta", "--controller", "pid", "--trajectory", "circle", "--engine", "warp"], "'--engine'"),
        (
            ["simulate", "sprinta", "--controller", "pid", "--trajectory", "circle", "--gains", "/no/such.toml"],
            "'--gains'",
        ),
        (["simulate"], "Missing argument 'ROBOT'"),
        (["generate", "planar2", "--precision", "quad"], "'--precision'"),
        (["tables"], "Missing argument 'ROBOT'"),  # ROBOT is required by every command that takes one
        (["no-such-command"], "No such command"),
    ],
)
def test_click_usage_errors_are_one_line(args, words):
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("modelgen") and ": error: " in lines[0] and words in lines[0], lines


def test_special_files_are_refused_not_read(tmp_path):
    """Issue 24: a FIFO as ROBOT would block for ever and a folder where a data file belongs was taken
    as "no data"; both are one-line errors naming the path."""
    import os
    import shutil
    import subprocess
    import sys

    fifo = tmp_path / "arm.toml"
    os.mkfifo(fifo)
    proc = subprocess.run(
        [sys.executable, "-m", "modelgen.cli", "derive", str(fifo)], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2 and "not a regular file" in proc.stderr and "Traceback" not in proc.stderr
    robots = Path(__file__).parent / "robots"
    shutil.copy(robots / "beltarm.toml", tmp_path / "beltarm.toml")
    (tmp_path / "beltarm.controllers.toml").mkdir()
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "modelgen.cli",
            "simulate",
            str(tmp_path / "beltarm.toml"),
            "--controller",
            "pid",
            "--trajectory",
            "joint_sweep",
        ],  # fmt: skip
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2, proc.stderr
    assert (
        proc.stderr.strip().splitlines()[-1].endswith("beltarm.controllers.toml: (file): is a folder; give a TOML file")
    )
