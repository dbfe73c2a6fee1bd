"""URDF chains through the recursive Newton-Euler route, checked against Pinocchio (an independent
implementation, reading the same URDF itself): the generated C at 1,000 random states on real arms
of example-robot-data, random chains written as URDF, and the one-line errors of bad files."""

from __future__ import annotations

import importlib.metadata
import json
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from cli_support import run_modelgen
from codegen_support import REFERENCE_BUILD

from modelgen.codegen import PRECISIONS
from modelgen.codegen.package import PackageConfig, chain_subject, render_model_package
from modelgen.description.urdf import load_chain, parse_chain
from modelgen.errors import DescriptionError
from modelgen.model.rnea import chain_functions
from modelgen.verify.c_library import CLibrary, compile_shared

pin = pytest.importorskip("pinocchio")


def robots_folder() -> Path:
    dist = importlib.metadata.distribution("example-robot-data")
    return Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))


REAL = {
    "ur5": ("ur_description/urdf/ur5_robot.urdf", None, "tool0", 6),
    "panda": ("panda_description/urdf/panda.urdf", None, "panda_hand", 7),
    "z1": ("z1_description/urdf/z1.urdf", None, None, 7),  # six arm joints and the gripper
    "double_pendulum": ("double_pendulum_description/urdf/double_pendulum.urdf", None, None, 2),
}


def pinocchio_chain(urdf: Path | str, chain, from_text: bool = False):
    """Pinocchio's model of the same URDF, with the joints off the chain locked at zero."""
    model = pin.buildModelFromXML(urdf) if from_text else pin.buildModelFromUrdf(str(urdf))
    lock = [i for i in range(1, model.njoints) if model.names[i] not in chain.joint_names]
    if lock:
        model = pin.buildReducedModel(model, lock, pin.neutral(model))
    assert [model.names[i] for i in range(1, model.njoints)] == chain.joint_names
    return model


def generated_library(chain, folder: Path) -> CLibrary:
    files = render_model_package(
        chain_subject(chain, "modelgen urdf (test)"), chain_functions(chain), PackageConfig(PRECISIONS["double"])
    )
    pkg = folder / "pkg"
    pkg.mkdir(parents=True)
    for name, data in files.items():
        (pkg / name).write_bytes(data)
    return CLibrary(compile_shared(pkg, folder / "build", extra=REFERENCE_BUILD), pkg / "manifest.json")


def to_pinocchio(model, q: np.ndarray) -> np.ndarray:
    """Pinocchio's configuration of joint positions q: a continuous joint is (cos, sin) there."""
    out = []
    for i in range(1, model.njoints):
        x = q[model.joints[i].idx_v]
        out += [np.cos(x), np.sin(x)] if model.joints[i].nq == 2 else [x]
    return np.array(out)


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def compare(chain, model, lib: CLibrary, states: int, seed: int, per_state: bool = True) -> dict[str, float]:
    """Largest relative error of each generated function against Pinocchio over random states (per
    state, or with ``per_state=False`` the largest difference over the largest value of all states);
    C qd is compared with Pinocchio's nonlinear effects without gravity, and Mdot - 2C is checked
    skew with Mdot from central differences of Pinocchio's mass matrix along qd (relative to the
    size of Mdot, at least max|M| max|qd|, as a constant M has Mdot = 0)."""
    n, p = chain.n, lib.manifest["robot"]
    data = model.createData()
    still = model.copy()
    still.gravity.linear[:] = 0.0
    still_data = still.createData()
    rng = np.random.default_rng(seed)
    worst = dict.fromkeys(("inverse_dynamics", "mass_matrix", "coriolis_qd", "gravity", "skew"), 0.0)
    diffs: dict[str, float] = {}
    sizes: dict[str, float] = {}

    def record(name: str, got: np.ndarray, expected: np.ndarray) -> None:
        worst[name] = max(worst[name], rel(got, expected))
        diffs[name] = max(diffs.get(name, 0.0), float(np.max(np.abs(got - expected))))
        sizes[name] = max(sizes.get(name, 0.0), float(np.max(np.abs(expected))))

    lo = np.array([j.lower if j.lower is not None else -3.0 for j in chain.joints])
    hi = np.array([j.upper if j.upper is not None else 3.0 for j in chain.joints])
    for _ in range(states):
        q = rng.uniform(lo, hi)
        qp = to_pinocchio(model, q)
        qd, qdd = rng.uniform(-2, 2, n), rng.uniform(-5, 5, n)
        call = lambda name, *x: lib.call(f"{p}_{name}", "double", *x)  # noqa: E731
        (s1, (tau,)), (s2, (M,)), (s3, (C,)), (s4, (G,)) = (
            call("inverse_dynamics", q, qd, qdd),
            call("mass_matrix", q),
            call("coriolis_matrix", q, qd),
            call("gravity", q),
        )
        assert s1 == s2 == s3 == s4 == 0
        M, C = M.reshape(n, n), C.reshape(n, n)
        Mp = pin.crba(model, data, qp)
        Mp = np.triu(Mp) + np.triu(Mp, 1).T
        record("inverse_dynamics", tau, pin.rnea(model, data, qp, qd, qdd))
        record("mass_matrix", M, Mp)
        record("gravity", G, pin.computeGeneralizedGravity(model, data, qp))
        record("coriolis_qd", C @ qd, pin.nonLinearEffects(still, still_data, qp, qd))
        h = 1e-6
        ahead, behind = (pin.crba(model, data, to_pinocchio(model, q + s * h * qd)).copy() for s in (1, -1))
        Mdot = (ahead - behind) / (2 * h)
        Mdot = np.triu(Mdot) + np.triu(Mdot, 1).T
        S = Mdot - 2 * C
        scale = max(float(np.max(np.abs(Mdot))), float(np.max(np.abs(M)) * np.max(np.abs(qd))))
        worst["skew"] = max(worst["skew"], float(np.max(np.abs(S + S.T))) / scale)
    if not per_state:
        worst.update({k: diffs[k] / sizes[k] for k in diffs})
    return worst


@pytest.mark.parametrize("robot", list(REAL))
def test_generated_c_equals_pinocchio_on_real_arms(robot, tmp_path):
    path, base, tip, joints = REAL[robot]
    urdf = robots_folder() / path
    chain = load_chain(urdf, base, tip, snap_rad=0.0)  # the URDF's numbers as written, as Pinocchio reads them
    assert chain.n == joints
    worst = compare(chain, pinocchio_chain(urdf, chain), generated_library(chain, tmp_path), 1000, seed=joints)
    skew = worst.pop("skew")
    assert max(worst.values()) < 1e-12, worst
    assert skew < 1e-6, skew  # central differences of M: truncation ~ h^2, rounding ~ 1e-16 / h


def test_snapped_quarter_turns_change_the_model_only_at_rounding_level(tmp_path):
    """UR5's 1.57079632679 is 5e-12 from a quarter turn: snapped, the model moves by about that, and
    its code is smaller."""
    urdf = robots_folder() / REAL["ur5"][0]
    raw, snapped = load_chain(urdf, tip="tool0", snap_rad=0.0), load_chain(urdf, tip="tool0")
    assert any("snapped to a quarter turn" in n for n in snapped.notes)
    assert not any("snapped" in n for n in raw.notes)
    lib = generated_library(snapped, tmp_path)
    worst = compare(snapped, pinocchio_chain(urdf, snapped), lib, 200, seed=1, per_state=False)
    worst.pop("skew")
    assert max(worst.values()) < 1e-10, worst
    ops = [chain_functions(c)[0].function.n_instructions() for c in (raw, snapped)]
    assert ops[1] < ops[0], ops
    # issue 24: the change is computed and stated; it is of the order of the angle moved, and of what
    # Pinocchio (reading the unsnapped URDF) sees against the snapped C above
    from modelgen.model.rnea import snap_change

    change = snap_change(snapped, raw)
    assert 0.1 * snapped.largest_snap < change < 10 * snapped.largest_snap, (change, snapped.largest_snap)
    assert 0.1 * max(worst.values()) < change < 10 * max(worst.values()), (change, worst)
    proc = subprocess.run(
        [sys.executable, "-m", "modelgen", "urdf", str(urdf), "--tip", "tool0", "--out", str(tmp_path / "cli")],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    assert f"note: the snap changed the model by at most {change:.2g} relative" in proc.stderr, proc.stderr


# ---------------------------------------------------------------------------- random chains


def _random_inertia(rng) -> np.ndarray:
    """A physical inertia: principal moments obeying the triangle inequality, a random orientation."""
    a, b = rng.uniform(0.01, 0.5, 2)
    c = rng.uniform(abs(a - b) + 1e-3, a + b - 1e-3)
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return Q @ np.diag([a, b, c]) @ Q.T


def random_urdf(rng, n: int, prismatic: bool = True) -> str:
    """A serial chain of n moving joints (revolute, continuous, prismatic unless not wanted; random
    unit axes, negative components included), with a fixed joint and a massless frame link here and
    there."""

    def origin() -> str:
        xyz = " ".join(f"{x:.17g}" for x in rng.uniform(-0.4, 0.4, 3))
        rpy = " ".join(f"{x:.17g}" for x in rng.uniform(-np.pi, np.pi, 3))
        return f'<origin xyz="{xyz}" rpy="{rpy}"/>'

    def inertial() -> str:
        inertia = _random_inertia(rng)
        return (
            f'<inertial>{origin()}<mass value="{rng.uniform(0.2, 5):.17g}"/>'
            f'<inertia ixx="{inertia[0, 0]:.17g}" ixy="{inertia[0, 1]:.17g}" ixz="{inertia[0, 2]:.17g}" '
            f'iyy="{inertia[1, 1]:.17g}" '
            f'iyz="{inertia[1, 2]:.17g}" izz="{inertia[2, 2]:.17g}"/></inertial>'
        )

    parts = ['<robot name="random">', '<link name="l0"/>']
    parent = "l0"
    for i in range(n):
        kind = rng.choice(["revolute", "continuous", "prismatic"], p=[0.6, 0.2, 0.2] if prismatic else [0.75, 0.25, 0])
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        limit = '<limit lower="-2" upper="2" effort="50" velocity="3"/>' if kind != "continuous" else ""
        parts.append(f'<link name="l{i + 1}">{inertial()}</link>')
        parts.append(
            f'<joint name="j{i + 1}" type="{kind}"><parent link="{parent}"/><child link="l{i + 1}"/>{origin()}'
            f'<axis xyz="{" ".join(f"{x:.17g}" for x in axis)}"/>{limit}</joint>'
        )
        parent = f"l{i + 1}"
        if rng.uniform() < 0.4:  # a link fixed to this one: merged into its body
            parts.append(f'<link name="f{i + 1}">{inertial()}</link>')
            parts.append(
                f'<joint name="fixed{i + 1}" type="fixed"><parent link="{parent}"/><child link="f{i + 1}"/>'
                f"{origin()}</joint>"
            )
            parent = f"f{i + 1}"
    parts.append("</robot>")
    return "\n".join(parts)


@pytest.mark.parametrize("n", range(1, 8))
def test_random_chains_equal_pinocchio(n, tmp_path):
    rng = np.random.default_rng(100 + n)
    text = random_urdf(rng, n)
    chain = parse_chain(text, "random.urdf", snap_rad=0.0)
    assert chain.n == n
    worst = compare(chain, pinocchio_chain(text, chain, from_text=True), generated_library(chain, tmp_path), 1000, n)
    skew = worst.pop("skew")
    assert max(worst.values()) < 1e-12, worst
    assert skew < 1e-6


# ---------------------------------------------------------------------------- bad files

LINK = '<link name="{0}"><inertial><mass value="{1}"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>'  # noqa: E501


def _robot(*body: str) -> str:
    return '<robot name="bad"><link name="base"/>' + "".join(body) + "</robot>"


def _joint(name, parent, child, kind="revolute", extra="") -> str:
    return f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/><axis xyz="0 0 1"/>{extra}</joint>'  # noqa: E501


@pytest.mark.parametrize(
    "text, message",
    [
        (
            _robot('<link name="a"/>', _joint("j", "base", "a")),
            r"link\[a\]\.inertial: is missing: it moves with joint 'j'",
        ),
        (_robot(LINK.format("a", -1), _joint("j", "base", "a")), r"link\[a\]\.inertial\.mass: must be > 0 kg"),
        (
            _robot(LINK.format("a", 1), _joint("j", "base", "a", "floating")),
            r"joint\[@name='j'\].*Invalid joint type|joint\[j\]\.type",
        ),
        (_robot(LINK.format("a", 1), _joint("j", "base", "zz")), r"joint\[j\]: names link 'zz'"),
        (_robot(LINK.format("a", 1), _joint("j", "base", "a", extra='<mimic joint="k"/>')), r"joint\[j\]\.mimic"),
        ("<robot", r"\(file\): is not a readable URDF"),
        # issue 24: what urdfdom refuses, and entities (XXE, billion laughs) never read
        (_robot(LINK.format("a", 1), LINK.format("a", 2), _joint("j", "base", "a")), r"link\[a\]: is defined twice"),
        (
            _robot(LINK.format("a", 1), LINK.format("b", 1), _joint("j", "base", "a"), _joint("j", "a", "b")),
            r"joint\[j\]: is defined twice",
        ),
        (
            _robot(
                LINK.format("a", 1),
                _joint("j", "base", "a", extra='<limit lower="1.0" upper="-1.0" effort="1" velocity="1"/>'),
            ),
            r"joint\[j\]\.limit: lower 1.0 is above upper -1.0",
        ),
        (
            '<?xml version="1.0"?><!DOCTYPE r [<!ENTITY % x SYSTEM "file:///etc/passwd"> %x;]>' + _robot(),
            r"\(file\): declares a DOCTYPE or an ENTITY",
        ),
        (
            '<!DOCTYPE r [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">]>'
            + _robot('<link name="&b;"/>'),
            r"\(file\): declares a DOCTYPE or an ENTITY",
        ),
    ],
)
def test_bad_urdf_is_a_one_line_error(text, message):
    with pytest.raises(DescriptionError, match=message) as err:
        parse_chain(text, "bad.urdf")
    assert str(err.value).startswith("bad.urdf: ") and "\n" not in str(err.value)


def test_broken_chain_and_bad_inertia(tmp_path):
    text = _robot(LINK.format("a", 1), LINK.format("b", 1), _joint("j", "base", "a"), _joint("k", "base", "b"))
    with pytest.raises(DescriptionError, match=r"--tip: must be given: links below 'base' end in a, b"):
        parse_chain(text, "bad.urdf")
    with pytest.raises(DescriptionError, match=r"--tip: link 'a' is not below link 'b': the chain is broken"):
        parse_chain(text, "bad.urdf", base="b", tip="a")
    bad = LINK.format("a", 1).replace('izz="1"', 'izz="5"')
    with pytest.raises(DescriptionError, match=r"link\[a\]\.inertial\.inertia: is not a physical inertia"):
        parse_chain(_robot(bad, _joint("j", "base", "a")), "bad.urdf")


def test_cli_writes_a_package_and_refuses_bad_files_without_a_traceback(tmp_path):
    urdf = robots_folder() / REAL["double_pendulum"][0]
    out = tmp_path / "pkg"
    ok = subprocess.run(
        [sys.executable, "-m", "modelgen", "urdf", str(urdf), "--out", str(out)], capture_output=True, text=True
    )
    assert ok.returncode == 0, ok.stderr
    manifest = json.loads((out / "manifest.json").read_text())
    assert (out / f"{manifest['robot']}.h").is_file() and "recursive Newton-Euler" in manifest["route"]
    subprocess.run(["make", "-s", "-C", str(out)], check=True, capture_output=True)
    bad = tmp_path / "bad.urdf"
    bad.write_text(_robot(LINK.format("a", -2), _joint("j", "base", "a")))
    res = subprocess.run(
        [sys.executable, "-m", "modelgen", "urdf", str(bad), "--out", str(tmp_path / "none")],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 2 and "Traceback" not in res.stderr  # 2: bad input, as for a TOML description
    assert f"{bad}: link[a].inertial.mass: must be > 0 kg" in res.stderr
    assert not (tmp_path / "none").exists()


def _three_link_chain(rpy: str) -> tuple[str, str]:
    """The links and joints of a 3-joint chain below base_link (axes z, y, x; each joint's origin at ``rpy``)."""
    links = "".join(
        f'<link name="l{i}"><inertial><mass value="{1.0 + i}"/><origin xyz="0.1 0.02 0.01"/>'
        f'<inertia ixx="0.01" iyy="0.02" izz="0.015" ixy="0.001" ixz="0" iyz="0"/></inertial></link>'
        for i in (1, 2, 3)
    )
    joints = "".join(
        f'<joint name="j{i}" type="revolute"><parent link="{"base_link" if i == 1 else f"l{i - 1}"}"/>'
        f'<child link="l{i}"/><origin xyz="0.2 0 0.05" rpy="{rpy}"/><axis xyz="{axis}"/>'
        f'<limit lower="-2" upper="2" effort="10" velocity="3"/></joint>'
        for i, axis in zip((1, 2, 3), ("0 0 1", "0 1 0", "1 0 0"))
    )
    return links, joints


@pytest.mark.parametrize(
    "rpy", ["0.3 0.5 0.0", "3.141592653589793 0 0", "1.5707963267948966 0 0"], ids=["tilted", "inverted", "sideways"]
)
def test_gravity_is_the_roots_for_a_base_link_that_is_not_upright(rpy, tmp_path):
    """Issue 24: a chain taken from a --base link turned against the URDF's root gets the root's
    gravity (carried into the base's frame), and says so in a note: G equals Pinocchio's model of the
    whole URDF to 1e-12, as do M and C."""
    links, joints = _three_link_chain("0.1 0.2 0")
    text = (
        '<robot name="tilted"><link name="world"/><link name="base_link"/>'
        f'<joint name="mount" type="fixed"><parent link="world"/><child link="base_link"/>'
        f'<origin xyz="0 0 0.5" rpy="{rpy}"/></joint>{links}{joints}</robot>'
    )
    chain = parse_chain(text, "tilted.urdf", base="base_link", snap_rad=0.0)
    assert any("not aligned with the URDF's root world" in n for n in chain.notes), chain.notes
    model = pinocchio_chain(text, chain, from_text=True)
    worst = compare(chain, model, generated_library(chain, tmp_path), 200, seed=9)
    assert worst["gravity"] < 1e-12 and all(v < 1e-12 for k, v in worst.items() if k != "skew"), worst
    # and through import-urdf's TOML description, the motor-space route
    urdf = tmp_path / "tilted.urdf"
    urdf.write_text(text)
    toml, pkg = tmp_path / "tilted.toml", tmp_path / "imported"
    for args in (
        ["import-urdf", str(urdf), "--base", "base_link", "--no-snap", "--out", str(toml)],
        ["generate", str(toml), "--out", str(pkg), "--precision", "double"],
    ):
        proc = run_modelgen(*args, timeout=600)
        assert proc.returncode == 0, proc.stderr
    lib = CLibrary(compile_shared(pkg, tmp_path / "imported_build", extra=REFERENCE_BUILD), pkg / "manifest.json")
    worst = compare(chain, model, lib, 100, seed=10)
    assert worst["gravity"] < 1e-12 and all(v < 1e-12 for k, v in worst.items() if k != "skew"), worst


@pytest.mark.parametrize(
    "gravity, rpy, route",
    [((0.0, -9.81, 0.0), "0 0 0", "Lagrange"), ((3.0, -4.0, -8.0), "0.1 0.2 0", "recursive Newton-Euler")],
    ids=["wall-lagrange", "tilted-newton-euler"],
)
def test_a_stated_gravity_vector_equals_pinocchio_on_both_routes(gravity, rpy, route, tmp_path):
    """Issue 24: --gravity X,Y,Z (m/s^2 in the URDF root's frame) for an arm mounted on a wall or
    tilted: the URDF route's C and import-urdf's description (which states the vector, and is derived
    by the Lagrangian route for quarter-turn frames, by Newton-Euler otherwise) equal Pinocchio's
    model with that gravity to 1e-12."""
    links, joints = _three_link_chain(rpy)
    text = f'<robot name="mounted"><link name="base_link"/>{links}{joints}</robot>'
    chain = parse_chain(text, "mounted.urdf", snap_rad=0.0, gravity=gravity)
    assert chain.gravity == gravity and any("gravity" in n for n in chain.notes), chain.notes
    model = pinocchio_chain(text, chain, from_text=True)
    model.gravity.linear[:] = gravity
    worst = compare(chain, model, generated_library(chain, tmp_path), 100, seed=11)
    assert worst["gravity"] < 1e-12 and all(v < 1e-12 for k, v in worst.items() if k != "skew"), worst
    # the standard gravity would be far off: the comparison sees the vector
    upright = pinocchio_chain(text, chain, from_text=True)
    assert compare(chain, upright, generated_library(chain, tmp_path / "again"), 5, seed=11)["gravity"] > 0.1

    urdf = tmp_path / "mounted.urdf"
    urdf.write_text(text)
    toml, pkg = tmp_path / "mounted.toml", tmp_path / "imported"
    flag = "--gravity=" + ",".join(repr(v) for v in gravity)
    for args in (
        ["import-urdf", str(urdf), flag, "--no-snap", "--out", str(toml)],
        ["generate", str(toml), "--out", str(pkg), "--precision", "double"],
    ):
        proc = run_modelgen(*args, timeout=600)
        assert proc.returncode == 0, proc.stderr
    written = toml.read_text()
    assert tomllib.loads(written)["robot"]["gravity"] == list(gravity) and flag in written, written[:1500]
    lib = CLibrary(compile_shared(pkg, tmp_path / "imported_build", extra=REFERENCE_BUILD), pkg / "manifest.json")
    assert lib.manifest["route"].startswith(route), lib.manifest["route"]  # which route derived it
    worst = compare(chain, model, lib, 100, seed=12)
    assert worst["gravity"] < 1e-12 and all(v < 1e-12 for k, v in worst.items() if k != "skew"), worst


@pytest.mark.parametrize("value", ["1,2", "a,b,c", "0,0,-1e3", "nan,0,0"])
def test_a_bad_gravity_vector_is_one_line(value, tmp_path):
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(_robot(LINK.format("a", 1), _joint("j", "base", "a")))
    res = run_modelgen("urdf", str(urdf), f"--gravity={value}", "--out", str(tmp_path / "pkg"))
    assert res.returncode == 2 and "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert "--gravity" in res.stderr, res.stderr
    assert not (tmp_path / "pkg").exists()
