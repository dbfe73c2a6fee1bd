"""Firmware targets as data: one file per processor and board (``targets/NAME.toml``), a registry.

A target says how the generated C is built for a processor (compiler flags, FPU and float ABI, the
precisions worth measuring there), where it runs under emulation (QEMU machine, CPU, the clock
SysTick counts, the UART the PIL harness talks through), its memory map (the start-up code and
linker script the budget and PIL harnesses link are rendered from it, ``templates/bare_metal``),
whether modelgen has a cycle model for it, and a typical part's clock for the share of a sample
period. ``cortex-m4f`` is the default; everything measured before targets were data ran there.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass
from functools import cache
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, ValidationError, model_validator

from modelgen.description.formats import Format, register_format
from modelgen.description.schema import StrictModel, validation_error
from modelgen.errors import DescriptionError, ModelgenError, did_you_mean

DEFAULT_TARGET = "cortex-m4f"
# a target file may be a user's own: its text reaches C comments, a linker script, a Makefile and a
# file name, so each field is held to what it needs (no newline, quote, shell or comment syntax)
TEXT_CHARACTERS = r"A-Za-z0-9 ().,:;/+_=%-"
Text = Annotated[str, Field(pattern=rf"^[{TEXT_CHARACTERS}]{{1,200}}$")]
Word = Annotated[str, Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")]
Flag = Annotated[str, Field(pattern=r"^-[A-Za-z0-9][A-Za-z0-9=_.+,-]{0,63}$")]
# picolibc's headers and libraries come through its specs file, at compile and link time alike
LIBC_FLAGS = {"arm-m": (), "riscv32": ("--specs=picolibc.specs",)}
LINK_FLAGS = {
    "arm-m": ("-nostartfiles", "--specs=nano.specs", "--specs=nosys.specs"),
    "riscv32": ("-nostartfiles",),
}
# where Debian has each architecture's tools (for the "not found" messages)
TOOL_PACKAGES = {
    "arm-m": ("gcc-arm-none-eabi libnewlib-arm-none-eabi", "qemu-system-arm"),
    "riscv32": ("gcc-riscv64-unknown-elf picolibc-riscv64-unknown-elf", "qemu-system-misc"),
}
COMMON_FLAGS = (
    "-O2",
    "-std=c99",
    "-fno-math-errno",  # as the package's Makefile and CMake build it
    "-ffunction-sections",
    "-fdata-sections",
)


class Emulator(StrictModel):
    """[target.emulator]: where the target runs bare-metal (qemu-system-arm, qemu-system-riscv32)."""

    binary: Word = "qemu-system-arm"
    """The QEMU system emulator (on PATH)."""
    machine: Word
    """QEMU machine (`-M`)."""
    cpu: Word
    """QEMU CPU (`-cpu`)."""
    systick_hz: Annotated[int, Field(ge=1_000_000, le=1_000_000_000)]
    """The clock the harnesses' counter counts on that machine, Hz: on Arm the processor clock SysTick
    counts; on RISC-V the `instret` counter, which QEMU advances by one per nanosecond of virtual
    time under -icount (1_000_000_000). The budget harness's self-check of a 1,000-instruction
    block fails if it is wrong."""
    timer_hz: Annotated[int, Field(ge=1_000, le=1_000_000_000)] | None = None
    """RISC-V: the machine timer's (`mtime`'s) rate, Hz, which paces the firmware example's samples
    (QEMU's virt board: 10 MHz). Arm's SysTick counts the processor clock instead."""


class Region(StrictModel):
    """A memory region of the map."""

    origin: Annotated[int, Field(ge=0, le=2**32 - 1)]
    """Start address."""
    length_kib: Annotated[int, Field(ge=1, le=4 * 1024 * 1024)]
    """Size, KiB."""


class Memory(StrictModel):
    """[target.memory]: the memory map the harnesses' linker script is rendered from."""

    note: Text
    """One line on the map, for the linker script's comment."""
    flash: Region
    """Code and read-only data (the vector table at its origin)."""
    ram: Region
    """Data, bss and the stack (at its top)."""


class TargetTable(StrictModel):
    """[target]: one processor and board."""

    summary: Text
    """One line: processor, FPU, board."""
    processor: Text
    """The processor as a firmware engineer names it."""
    board: Word
    """The board (QEMU's machine) the measurements ran on; the package's linker script is named after it."""
    arch_flags: list[Flag]
    """Compiler flags that select the processor, instruction set, float ABI and FPU."""
    architecture: Literal["arm-m", "riscv32"] = "arm-m"
    """The instruction set family, which picks the start-up code, linker script, counter and
    semihosting call of the harnesses and the firmware example's timer (templates/bare_metal):
    Arm M profile (vector table, SysTick, `bkpt 0xab`) or 32-bit RISC-V (machine mode, `instret`, the
    machine timer, `ebreak` semihosting)."""
    fpu: Literal["none", "single", "double"]
    """Floating-point hardware: none (soft-float calls), single or double precision."""
    precisions: list[Literal["float", "double"]]
    """The builds measured on this target, first the one budgets gate."""
    cycle_model: Literal["cortex-m4", "cortex-m3", "cortex-m0", "none"]
    """The reference manual's timings that price an executed-instruction trace
    (modelgen.verify.cycles), or none (instructions only: never an assumed cycles-per-instruction)."""
    cycle_model_note: Annotated[str, Field(pattern=rf"^[{TEXT_CHARACTERS}]{{0,200}}$")] = ""
    """Why there is no cycle model (with cycle_model = "none")."""
    issue_width: Annotated[int, Field(ge=1, le=4)] = 1
    """Instructions the processor can issue per cycle (the Cortex-M7 dual-issues: 2): without a
    cycle model, cycles are at least instructions / issue_width, and that bound is all that is said."""
    clock_hz: Annotated[int, Field(ge=1_000_000, le=10_000_000_000)]
    """A typical part's core clock, Hz: microseconds and the share of a sample period use it
    unless the robot's budget file gives its own board's clock."""
    clock_source: Text
    """The part the clock is that of."""
    compiler: Word = "arm-none-eabi-gcc"
    """The cross-compiler (on PATH)."""
    emulator: Emulator
    memory: Memory

    @model_validator(mode="after")
    def _architecture_fits(self) -> TargetTable:
        if self.architecture == "riscv32":
            if self.emulator.timer_hz is None:
                raise ValueError("a riscv32 target needs emulator.timer_hz (the machine timer's rate)")
            if self.cycle_model != "none":
                raise ValueError('the cycle models are Cortex-M ones: a riscv32 target has cycle_model = "none"')
        return self


class TargetFile(StrictModel):
    """A firmware target file (``modelgen/description/targets/NAME.toml``)."""

    target: TargetTable


@dataclass(frozen=True)
class FirmwareTarget:
    """A processor and board generated C is built for and measured on."""

    name: str
    table: TargetTable

    @property
    def processor_flags(self) -> tuple[str, ...]:
        """The C library's flags (picolibc's specs on RISC-V, none on Arm), then the processor's."""
        return (*LIBC_FLAGS[self.table.architecture], *self.table.arch_flags)

    @property
    def flags(self) -> tuple[str, ...]:
        """Every flag the harnesses and the package's firmware build compile with."""
        return (*self.processor_flags, *COMMON_FLAGS)

    @property
    def link_flags(self) -> tuple[str, ...]:
        """What a bare-metal link adds: no start files (the rendered start-up code is linked) and
        the C library's specs (newlib-nano without system calls on Arm, picolibc on RISC-V)."""
        return LINK_FLAGS[self.table.architecture]

    @property
    def is_riscv(self) -> bool:
        return self.table.architecture == "riscv32"

    @property
    def qemu_machine(self) -> tuple[str, ...]:
        e = self.table.emulator
        # RISC-V: the ELF runs in machine mode from reset, without the default OpenSBI firmware
        return ("-M", e.machine, "-cpu", e.cpu, *(("-bios", "none") if self.is_riscv else ()))

    @property
    def qemu(self) -> str:
        return self.table.emulator.binary

    @property
    def compiler_missing(self) -> str:
        """What to say when the cross-compiler is not on PATH."""
        return f"{self.table.compiler} not found (Debian: {TOOL_PACKAGES[self.table.architecture][0]})"

    @property
    def emulator_missing(self) -> str:
        """What to say when the emulator is not on PATH."""
        return f"{self.qemu} not found (Debian: {TOOL_PACKAGES[self.table.architecture][1]})"

    def tool(self, name: str) -> str:
        """A binutils program of the cross toolchain (``nm``, ``objdump``), named as its compiler is."""
        return self.table.compiler.removesuffix("gcc") + name

    @property
    def has_cycle_model(self) -> bool:
        return self.table.cycle_model != "none"


def _folder() -> Traversable:
    return resources.files("modelgen.description") / "targets"


def _parse(name: str, text: str, label: str) -> FirmwareTarget:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DescriptionError(label, "(file)", f"not valid TOML: {exc}") from None
    try:
        return FirmwareTarget(name, TargetFile.model_validate(data).target)
    except ValidationError as exc:
        raise validation_error(label, data, exc, TargetFile) from None


@cache
def targets() -> dict[str, FirmwareTarget]:
    """Every shipped target by name, the default first."""
    found: dict[str, FirmwareTarget] = {}
    for entry in sorted(_folder().iterdir(), key=lambda e: (e.name != f"{DEFAULT_TARGET}.toml", e.name)):
        if not entry.name.endswith(".toml") or entry.name.startswith("generic_"):
            continue
        name = entry.name.removesuffix(".toml")
        found[name] = _parse(name, entry.read_text(), f"modelgen/description/targets/{entry.name}")
    return found


def is_target_file(name: str) -> bool:
    """A --target value that names a user's own target file rather than a shipped target."""
    return name.endswith(".toml")


def firmware_target(name: str) -> FirmwareTarget:
    """The shipped target called ``name``, or a user's own target file (a path ending in .toml,
    named by its stem); a clear error otherwise."""
    known = targets()
    if is_target_file(name):
        path = Path(name)
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise DescriptionError(name, "(file)", f"cannot read the target file: {exc}") from None
        stem = path.name.removesuffix(".toml")
        if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}", stem) or stem in known:
            why = "not a shipped target's name" if stem in known else "letters, digits, '.', '_' and '-' only"
            raise DescriptionError(name, "(file name)", f"the target's name is the file's stem: {why}")
        return _parse(stem, text, name)
    if name not in known:
        raise ModelgenError(
            f"--target: no target {name!r}{did_you_mean(name, list(known))} (known: {', '.join(known)}, "
            "or the path of a target file NAME.toml)"
        )
    return known[name]


def default_target() -> FirmwareTarget:
    return targets()[DEFAULT_TARGET]


register_format(
    Format(
        "target",
        "modelgen/description/targets/NAME.toml",
        TargetFile,
        "A firmware target: the processor's compiler flags and FPU, the precisions measured there, "
        "the QEMU machine it runs on, its memory map and whether a cycle model prices its traces.",
    )
)
