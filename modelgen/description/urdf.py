"""A serial chain read from a URDF: the joints from a named base link to a named tip link, and the
body each joint moves, as plain typed data for the recursive Newton-Euler route (model/rnea.py).

The XML is read by ``urdf_parser_py`` (the ROS URDF parser); this module turns its tree into a
chain and checks what the dynamics needs, with the same one-line errors as a TOML description
(file, field, problem). What it does with what a URDF allows:

- fixed joints are merged: a link fixed to a moving one adds its inertial to that body (the
  inertia carried to the body's frame with the parallel-axis theorem);
- links below the chain that are not on it (a gripper's fingers, a tool) are merged into the chain
  body they hang from at the zero position of their own joints, and the merge is reported: the
  chain's dynamics is then that of the whole tree with the off-chain joints locked at zero;
- links above the base and branches fixed to the world carry no dynamics and are dropped;
- ``revolute`` and ``continuous`` joints rotate about their axis, ``prismatic`` ones slide along it
  (any unit axis, negative components included); ``floating`` and ``planar`` joints, and a mimic
  joint on the chain, are refused;
- an rpy angle within ``snap_rad`` of a quarter turn is snapped to it exactly (so that a URDF's
  ``1.570796325`` gives exact zeros and ones, and smaller code), and each snap is reported.
"""

from __future__ import annotations

import hashlib
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from modelgen.errors import DescriptionError

MOVING = {"revolute": "revolute", "continuous": "revolute", "prismatic": "prismatic"}
# an rpy angle within this of a nonzero multiple of a quarter turn is taken as that multiple: a URDF
# prints pi/2 to 11-17 digits (UR5's 1.57079632679 is 4.9e-12 off), so 1e-9 catches the printing and
# never a deliberate angle; an angle near zero is left as written (so101's -5.24e-8 rad pitch is one)
SNAP_RAD = 1e-9


@dataclass(frozen=True)
class ChainJoint:
    """Joint i: its frame is the previous joint's frame (or the base's) times ``rotation`` and
    ``translation``, then the motion about or along ``axis`` (in its own frame)."""

    name: str
    kind: str  # "revolute" or "prismatic"
    rotation: tuple[tuple[float, float, float], ...]
    translation: tuple[float, float, float]
    axis: tuple[float, float, float]
    lower: float | None
    upper: float | None
    effort: float | None
    velocity: float | None


@dataclass(frozen=True)
class ChainBody:
    """What joint i moves, in joint i's frame: mass, centre of mass, inertia about the centre of mass."""

    mass: float
    com: tuple[float, float, float]
    inertia: tuple[tuple[float, float, float], ...]
    links: tuple[str, ...]  # the URDF links merged into it


@dataclass(frozen=True)
class Chain:
    name: str
    source: str
    base: str
    tip: str
    joints: tuple[ChainJoint, ...]
    bodies: tuple[ChainBody, ...]
    hash: str = ""  # sha256 of the URDF's bytes and the chain's options
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)  # in the base frame, m/s^2
    # per joint, a SimpleTransmission's mechanicalReduction (actuator turns per joint turn), or
    # None where the URDF states none; empty for a chain that is not from a URDF
    reductions: tuple[float | None, ...] = ()
    notes: tuple[str, ...] = field(default=(), compare=False)  # snaps, merges, dropped links
    largest_snap: float = field(default=0.0, compare=False)  # rad: the largest rpy angle the snap moved

    @property
    def n(self) -> int:
        return len(self.joints)

    @property
    def joint_names(self) -> list[str]:
        return [j.name for j in self.joints]


# ---------------------------------------------------------------------------- geometry


def vector3(v: Any) -> tuple[float, float, float]:
    x, y, z = (float(a) for a in v)
    return (x, y, z)


def matrix3(m: Any) -> tuple[tuple[float, float, float], ...]:
    return tuple(vector3(row) for row in m)


def _snap(angle: float, tol: float) -> tuple[float, bool]:
    k = round(angle / (math.pi / 2))
    if tol > 0 and k != 0 and abs(angle - k * math.pi / 2) <= tol and angle != k * math.pi / 2:
        return k * math.pi / 2, True
    return angle, False


def _cos_sin(angle: float) -> tuple[float, float]:
    """Exact at quarter turns (a snapped angle gives exact 0 and +-1)."""
    k = angle / (math.pi / 2)
    if k == round(k):
        return ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))[int(round(k)) % 4]
    return math.cos(angle), math.sin(angle)


def rpy_matrix(rpy: tuple[float, float, float]) -> np.ndarray:
    """URDF's fixed-axis roll, pitch, yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    (cr, sr), (cp, sp), (cy, sy) = (_cos_sin(a) for a in rpy)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]], dtype=float)
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]], dtype=float)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]], dtype=float)
    return rz @ ry @ rx


@dataclass
class Inertial:
    mass: float
    com: np.ndarray
    inertia: np.ndarray  # about the com, in the frame com is expressed in

    def moved(self, R: np.ndarray, p: np.ndarray) -> Inertial:
        """The same inertial expressed in a frame where this one's frame is at (R, p)."""
        return Inertial(self.mass, R @ self.com + p, R @ self.inertia @ R.T)

    def __add__(self, other: Inertial) -> Inertial:
        m = self.mass + other.mass
        if m == 0:
            return Inertial(0.0, np.zeros(3), np.zeros((3, 3)))
        c = (self.mass * self.com + other.mass * other.com) / m

        def about(part: Inertial) -> np.ndarray:
            d = part.com - c
            return part.inertia + part.mass * (float(d @ d) * np.eye(3) - np.outer(d, d))

        return Inertial(m, c, about(self) + about(other))


# ---------------------------------------------------------------------------- reading


class _Reader:
    def __init__(self, source: str, snap_rad: float):
        self.source, self.snap_rad = source, snap_rad
        self.notes: list[str] = []
        self.largest_snap = 0.0  # rad: the largest angle a snap moved

    def error(self, where: str, problem: str) -> DescriptionError:
        return DescriptionError(self.source, where, problem)

    def number(self, where: str, value: Any) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise self.error(where, f"must be a finite number (got {value!r})")
        return float(value)

    def vector(self, where: str, value: Any, default: tuple[float, float, float]) -> np.ndarray:
        if value is None:
            return np.array(default, dtype=float)
        if not (isinstance(value, (list, tuple)) and len(value) == 3):
            raise self.error(where, "must be three numbers")
        return np.array([self.number(f"{where}[{i}]", v) for i, v in enumerate(value)])

    def pose(self, where: str, origin: Any) -> tuple[np.ndarray, np.ndarray]:
        if origin is None:
            return np.eye(3), np.zeros(3)
        xyz = self.vector(f"{where}.xyz", origin.xyz, (0.0, 0.0, 0.0))
        rpy = self.vector(f"{where}.rpy", origin.rpy, (0.0, 0.0, 0.0))
        snapped = []
        for k, a in enumerate(rpy):
            rpy[k], did = _snap(float(a), self.snap_rad)
            if did:
                moved = abs(float(rpy[k]) - float(a))
                self.largest_snap = max(self.largest_snap, moved)
                snapped.append(f"{('roll', 'pitch', 'yaw')[k]} {float(a)!r} -> {float(rpy[k])!r} ({moved:.2g} rad)")
        if snapped:
            self.notes.append(f"{where}.rpy: snapped to a quarter turn: {', '.join(snapped)}")
        return rpy_matrix((rpy[0], rpy[1], rpy[2])), xyz

    def inertial(self, link: Any) -> Inertial | None:
        where = f"link[{link.name}].inertial"
        i = link.inertial
        if i is None:
            return None
        if i.mass is None:
            raise self.error(f"{where}.mass", "is missing")
        m = self.number(f"{where}.mass", i.mass)
        if m < 0:
            raise self.error(f"{where}.mass", f"must be > 0 kg (got {m!r})")
        if i.inertia is None:
            raise self.error(f"{where}.inertia", "is missing")
        t = i.inertia
        vals = {
            k: self.number(f"{where}.inertia.{k}", getattr(t, k)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
        }
        inertia = np.array(
            [
                [vals["ixx"], vals["ixy"], vals["ixz"]],
                [vals["ixy"], vals["iyy"], vals["iyz"]],
                [vals["ixz"], vals["iyz"], vals["izz"]],
            ]
        )
        ev = np.linalg.eigvalsh(inertia)
        scale = max(float(np.max(np.abs(ev))), 1e-300)
        if ev[0] < -1e-9 * scale or any(ev[k] > ev[(k + 1) % 3] + ev[(k + 2) % 3] + 1e-9 * scale for k in range(3)):
            raise self.error(
                f"{where}.inertia",
                f"is not a physical inertia (principal moments {', '.join(f'{x:.4g}' for x in ev)} must be >= 0 "
                "and each at most the sum of the other two)",
            )
        if m == 0:
            # a massless frame link (a URDF's ee_link or tool0): nothing to carry, unless it claims inertia
            if np.any(inertia != 0):
                raise self.error(f"{where}.mass", "must be > 0 kg: the link has inertia but no mass")
            return None
        R, p = self.pose(f"{where}.origin", i.origin)
        return Inertial(m, p, R @ inertia @ R.T)


def _parse(text: str, source: str) -> Any:
    import urdf_parser_py.xml_reflection.core as core
    from urdf_parser_py.urdf import URDF

    if re.search(r"<!\s*(DOCTYPE|ENTITY)", text, flags=re.IGNORECASE):
        # entities (external, parameter, or nested to blow up) are never resolved: refused outright
        raise DescriptionError(source, "(file)", "declares a DOCTYPE or an ENTITY, which modelgen does not read")
    messages: list[str] = []
    previous = core.on_error
    core.on_error = messages.append  # the parser prints what it ignores (e.g. unknown attributes)
    try:
        return URDF.from_xml_string(text)
    except core.ParseError as exc:
        where = str(getattr(exc, "path", "") or "(file)").strip()
        problem = str(getattr(exc, "e", exc)).strip().splitlines()[-1]
        raise DescriptionError(source, where or "(file)", problem) from None
    except Exception as exc:  # the parser raises bare exceptions for malformed XML
        raise DescriptionError(source, "(file)", f"is not a readable URDF: {str(exc).splitlines()[0]}") from None
    finally:
        core.on_error = previous


STANDARD_GRAVITY = (0.0, 0.0, -9.81)  # m/s^2 in the URDF root's frame: a URDF states none


def load_chain(
    path: str | Path,
    base: str | None = None,
    tip: str | None = None,
    snap_rad: float = SNAP_RAD,
    gravity: tuple[float, float, float] = STANDARD_GRAVITY,
) -> Chain:
    """The chain of the URDF at ``path`` from link ``base`` (default: the root) to link ``tip``
    (default: the only leaf below the base reached through moving joints), under ``gravity`` (m/s^2
    in the URDF root's frame)."""
    path = Path(path)
    source = str(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise DescriptionError(source, "(file)", f"cannot be read: {getattr(exc, 'strerror', None) or exc}") from None
    return parse_chain(text, source, base, tip, snap_rad, gravity)


def parse_chain(
    text: str,
    source: str,
    base: str | None = None,
    tip: str | None = None,
    snap_rad: float = SNAP_RAD,
    gravity: tuple[float, float, float] = STANDARD_GRAVITY,
) -> Chain:
    gx, gy, gz = (float(v) for v in gravity)
    if not (all(math.isfinite(v) for v in (gx, gy, gz)) and math.hypot(gx, gy, gz) <= 100.0):
        raise DescriptionError(
            source, "--gravity", f"must be 3 finite numbers of at most 100 m/s^2 in all (got {gravity})"
        )
    urdf = _parse(text, source)
    r = _Reader(source, snap_rad)
    for kind, items in (("link", urdf.links), ("joint", urdf.joints)):
        seen: set[str] = set()
        for item in items:
            if item.name in seen:
                raise r.error(
                    f"{kind}[{item.name}]", f"is defined twice (a {kind} name must be unique, as urdfdom requires)"
                )
            seen.add(item.name)
    links = {link.name: link for link in urdf.links}
    if not links:
        raise r.error("(file)", "has no links")
    children: dict[str, list[Any]] = {}
    parent_joint: dict[str, Any] = {}
    for j in urdf.joints:
        for end in (j.parent, j.child):
            if end not in links:
                raise r.error(f"joint[{j.name}]", f"names link {end!r}, which the file does not define")
        if j.child in parent_joint:
            raise r.error(f"joint[{j.name}].child", f"link {j.child!r} already has a parent joint")
        if j.type not in MOVING and j.type != "fixed":
            raise r.error(
                f"joint[{j.name}].type",
                f"{j.type!r} is not a joint of a serial arm (revolute, continuous, prismatic, fixed)",
            )
        parent_joint[j.child] = j
        children.setdefault(j.parent, []).append(j)
    roots = [name for name in links if name not in parent_joint]
    if len(roots) != 1:
        raise r.error("(file)", f"must be one tree with one root link (roots: {', '.join(roots) or 'none, a loop'})")
    base = base or roots[0]
    if base not in links:
        raise r.error("--base", f"names no link of the file (links: {', '.join(links)})")

    def moving_leaves(link: str) -> list[str]:
        out = []
        for j in children.get(link, []):
            below = moving_leaves(j.child)
            if j.type in MOVING or below:
                out += below or [j.child]
        return out

    if tip is None:
        leaves = moving_leaves(base)
        if len(leaves) != 1:
            raise r.error(
                "--tip", f"must be given: links below {base!r} end in {', '.join(leaves) or 'no moving joint'}"
            )
        tip = leaves[0]
    if tip not in links:
        raise r.error("--tip", f"names no link of the file (links: {', '.join(links)})")
    path_joints: list[Any] = []
    link = tip
    while link != base:
        if link not in parent_joint:
            raise r.error("--tip", f"link {tip!r} is not below link {base!r}: the chain is broken")
        path_joints.append(parent_joint[link])
        link = parent_joint[link].parent
    path_joints.reverse()
    on_chain = {base} | {j.child for j in path_joints}
    moving = [j for j in path_joints if j.type in MOVING]
    from modelgen.description.robot import MAX_JOINTS

    if len(moving) > MAX_JOINTS:
        raise r.error("--tip", f"{len(moving)} moving joints from {base!r} to {tip!r}: at most {MAX_JOINTS}")
    if not moving:
        raise r.error("--tip", f"no moving joint between {base!r} and {tip!r}")
    for j in moving:
        if j.mimic is not None:
            raise r.error(
                f"joint[{j.name}].mimic", "a mimic joint on the chain is not supported (lock it or make it a joint)"
            )

    def subtree(
        link: str, R: np.ndarray, p: np.ndarray, out: list[tuple[str, Inertial | None]], read: bool = True
    ) -> None:
        """Every link hanging from ``link`` off the chain, at the zero position of its joints (their
        inertials read only where they move: links fixed to the base are dropped unread)."""
        inertial = r.inertial(links[link]) if read else None
        out.append((link, None if inertial is None else inertial.moved(R, p)))
        for j in children.get(link, []):
            if j.child in on_chain:
                continue
            Rj, pj = r.pose(f"joint[{j.name}].origin", j.origin)
            if j.type in MOVING:
                r.notes.append(
                    f"joint[{j.name}]: off the chain; locked at zero and its links merged into the chain"
                    if read
                    else f"joint[{j.name}]: off the chain, below a link fixed to the base; dropped with it"
                )
            subtree(j.child, R @ Rj, R @ pj + p, out, read)

    joints: list[ChainJoint] = []
    bodies: list[ChainBody] = []
    # gravity is the URDF root's -z: a base link below the root is turned by the joints above it (at
    # their zero), so the chain is expressed in a frame at the base link's origin with the root's axes
    R_world = np.eye(3)
    link = base
    while link in parent_joint:
        above = parent_joint[link]
        R_above, _ = r.pose(f"joint[{above.name}].origin", above.origin)
        R_world = R_above @ R_world
        link = above.parent
    if not np.allclose(R_world, np.eye(3), atol=1e-15, rtol=0.0):
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, float(R_world[2, 2])))))
        r.notes.append(
            f"--base {base}: not aligned with the URDF's root {link} (its z axis is {tilt:.1f} deg from the root's); "
            f"the chain is expressed in a frame at {base}'s origin with the root's axes, so that gravity is the "
            "root's -z"
        )
    R_acc, p_acc = R_world, np.zeros(3)  # pose of the current link in the last moving frame (the base's first)
    subtree_of_chain_link = {}
    for j in path_joints:
        # links fixed to the previous frame along the way, with their off-chain subtrees
        subtree_of_chain_link[j.parent] = (R_acc, p_acc)
        Rj, pj = r.pose(f"joint[{j.name}].origin", j.origin)
        if j.type == "fixed":
            R_acc, p_acc = R_acc @ Rj, R_acc @ pj + p_acc
            continue
        axis = r.vector(f"joint[{j.name}].axis", j.axis, (1.0, 0.0, 0.0))
        norm = float(np.linalg.norm(axis))
        if norm < 1e-9:
            raise r.error(f"joint[{j.name}].axis", "must not be zero")
        if abs(norm - 1.0) > 1e-9:
            r.notes.append(f"joint[{j.name}].axis: normalised (its length was {norm:.6g})")
        lim = j.limit
        if (
            lim is not None
            and j.type != "continuous"
            and lim.lower is not None
            and lim.upper is not None
            and float(lim.lower) > float(lim.upper)
        ):
            raise r.error(f"joint[{j.name}].limit", f"lower {lim.lower} is above upper {lim.upper}")
        joints.append(
            ChainJoint(
                j.name,
                MOVING[j.type],
                matrix3(R_acc @ Rj),
                vector3(R_acc @ pj + p_acc),
                vector3(axis / norm),
                None if lim is None or j.type == "continuous" or lim.lower is None else float(lim.lower),
                None if lim is None or j.type == "continuous" or lim.upper is None else float(lim.upper),
                None if lim is None or lim.effort is None else float(lim.effort),
                None if lim is None or lim.velocity is None else float(lim.velocity),
            )
        )
        R_acc, p_acc = np.eye(3), np.zeros(3)
    subtree_of_chain_link[path_joints[-1].child] = (R_acc, p_acc)
    # bodies: each moving joint's frame carries the chain links up to the next moving joint
    dropped: list[str] = []  # links before the first moving joint: fixed to the base
    groups: list[list[tuple[str, Inertial | None]]] = []
    for link_name in [base] + [j.child for j in path_joints]:
        jt = parent_joint.get(link_name)
        if link_name != base and jt is not None and jt.type in MOVING:
            groups.append([])
        R, p = subtree_of_chain_link.get(link_name, (np.eye(3), np.zeros(3)))
        found: list[tuple[str, Inertial | None]] = []
        subtree(link_name, R, p, found, read=bool(groups))
        if groups:
            groups[-1] += found
        else:
            dropped += [name for name, _ in found]
    for j, group in zip(joints, groups):
        inertials = [part for _, part in group if part is not None]
        if not inertials:
            raise r.error(
                f"link[{group[0][0]}].inertial",
                f"is missing: it moves with joint {j.name!r} and nothing it carries has a mass",
            )
        total = inertials[0]
        for part in inertials[1:]:
            total = total + part
        bodies.append(
            ChainBody(
                total.mass,
                vector3(total.com),
                matrix3(total.inertia),
                tuple(name for name, _ in group),
            )
        )
    if dropped:
        r.notes.append(f"fixed to the base (no dynamics): {', '.join(dropped)}")
    if r.largest_snap:
        r.notes.append(
            f"snapping moved rpy angles by at most {r.largest_snap:.2g} rad (tolerance {snap_rad:g}; --no-snap "
            "keeps every angle as written)"
        )
    reductions = _reductions(urdf, [j.name for j in moving], r)
    if (gx, gy, gz) != STANDARD_GRAVITY:
        r.notes.append(f"gravity ({gx:g}, {gy:g}, {gz:g}) m/s^2 in the root's frame, as given (not 9.81 along its -z)")
    # the standard gravity keeps the hash chains had before gravity could be given
    given = "" if (gx, gy, gz) == STANDARD_GRAVITY else f"\0gravity={(gx, gy, gz)!r}"
    digest = hashlib.sha256(f"{text}\0base={base}\0tip={tip}\0snap={snap_rad!r}{given}".encode()).hexdigest()
    return Chain(
        urdf.name or "robot",
        source,
        base,
        tip,
        tuple(joints),
        tuple(bodies),
        hash=digest,
        gravity=(gx, gy, gz),
        reductions=reductions,
        notes=tuple(r.notes),
        largest_snap=r.largest_snap,
    )


def _reductions(urdf: Any, chain_joints: list[str], r: _Reader) -> tuple[float | None, ...]:
    """Each chain joint's SimpleTransmission reduction; other transmission types on the chain (a
    differential couples two joints) are reported and not imported."""
    found: dict[str, float] = {}
    for t in getattr(urdf, "transmissions", None) or []:
        names = [j.name for j in (getattr(t, "joints", None) or [])]
        on_chain = [n for n in names if n in chain_joints]
        if not on_chain:
            continue
        kind = str(getattr(t, "type", "") or "")
        actuators = getattr(t, "actuators", None) or []
        where = f"transmission[{t.name}]"
        if not kind.endswith("SimpleTransmission") or len(names) != 1 or len(actuators) != 1:
            r.notes.append(
                f"{where} ({kind or 'no type'}) of {', '.join(on_chain)}: not imported "
                "(only a SimpleTransmission maps to a description's linear transmission)"
            )
            continue
        value = getattr(actuators[0], "mechanicalReduction", None)
        if value is None:
            continue
        reduction = r.number(f"{where}.actuator[{actuators[0].name}].mechanicalReduction", value)
        if reduction == 0.0:
            raise r.error(f"{where}.actuator[{actuators[0].name}].mechanicalReduction", "must not be zero")
        if on_chain[0] in found:
            raise r.error(f"{where}.joint", f"joint {on_chain[0]!r} already has a transmission")
        found[on_chain[0]] = reduction
    return tuple(found.get(n) for n in chain_joints)


def c_identifier(text: str, fallback: str = "robot") -> str:
    """A C identifier made from a URDF name (which need not be one): other characters become _."""
    out = re.sub(r"[^A-Za-z0-9_]", "_", text).strip("_") or fallback
    return out if out[0].isalpha() else f"{fallback}_{out}"


__all__ = ["c_identifier", "Chain", "ChainBody", "ChainJoint", "load_chain", "parse_chain", "rpy_matrix"]
