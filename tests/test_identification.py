"""Identification (issue 28): base parameters against the regressor's numerical rank and the full
regressor, the regressor against Pinocchio's on the UR5, the designed excitation against random
Fourier trajectories, identification of a simulated plant with a known 20 % parameter error over 20
seeds, the physically consistent estimate's constraints, the overlay read back, and the commands."""

from __future__ import annotations

import dataclasses
import importlib.metadata
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from modelgen import api
from modelgen.analysis.identification import (
    ExcitationOptions,
    ExcitationProblem,
    FilterOptions,
    SimulatedLogging,
    design_excitation,
    identify,
    overlay_text,
    perturbed_parameters,
    prepare,
    read_log,
    simulated_log,
    validate,
)
from modelgen.cli import main
from modelgen.description import load_robot, parse_robot
from modelgen.description.plant_file import Friction, PlantProfile
from modelgen.errors import DescriptionError
from modelgen.model.base_parameters import base_parameters, identification_regressor
from modelgen.model.sampling import random_motor_states


@pytest.mark.parametrize("name", ["planar2", "sprinta"])
def test_base_parameters_count_is_the_rank_and_reproduce_the_full_regressor(name):
    robot = load_robot(name)
    model = api.derive(robot).model
    reg = identification_regressor(model)
    base = base_parameters(reg)
    q, qd, qdd = random_motor_states(robot, 300, seed=11)  # other states than the reduction's
    W = reg.evaluate(q, qd, qdd)
    Ws = W / np.linalg.norm(W, axis=0)
    s = np.linalg.svd(Ws, compute_uv=False)
    assert base.rank == int(np.sum(s > 1e-9 * s[0])), s  # the numerical rank on fresh states
    assert base.rank < len(reg.columns)  # some parameters only act in combinations
    rng = np.random.default_rng(3)
    for _ in range(5):
        delta = reg.cad + rng.normal(size=len(reg.cad))
        full, reduced = W @ delta, base.regressor(W) @ base.values(delta)
        assert np.max(np.abs(full - reduced)) <= 1e-10 * np.max(np.abs(full))
    # the CAD values through the regressor are the model's own inverse dynamics (a second route)
    tau = np.array([model.reference.inverse_dynamics(q[k], qd[k], qdd[k]) for k in range(len(q))]).ravel()
    assert np.max(np.abs(W @ reg.cad - tau)) <= 1e-10 * np.max(np.abs(tau))
    assert len(base.combinations()) == base.rank


def test_compiled_regressor_computes_what_casadi_does(planar2_model):
    from modelgen.analysis.identification import compiled_regressor

    reg = identification_regressor(planar2_model)
    fast = compiled_regressor(reg)
    assert fast.function is not reg.function  # gcc is on every machine the suite runs on
    q, qd, qdd = random_motor_states(planar2_model.robot, 64, seed=8)
    a, b = reg.evaluate(q, qd, qdd), fast.evaluate(q, qd, qdd)
    assert np.max(np.abs(a - b)) <= 1e-13 * np.max(np.abs(a))


def test_planar2_base_parameters_are_the_textbook_combinations():
    """A direct-drive two-link arm in a vertical plane: link 2's mass moves link 1 only through the
    first moment m2 L1 (L1 = 1 m) and the inertia m2 L1^2 about joint 1 (with the rotor's I_r1)."""
    reg = identification_regressor(api.derive(load_robot("planar2")).model)
    combos = set(base_parameters(reg).combinations())
    assert "mx_link1 + 1 m_link2" in combos
    assert any(c.startswith(("rotor_inertia_q1", "Izz_link1")) and "m_link2" in c for c in combos), combos


def _evaluate_combination(text: str, env: dict[str, float]) -> float:
    """A combination's text read back: terms joined by + and -, factors by spaces, "/ x" divides,
    "x^2" squares; names from ``env``, anything else a number."""
    total, sign, term, divide = 0.0, 1.0, 1.0, False
    for tok in text.split():
        if tok in ("+", "-"):
            total, sign, term = total + sign * term, 1.0 if tok == "+" else -1.0, 1.0
            continue
        if tok == "/":
            divide = True
            continue
        name, _, power = tok.partition("^")
        v = (env[name] if name in env else float(name)) ** (int(power) if power else 1)
        term, divide = (term / v if divide else term * v), False
    return total + sign * term


@pytest.mark.parametrize("robot_name", ["planar2", "sprinta"])
def test_combinations_in_the_descriptions_lengths_are_the_numeric_ones(robot_name):
    """Each coefficient written in the description's lengths (where one product of them fits, of the
    dimension the units leave) evaluates, read back by SymPy, to the numeric combination's value."""
    from modelgen.model.base_parameters import description_lengths

    robot = load_robot(robot_name)
    reg = identification_regressor(api.derive(robot).model)
    base = base_parameters(reg)
    lengths = description_lengths(robot)
    symbolic = base.symbolic_combinations(lengths)
    rng = np.random.default_rng(4)
    delta = rng.normal(size=len(reg.cad))
    values = dict(zip(reg.names, delta))
    beta = base.values(delta)
    written = 0
    for text, b in zip(symbolic, beta):
        assert _evaluate_combination(text, {**lengths, **values}) == pytest.approx(b, rel=1e-8, abs=1e-12), text
        written += any(n in text for n in lengths)
    if robot_name == "planar2":  # the textbook pair, L1 = link2.x = 1 m
        assert "mx_link1 + link2.x m_link2" in symbolic
        assert any("link2.x^2 m_link2" in t and "Izz_link1" in t for t in symbolic), symbolic
    else:  # the forearm's 0.4 m: its first moment, its inertia about the shoulder, mz over the length
        assert "mx_humerus + forearm.x m_forearm" in symbolic
        assert written >= 6, symbolic


def _robots_folder() -> Path:
    dist = importlib.metadata.distribution("example-robot-data")
    return Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))


def test_regressor_equals_pinocchios_on_the_ur5(tmp_path):
    pin = pytest.importorskip("pinocchio")
    urdf = _robots_folder() / "ur_description/urdf/ur5_robot.urdf"
    (tmp_path / "ur5.toml").write_text(
        f'[robot]\nname = "ur5"\ngravity = 9.81\n[urdf]\nfile = "{urdf}"\ntip = "tool0"\nsnap = false\n'
    )
    robot = load_robot(tmp_path / "ur5.toml")
    Y, _, names = api.derive(robot).model.parameter_regressor()
    model = pin.buildModelFromUrdf(str(urdf))
    data = model.createData()
    bodies = [b.name for b in robot.data.bodies]
    order = ["m", "mx", "my", "mz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz"]  # Pinocchio's dynamic parameters
    cols = []
    for name in names:
        kind, _, body = name.partition("_")
        cols.append(10 * bodies.index(body) + order.index(kind))
    others = [j for j in range(10 * len(bodies)) if j not in cols]
    rng = np.random.default_rng(5)
    worst = unused = 0.0
    for _ in range(1000):
        q, v, a = rng.uniform(-np.pi, np.pi, 6), rng.uniform(-3, 3, 6), rng.uniform(-10, 10, 6)
        Yp = pin.computeJointTorqueRegressor(model, data, q, v, a)
        Yo = np.array(Y(q, v, v, a))
        scale = max(float(np.max(np.abs(Yp))), 1.0)
        worst = max(worst, float(np.max(np.abs(Yo - Yp[:, cols]))) / scale)
        unused = max(unused, float(np.max(np.abs(Yp[:, others]), initial=0.0)) / scale)
    assert worst < 1e-10, worst
    assert unused < 1e-10, unused  # what our regressor leaves out moves nothing in Pinocchio's either


def test_designed_excitation_is_better_conditioned_than_random_ones_and_within_the_limits(planar2_model):
    options = ExcitationOptions(harmonics=4, starts=1, seed=2)
    design = design_excitation(planar2_model, options)
    assert design.condition < design.random_condition, (design.condition, design.random_conditions)
    robot = planar2_model.robot
    t = np.linspace(0, options.period_s, 5001)
    q, qd, qdd = design.trajectory.evaluate(t)
    assert np.max(np.abs(qd[0])) < 1e-12 and np.max(np.abs(qdd[0])) < 1e-9  # starts at rest
    r = robot.joint_ranges
    assert np.all((q >= r[:, 0]) & (q <= r[:, 1]))  # direct drives: joint = motor angle
    assert np.all(np.abs(qd) <= robot.velocity_limits * (options.velocity_share + 1e-3))
    # the CSV is a user test the simulator reads
    from modelgen.sim.user_trajectory import read_csv_trajectory

    path = Path(__file__).parent / "_excitation_tmp.csv"
    try:
        path.write_text(design.trajectory.csv(robot, 1e-2))
        traj = read_csv_trajectory(robot, path)
    finally:
        path.unlink(missing_ok=True)
    q_back = design.trajectory.evaluate(traj.t)[0]
    assert np.max(np.abs(traj.q - q_back)) < 1e-6


def test_excitation_problem_margins_catch_a_torque_limit(planar2_model):
    """The torque share is a limit the design honours: at a share below what gravity alone needs
    holding the arm out, no point of any trajectory has every margin positive."""
    prob = ExcitationProblem(planar2_model, ExcitationOptions(harmonics=2, torque_share=0.05, samples=50))
    x = prob.random_point(np.random.default_rng(0))
    # the random point was scaled to the limits: either it met them or it shrank to the offset alone
    assert np.min(prob.margins(x)) >= -1e-9 or np.allclose(x.reshape(prob.n, -1)[:, 1:], 0.0)


SEEDS = 20


@pytest.fixture(scope="module")
def simulated_identifications(sprinta_study):
    """20 identifications of the SPRINTA from simulated logs of its reference plant: each seed a new
    physically consistent 20 % parameter error (every body's mass, COG coordinates and inertia
    scaled by U(0.8, 1.2)), the calibrated profile's friction, encoder quantisation and its 0.5 counts
    of noise (its amplifier, delay and torque drop left out: the log's torque is the command the drive
    holds over each sample, identified with half a sample of delay), 0.2 % of the limit of torque
    noise, 20 s of a designed excitation; the held-out log is 10 s of another design."""
    study = sprinta_study
    model = study.model
    calibrated = study.plant_file.profile("calibrated")
    friction = calibrated.friction
    profile = PlantProfile("identification", friction=friction, encoder_noise_counts=calibrated.encoder_noise_counts)
    reg = identification_regressor(model, smoothing=friction.smoothing)
    base = base_parameters(reg)
    design = design_excitation(model, ExcitationOptions(starts=1, samples=100))
    held_out = design_excitation(model, ExcitationOptions(starts=1, samples=100, seed=7, harmonics=3))
    Ts = study.controller("computed_torque", "full").sample_period
    options = FilterOptions(cutoff_hz=10.0, torque_delay_s=Ts / 2)
    out = []
    for seed in range(SEEDS):
        truth = perturbed_parameters(study.robot, np.random.default_rng(100 + seed))
        true_full = np.array([truth.get(c.name, v) for c, v in zip(reg.columns, reg.cad)])
        for k, c in enumerate(reg.columns):
            if c.kind == "viscous_friction":
                true_full[k] = friction.viscous[c.motor]
            elif c.kind == "coulomb_friction":
                true_full[k] = friction.coulomb[c.motor]
        log = simulated_log(study, design.trajectory, profile, truth, seed)
        ident = identify(model, log, options, reg=reg)
        held = simulated_log(study, held_out.trajectory, profile, truth, seed + 1000, SimulatedLogging(periods=1))
        # the torque the drive applied: what the log's torque noise alone leaves after the filtering
        clean = dataclasses.replace(held, tau=held.tau_applied)
        tau_noisy, tau_clean = (prepare(reg, x, options)[2] for x in (held, clean))
        floor = np.sqrt(np.mean((tau_noisy - tau_clean) ** 2, axis=0))
        out.append((true_full, base.values(true_full), ident, validate(ident, held), floor))
    return reg, base, out


def test_simulated_identification(simulated_identifications):
    """The base parameters within their 3-sigma intervals in at least 90 % of the seeds (each
    parameter; measured 95-100 %), friction within 10 % or 0.1 % of its motor's limit, whichever is
    larger (measured 1.4 % at worst on a plant with every term far from zero), the held-out torque
    error at least 100 times below the CAD model's (which has no friction) or, where the log's torque
    noise alone leaves more than that (the elbow: its 0.02 N m of noise is 0.0035 N m rms after the
    10 Hz low-pass, a 118th of the CAD model's error), within 1.2 times that noise, and the physically
    consistent estimate within its constraints and no more than 10 % worse than least squares on the
    held-out log (measured 4 % at worst)."""
    reg, base, runs = simulated_identifications
    inside = np.array([np.abs(ident.ols.values - beta) <= 3 * ident.ols.std for _, beta, ident, _, _ in runs])
    per_parameter = inside.mean(axis=0)
    assert np.all(per_parameter >= 0.9), "; ".join(f"{n} {p:.2f}" for n, p in zip(base.names, per_parameter))
    # a fitted friction may be zero (the calibrated profile's waist and elbow Coulomb terms are), where
    # a relative error means nothing: there the error is judged against 0.1 % of the motor's limit
    limits, columns = reg.robot.torque_limits, {c.name: c for c in reg.columns}
    for _, beta, ident, check, floor in runs:
        for k, name in enumerate(base.names):
            if name.startswith(("viscous_friction", "coulomb_friction")):
                floor = 1e-3 * limits[columns[name].motor]
                assert abs(ident.ols.values[k] - beta[k]) <= max(0.1 * abs(beta[k]), floor), (
                    name, ident.ols.values[k], beta[k]
                )  # fmt: skip
        # measured over the 20 seeds: at least 272, 549 and 98.7 times below the CAD model's (waist,
        # shoulder, elbow); the elbow's error at most 1.28 times its noise floor
        assert np.all(check.rms["ols"] <= np.maximum(check.rms["cad"] / 100, 1.2 * floor)), (check.rms, floor)
        assert np.all(check.rms["physical"] <= 1.1 * check.rms["ols"]), check.rms
        for body, p in ident.physical.full.items():
            m, h = p[0], p[1:4]
            Ixx, Ixy, Ixz, Iyy, Iyz, Izz = p[4:]
            inertia = np.array([[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]])
            J = np.zeros((4, 4))
            J[:3, :3] = 0.5 * np.trace(inertia) * np.eye(3) - inertia
            J[:3, 3] = J[3, :3] = h
            J[3, 3] = m
            assert m > 0
            assert np.min(np.linalg.eigvalsh(J)) >= -1e-7 * np.max(np.abs(J)), (body, np.linalg.eigvalsh(J))
        for c, v in zip(reg.columns, ident.physical.values):
            if c.motor is not None and c.kind != "offset":
                assert v >= -1e-8, (c.name, v)


def _overlay(tmp_path: Path, text: str) -> Path:
    for f in ("planar2.toml", "planar2.controllers.toml", "planar2.study.toml"):
        src = Path(api.__file__).parent / "description" / "robots" / f
        (tmp_path / f).write_bytes(src.read_bytes())
    path = tmp_path / "planar2.identified.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def one_identification(planar2):
    study = api.study(planar2)
    design = design_excitation(study.model, ExcitationOptions(starts=1, harmonics=3))
    profile = PlantProfile("identification", friction=Friction((5.0, 3.0), (2.0, 1.0)), encoder_noise_counts=0.5)
    reg = identification_regressor(study.model)
    truth = {c.name: 1.15 * v for c, v in zip(reg.columns, reg.cad) if c.body}
    log = simulated_log(study, design.trajectory, profile, truth, 0)
    return study, log, identify(study.model, log)


def test_overlay_reads_back_into_the_identified_parameters(one_identification, tmp_path):
    study, _, ident = one_identification
    path = _overlay(tmp_path, overlay_text(ident, "planar2.toml", "planar2_id"))
    robot = load_robot(path)
    assert robot.name == "planar2_id" and robot.source.base is not None
    assert robot.source.companion("controllers")[1] == tmp_path / "planar2.controllers.toml"  # the description's
    back = identification_regressor(api.derive(robot).model)
    assert back.names == ident.regressor.names
    from modelgen.analysis.identification import insignificant_motor_terms

    zero = insignificant_motor_terms(ident)
    assert "rotor_inertia_q2" in zero  # the truth has none; its estimate is within 3 sd of 0
    for c, v_back, v in zip(back.columns, back.cad, ident.physical.values):
        if c.kind == "offset":  # a sensor's bias: not a property of the robot, not in the overlay
            continue
        assert v_back == (0.0 if c.name in zero else pytest.approx(v, rel=1e-9, abs=1e-12)), c.name
    # and every command takes it: the C is generated from the identified numbers
    result = CliRunner().invoke(main, ["generate", str(path), "--out", str(tmp_path / "gen")])
    assert result.exit_code == 0, result.output
    assert "planar2_id_inverse_dynamics" in (tmp_path / "gen" / "planar2_id.h").read_text()


def test_overlay_errors_name_the_file_and_field(tmp_path):
    base = '[overlay]\ndescription = "planar2.toml"\n'
    bad_body = _overlay(
        tmp_path,
        base + '[[bodies]]\nname = "link3"\nmass = 1.0\ncog = [0, 0, 0]\ninertia = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n',
    )
    with pytest.raises(DescriptionError) as exc:
        load_robot(bad_body)
    assert exc.value.field == "bodies[0].name" and "did you mean 'link2'" in str(exc.value)
    stale = _overlay(tmp_path, base + f'description_sha256 = "{"0" * 64}"\n')
    with pytest.raises(DescriptionError, match="has changed since the overlay was written"):
        load_robot(stale)
    missing = _overlay(tmp_path, '[overlay]\ndescription = "nowhere.toml"\n')
    with pytest.raises(DescriptionError) as exc:
        load_robot(missing)
    assert exc.value.field == "overlay.description"
    negative = _overlay(tmp_path, base + '[[motors]]\nname = "q1"\nviscous_friction = "a lot"\n')
    with pytest.raises(DescriptionError):
        load_robot(negative)
    (tmp_path / "broken.toml").write_text("[robot\n")
    broken = _overlay(tmp_path, '[overlay]\ndescription = "broken.toml"\n')
    with pytest.raises(DescriptionError, match="is not valid TOML"):  # one line naming the file, no traceback
        load_robot(broken)
    with pytest.raises(DescriptionError):  # an overlay is not parsed from bytes without its folder's description
        parse_robot(b'[overlay]\ndescription = "../../etc/passwd"\n', str(tmp_path / "x.toml"))


def test_identify_and_validate_commands(one_identification, tmp_path):
    study, log, _ = one_identification
    _overlay(tmp_path, "")
    (tmp_path / "planar2.identified.toml").unlink()
    log_path = tmp_path / "log.csv"
    log_path.write_text(log.csv(study.robot))
    runner = CliRunner()
    result = runner.invoke(main, ["identify", str(tmp_path / "planar2.toml"), str(log_path)])
    assert result.exit_code == 0, result.output
    overlay = tmp_path / "planar2.identified.toml"
    assert overlay.exists() and (tmp_path / "planar2.identified.json").exists()
    record = json.loads((tmp_path / "planar2.identified.json").read_text())
    assert record["rank"] == len(record["base_parameters"]) and record["physical"]["solver"].startswith("Clarabel")
    result = runner.invoke(main, ["validate", str(overlay), str(log_path), "--json", str(tmp_path / "v.json")])
    assert result.exit_code == 0, result.output
    errors = json.loads((tmp_path / "v.json").read_text())["rms_torque_error"]
    assert all(p < c for p, c in zip(errors["physical"], errors["cad"])), errors
    # the base regressor's C equals the Python regressor's base columns
    from modelgen.verify.c_library import CLibrary, compile_shared

    pkg = tmp_path / "planar2_base_regressor"
    lib = CLibrary(compile_shared(pkg, tmp_path / "build"), pkg / "manifest.json")
    reg = identification_regressor(study.model)
    base = base_parameters(reg)
    q, qd, qdd = random_motor_states(study.robot, 50, seed=4)
    for k in range(50):
        status, (W,) = lib.call("planar2_base_regressor", "double", q[k], qd[k], qdd[k])
        assert status == 0
        expect = base.regressor(reg.evaluate(q[k : k + 1], qd[k : k + 1], qdd[k : k + 1])).ravel()
        assert np.max(np.abs(W - expect)) <= 1e-12 * max(1.0, float(np.max(np.abs(expect))))
    # a bad log: one line naming the file, row and column; nothing written
    bad = tmp_path / "bad.csv"
    bad.write_text("t,q1,q2,q1.tau,q2.tau\n0,0,0,0,0\n0.001,0,0,x,0\n0.002,0,0,0,0\n")
    out = tmp_path / "never.toml"
    result = runner.invoke(main, ["identify", str(tmp_path / "planar2.toml"), str(bad), "--out", str(out)])
    assert result.exit_code == 2 and "row 3, column q1.tau" in result.output and "Traceback" not in result.output
    assert not out.exists()
    # the report of the overlay shows the identification and the held-out errors
    result = runner.invoke(main, ["report", str(overlay), "--no-budgets", "--out", str(tmp_path / "rep")])
    assert result.exit_code == 0, result.output
    data = json.loads((tmp_path / "rep" / "report.json").read_text())
    assert data["identification"]["identification"]["rank"] == record["rank"]
    assert data["identification"]["validation"]["rms_torque_error"] == errors
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "## Parameter identification" in md and "RMS torque error on the held-out log" in md
    from modelgen.report.plots import png_overlaps

    assert png_overlaps((tmp_path / "rep" / "figures" / "identification_torques.png").read_bytes()) == []
    # logged velocities and accelerations are read and used (here: differences of the log's positions,
    # so the estimates stay close to those that differentiate the filtered positions)
    names = study.robot.motor_names
    qd_log = np.gradient(log.q, log.t, axis=0)
    qdd_log = np.gradient(qd_log, log.t, axis=0)
    head = ["t", *names, *(f"{m}.tau" for m in names), *(f"{m}.vel" for m in names), *(f"{m}.acc" for m in names)]
    lines = [",".join(head)] + [
        ",".join(f"{v:.12g}" for v in (log.t[k], *log.q[k], *log.tau[k], *qd_log[k], *qdd_log[k]))
        for k in range(len(log.t))
    ]
    vel_path = tmp_path / "with_vel.csv"
    vel_path.write_text("\n".join(lines) + "\n")
    with_vel = read_log(study.robot, vel_path)
    assert with_vel.qd is not None and np.allclose(with_vel.qdd, qdd_log, rtol=1e-10, atol=1e-9)
    a, b = identify(study.model, with_vel), identify(study.model, read_log(study.robot, log_path))
    assert np.all(np.abs(a.ols.values - b.ols.values) <= 5 * b.ols.std + 1e-3 * np.abs(b.ols.values))
    bad_vel = tmp_path / "vel.csv"
    bad_vel.write_text("t,q1,q2,q1.tau,q2.tau,q1.vel\n0,0,0,0,0,0\n0.001,0,0,0,0,0\n0.002,0,0,0,0,0\n")
    with pytest.raises(DescriptionError, match="give a vel column for every motor"):
        read_log(study.robot, bad_vel)
    # read_log takes what it wrote
    back = read_log(study.robot, log_path)
    assert np.allclose(back.q, log.q, rtol=1e-11) and np.allclose(back.tau, log.tau, rtol=1e-11)
