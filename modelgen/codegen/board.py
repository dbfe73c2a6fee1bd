"""The board files of a firmware target: start-up code and linker script, rendered from its data.

The budget and PIL harnesses link them, and every package with controllers ships them in
``firmware/`` for its example (a user's own part replaces both).
"""

from __future__ import annotations

from modelgen.description import FirmwareTarget
from modelgen.templates import environment


def _length(kib: int) -> str:
    return f"{kib // 1024}M" if kib % 1024 == 0 else f"{kib}K"


# each architecture's start-up code and linker script (the Arm M profile's keep their first names)
STARTUP_TEMPLATES = {"arm-m": "startup.c.j2", "riscv32": "startup_riscv32.c.j2"}
LINKER_TEMPLATES = {"arm-m": "link.ld.j2", "riscv32": "link_riscv32.ld.j2"}


def startup_source(target: FirmwareTarget) -> str:
    """Vector table (Arm) or trap vector (RISC-V), .data copy, .bss zeroing, the FPU enabled where
    there is one, then main."""
    t = target.table
    return (
        environment("bare_metal")
        .get_template(STARTUP_TEMPLATES[t.architecture])
        .render(board=t.board, processor=t.processor, fpu=t.fpu != "none")
    )


def linker_script(target: FirmwareTarget) -> str:
    """The target's memory map: code and read-only data in its flash region, the rest in RAM."""
    t = target.table
    m = t.memory
    return (
        environment("bare_metal")
        .get_template(LINKER_TEMPLATES[t.architecture])
        .render(
            board=t.board,
            memory_note=m.note,
            flash_origin=f"0x{m.flash.origin:08X}",
            flash_length=_length(m.flash.length_kib),
            ram_origin=f"0x{m.ram.origin:08X}",
            ram_length=_length(m.ram.length_kib),
        )
    )


def linker_script_name(target: FirmwareTarget) -> str:
    """The linker script's file name in a package's firmware folder (the board's, as before targets)."""
    return target.table.board.replace("-", "_") + ".ld"
