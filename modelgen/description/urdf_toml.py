"""A full TOML description from a URDF chain (``modelgen import-urdf``), for users who prefer one
file: the chain's joints become frames (their origin as a translation and a 3x3 fixed rotation,
their axis as a coordinate axis or a unit vector), its merged bodies become bodies, and what a
URDF does not hold gets a stated default the file's comments flag for editing: each motor a direct
drive of its joint (or a linear transmission of the joint's SimpleTransmission reduction) with the
URDF's effort and velocity limits, the encoder resolution and drive
command scale, and a generic simplified-model section (the dense constant M, squared rates per row).

Revolute and prismatic joints map (a description with prismatic joints takes the Newton-Euler route).
"""

from __future__ import annotations

import math
from pathlib import PurePath

import tomli_w

from modelgen.description.urdf import Chain, c_identifier
from modelgen.errors import ModelgenError

HEADER = "# Written by modelgen import-urdf"
DEFAULT_EFFORT = 100.0  # N m, when the URDF states none
DEFAULT_VELOCITY = 3.0  # rad/s
ENCODER_COUNTS = 4096
COMMAND_FULL_SCALE = 2047


JOINT_NAME_MAX = 31 - len("_motor")  # a joint's motor is JOINT_motor, a C identifier of at most 31


def fitted_name(name: str, limit: int = JOINT_NAME_MAX) -> str:
    """``name`` within ``limit`` characters: itself if it fits, else its head and a stable hash of the
    whole name (sha256, 6 hex digits), so that two long names stay distinct and the map is the same
    on every import."""
    import hashlib

    if len(name) <= limit:
        return name
    digest = hashlib.sha256(name.encode()).hexdigest()[:6]
    return f"{name[: limit - 7].rstrip('_')}_{digest}"


def _unique(names: list[str]) -> list[str]:
    out: list[str] = []
    for n in names:
        k, name = 2, n
        while name in out:
            name, k = f"{n}_{k}", k + 1
        out.append(name)
    return out


def _axis(a: tuple[float, float, float]) -> str | list[float]:
    for letter, unit in zip("xyz", ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))):
        if tuple(a) == unit:
            return letter
    return [float(x) for x in a]


def description_data(chain: Chain, name: str) -> tuple[dict, list[str], list[str]]:
    """A full description of ``chain`` named ``name`` (a lower-case C identifier) as data, with the
    joints whose limits were not stated and those without a range."""
    if c_identifier(name) != name or name != name.lower():
        raise ModelgenError(f"--name: must be a lower-case C identifier (got {name!r})")
    joints = _unique([fitted_name(c_identifier(j.name, "joint").lower()) for j in chain.joints])
    frames = _unique([f"{j}_link" for j in joints])
    bodies = _unique([c_identifier(b.links[0] if b.links else f, "body").lower() + "_body" for b, f in
                      zip(chain.bodies, frames)])  # fmt: skip
    # a number where gravity is the base's -z (as a hand-written description states it), else the vector
    upright = not (chain.gravity[0] or chain.gravity[1]) and chain.gravity[2] <= 0
    gravity: float | list[float] = abs(chain.gravity[2]) if upright else list(chain.gravity)
    flagged: list[str] = []
    unbounded: list[str] = []
    data: dict = {
        "robot": {
            "name": name,
            "title": f"{chain.name}, {chain.base} to {chain.tip} (from {PurePath(chain.source).name})",
            "gravity": gravity,
            "encoder_counts_per_rev": ENCODER_COUNTS,
            "command_full_scale": COMMAND_FULL_SCALE,
        },
        "joints": [],
        "motors": [],
        "transmissions": [],
        "frames": [],
        "end_point": {"frame": frames[-1], "position": [0.0, 0.0, 0.0]},
        "bodies": [],
        "simplified": {
            "mass_pattern": [[i, j] for i in range(1, chain.n + 1) for j in range(1, chain.n + 1)],
            "coriolis_monomials": [[r, j, j] for r in range(1, chain.n + 1) for j in range(1, chain.n + 1)],
        },
    }
    for k, j in enumerate(chain.joints):
        # to a micro-degree: a URDF's 6.28318530718 is 360 degrees, not 360.0000000000237; a
        # continuous joint, or limits that bound nothing (lower >= upper), get one turn
        if j.kind == "prismatic":  # in metres; a limit that bounds nothing gets +/-1 m
            if j.lower is not None and j.upper is not None and j.lower < j.upper:
                lo, hi = float(j.lower), float(j.upper)
            else:
                lo, hi = -1.0, 1.0
                unbounded.append(joints[k])
            data["joints"].append({"name": joints[k], "kind": "prismatic", "range_m": [lo, hi]})
        else:
            if j.lower is None or j.upper is None or j.lower >= j.upper:
                lo, hi = -180.0, 180.0
                unbounded.append(joints[k])
            else:
                lo, hi = round(math.degrees(j.lower), 6), round(math.degrees(j.upper), 6)
            data["joints"].append({"name": joints[k], "range_deg": [lo, hi]})
        if j.effort is None or j.velocity is None:
            flagged.append(joints[k])
        # the URDF's limits are the joint's; through a reduction N the motor turns N times as fast
        # and needs 1/N of the torque
        reduction = chain.reductions[k] if chain.reductions else None
        if reduction == 1.0:
            reduction = None
        scale = 1.0 if reduction is None else abs(reduction)
        data["motors"].append(
            {
                "name": f"{joints[k]}_motor",
                "description": (
                    f"drives URDF joint {j.name} through its SimpleTransmission (reduction {reduction:g})"
                    if reduction is not None
                    else f"direct drive of URDF joint {j.name}"
                ),
                "torque_limit": float(j.effort or DEFAULT_EFFORT) / scale,
                "velocity_limit": float(j.velocity or DEFAULT_VELOCITY) * scale,
            }
        )
        transmission: dict = {"joint": joints[k], "type": "direct", "input": {f"{joints[k]}_motor": 1}}
        if reduction is not None:
            transmission.update(type="linear", reduction=float(reduction))
        data["transmissions"].append(transmission)
        data["frames"].append(
            {
                "name": frames[k],
                "parent": "base" if k == 0 else frames[k - 1],
                "translation": [float(x) for x in j.translation],
                "fixed_rotation": [[float(x) for x in row] for row in j.rotation],
                "axis": _axis(j.axis),
                "angle": {joints[k]: 1},
            }
        )
    for k, b in enumerate(chain.bodies):
        data["bodies"].append(
            {
                "name": bodies[k],
                "frame": frames[k],
                "mass": float(b.mass),
                "cog": [float(x) for x in b.com],
                "inertia": [[float(x) for x in row] for row in b.inertia],
            }
        )
    return data, flagged, unbounded


def description_toml(chain: Chain, name: str, command: str, model_only: bool = False) -> str:
    """The TOML text of a description of ``chain``; ``model_only``: only what the model needs (no
    motors, encoder, command scale or simplified section: the joints carry the URDF's limits and
    are driven directly or through their SimpleTransmission)."""
    data, flagged, unbounded = description_data(chain, name)
    if model_only:
        return _model_only(model_only_data(data), chain, command, unbounded)
    intro = [
        "# A URDF holds no motors, encoders or controller-board model: each motor drives its joint",
        "# directly, or through the joint's SimpleTransmission reduction as a linear transmission, with",
        "# the URDF's effort and velocity limits carried to the motor"
        + (
            f" (none stated for {', '.join(flagged)}: {DEFAULT_EFFORT:g} N m and {DEFAULT_VELOCITY:g} rad/s)"
            if flagged
            else ""
        )
        + ",",  # fmt: skip
        f"# {ENCODER_COUNTS} encoder counts per revolution and a drive command full scale of {COMMAND_FULL_SCALE}",
        "# are placeholders, and [simplified] is a generic start (the dense constant M, squared rates per",
        "# row): edit them for your robot.",
    ]
    return _file_text(command, intro, chain, unbounded, data)


def model_only_data(data: dict) -> dict:
    """A full description's data cut to what a model needs (robot.py fills in the rest): the motors'
    limits go to their joints, only the geared transmissions stay."""
    for joint, motor in zip(data["joints"], data.pop("motors")):
        joint.update(torque_limit=motor["torque_limit"], velocity_limit=motor["velocity_limit"])
    data["transmissions"] = [t for t in data["transmissions"] if t["type"] != "direct"]
    if not data["transmissions"]:
        del data["transmissions"]
    for key in ("encoder_counts_per_rev", "command_full_scale"):
        del data["robot"][key]
    del data["simplified"]
    return data


def _model_only(data: dict, chain: Chain, command: str, unbounded: list[str]) -> str:
    intro = [
        "# The model only: each joint is driven directly by a motor named JOINT_motor (or through its",
        "# SimpleTransmission reduction), with the URDF's limits carried to the motor; no encoder, drive",
        "# command scale or simplified models (add them, and [[motors]], for controllers).",
    ]
    return _file_text(command, intro, chain, unbounded, data)


def _file_text(command: str, intro: list[str], chain: Chain, unbounded: list[str], data: dict) -> str:
    """The written file: the header naming the command, ``intro``, what holds for every import
    (merged bodies, the end point, joints without a range), the chain's notes, then the TOML."""
    lines = [
        HEADER + f": {command}",
        *intro,
        "# Bodies are the URDF's links with fixed children merged; the end point is the last joint's origin."
        + (f" No range in the URDF for {', '.join(unbounded)}: +/-180 degrees (+/-1 m)." if unbounded else ""),
        *(f"# note: {n}" for n in chain.notes),
        "",
    ]
    return "\n".join(lines) + tomli_w.dumps(data)
