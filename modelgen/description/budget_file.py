"""Timing-budget data files: the target's clock and the limits per function and controller step."""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from modelgen.description.robot import Robot, data_file, read_data_file
from modelgen.errors import ModelgenError, did_you_mean

MEASURES = ("arithmetic", "transcendental", "m4_instructions", "host_instructions")


@dataclass(frozen=True)
class Target:
    """The firmware's MCU: its clock, and the flash wait states of the estimate beside the
    zero-wait-state one (cycles are estimated from the executed instructions, modelgen.verify.cycles)."""

    clock_hz: float
    flash_wait_states: int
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
    label, where = data_file(robot, "budgets", path)
    if not where.is_file():
        default = resources.files("modelgen.description") / "robots" / "sprinta.budgets.toml"
        data = tomllib.loads(default.read_text())
        return Budgets(
            f"{label} (absent: nothing gated; clock, wait states and sweep of the built-in sprinta file)",
            _target(data["target"], "<built-in sprinta.budgets>"),
            {},
        )
    text = read_data_file(label, where)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ModelgenError(f"{label}: not valid TOML: {exc}") from None
    if "target" not in data:
        raise ModelgenError(f"{label}: field 'target': missing")
    for key in data:
        if key not in ("target", "functions", "controllers"):
            hint = did_you_mean(key, ["target", "functions", "controllers"])
            raise ModelgenError(f"{label}: field '{key}': unknown section{hint}: its limits would gate nothing")
    limits = {}
    for section in ("functions", "controllers"):
        tables = data.get(section, {})
        if not isinstance(tables, dict):
            raise ModelgenError(f"{label}: field '{section}': expected tables of limits, one per {section[:-1]}")
        for name, table in tables.items():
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


_TARGET_RANGES = {  # field -> (type, low, high, unit)
    "clock_hz": (float, 1e6, 1e10, "Hz"),
    "flash_wait_states": (int, 0, 15, "wait states"),
    "sweep_count": (int, 1, 100_000, "inputs"),
    "seed": (int, 0, 2**32 - 1, ""),
}


def _target(t: object, path: str) -> Target:
    if not isinstance(t, dict):
        raise ModelgenError(f"{path}: field 'target': expected a table")
    for key in t:
        if key in ("cycles_per_instruction", "cpi_note"):
            raise ModelgenError(
                f"{path}: field 'target.{key}': no longer used: cycles are estimated from the executed "
                "instructions; give target.flash_wait_states instead"
            )
        if key not in _TARGET_RANGES:
            raise ModelgenError(f"{path}: field 'target.{key}': unknown field (known: {', '.join(_TARGET_RANGES)})")
    for key in _TARGET_RANGES:
        if key not in t:
            raise ModelgenError(f"{path}: field 'target.{key}': missing")
    values: dict[str, float] = {}
    for key, (kind, lo, hi, unit) in _TARGET_RANGES.items():
        v = t[key]
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and (kind is float or isinstance(v, int))
        if not ok or not math.isfinite(v) or not lo <= v <= hi:
            raise ModelgenError(
                f"{path}: field 'target.{key}': must be {'an integer' if kind is int else 'a number'}"
                f" in [{lo:g}, {hi:g}] {unit} (got {v!r})".rstrip()
            )
        values[key] = v
    return Target(
        float(values["clock_hz"]),
        int(values["flash_wait_states"]),
        int(values["sweep_count"]),
        int(values["seed"]),
    )
