"""Controller data files: a table of gains per controller, read once at the edge."""

from __future__ import annotations

import hashlib
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from modelgen.description.robot import Robot, data_file, data_file_present, read_data_file
from modelgen.errors import DescriptionError


@dataclass(frozen=True, eq=False)
class Gains:
    """A controller data file's tables (controller name -> its fields), with where it came from."""

    source: str
    tables: dict[str, Any]
    key: str = field(init=False)  # content hash: equal gains give equal keys (memoised runs)

    def __post_init__(self) -> None:
        blob = json.dumps(self.tables, sort_keys=True, default=repr).encode()
        object.__setattr__(self, "key", hashlib.sha256(blob).hexdigest())

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Gains) and other.key == self.key

    def __hash__(self) -> int:
        return hash(self.key)

    def __contains__(self, name: str) -> bool:
        return isinstance(self.tables.get(name), dict)

    @property
    def controllers(self) -> list[str]:
        """The names of the tables, in the file's order."""
        return [k for k, v in self.tables.items() if isinstance(v, dict)]

    def table(self, name: str) -> dict[str, Any]:
        if name not in self:
            raise DescriptionError(self.source, name, "no gains for this controller")
        return dict(self.tables[name])

    def with_table(self, name: str, table: dict[str, Any], note: str = "modified") -> Gains:
        """The same data with one controller's table replaced (tuning candidates)."""
        return Gains(f"{self.source} [{note} {name}]", {**self.tables, name: dict(table)})

    def with_tables(self, tables: dict[str, dict[str, Any]], note: str) -> Gains:
        """The same data with several tables replaced, noted once (a comparison's shared bandwidth)."""
        return Gains(f"{self.source} [{note}]", {**self.tables, **{k: dict(v) for k, v in tables.items()}})


def parse_gains(text: str, source: str) -> Gains:
    try:
        return Gains(source, tomllib.loads(text))
    except tomllib.TOMLDecodeError as exc:
        raise DescriptionError(source, "(file)", f"is not valid TOML: {exc}") from None


def load_gains(robot: Robot, path: str | Path | None = None) -> Gains:
    """The controller data file ``path``, or the one that goes with the robot's description."""
    source, where = data_file(robot, "controllers", path)
    if path is None and not data_file_present(source, where):
        raise DescriptionError(source, "(file)", f"no controller data for robot {robot.name!r}")
    return parse_gains(read_data_file(source, where), source)


def has_gains(robot: Robot) -> bool:
    """Whether the robot's description comes with a controller data file."""
    return data_file_present(*robot.source.companion("controllers"))
