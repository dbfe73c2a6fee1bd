"""The Newton-Euler route behind a TOML description (model/newton_euler_model.py): motor
coordinates through the transmissions without expanding anything. Checked three ways: against the
Lagrangian route on the descriptions where both go (planar2, planar2 behind gears, the SPRINTA's
link chain with its gimbal drives), its numeric reference (spatial algebra) against the Lagrangian
reference, and real and random arms imported from URDF against Pinocchio through `modelgen
generate` and the compiled C."""

from __future__ import annotations

import subprocess
import tomllib
from importlib import resources

import numpy as np
import pytest
import tomli_w
from cli_support import run_modelgen
from codegen_support import REFERENCE_BUILD

from modelgen.description import load_robot, parse_robot
from modelgen.description.urdf import load_chain, parse_chain
from modelgen.errors import DescriptionError
from modelgen.model.bundle import DerivedModel
from modelgen.model.catalogue import model_functions
from modelgen.model.dynamics import Model
from modelgen.model.newton_euler_model import NewtonEulerModel
from modelgen.model.routes import derive_model, route_name
from modelgen.model.sampling import random_motor_states
from modelgen.verify.c_library import CLibrary, compile_shared

pin = pytest.importorskip("pinocchio")
from test_transmission import geared_planar2  # noqa: E402
from test_urdf import REAL, compare, pinocchio_chain, random_urdf, robots_folder  # noqa: E402


def builtin(name: str) -> dict:
    return tomllib.loads((resources.files("modelgen.description") / "robots" / f"{name}.toml").read_text())


def sprinta_links() -> dict:
    """The SPRINTA without its drive bodies: its link chain (forearm by elbow - shoulder) behind
    the two gimbal drives, which the Newton-Euler route can take."""
    d = builtin("sprinta")
    d["bodies"] = [b for b in d["bodies"] if not b.get("drive")]
    used = {b["frame"] for b in d["bodies"]} | {d["end_point"]["frame"]}
    d["frames"] = [f for f in d["frames"] if f["name"] in used]
    return d


def with_route(d: dict, route: str, name: str):
    d = {**d, "robot": {**d["robot"], "derivation": route}}
    return parse_robot(tomli_w.dumps(d).encode(), f"{name}.toml")


def _descriptions():
    geared = tomllib.loads(tomli_w.dumps(geared_planar2().data.model_dump(exclude_none=True)))
    # gravity stated as a vector in the base frame (issue 24): a wall-mounted and a tilted arm
    wall = {**builtin("planar2"), "robot": {**builtin("planar2")["robot"], "gravity": [-9.81, 0.0, 0.0]}}
    tilted = sprinta_links()
    tilted["robot"]["gravity"] = [2.0, -3.0, -9.0]
    return {
        "planar2": builtin("planar2"),
        "geared2": geared,
        "sprinta_links": sprinta_links(),
        "planar2_wall": wall,
        "sprinta_links_tilted": tilted,
    }


@pytest.mark.parametrize("name", ["planar2", "geared2", "sprinta_links", "planar2_wall", "sprinta_links_tilted"])
def test_newton_euler_route_equals_the_lagrangian_route(name):
    d = _descriptions()[name]
    lag, ne = derive_model(with_route(d, "lagrange", name)), derive_model(with_route(d, "newton_euler", name))
    assert isinstance(lag, Model) and isinstance(ne, NewtonEulerModel)
    robot = lag.robot
    q, qd, qdd = random_motor_states(robot, 300, seed=5, near_dead_points=0.1)
    tau = np.random.default_rng(6).uniform(-1, 1, q.shape) * robot.torque_limits
    lag_f = {s.name: s.function for s in model_functions(lag.expressions)}
    ne_f = {s.name: s.function for s in model_functions(ne.expressions)}
    assert list(lag_f) == list(ne_f)
    args = {
        "inverse_dynamics": (q, qd, qdd),
        "mass_matrix": (q,),
        "coriolis": (q, qd),
        "coriolis_matrix": (q, qd),
        "gravity": (q,),
        "forward_dynamics": (q, qd, tau),
        "transmission": (q,),
        "forward_kinematics": (q,),
    }
    worst = {}
    for fn, a in args.items():
        for k in range(len(q)):
            x = [v[k] for v in a]
            got, want = ne_f[fn](*x), lag_f[fn](*x)
            got, want = (got, want) if isinstance(got, tuple) else ((got,), (want,))
            for g, w in zip(got, want):
                g, w = np.array(g).ravel(), np.array(w).ravel()
                worst[fn] = max(worst.get(fn, 0.0), float(np.max(np.abs(g - w)) / max(np.max(np.abs(w)), 1e-300)))
    print(f"{name}: Newton-Euler vs Lagrange at 300 states: { ({k: f'{v:.1e}' for k, v in worst.items()}) }")
    assert all(v < 1e-12 for v in worst.values()), worst
    # the numeric references, one lambdified SymPy, one spatial algebra in numpy
    for fn in ("inverse_dynamics", "mass_matrix", "coriolis", "gravity", "potential_energy", "forward_dynamics"):
        a = args.get(fn, (q,))
        ref_l, ref_n = getattr(lag.reference, fn)(*a), getattr(ne.reference, fn)(*a)
        assert float(np.max(np.abs(ref_n - ref_l)) / np.max(np.abs(ref_l))) < 1e-12, fn


def test_the_newton_euler_route_refuses_drive_bodies():
    with pytest.raises(DescriptionError) as info:
        derive_model(with_route(builtin("sprinta"), "newton_euler", "sprinta"))
    assert info.value.field == "robot.derivation"
    assert "humerus_gimbal_drive" in info.value.problem and "drive bodies" in info.value.problem
    assert route_name(load_robot("sprinta")) == "lagrange"  # auto: the drive bodies keep it there


def _cli(*args: str) -> subprocess.CompletedProcess:
    return run_modelgen(*args, timeout=900)


def _import_and_generate(urdf, tmp_path, name: str, *extra: str) -> CLibrary:
    toml = tmp_path / f"{name}.toml"
    proc = _cli("import-urdf", str(urdf), "--out", str(toml), "--name", name, "--no-snap", *extra)
    assert proc.returncode == 0, proc.stderr
    pkg = tmp_path / f"{name}_pkg"
    proc = _cli("generate", str(toml), "--out", str(pkg), "--precision", "double")
    assert proc.returncode == 0, proc.stderr
    return CLibrary(compile_shared(pkg, tmp_path / f"{name}_build", extra=REFERENCE_BUILD), pkg / "manifest.json")


@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_imported_arms_through_the_toml_route_equal_pinocchio(robot, tmp_path):
    """A 6- and a 7-joint arm written by import-urdf, derived by the TOML route (auto: Newton-Euler),
    generated and compiled: M, C q', G, the inverse dynamics and Mdot - 2C skew against Pinocchio."""
    path, base, tip, joints = REAL[robot]
    urdf = robots_folder() / path
    chain = load_chain(urdf, base, tip, snap_rad=0.0)
    lib = _import_and_generate(urdf, tmp_path, robot, *(["--tip", tip] if tip else []))
    assert lib.manifest["route"].startswith("recursive Newton-Euler in motor coordinates")
    assert all(f["route"] for f in lib.manifest["functions"])
    worst = compare(chain, pinocchio_chain(urdf, chain), lib, 1000, seed=joints)
    print(
        f"{robot} ({joints} joints) through import-urdf and the TOML route vs Pinocchio at 1,000 states: "
        f"{ ({k: f'{v:.1e}' for k, v in worst.items()}) }"
    )
    skew = worst.pop("skew")
    assert max(worst.values()) < 1e-12, worst
    assert skew < 1e-6


@pytest.mark.parametrize(
    "n,prismatic", [(n, False) for n in (4, 5, 6, 7)] + [(n, True) for n in range(1, 8)], ids=lambda x: str(x)
)
def test_random_chains_through_the_toml_route_equal_pinocchio(n, prismatic, tmp_path):
    """Revolute chains of 4-7 joints, and chains of 1-7 joints with prismatic ones (a description
    with a prismatic joint takes the Newton-Euler route at any size)."""
    text = random_urdf(np.random.default_rng((300 if prismatic else 200) + n), n, prismatic=prismatic)
    urdf = tmp_path / "random.urdf"
    urdf.write_text(text)
    chain = parse_chain(text, "random.urdf", snap_rad=0.0)
    lib = _import_and_generate(urdf, tmp_path, "random")
    # random rotations are not quarter turns: auto takes Newton-Euler at every size
    assert lib.manifest["route"].startswith("recursive Newton-Euler")
    # one joint: C is zero and G may vanish at a state (a near-vertical axis), where a per-state
    # relative error measures rounding; judge it on the largest value over all states instead
    worst = compare(chain, pinocchio_chain(text, chain, from_text=True), lib, 1000, n, per_state=n > 1)
    skew = worst.pop("skew")
    if n == 1:
        _, (C,) = lib.call("random_coriolis_matrix", "double", np.array([0.3]), np.array([1.0]))
        assert C[0] == 0.0
        worst.pop("coriolis_qd")
    assert max(worst.values()) < 1e-12, worst
    assert skew < 1e-6


def test_auto_takes_lagrange_up_to_three_joints_and_newton_euler_beyond(tmp_path):
    urdf = robots_folder() / REAL["ur5"][0]
    for tip, route in (("forearm_link", "lagrange"), ("wrist_1_link", "newton_euler")):
        toml = tmp_path / f"{tip}.toml"
        assert _cli("import-urdf", str(urdf), "--out", str(toml), "--tip", tip, "--name", "ur").returncode == 0
        robot = load_robot(str(toml))
        assert route_name(robot) == route
        assert DerivedModel(robot).model.route.startswith("Lagrange" if route == "lagrange" else "recursive")


def test_a_prismatic_joint_takes_the_newton_euler_route_and_lagrange_refuses_it():
    """planar2 with its elbow a slide along the upper arm: auto takes Newton-Euler; forcing
    Lagrange is a one-line error; the model holds the slide's gravity and the arm's inertia as a
    closed form says (M11 = I1 + I2 + m1 lc1^2 + m2 (d + lc2)^2 with the slide at d)."""
    d = builtin("planar2")
    d["joints"][1] = {"name": "theta2", "kind": "prismatic", "range_m": [-0.3, 0.3]}
    d["frames"][1]["axis"] = "x"
    d["robot"]["name"] = "slide2"
    robot = with_route(d, "auto", "slide2")
    assert route_name(robot) == "newton_euler"
    with pytest.raises(DescriptionError) as info:
        route_name(with_route(d, "lagrange", "slide2"))
    assert info.value.field == "robot.derivation" and "prismatic joints (theta2)" in info.value.problem
    ref = derive_model(robot).reference
    for x in (-0.2, 0.0, 0.25):
        q = np.array([0.4, x])
        M = ref.mass_matrix(q)
        # link 2's COG is 0.5 m beyond its frame, which sits 1 m + x along link 1
        want = 0.8 + 0.2 + 20 * 0.5**2 + 10 * (1.0 + x + 0.5) ** 2
        assert abs(M[0, 0] - want) < 1e-12 * want and abs(M[1, 1] - 10.0) < 1e-12
        G = ref.gravity(q)
        assert abs(G[1] - 10 * 9.81 * np.sin(0.4)) < 1e-12 * 100  # the slide holds m2 g sin(theta1)


def test_gravity_as_the_vector_0_0_minus_g_is_the_number_g_with_the_drive_bodies():
    """The Lagrangian route with the SPRINTA's drive bodies (which Newton-Euler cannot take): gravity
    written [0, 0, -9.81] gives the model of 9.81, and [0, -9.81, 0] a different one with the same
    mass matrix whose potential energy is the bodies' -m g.p (here along -y instead of -z)."""
    d = builtin("sprinta")
    number = derive_model(with_route(d, "lagrange", "sprinta"))
    as_vector = derive_model(with_route({**d, "robot": {**d["robot"], "gravity": [0.0, 0.0, -9.81]}}, "lagrange", "s"))
    wall = derive_model(with_route({**d, "robot": {**d["robot"], "gravity": [0.0, -9.81, 0.0]}}, "lagrange", "s"))
    q, qd, qdd = random_motor_states(number.robot, 200, seed=7, near_dead_points=0.1)
    for fn, a in (("inverse_dynamics", (q, qd, qdd)), ("gravity", (q,)), ("potential_energy", (q,))):
        want, got = getattr(number.reference, fn)(*a), getattr(as_vector.reference, fn)(*a)
        assert float(np.max(np.abs(got - want)) / np.max(np.abs(want))) < 1e-12, fn
    np.testing.assert_allclose(wall.reference.mass_matrix(q), number.reference.mass_matrix(q), rtol=1e-12, atol=0)
    G_wall, G = wall.reference.gravity(q), number.reference.gravity(q)
    assert float(np.max(np.abs(G_wall - G))) > 0.1 * float(np.max(np.abs(G)))
    # G = dV/dq: the wall model's gravity is the gradient of its own potential energy
    h, k = 1e-6, 3
    for j in range(number.n):
        e = np.zeros(number.n)
        e[j] = h
        dV = (wall.reference.potential_energy(q[:k] + e) - wall.reference.potential_energy(q[:k] - e)) / (2 * h)
        np.testing.assert_allclose(dV, G_wall[:k, j], rtol=1e-6, atol=1e-6 * float(np.max(np.abs(G_wall))))
