"""Batches of closed-loop runs: serial and on a Dask LocalCluster give the same results; a worker
killed mid-study loses and duplicates nothing; an interrupted study resumes from its store."""

import json
import os

import pytest

from modelgen.analysis.batch import ResultStore, run_batch, run_spec
from modelgen.description.plant_file import PlantProfile, Torsion

distributed = pytest.importorskip("distributed")

PLANT = PlantProfile("noisy", encoder_noise_counts=2.0, delay_fraction=0.5)


# the store, the cluster and the resumption do not depend on what computes a run: these tests run
# the loop in C (the circle in 0.3 s, not 2.5); the engines' agreement is tested below
ENGINE = "c"


def _specs(study, seeds):
    return [run_spec(study, "pid", "circle", PLANT, seed=s, engine=ENGINE) for s in seeds]


@pytest.fixture(scope="module")
def cluster():
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as c:
        with Client(c) as client:
            yield client


@pytest.fixture(scope="module")
def serial(sprinta_study, tmp_path_factory):
    store = ResultStore(tmp_path_factory.mktemp("serial"))
    report = run_batch(_specs(sprinta_study, range(4)), store)
    assert (report.ran, report.reused) == (4, 0)
    return report.results


def test_cluster_gives_the_serial_results(sprinta_study, serial, cluster, tmp_path):
    report = run_batch(_specs(sprinta_study, range(4)), ResultStore(tmp_path), cluster)
    assert report.ran == 4
    assert json.dumps(report.results, sort_keys=True) == json.dumps(serial, sort_keys=True)
    # the seed matters: different noise, different errors
    assert len({json.dumps(r["abs_error_integral_counts_s"]) for r in serial}) == 4


def test_interrupted_study_resumes_from_its_store(sprinta_study, serial, tmp_path):
    store = ResultStore(tmp_path)
    first = run_batch(_specs(sprinta_study, range(2)), store)  # "interrupted" after two runs
    assert (first.ran, first.reused) == (2, 0)
    again = run_batch(_specs(sprinta_study, range(4)), store)
    assert (again.ran, again.reused) == (2, 2)
    assert json.dumps(again.results, sort_keys=True) == json.dumps(serial, sort_keys=True)
    assert len(store.keys()) == 4


def test_killed_worker_loses_and_duplicates_nothing(sprinta_study, serial, cluster, tmp_path):
    from distributed import as_completed

    from modelgen.analysis.batch import execute_and_store, step_package

    store = ResultStore(tmp_path)
    specs = _specs(sprinta_study, range(4))
    package = step_package(specs[0])  # one law: one package for the four seeds
    futures = [
        cluster.submit(execute_and_store, s, str(store.folder), package, key=f"kill-{s.key}", pure=False) for s in specs
    ]
    done = as_completed(futures)
    next(done).result()  # one run is stored; kill a worker while the others run
    victim = next(iter(cluster.scheduler_info()["workers"]))
    try:
        cluster.run(os._exit, 1, workers=[victim])
    except Exception:  # noqa: BLE001 - the worker dies before it can answer
        pass
    for fut in done:
        fut.result()
    assert store.keys() == {s.key for s in specs}  # one file per run: none lost, none twice
    report = run_batch(specs, store)
    assert report.ran == 0
    assert json.dumps(report.results, sort_keys=True) == json.dumps(serial, sort_keys=True)


def _c_specs(study, seeds, engine):
    return [run_spec(study, c, "circle", PLANT, seed=s, engine=engine) for c in ("pid", "controller2") for s in seeds]


def test_generated_c_engine_runs_as_the_casadi_engine_and_ships_to_workers(
    sprinta_study, cluster, tmp_path, monkeypatch
):
    """The generated C step (compiled by each worker from the shipped source, cached by content hash)
    gives the CasADi step's metrics: both are the same law in double precision, so the two loops
    differ only by rounding, which could flip one command count and is not seen at the metrics'
    printed precision; and the cluster gives the serial C-engine results."""
    monkeypatch.setenv("MODELGEN_CACHE", str(tmp_path / "cache"))  # a cold package cache
    casadi = run_batch(_c_specs(sprinta_study, (0, 1), "python"), ResultStore(tmp_path / "a")).results
    serial = run_batch(_c_specs(sprinta_study, (0, 1), "c"), ResultStore(tmp_path / "b"))
    on_cluster = run_batch(_c_specs(sprinta_study, (0, 1), "c"), ResultStore(tmp_path / "c"), cluster)
    assert serial.ran == on_cluster.ran == 4
    assert json.dumps(on_cluster.results, sort_keys=True) == json.dumps(serial.results, sort_keys=True)
    for a, b in zip(casadi, serial.results):
        for key in ("abs_error_max_counts", "abs_error_integral_counts_s"):
            assert b[key] == pytest.approx(a[key], rel=1e-9), key
    # the keys differ by engine, and the CasADi engine's keys are those of specs without one
    assert {s.key for s in _c_specs(sprinta_study, (0,), "c")}.isdisjoint(
        {s.key for s in _c_specs(sprinta_study, (0,), "python")}
    )
    from modelgen.analysis.study import Study

    python_study = Study(sprinta_study.robot, derived=sprinta_study.derived)  # the Python loop, the default
    assert run_spec(python_study, "pid", "circle", PLANT, seed=0).key == (
        run_spec(sprinta_study, "pid", "circle", PLANT, seed=0, engine="python").key
    )


TORSION = PlantProfile(
    "flexible",
    torsion=Torsion((2.0e4, 2.0e4, 2.0e3), (5.0, 5.0, 0.5), (0.01, 0.01, 0.001)),
    delay_fraction=0.3,
    encoder_noise_counts=1.0,
)


@pytest.mark.parametrize("profile", ["calibrated", "noisy", "flexible"])
def test_the_loop_in_c_computes_what_the_python_loop_computes(sprinta_study, profile, tmp_path, monkeypatch):
    """On a plant profile the C engine runs the whole loop in C (modelgen.sim.profile_loop); its
    metrics are those of the Python loop stepping the same generated C, to the last digit: the same
    noise stream, demand interpolation, rounding (half to even) and plant arithmetic. Covers
    friction and the current loop (calibrated), noise and delay (noisy), a torsional mode (flexible)."""
    from modelgen.analysis.batch import _gains, execute, step_package
    from modelgen.analysis.c_engine import CStep, load_package

    monkeypatch.setenv("MODELGEN_CACHE", str(tmp_path / "cache"))
    plant = {"calibrated": sprinta_study.study_plant, "noisy": PLANT, "flexible": TORSION}[profile]
    for controller, test in (("pid", "straight_line"), ("controller2", "circle")):
        spec = run_spec(sprinta_study, controller, test, plant, seed=5, engine="c")
        package = step_package(spec)
        in_c = execute(spec, package)
        ctl = sprinta_study.controller(spec.controller, spec.model, spec.model_scale, _gains(spec))
        python = sprinta_study.run(
            spec.request(_gains(spec)), keep=False, stepper=CStep(load_package(package), "sprinta", ctl)
        )
        c_prov = in_c.pop("provenance")
        py = json.loads(json.dumps(python.metrics))
        py_prov = py.pop("provenance")
        assert c_prov.pop("engine") == "c" and py_prov.pop("engine") == "python loop, generated double step"
        assert c_prov == py_prov  # the same plant, scaling, gains, model scale, step and seed recorded
        assert json.dumps(in_c, sort_keys=True) == json.dumps(py, sort_keys=True)


def test_a_coarser_plant_step_is_checked_before_a_monte_carlo_uses_it(sprinta_study, tmp_path):
    """--plant-dt: the recorded times stay those of the study's step (decimation scaled); a step at
    which the plant diverges is refused, saying so; one that changes a metric by more than 1 % on
    the study plant or the stiffest draw is refused; one that does not is used and its check goes
    into the record (Controller 2 on the straight line, the calibrated plant's 1.9 kHz current loop:
    5e-4 s diverges, 2e-4 s changes its integral |E| by 12 %, 5e-5 s by 0.23 %)."""
    from modelgen.analysis.montecarlo import Draws, monte_carlo, with_plant_step
    from modelgen.errors import ModelgenError

    cfg = with_plant_step(sprinta_study.comparison_config, 5e-5)
    base = sprinta_study.comparison_config
    assert cfg.plant_dt * cfg.decimation == pytest.approx(base.plant_dt * base.decimation)
    store = ResultStore(tmp_path)
    args = (sprinta_study, [("controller2", "simplified")], Draws(1, seed=4), store)
    with pytest.raises(ModelgenError, match=r"--plant-dt 0.0005: a check run failed at that step .*non-finite"):
        monte_carlo(*args, tests=("straight_line",), engine="c", plant_dt=5e-4)
    with pytest.raises(ModelgenError, match=r"--plant-dt 0.0002: changes .* by 12\.\d+ %"):
        monte_carlo(*args, tests=("straight_line",), engine="c", plant_dt=2e-4)
    summary = monte_carlo(*args, tests=("straight_line",), engine="c", plant_dt=5e-5)
    check = summary["step_check"]
    assert summary["plant_dt_s"] == 5e-5 and check["runs"] == 4
    assert check["largest_relative_change"] < check["tolerance"]


def test_a_changed_demand_is_a_new_key_and_a_bad_stored_result_is_recomputed(sprinta, sprinta_study, serial, tmp_path):
    """Issue 24: the store's key holds the demand itself, so a study file whose [trajectory] hold
    changed gets new runs, not the old ones; an empty, truncated or tampered stored result is not a
    result: the batch recomputes it (the same metrics) instead of failing."""
    import dataclasses

    from modelgen.analysis.study import Study

    spec = _specs(sprinta_study, [0])[0]
    plan = sprinta_study.study_plan
    longer = dataclasses.replace(plan, trajectory=dataclasses.replace(plan.trajectory, hold=plan.trajectory.hold + 2.0))
    other = Study(sprinta, plan=longer, derived=sprinta_study.derived)
    # the hold follows a point-to-point move (the circle is cyclic: its demand, and key, stay)
    assert (
        run_spec(other, "pid", "straight_line", PLANT).key != run_spec(sprinta_study, "pid", "straight_line", PLANT).key
    )
    assert run_spec(other, "pid", "circle", PLANT, seed=0, engine=ENGINE).key == spec.key
    store = ResultStore(tmp_path)
    run_batch([spec], store)
    path = store.path(spec.key)
    good = path.read_text()
    for broken in (
        "",
        good[: len(good) // 2],
        good.replace('"abs_error_max_counts": [', '"abs_error_max_counts": [1, '),
    ):
        path.write_text(broken)
        assert not store.has(spec.key)
        report = run_batch([spec], store)
        assert report.ran == 1 and json.dumps(report.results[0], sort_keys=True) == json.dumps(
            serial[0], sort_keys=True
        )
    assert not list(tmp_path.glob(".tmp-*"))


def test_montecarlo_takes_its_default_laws_from_the_robots_study_file(sprinta_study, tmp_path):
    """No law names written into the command: the SPRINTA's default is its study file's laws with
    the simplified model (pid, controller1, controller2, as before), planar2's its own four sliding
    laws, so `modelgen montecarlo planar2` runs without --controller."""
    from click.testing import CliRunner

    from modelgen.cli import main
    from modelgen.cli.study_commands import board_laws

    assert board_laws(sprinta_study) == ("pid", "controller1:simplified", "controller2:simplified")
    out = tmp_path / "mc.json"
    args = ["montecarlo", "planar2", "--runs", "1", "--workers", "0", "--store", str(tmp_path / "runs")]
    result = CliRunner().invoke(main, [*args, "--out", str(out)])
    assert result.exit_code == 0, result.output
    rows = json.loads(out.read_text())["rows"]
    assert {(r["controller"], r["model"]) for r in rows} == {
        (law, "simplified") for law in ("vsc_fixed", "vsc_indexed", "vsc_integral", "slotine_boundary")
    }
