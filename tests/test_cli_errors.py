"""An unexpected exception is one line with a pointer to --debug and exit 3; --debug shows it."""

from __future__ import annotations

from click.testing import CliRunner

import modelgen.model.derivation
from modelgen.cli import main


def _boom(robot):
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
