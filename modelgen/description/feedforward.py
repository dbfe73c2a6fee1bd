"""Which model a controller's feedforward uses: one name for every stage and record.

The stored spelling is the enum's value, so JSON records read as before: ``"-"`` for a law that
has no feedforward model (PID), ``"simplified"`` or ``"full"`` otherwise.
"""

from __future__ import annotations

from enum import StrEnum


class Feedforward(StrEnum):
    NONE = "-"  # a law without a feedforward model
    SIMPLIFIED = "simplified"  # the description's controller model (a simplified family member)
    FULL = "full"  # the full model

    @classmethod
    def parse(cls, value: str | None) -> Feedforward:
        """A stored or written value: None and "-" are NONE."""
        return cls.NONE if value is None else cls(value)

    @property
    def build_model(self) -> str:
        """The model a law's step is built with (a law without feedforward ignores it)."""
        return "full" if self is Feedforward.FULL else "simplified"

    def label(self, controller: str) -> str:
        """How tables name a run: ``controller`` or ``controller (model)``."""
        return controller if self is Feedforward.NONE else f"{controller} ({self.value})"

    def __str__(self) -> str:
        return self.value

    def __hash__(self) -> int:  # equal to its stored spelling, so hashed as it (Enum hashes the name)
        return hash(self.value)


__all__ = ["Feedforward"]
