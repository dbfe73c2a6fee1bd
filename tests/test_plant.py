"""The reference plant's elements, each against a closed form or a physical identity (planar2, whose
M, C and G are eq. 151-153), and its rigid part against the generated forward dynamics."""

import math

import casadi as ca
import numpy as np
import pytest

from modelgen.analysis.study import RunRequest
from modelgen.description import load_robot, parse_robot
from modelgen.description.plant_file import IDEAL, Friction, PlantProfile, Torsion, load_plant, parse_plant
from modelgen.errors import DescriptionError
from modelgen.model.lagrange import derive
from modelgen.model.reference import ReferenceModel
from modelgen.model.sampling import random_motor_states
from modelgen.sim.plant import Plant


@pytest.fixture(scope="module")
def planar2_plant(planar2, planar2_model):
    return Plant(planar2, planar2_model, PlantProfile("test"))


def _derivative(plant, theta=None):
    lay = plant.layout
    x = ca.SX.sym("x", lay.size)
    u = ca.SX.sym("u", plant.robot.n)
    th = ca.SX.sym("th", len(plant.parameters()))
    f = ca.Function("f", [x, u, th], [plant._derivative(x, u, th)])
    values = plant.parameters() if theta is None else theta
    return lambda xv, uv: np.array(f(xv, uv, values)).ravel()


def test_rigid_part_is_the_generated_forward_dynamics(sprinta, sprinta_study):
    """The regressor route (M columns from Y(q, 0, 0, e_j) delta) against the generated forward dynamics."""
    plant = Plant(sprinta, sprinta_study.model, IDEAL.with_values(name="rigid"))
    f = _derivative(plant)
    fd = {s.name: s for s in sprinta_study.specs}["forward_dynamics"].function
    q, qd, _ = random_motor_states(sprinta, 20, seed=8)
    tau = np.random.default_rng(2).uniform(-10, 10, size=(20, 3))
    for k in range(20):
        expected = np.array(fd(q[k], qd[k], tau[k])).ravel()
        np.testing.assert_allclose(f(np.r_[q[k], qd[k]], tau[k])[3:], expected, rtol=1e-9, atol=1e-9)


def test_friction_decelerates_by_its_force(planar2, planar2_model):
    """qdd with friction minus qdd without is -M^-1 F(qd), F = coulomb tanh(qd / v_s) + viscous qd."""
    fr = Friction((3.0, 1.0), (2.0, 0.5), 0.05)
    plant = Plant(planar2, planar2_model, PlantProfile("friction", friction=fr))
    rigid = _derivative(Plant(planar2, planar2_model, PlantProfile("rigid")))
    f = _derivative(plant)
    ref = ReferenceModel(planar2_model)
    rng = np.random.default_rng(4)
    for _ in range(10):
        q, qd, tau = rng.uniform(-2, 2, 2), rng.uniform(-1, 1, 2), rng.uniform(-50, 50, 2)
        force = np.array(fr.coulomb) * np.tanh(qd / fr.smoothing) + np.array(fr.viscous) * qd
        expected = -np.linalg.solve(ref.mass_matrix(q), force)
        np.testing.assert_allclose(f(np.r_[q, qd], tau)[2:] - rigid(np.r_[q, qd], tau)[2:], expected, atol=1e-9)


def test_energy_never_increases_with_friction_and_no_torque(planar2, planar2_model):
    """RK4 at 1e-5 s, zero torque: T + V falls, and by the work of friction (to 0.1 %)."""
    fr = Friction((2.0, 1.0), (1.0, 0.5), 0.01)
    plant = Plant(planar2, planar2_model, PlantProfile("friction", friction=fr))
    seg = plant.segment(1000)
    ref = ReferenceModel(planar2_model)
    x = np.array([0.3, -0.5, 2.0, -1.0])
    th = plant.parameters()

    def energy(s):
        q, qd = s[:2], s[2:]
        return 0.5 * qd @ ref.mass_matrix(q) @ qd + ref.potential_energy(q)

    energies, work = [energy(x)], 0.0
    for _ in range(20):  # 0.2 s
        xs = np.array(seg(x, np.zeros((2, 1000)), th))
        qd = np.concatenate([x[None, 2:], xs[2:].T])
        force = np.array(fr.coulomb) * np.tanh(qd / fr.smoothing) + np.array(fr.viscous) * qd
        power = np.sum(force * qd, axis=1)
        work += np.sum(0.5 * (power[1:] + power[:-1])) * 1e-5
        x = xs[:, -1]
        energies.append(energy(x))
    assert np.all(np.diff(energies) <= 1e-9)
    assert energies[0] - energies[-1] == pytest.approx(work, rel=1e-3)


def test_amplifier_is_a_first_order_lag(planar2, planar2_model):
    """A torque step through the current loop: tau(t) = tau_cmd (1 - exp(-2 pi f t))."""
    plant = Plant(planar2, planar2_model, PlantProfile("amp", amplifier_bandwidth_hz=50.0))
    seg = plant.segment(100)
    x = plant.initial_state(np.array([0.1, 0.2]))
    cmd = np.array([100.0, -40.0])
    xs = np.array(seg(x, np.tile(cmd[:, None], (1, 100)), plant.parameters()))
    t = 1e-5 * np.arange(1, 101)
    expected = cmd[:, None] * (1 - np.exp(-2 * math.pi * 50.0 * t))
    np.testing.assert_allclose(xs[4:6], expected, rtol=1e-8, atol=1e-9)


def test_torque_falls_with_speed(planar2, planar2_model):
    """drop 0.2: at half the velocity limit the drive delivers 90 % of the command."""
    plant = Plant(planar2, planar2_model, PlantProfile("ts", torque_drop_at_velocity_limit=0.2))
    rigid = _derivative(Plant(planar2, planar2_model, PlantProfile("rigid")))
    f = _derivative(plant)
    q, qd = np.array([0.2, 0.4]), 0.5 * planar2.velocity_limits * np.array([1.0, -1.0])
    tau = np.array([300.0, -100.0])
    np.testing.assert_allclose(f(np.r_[q, qd], tau), rigid(np.r_[q, qd], 0.9 * tau), atol=1e-9)


def test_torsional_mode_frequencies(planar2):
    """Without gravity (so M is constant to first order about the pose), rotor J and spring k per motor:
    small oscillations have the frequencies of the linear closed form det(K - w^2 [J 0; 0 M]) = 0."""
    text = (load_robot("planar2").source.companion("x")[1].parent / "planar2.toml").read_text()
    robot = parse_robot(text.replace("gravity = 9.81", "gravity = 0.0").encode(), "planar2_no_gravity.toml")
    model = derive(robot)
    k, J = np.array([4000.0, 1500.0]), np.array([0.5, 0.2])
    plant = Plant(robot, model, PlantProfile("tors", torsion=Torsion(tuple(k), (0.0, 0.0), tuple(J))))
    q0 = np.array([0.3, 0.7])
    M = ReferenceModel(model).mass_matrix(q0)
    Mt = np.block([[np.diag(J), np.zeros((2, 2))], [np.zeros((2, 2)), M]])
    K = np.block([[np.diag(k), -np.diag(k)], [-np.diag(k), np.diag(k)]])
    w2, modes = np.linalg.eig(np.linalg.solve(Mt, K))
    top = int(np.argmax(w2.real))
    w = math.sqrt(w2[top].real)
    mode = modes[:, top].real
    amp = 1e-4 / np.max(np.abs(mode))
    x = plant.initial_state(q0)
    x[[0, 1, 4, 5]] += amp * mode
    seg = plant.segment(2000)
    xs = [x]
    for _ in range(10):  # 0.2 s
        out = np.array(seg(xs[-1], np.zeros((2, 2000)), plant.parameters()))
        xs += list(out.T)
    xs = np.array(xs)
    s = (xs[:, [0, 1, 4, 5]] - plant.initial_state(q0)[[0, 1, 4, 5]]) @ mode
    crossings = np.flatnonzero(np.sign(s[1:]) != np.sign(s[:-1]))
    period = 2 * (crossings[-1] - crossings[0]) / (len(crossings) - 1) * 1e-5
    assert 2 * math.pi / period == pytest.approx(w, rel=5e-3)


def test_payload_adds_its_gravity(planar2, planar2_model):
    """1.5 kg at the end point of planar2: dG1 = m g (l1 cos q1 + l2 cos(q1 + q2)), dG2 = m g l2 cos(q1 + q2)."""
    base = Plant(planar2, planar2_model, PlantProfile("rigid"))
    loaded = base.variant(PlantProfile("payload", payload_kg=1.5))
    f0, f1 = _derivative(base), _derivative(loaded)
    ref = ReferenceModel(planar2_model)
    q = np.array([0.4, -0.9])
    # the torque that holds each still is its gravity: qdd = 0 there
    g0 = ref.gravity(q)
    dg = 1.5 * 9.81 * np.array([math.cos(q[0]) + math.cos(q[0] + q[1]), math.cos(q[0] + q[1])])
    np.testing.assert_allclose(f0(np.r_[q, 0, 0], g0)[2:], 0.0, atol=1e-9)
    np.testing.assert_allclose(f1(np.r_[q, 0, 0], g0 + dg)[2:], 0.0, atol=1e-9)


def test_delay_holds_the_previous_command(sprinta, sprinta_study):
    """Half a sample of delay: the applied torque changes half-way through each sample."""
    from modelgen.sim.simulation import SimulationConfig

    profile = PlantProfile("delay", delay_fraction=0.5)
    cfg = SimulationConfig(decimation=1)
    res = sprinta_study.run(RunRequest("pid", "circle", config=cfg, plant=profile), keep=False)
    steps = 100  # PID: 1 ms at 1e-5 s
    tau = res.tau[: 40 * steps]
    changes = np.flatnonzero(np.any(np.diff(tau, axis=0) != 0, axis=1)) + 1
    assert len(changes) > 10
    assert set(changes % steps) == {steps // 2}


def test_encoder_noise_has_its_spread(sprinta, sprinta_study):
    profile = PlantProfile("noise", encoder_noise_counts=20.0)
    res = sprinta_study.run(RunRequest("pid", "circle", plant=profile, seed=3), keep=False)
    cpr = sprinta.counts_per_unit[0]  # one resolution for every SPRINTA motor
    at_sample = slice(None, None, 10)  # PID 1 ms = 10 stored rows: the first is at the sample instant
    seen = (res.q_measured[at_sample] - res.q[at_sample]) * cpr
    # per sample: round(q + noise) - q, noise ~ N(0, 20 counts) (quantisation adds 1/12 count^2)
    assert np.std(seen) == pytest.approx(math.sqrt(400 + 1 / 12), rel=0.1)


def test_plant_file_errors_name_the_field():
    bad = [
        ("[profiles.x]\nfriction = { coulomb = [1.0, 1.0] , viscous = [0, 0, 0] }", "profiles.x.friction.coulomb"),
        ("[profiles.x]\namplifier = { bandwidth_hz = 0.0 }", "profiles.x.amplifier.bandwidth_hz"),
        ("[profiles.x]\ndelay = { fraction = 2 }", "profiles.x.delay.fraction"),
        ("[profiles.x]\nfriction = { coulomb = [1, 1, 1] }", "profiles.x.friction.viscous"),
        ("[profiles.x]\nspring = 3", "profiles.x.spring"),
        ("[profiles.ideal]\nnote = 'mine'", "profiles.ideal"),
        ('study_profile = "realistik"', "study_profile"),
        (
            '[calibration]\nstart_profile = "ideal"\nparameters = [{ kind = "cogging", lower = 0, upper = 1 }]',
            "calibration.parameters[0].kind",
        ),
        (
            '[calibration]\nstart_profile = "ideal"\nparameters = [{ kind = "coulomb", lower = 0, upper = 1 }]',
            "calibration.parameters[0].motor",
        ),
    ]
    for text, field in bad:
        with pytest.raises(DescriptionError) as info:
            parse_plant(text, "my.plant.toml", 3)
        assert field in str(info.value) and "my.plant.toml" in str(info.value), (text, str(info.value))


def test_sprinta_plant_file(sprinta):
    pf = load_plant(sprinta)
    assert pf.profile("ideal").is_ideal
    assert not pf.profile("realistic").is_ideal
    assert pf.calibration is not None and 3 * len(pf.calibration.parameters) <= 21


def test_cog_shift_is_the_description_with_the_cog_moved(planar2, planar2_model):
    """A profile's COG shift gives the inertial parameters of a description whose bodies' COGs are
    moved by the same vectors (derived afresh), and the same forward dynamics."""
    import tomllib

    import tomli_w

    shifts = ((0.03, -0.02, 0.0), (-0.05, 0.04, 0.0))
    from importlib import resources

    raw = tomllib.loads((resources.files("modelgen.description") / "robots" / "planar2.toml").read_text())
    for body, d in zip(raw["bodies"], shifts):
        body["cog"] = [c + x for c, x in zip(body["cog"], d)]
    moved = parse_robot(tomli_w.dumps(raw).encode(), "moved.toml")
    moved_plant = Plant(moved, derive(moved), PlantProfile("rigid"))
    shifted = Plant(planar2, planar2_model, PlantProfile("shifted", cog_shift_m=shifts))
    np.testing.assert_allclose(shifted.inertial_parameters(), moved_plant.inertial_parameters(), atol=1e-12)
    unshifted = Plant(planar2, planar2_model, PlantProfile("r")).inertial_parameters()
    assert not np.allclose(shifted.inertial_parameters(), unshifted)
    f, g = _derivative(shifted), _derivative(moved_plant)
    rng = np.random.default_rng(6)
    for _ in range(5):
        x, u = rng.uniform(-1, 1, 4), rng.uniform(-20, 20, 2)
        np.testing.assert_allclose(f(x, u), g(x, u), rtol=1e-9, atol=1e-9)


def test_cog_shift_needs_one_vector_per_body(planar2):
    text = "[profiles.p.inertia]\ncog_shift_m = [[0.0, 0.0, 0.0]]\n"
    with pytest.raises(DescriptionError, match=r"profiles\.p\.inertia\.cog_shift_m: must be a list of 2"):
        parse_plant(text, "my.plant.toml", 2, 2)
    text = "[profiles.p.inertia]\ncog_shift_m = [[0.0, 0.0, 0.0], [0.0, 0.9, 0.0]]\n"
    with pytest.raises(DescriptionError, match=r"cog_shift_m\[1\]\[1\]"):
        parse_plant(text, "my.plant.toml", 2, 2)
