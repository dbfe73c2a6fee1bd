"""Which code computes a closed-loop run: one name for ``modelgen simulate``, the batches and every
record. Every engine runs the one sample loop (sim/simulation.py, and its C rendering
templates/c/sample_loop.c.j2) on the same plant; they differ in the controller step and in where
the loop runs."""

from __future__ import annotations

from enum import StrEnum


class Engine(StrEnum):
    PYTHON = "python"  # the Python loop, the controller step as its CasADi function
    C = "c"  # the whole loop in C, the generated double step
    HOST_F32 = "host-f32"  # the Python loop, the generated float32 step compiled for the host
    PIL = "pil"  # the Python loop, the generated float32 step on a Cortex-M4F under QEMU

    @classmethod
    def parse(cls, value: str) -> Engine:
        """A written or stored name; ``casadi`` is what the batches called PYTHON before one enum."""
        return cls.PYTHON if value == "casadi" else cls(value)

    def __hash__(self) -> int:  # hashed as its stored spelling, to which it is equal
        return hash(self.value)


BATCH_ENGINES = (Engine.PYTHON, Engine.C)  # what a worker can run without a target
GENERATED_F32 = (Engine.HOST_F32, Engine.PIL)

__all__ = ["BATCH_ENGINES", "GENERATED_F32", "Engine"]
