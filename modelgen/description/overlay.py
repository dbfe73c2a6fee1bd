"""A description overlay: identified parameters beside a description, never written over it.

``modelgen identify`` writes one (``<stem>.identified.toml``); every command that takes a robot takes
it in the description's place. It names the description it overlays and replaces, by name, bodies'
mass, centre of gravity and inertia and motors' rotor inertia and friction; everything else (chain,
transmissions, limits, the data files beside it) is the description's. An overlaid body's inertia is
given in its frame's axes (its ``rotation`` is dropped), as identification finds it.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

from modelgen.description.formats import Format, register_format
from modelgen.description.schema import StrictModel

Name = Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]{0,62}$")]
Note = Annotated[str, Field(max_length=2000)]


class OverlayInfo(StrictModel):
    """[overlay]: what this file overlays."""

    description: Annotated[str, Field(min_length=1, max_length=500)]
    """The description: a built-in robot's name or a path (relative to this file's folder)."""
    name: Name | None = None
    """The robot's name with the overlay (its generated C's prefix); default: the description's."""
    note: Note = ""
    """Free text: where the numbers come from."""
    description_sha256: Annotated[str, Field(pattern=r"^[0-9a-f]{64}$")] | None = None
    """The description's hash when the overlay was written: a different description is an error."""


class OverlayBody(StrictModel):
    """[[bodies]]: a body of the description, by name, with new inertial data."""

    name: str
    """The description's body."""
    mass: float
    """kg."""
    cog: list[float]
    """Centre of gravity in the body's frame, m."""
    inertia: list[list[float]]
    """3x3 inertia tensor at the COG in the frame's axes, kg m^2."""


class OverlayMotor(StrictModel):
    """[[motors]]: a motor of the description, by name, with new actuator data (fields left out keep
    the description's)."""

    name: str
    """The description's motor."""
    rotor_inertia: float | None = None
    """kg m^2 (kg for a linear motor)."""
    viscous_friction: float | None = None
    """N m s/rad (N s/m)."""
    coulomb_friction: float | None = None
    """N m (N)."""
    friction_smoothing: float | None = None
    """rad/s (m/s)."""


class OverlayFile(StrictModel):
    """A description overlay (``modelgen identify`` writes one)."""

    overlay: OverlayInfo
    bodies: list[OverlayBody] = []
    motors: list[OverlayMotor] = []


OVERLAY_FORMAT = register_format(
    Format(
        "overlay",
        "ROBOT.identified.toml",
        OverlayFile,
        "A description overlay: identified masses, centres of gravity, inertias and motor friction that "
        "replace the description's by name, beside it, never over it (`modelgen identify` writes one; "
        "every command takes it where it takes a description).",
    )
)
