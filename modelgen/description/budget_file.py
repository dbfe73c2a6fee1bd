"""Timing-budget data files: the target's clock and the limits per function and controller step."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from modelgen.description.robot import Robot
from modelgen.errors import ModelgenError

MEASURES = ("arithmetic", "transcendental", "m4_instructions", "host_instructions")


@dataclass(frozen=True)
class Target:
    """The stated conversion of instruction counts to time on the firmware's MCU."""

    clock_hz: float
    cycles_per_instruction: float
    cpi_note: str
    sweep_count: int
    seed: int


@dataclass
class Budgets:
    source: str
    target: Target
    limits: dict[str, dict[str, int]]  # short name (inverse_dynamics, controller2_simplified) -> measure -> max
    note: str = ""  # the file's own comment after the standard header, kept when the file is rewritten


def _own_note(text: str) -> str:
    """Comment lines after the standard header's last line, up to the first table."""
    lines = text.splitlines()
    end = next((i for i, ln in enumerate(lines) if "Raise a limit only with a reason." in ln), None)
    if end is None:
        return ""
    note = []
    for ln in lines[end + 1 :]:
        if not ln.startswith("#"):
            break
        note.append(ln)
    return "\n".join(note) + "\n" if note else ""


def load_budgets(robot: Robot, path: str | Path | None = None) -> Budgets:
    """The robot's budget data file: given, built-in, or beside the description file."""
    if path is None:
        label, where = robot.source.companion("budgets")
    else:
        label, where = str(path), Path(path)
    if not where.is_file():
        default = resources.files("modelgen.description") / "robots" / "sprinta.budgets.toml"
        data = tomllib.loads(default.read_text())
        return Budgets(
            f"{label} (absent: nothing gated; clock, CPI and sweep of the built-in sprinta file)",
            _target(data["target"], "<built-in sprinta.budgets>"),
            {},
        )
    try:
        text = where.read_text(encoding="utf-8")
        data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ModelgenError(f"{label}: not valid TOML: {exc}") from None
    if "target" not in data:
        raise ModelgenError(f"{label}: field 'target': missing")
    limits = {}
    for section in ("functions", "controllers"):
        for name, table in data.get(section, {}).items():
            if not isinstance(table, dict):
                raise ModelgenError(f"{label}: field '{section}.{name}': expected a table of limits")
            for k, v in table.items():
                if k not in MEASURES or not isinstance(v, int) or isinstance(v, bool) or v < 0:
                    raise ModelgenError(
                        f"{label}: field '{section}.{name}.{k}': expected one of "
                        f"{', '.join(MEASURES)} with a non-negative integer limit"
                    )
            limits[name] = dict(table)
    return Budgets(label, _target(data["target"], label), limits, _own_note(text))


def _target(t: dict, path: str) -> Target:
    try:
        return Target(
            float(t["clock_hz"]),
            float(t["cycles_per_instruction"]),
            str(t.get("cpi_note", "")),
            int(t["sweep_count"]),
            int(t["seed"]),
        )
    except KeyError as exc:
        raise ModelgenError(f"{path}: field 'target.{exc.args[0]}': missing") from None
