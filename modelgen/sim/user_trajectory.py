"""A user's own test: a CSV file of joint or motor positions against time.

The file's first row names its columns: ``t`` (s, from 0, strictly increasing), then one column per
joint (by the joint's name: rad, or m for a prismatic joint) or one per motor (by the motor's name:
rad, or m for a linear motor) - all joints or all motors. Optional ``NAME.vel`` and ``NAME.acc``
columns give velocities and accelerations.

Between the rows the demand is a spline, resampled every 0.5 ms (the built-in tests' demand
period): with velocities, a cubic Hermite spline through positions and velocities (accelerations
from the given column where there is one, else the spline's); without, a cubic spline with zero
velocity at both ends (the arm starts and ends at rest). The description of the test states which.
Joint demands are mapped to the motors through the transmissions as ``joint_sweep`` is. Every
joint position is checked against the joint's range; every problem is one line naming the file,
the row and the column.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from modelgen.description import Robot
from modelgen.errors import DescriptionError, did_you_mean
from modelgen.model.kinematics import KinematicChain
from modelgen.model.transmission import Transmissions
from modelgen.sim.trajectory import DEMAND_PERIOD, Trajectory

MAX_ROWS = 1_000_000
MAX_DURATION_S = 3600.0


def is_file_test(name: str) -> bool:
    """A test named by a CSV file rather than a built-in name."""
    return name.lower().endswith(".csv")


def resolve(robot: Robot, name: str) -> Path:
    """The CSV's path: as given (absolute or from the working folder) if it exists, else beside the
    robot's description (how a study file names it)."""
    given = Path(name)
    if given.is_absolute() or given.exists() or robot.source.path is None:
        return given
    return Path(str(robot.source.path)).parent / given


def _number(text: str, label: str, row: int, column: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise DescriptionError(label, f"row {row}, column {column}", f"not a number ({text!r})") from None
    if not math.isfinite(value):
        raise DescriptionError(label, f"row {row}, column {column}", f"must be finite (got {text})")
    return value


def csv_rows(path: Path) -> list[list[str]]:
    """A CSV file's rows without its comment lines (``#``): a header and at least two rows, at most
    MAX_ROWS, or a one-line error naming the file."""
    label = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DescriptionError(label, "(file)", "not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DescriptionError(label, "(file)", f"cannot be read as UTF-8 text ({exc})") from None
    rows = [r for r in csv.reader(io.StringIO(text)) if r and not r[0].lstrip().startswith("#")]
    if len(rows) < 3:
        raise DescriptionError(label, "(file)", "needs a header row and at least two rows of values")
    if len(rows) > MAX_ROWS:
        raise DescriptionError(label, "(file)", f"more than {MAX_ROWS} rows")
    return rows


def read_csv_trajectory(robot: Robot, path: Path, name: str | None = None) -> Trajectory:
    """The test in the CSV file ``path`` (the module's doc), named ``name`` (default: the path as
    given), or a one-line error naming the file, row and column."""
    label = str(path)
    rows = csv_rows(path)
    header = [h.strip() for h in rows[0]]
    if header[0] != "t":
        raise DescriptionError(label, "row 1, column 1", f"must be t (time in s), got {header[0]!r}")
    joints, motors = robot.joint_names, robot.motor_names
    names = [h for h in header[1:] if "." not in h]
    space = "joint" if any(h in joints for h in names) or not any(h in motors for h in names) else "motor"
    known = joints if space == "joint" else motors
    allowed = set(known) | {f"{k}.{s}" for k in known for s in ("vel", "acc")}
    for i, h in enumerate(header[1:], start=2):
        if h not in allowed:
            hint = did_you_mean(h, sorted(set(joints) | set(motors)))
            raise DescriptionError(
                label,
                f"row 1, column {i}",
                f"{h!r} is not a joint or motor of {robot.name} (joints: {', '.join(joints)}; motors: "
                f"{', '.join(motors)}; velocities NAME.vel, accelerations NAME.acc){hint}",
            )
    if len(set(header)) != len(header):
        raise DescriptionError(label, "row 1", "a column is named twice")
    missing = [k for k in known if k not in header]
    if missing:
        raise DescriptionError(label, "row 1", f"no column for {', '.join(missing)}: give every {space}'s position")
    values = np.zeros((len(rows) - 1, len(header)))
    for r, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise DescriptionError(label, f"row {r}", f"has {len(row)} values; the header has {len(header)} columns")
        values[r - 2] = [_number(v, label, r, header[c]) for c, v in enumerate(row)]
    t = values[:, 0]
    if t[0] != 0.0:
        raise DescriptionError(label, "row 2, column t", f"the first time must be 0 s (got {t[0]:g})")
    bad = np.nonzero(np.diff(t) <= 0.0)[0]
    if bad.size:
        r = int(bad[0]) + 3
        raise DescriptionError(label, f"row {r}, column t", f"time must increase ({t[r - 2]:g} s after {t[r - 3]:g} s)")
    if t[-1] > MAX_DURATION_S:
        raise DescriptionError(label, f"row {len(rows)}, column t", f"longer than {MAX_DURATION_S:g} s")
    col = {h: values[:, i] for i, h in enumerate(header)}
    pos = np.stack([col[k] for k in known], axis=1)
    trans = Transmissions(robot)
    ranges = robot.joint_ranges
    theta = pos if space == "joint" else trans.joint_angles(pos)
    for j, joint in enumerate(robot.joint_names):
        outside = np.nonzero((theta[:, j] < ranges[j, 0] - 1e-12) | (theta[:, j] > ranges[j, 1] + 1e-12))[0]
        if outside.size:
            r = int(outside[0]) + 2
            unit = "m" if robot.prismatic[j] else "rad"
            where = f"row {r}, column {joint if space == 'joint' else known[j]}"
            raise DescriptionError(
                label, where, f"joint {joint} at {theta[r - 2, j]:.6g} {unit} is outside its range "
                f"[{ranges[j, 0]:.6g}, {ranges[j, 1]:.6g}] {unit}"
            )  # fmt: skip
    ts = np.round(np.arange(0.0, t[-1] + 0.5 * DEMAND_PERIOD, DEMAND_PERIOD), 12)
    ts = ts[ts <= t[-1] + 1e-12]
    velocities = [f"{k}.vel" in col for k in known]
    if any(velocities) and not all(velocities):
        raise DescriptionError(label, "row 1", "give a velocity column for every position or for none")
    # imported here: scipy.interpolate takes 0.4 s to import, and every command that names a test
    # imports this module (to tell a file from a built-in test) without reading a CSV
    from scipy.interpolate import CubicHermiteSpline, CubicSpline

    if all(velocities):
        vel = np.stack([col[f"{k}.vel"] for k in known], axis=1)
        spline = CubicHermiteSpline(t, pos, vel, axis=0)
        how = "cubic Hermite spline through the given positions and velocities"
    else:
        spline = CubicSpline(t, pos, axis=0, bc_type="clamped")
        how = "cubic spline through the positions, at rest at both ends"
    p, v, a = spline(ts), spline(ts, 1), spline(ts, 2)
    given_acc = [f"{k}.acc" in col for k in known]
    if any(given_acc):
        for j, k in enumerate(known):
            if given_acc[j]:
                a[:, j] = np.interp(ts, t, col[f"{k}.acc"])
        how += "; the given accelerations interpolated linearly"
    if space == "joint":
        q = trans.motor_angles(p)
        J = trans.jacobian(q)
        qd = np.linalg.solve(J, v[..., None])[..., 0]
        qdd = np.linalg.solve(J, (a - trans.jacobian_dot_qd(q, qd))[..., None])[..., 0]
    else:
        q, qd, qdd = p, v, a
    point = KinematicChain(robot).end_points_from_motors(q)
    return Trajectory(
        name or str(path),
        robot.name,
        ts,
        q,
        qd,
        qdd,
        point,
        None,
        0.0,
        f"{path.name}: {len(t)} rows of {space} positions over {t[-1]:g} s; {how}, sampled every "
        f"{DEMAND_PERIOD * 1000:g} ms"
        + (", mapped to the motors through the transmissions" if space == "joint" else ""),
    )


__all__ = ["is_file_test", "read_csv_trajectory", "resolve"]
