"""Timing-budget data files: the target's clock and the limits per function and controller step."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, ValidationError

from modelgen.description.formats import Format, register_format
from modelgen.description.robot import Robot, data_file, data_file_present, read_data_file
from modelgen.description.schema import StrictModel, validation_error
from modelgen.errors import DescriptionError, did_you_mean

MEASURES = ("arithmetic", "transcendental", "m4_instructions", "m4_cycles", "host_instructions")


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
    # other firmware targets: target -> (short name, precision) -> "instructions" | "cycles" -> max
    target_limits: dict[str, dict[tuple[str, str], dict[str, int]]] = field(default_factory=dict)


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


class TargetTable(StrictModel):
    """[target]: the controller board's processor."""

    clock_hz: Annotated[float, Field(ge=1e6, le=1e10, strict=False, allow_inf_nan=False)]
    """Core clock, Hz."""
    flash_wait_states: Annotated[int, Field(ge=0, le=15)]
    """Flash wait states of the estimate beside the zero-wait-state one."""
    sweep_count: Annotated[int, Field(ge=1, le=100_000)]
    """Inputs per function of the budget sweep."""
    seed: Annotated[int, Field(ge=0, le=2**32 - 1)]
    """Seed of the sweep."""


RETIRED_TARGET_FIELDS = ("cycles_per_instruction", "cpi_note")
NonNegative = Annotated[int, Field(ge=0)]


class Limits(StrictModel):
    """The largest value each measure may take (one limit per measure the budget gates)."""

    arithmetic: NonNegative | None = None
    """Arithmetic operations of the printed code."""
    transcendental: NonNegative | None = None
    """Transcendental calls (sin, cos, sqrt, ...) of the printed code."""
    m4_instructions: NonNegative | None = None
    """Cortex-M4F instructions of the float32 build, worst case over the sweep."""
    m4_cycles: NonNegative | None = None
    """Estimated Cortex-M4 cycles of the float32 build at zero wait states (the reference manual's
    timings over QEMU's executed-instruction trace), worst over the traced inputs: deterministic."""
    host_instructions: NonNegative | None = None
    """Host instructions under callgrind, mean over the sweep (regression tracking)."""


class TargetLimits(StrictModel):
    """The largest counts on another firmware target (worst case over the sweep)."""

    instructions: NonNegative | None = None
    """Instructions of the target's `precision` build, worst case over the sweep."""
    cycles: NonNegative | None = None
    """Estimated cycles at zero wait states (only on a target with a cycle model)."""


class OtherTarget(StrictModel):
    """[targets.NAME]: limits on a firmware target other than the default (modelgen/description/targets)."""

    precision: Literal["float", "double"] = "float"
    """The build these limits are for (one of the target's precisions)."""
    functions: dict[str, TargetLimits] = {}
    """[targets.NAME.functions.FUNCTION]: limits of a model function there."""
    controllers: dict[str, TargetLimits] = {}
    """[targets.NAME.controllers.STEP]: limits of a controller step there."""


class BudgetFile(StrictModel):
    """A budget file (``ROBOT.budgets.toml``): the target and the limits per generated function."""

    target: TargetTable
    functions: dict[str, Limits] = {}
    """[functions.NAME]: limits of a model function (inverse_dynamics, mass_matrix, ...)."""
    controllers: dict[str, Limits] = {}
    """[controllers.NAME]: limits of a controller step (pid, controller2_simplified, ...)."""
    targets: dict[str, OtherTarget] = {}
    """[targets.NAME]: limits on another firmware target (cortex-m3, ...): `modelgen budget --target`
    gates them; the tables above are the default target's."""


def _limits(table: Limits) -> dict[str, int]:
    return {k: v for k, v in table.model_dump().items() if v is not None}


def _parsed(data: Any, label: str) -> BudgetFile:
    if isinstance(data, dict):
        for key in data:
            if key not in BudgetFile.model_fields:
                hint = did_you_mean(key, list(BudgetFile.model_fields))
                raise DescriptionError(label, key, f"unknown section{hint}: its limits would gate nothing")
        for key in RETIRED_TARGET_FIELDS:
            if isinstance(data.get("target"), dict) and key in data["target"]:
                raise DescriptionError(
                    label,
                    f"target.{key}",
                    "no longer used: cycles are estimated from the executed instructions; give "
                    "target.flash_wait_states instead",
                )
    try:
        return BudgetFile.model_validate(data)
    except ValidationError as exc:
        raise validation_error(label, data, exc, BudgetFile) from None


def load_budgets(robot: Robot, path: str | Path | None = None) -> Budgets:
    """The robot's budget data file: given, built-in, or beside the description file."""
    label, where = data_file(robot, "budgets", path)
    if path is None and not data_file_present(label, where):
        target = generic_target()
        return Budgets(
            f"{label} (absent: nothing gated; {GENERIC_TARGET_NAME}: {target.clock_hz / 1e6:g} MHz, "
            f"{target.flash_wait_states} flash wait states, {target.sweep_count} inputs)",
            target,
            {},
        )
    text = read_data_file(label, where)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DescriptionError(label, "(file)", f"not valid TOML: {exc}") from None
    parsed = _parsed(data, label)
    limits = {name: _limits(t) for section in (parsed.functions, parsed.controllers) for name, t in section.items()}
    return Budgets(label, _target(parsed.target), limits, _own_note(text), _target_limits(parsed, label))


def _target_limits(parsed: BudgetFile, label: str) -> dict[str, dict[tuple[str, str], dict[str, int]]]:
    from modelgen.description.firmware_target import DEFAULT_TARGET, targets

    known = targets()
    out: dict[str, dict[tuple[str, str], dict[str, int]]] = {}
    for name, table in parsed.targets.items():
        if name not in known or name == DEFAULT_TARGET:
            why = (
                "the default target's limits are the [functions] and [controllers] tables"
                if name == DEFAULT_TARGET
                else (f"no such firmware target{did_you_mean(name, list(known))} (known: {', '.join(known)})")
            )
            raise DescriptionError(label, f"targets.{name}", why)
        out[name] = {}
        if table.precision not in known[name].table.precisions:
            builds = ", ".join(known[name].table.precisions)
            raise DescriptionError(label, f"targets.{name}.precision", f"{name} builds {builds} only")
        for kind, section in (("functions", table.functions), ("controllers", table.controllers)):
            for entry, lim in section.items():
                if lim.cycles is not None and not known[name].has_cycle_model:
                    where = f"targets.{name}.{kind}.{entry}.cycles"
                    raise DescriptionError(label, where, f"{name} has no cycle model")
                pairs = (("instructions", lim.instructions), ("cycles", lim.cycles))
                out[name][(entry, table.precision)] = {k: v for k, v in pairs if v is not None}
    return out


GENERIC_TARGET_NAME = "modelgen's generic Cortex-M4F target"


def generic_target() -> Target:
    """The target of a robot without a budget file: a generic Cortex-M4F shipped with modelgen
    (``targets/generic_cortex_m4f.toml``), never another robot's board."""
    where = resources.files("modelgen.description") / "targets" / "generic_cortex_m4f.toml"
    return _target(_parsed(tomllib.loads(where.read_text()), "<generic_cortex_m4f.toml>").target)


def _target(t: TargetTable) -> Target:
    return Target(float(t.clock_hz), t.flash_wait_states, t.sweep_count, t.seed)


register_format(
    Format(
        "budgets",
        "ROBOT.budgets.toml",
        BudgetFile,
        "Timing budgets: the controller board's processor and the largest count each generated function "
        "and controller step may take (`modelgen budget ROBOT --write-budgets FILE` writes one).",
    )
)
