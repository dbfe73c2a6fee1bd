"""The vibration study (issue 23): the torsional mode's frequency and damping ratio as calibration
parameters, the plant file's [vibration] plan, and the study's verdict computed from its numbers."""

import math

import numpy as np
import pytest

from modelgen.analysis.calibration import FITTERS, Entry, apply, arm_inertia, mode_of, mode_spring
from modelgen.description.plant_file import FitParameter, PlantProfile, Torsion, VibrationPlan, parse_plant
from modelgen.errors import DescriptionError, ModelgenError

PLAN = """
[vibration]
rotor_inertia = [0.01, 0.002]
start_frequency_hz = 20.0
start_damping_ratio = 0.1
frequency_hz = [2.0, 200.0]
damping_ratio = [0.01, 1.0]
sweep_motor = 2
sweep_hz = [5.0, 50.0]
"""


def test_a_mode_is_the_two_inertia_systems_eigenfrequency():
    """mode_spring and mode_of are inverses, and the frequency is the undamped eigenfrequency of rotor
    and arm on the spring (numpy's eigenvalues of M^-1 K), the damping ratio that of the state matrix."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        f, z = rng.uniform(2, 300), rng.uniform(0.01, 0.9)
        rotor, arm = rng.uniform(1e-4, 0.5), rng.uniform(1e-3, 2.0)
        k, c = mode_spring(f, z, rotor, arm)
        assert mode_of(k, c, rotor, arm) == pytest.approx((f, z), rel=1e-12)
        M, K, C = np.diag([rotor, arm]), k * np.array([[1, -1], [-1, 1]]), c * np.array([[1, -1], [-1, 1]])
        w2 = max(np.linalg.eigvals(np.linalg.solve(M, K)).real)
        assert math.sqrt(w2) / (2 * math.pi) == pytest.approx(f, rel=1e-9)
        A = np.block([[np.zeros((2, 2)), np.eye(2)], [-np.linalg.solve(M, K), -np.linalg.solve(M, C)]])
        lam = max(np.linalg.eigvals(A), key=abs)  # the oscillating pair (the other two: rigid motion)
        assert -lam.real / abs(lam) == pytest.approx(z, rel=1e-6)


def test_the_torsion_fit_kinds_set_one_drive_and_read_back(planar2):
    """Setting a drive's frequency keeps its damping ratio and the other drive's mode; setting the ratio
    keeps the frequency; each kind reads back the value it set (planar2, not the SPRINTA)."""
    from modelgen.analysis.study import Study

    study = Study(planar2)
    arm = arm_inertia(study)
    plan = parse_plant(PLAN, "my.plant.toml", 2).vibration
    springs = [mode_spring(20.0, 0.1, r, a) for r, a in zip(plan.rotor_inertia, arm)]
    start = PlantProfile(
        "m", torsion=Torsion(tuple(k for k, _ in springs), tuple(c for _, c in springs), plan.rotor_inertia)
    )
    params = (
        FitParameter("torsion_frequency_hz", 2.0, 200.0, motor=1),
        FitParameter("torsion_damping_ratio", 0.01, 1.0, motor=1),
    )
    gains = study.default_gains
    profile, _ = apply(study, start, gains, "pid", params[:1], [55.0])
    t = profile.torsion
    assert mode_of(t.stiffness[1], t.damping[1], t.motor_inertia[1], arm[1]) == pytest.approx((55.0, 0.1), rel=1e-12)
    assert (t.stiffness[0], t.damping[0]) == start.torsion.stiffness[:1] + start.torsion.damping[:1]
    profile, _ = apply(study, start, gains, "pid", params, [55.0, 0.4])
    for p, v in zip(params, (55.0, 0.4)):
        assert FITTERS[p.kind].read(p, profile, start, gains, "pid", study) == pytest.approx(v, rel=1e-12)
    with pytest.raises(ModelgenError, match="needs a torsion element"):
        apply(study, PlantProfile("bare"), gains, "pid", params, [55.0, 0.4])


def test_the_vibration_plan_is_read_and_checked():
    plan = parse_plant(PLAN, "my.plant.toml", 2).vibration
    assert plan == VibrationPlan((0.01, 0.002), 20.0, 0.1, (2.0, 200.0), (0.01, 1.0), 1, (5.0, 50.0))
    bad = [
        (PLAN.replace("sweep_motor = 2", "sweep_motor = 3"), "vibration.sweep_motor"),
        (PLAN.replace("start_frequency_hz = 20.0", "start_frequency_hz = 500.0"), "vibration.start_frequency_hz"),
        (PLAN.replace("damping_ratio = [0.01, 1.0]", "damping_ratio = [0.5, 0.2]"), "vibration.damping_ratio"),
        (PLAN.replace("rotor_inertia = [0.01, 0.002]", "rotor_inertia = [0.01]"), "vibration.rotor_inertia"),
        (PLAN + "modes = 2\n", "vibration.modes"),
    ]
    for text, field in bad:
        with pytest.raises(DescriptionError) as info:
            parse_plant(text, "my.plant.toml", 2)
        assert field in str(info.value) and "my.plant.toml" in str(info.value), (field, str(info.value))


def test_the_verdict_follows_the_swept_ratios(sprinta_study):
    """The summary's verdict is computed: a sweep point within the stated factor of the measured
    ratio on every test is named; without one the lowest simulated ratio is."""
    from modelgen.analysis.calibration import Calibration, CalibrationPlan, Fit
    from modelgen.analysis.vibration import RATIO_MATCH, ModeFit, SweepPoint, vibration_body

    tests = list(sprinta_study.study_plan.tests)
    plan = sprinta_study.plant_file.vibration
    fit = Fit("trapezoidal", {}, 0.3, [Entry("t", "max", 0, 1.0, 1.0)], converged=True)
    cal = Calibration(CalibrationPlan("calibrated", ()), [fit], fit, PlantProfile("c"), sprinta_study.default_gains, 21)
    fitted = ModeFit(cal, [], 0.31, 0.01, 0.02, [30.0, 30.0, 30.0], [0.1, 0.1, 0.1])
    measured = {t: 0.4 for t in tests}

    def body(ratios):
        points = [SweepPoint(f, 0.3, {}, {t: r for t in tests}) for f, r in ratios]
        return vibration_body(sprinta_study, plan, fitted, points, ("controller1", "controller2"), measured)

    far = body([(10.0, 0.97), (50.0, 0.9)])
    assert far["matching_hz"] == [] and "At no swept frequency" in far["verdict"] and "lowest 0.90" in far["verdict"]
    near = body([(10.0, 0.97), (50.0, 0.4 * RATIO_MATCH * 0.99)])
    assert near["matching_hz"] == [50.0] and near["verdict"].startswith("At 50 Hz")
    assert "NOT decided by the data" in near["summary"][1]  # 0.01 +- 0.02 does not ask for the modes


def test_the_report_shows_a_stored_vibration_study(sprinta, sprinta_study, tmp_path):
    """The record is written, read back checked, and the report's section tabulates every swept
    frequency beside the measured ratio and states the verdict."""
    from modelgen.analysis.calibration import Calibration, CalibrationPlan, Fit
    from modelgen.analysis.records import read_records, record, write_record
    from modelgen.analysis.vibration import ModeFit, SweepPoint, vibration_body
    from modelgen.report.document import _study_sections

    tests = list(sprinta_study.study_plan.tests)
    plan = sprinta_study.plant_file.vibration
    fit = Fit("trapezoidal", {}, 0.3, [], converged=False)
    cal = Calibration(CalibrationPlan("calibrated", ()), [fit], fit, PlantProfile("c"), sprinta_study.default_gains, 21)
    fitted = ModeFit(cal, [], 0.5, 0.2, 0.05, [30.0, 40.0, 50.0], [0.1, 0.2, 0.3])
    points = [SweepPoint(f, 0.3 + f / 1000, {}, {t: 0.9 + i / 100 for i, t in enumerate(tests)}) for f in (5.0, 50.0)]
    measured = {t: 0.4 for t in tests}
    body = vibration_body(sprinta_study, plan, fitted, points, ("controller1", "controller2"), measured)
    write_record(record("vibration", sprinta_study, sprinta_study.study_plant.name, body), tmp_path / "vibration.json")
    records, notes = read_records(tmp_path, sprinta.hash)
    (sec,) = _study_sections(sprinta, records, notes)
    rows = sec.tables[0].rows
    assert [r[0] for r in rows] == ["5", "50", "measured"] and rows[1][2:] == ["0.90", "0.91", "0.92"]
    assert "asks for the modes" in sec.text[0] and "q3 50 Hz" in sec.text[0]  # 0.2 > 2 x 0.05
    assert sec.text[1] == body["verdict"] and sec.figures[0].png.startswith(b"\x89PNG")
    # the record says what ran: plant, footing, time scaling, gains, engine
    assert (
        f"engine {sprinta_study.engine.value}" in sec.text[0]
        and f"{records['vibration']['runs']['time_scaling']} time scaling" in sec.text[0]
    )
