"""Errors that the CLI turns into one clear line and a non-zero exit (never a traceback)."""

from __future__ import annotations

import difflib
import re
from collections.abc import Iterable


def did_you_mean(name: str, known: Iterable[str], list_known: bool = True) -> str:
    """The hint after an unknown name: the closest known one, else (``list_known``) every known one."""
    known = list(known)
    close = difflib.get_close_matches(name, known, n=1)
    if close:
        return f" (did you mean {close[0]!r}?)"
    return f" (known: {', '.join(known)})" if list_known else ""


def one_line(text: str) -> str:
    """White space (newlines of an array's repr, say) folded so that a message stays one line."""
    return re.sub(r"\s+", " ", str(text)).strip()


class ModelgenError(Exception):
    """Base class for every error a user can cause with their input; its message is one line."""

    def __init__(self, message: str = "") -> None:
        super().__init__(one_line(message))


class DescriptionError(ModelgenError):
    """A robot description file is unreadable or invalid.

    The message always names the file, the field (a dotted path such as
    ``bodies[2].inertia``) and the problem.
    """

    def __init__(self, file: str, field: str, problem: str):
        self.file = file
        self.field = field
        self.problem = problem
        super().__init__(f"{file}: {field}: {problem}")

    def __reduce__(self) -> tuple[type, tuple[str, str, str]]:
        # picklable, so that one raised in a worker process (the build's runs, a Dask batch)
        # reaches the user as itself, not as a broken process pool
        return (type(self), (self.file, self.field, self.problem))


class OutOfRangeError(ModelgenError):
    """A joint, motor or Cartesian value lies outside what the robot can reach."""
