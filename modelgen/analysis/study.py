"""Running simulations for a robot: one controller on one test, and the comparison its study file
names (for the SPRINTA, the thesis's tables 2-4 beside the real robot's measurements)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Literal, NotRequired, TypedDict

import numpy as np

from modelgen.control import Controller, build_controller, registry, spec
from modelgen.description import (
    Feedforward,
    Gains,
    Robot,
    StudyPlan,
    TrajectoryOptions,
    has_gains,
    load_gains,
    load_study,
)
from modelgen.description.plant_file import PlantFile, PlantProfile, load_plant
from modelgen.model.bundle import DerivedModel
from modelgen.model.interfaces import DynamicsModel
from modelgen.model.kinematics import KinematicChain
from modelgen.model.simplified import SimplifiedModel
from modelgen.model.spec import FunctionSpec
from modelgen.sim.engines import Engine
from modelgen.sim.plant import Plant, RigidPlant, SimulatedPlant
from modelgen.sim.simulation import RunMetrics, SimulationConfig, SimulationResult, Stepper, simulate
from modelgen.sim.trajectory import Trajectory, check_tests, make_trajectory

Progress = Callable[[str, str, str | None], None]
Footing = Literal["shared", "own"]
FOOTINGS: tuple[Footing, ...] = ("shared", "own")


@dataclass(frozen=True)
class PlannedRun:
    test: str
    controller: str
    model: Feedforward  # NONE for a law without one
    model_scale: float
    config: SimulationConfig

    @property
    def feedforward(self) -> str:
        """The model the law's step is built with."""
        return self.model.build_model


class ComparisonRow(TypedDict):
    """One run of a controller comparison as tables and records hold it (the same JSON as stored)."""

    test: str
    controller: str
    model: Feedforward
    metrics: RunMetrics
    thesis: dict[str, Any] | None  # the real robot's numbers for this run, where the study file has them
    model_scale: NotRequired[float]  # recorded for a robot without measurements
    footing: NotRequired[str]  # "shared" (every law at one bandwidth) or "own" (each law's own gains)


@dataclass(frozen=True)
class RunRequest:
    """One closed-loop run of a study: everything that determines it (and so its memo key)."""

    controller: str
    test: str
    model: str = "simplified"  # the model the law's step is built with (a law without feedforward ignores it)
    model_scale: float = 1.0
    config: SimulationConfig = SimulationConfig()
    gains: Gains | None = None  # default: the study's controller data
    time_scaling: str | None = None  # default: the study file's
    plant: PlantProfile | None = None  # default: the ideal, rigid plant
    theta: tuple[float, ...] | None = None  # the plant's parameters, if not the profile's
    seed: int = 0  # the plant's encoder noise


def run_provenance(request: RunRequest, gains: Gains, time_scaling: str, plant: str, engine: str) -> dict[str, Any]:
    """What a run ran, as every record states it: the plant profile, the demand's time scaling, the
    gains file and its content hash, the controller's feedback bandwidth read back through its tuning
    rule (:meth:`TuningRule.bandwidth`), the model scale, the plant step, the noise seed, the engine."""
    w = spec(request.controller).tuning.bandwidth(gains.tables.get(request.controller, {}))
    return {
        "plant": plant,
        "time_scaling": time_scaling or "(the test's own)",
        "gains": gains.source,
        "gains_sha256": gains.key,
        "bandwidth_rad_s": None if w is None else round(w, 4),
        "model_scale": request.model_scale,
        "plant_dt_s": request.config.plant_dt,
        "seed": request.seed,
        "engine": engine,
    }


@dataclass
class Study:
    """A robot with its model stages derived once and its runs memoised.

    ``gains`` and ``plan`` default to the data files that go with the robot's description."""

    robot: Robot
    gains: Gains | None = None
    plan: StudyPlan | None = None
    derived: DerivedModel | None = None  # the model stage's product (derived on first use if not given)
    plants: PlantFile | None = None  # the plant profiles (default: the file beside the description)
    plant_profile: str | None = None  # the comparison's plant (default: the plant file's study profile)
    # on a calibrated plant: "shared" runs every law at the study file's experiment bandwidth (equal
    # footing, the default); "own" at its own gains (the data file's, with the experiment's tables)
    footing: Footing = "shared"
    # what computes a run without a stepper: the Python loop with the CasADi step, or the whole loop
    # in C with the generated double step (Engine.C: the same numbers to rounding, several times faster)
    engine: Engine = Engine.PYTHON
    _runs: dict[tuple, SimulationResult] = field(default_factory=dict, init=False, repr=False)
    _step_packages: dict[tuple, dict[str, bytes]] = field(default_factory=dict, init=False, repr=False)
    _plants: dict[tuple, Plant] = field(default_factory=dict, init=False, repr=False)
    _rigid: dict[float, RigidPlant] = field(default_factory=dict, init=False, repr=False)
    _trajectories: dict[tuple[str, str], Trajectory] = field(default_factory=dict, init=False, repr=False)

    @property
    def study_plan(self) -> StudyPlan:
        """The robot's study file, its tests checked against the robot when read (a one-line error
        naming the file for a test that cannot run, for every command that reads it)."""
        if self.plan is None:
            plan = load_study(self.robot)
            check_tests(self.robot, plan.tests, plan.source)
            self.plan = plan
        return self.plan

    @property
    def plant_file(self) -> PlantFile:
        if self.plants is None:
            self.plants = load_plant(self.robot)
        return self.plants

    def experiment_gains(self, plant: PlantProfile | None, footing: Footing | None = None) -> Gains:
        """The gains a comparison on ``plant`` runs. On the ideal plant, the data file's. On another:
        with footing "shared" (the study's default) and an experiment bandwidth, every law's gains by
        its tuning rule at that one bandwidth (the data file's other fields kept); with "own", the data
        file's, with the study file's experiment gains (fitted by the calibration)."""
        gains = self.default_gains
        if plant is None or plant.is_ideal:
            return gains
        w = self.study_plan.experiment.bandwidth
        if self.applied_footing(plant, footing) == "shared":
            assert w is not None
            laws = registry()
            return self.shared_gains(gains, w, [n for n in gains.controllers if n in laws])
        for name, table in self.study_plan.experiment.gains.items():
            gains = gains.with_table(name, {**gains.table(name), **table}, note="experiment")
        return gains

    def applied_footing(self, plant: PlantProfile | None, footing: Footing | None = None) -> Footing:
        """The footing :meth:`experiment_gains` applies on ``plant``: "shared" only on a non-ideal plant
        of a study file with an experiment bandwidth; otherwise each law's own gains."""
        shared = plant is not None and not plant.is_ideal and self.study_plan.experiment.bandwidth is not None
        return "shared" if shared and (footing or self.footing) == "shared" else "own"

    def shared_gains(self, gains: Gains, omega: float, names: list[str]) -> Gains:
        """``gains`` with the tables of ``names`` by their laws' tuning rules at one bandwidth ``omega``
        (bound scale 1, the other fields kept): the equal-footing comparison's gains."""
        tables = {n: self.rule_table(n, omega, 1.0, gains.table(n)) for n in names}
        return gains.with_tables(tables, note=f"every law at the shared bandwidth w = {omega:.4g} rad/s")

    def rule_table(self, name: str, omega: float, scale: float, base: dict) -> dict:
        """Law ``name``'s data table at bandwidth ``omega`` and bound scale ``scale`` by its tuning rule
        on the eq. 96 average inertia (:meth:`TuningRule.table`); other fields kept from ``base``."""
        mass = self.family["eq96"].mass
        assert mass is not None, "eq. 96 has a constant M"
        return spec(name).tuning.table(np.diag(mass).tolist(), omega, scale, base)

    def experiment_scaling(self, plant: PlantProfile | None) -> str | None:
        """The time scaling a comparison on ``plant`` runs (the calibration's choice on a non-ideal plant)."""
        if plant is None or plant.is_ideal:
            return None
        return self.study_plan.experiment.time_scaling

    @property
    def study_plant(self) -> PlantProfile:
        """The plant the controller comparison runs on (the plant file's ``study_profile`` unless named)."""
        return self.plant_file.profile(self.plant_profile)

    def plant(self, profile: PlantProfile | None, plant_dt: float = 1e-5) -> SimulatedPlant:
        """The plant of a profile; for the ideal one (or None), the rigid model: the generated forward
        dynamics (:class:`RigidPlant`)."""
        if profile is None or profile.is_ideal:
            if plant_dt not in self._rigid:
                self._rigid[plant_dt] = RigidPlant(self.robot, self.specs, plant_dt)
            return self._rigid[plant_dt]
        key = (profile, plant_dt)
        if key not in self._plants:
            sibling = next((pl for (_, dt), pl in self._plants.items() if dt == plant_dt), None)
            self._plants[key] = (
                sibling.variant(profile) if sibling is not None else Plant(self.robot, self.model, profile, plant_dt)
            )
        return self._plants[key]

    @property
    def default_gains(self) -> Gains:
        """The study's controller data (the robot's own file unless given; an error if it has none)."""
        if self.gains is None:
            self.gains = load_gains(self.robot)
        return self.gains

    def __post_init__(self) -> None:
        if self.derived is None:
            self.derived = DerivedModel(self.robot)
        elif self.derived.robot is not self.robot:
            raise ValueError("the derived model is of another robot")

    @property
    def model(self) -> DynamicsModel:
        assert self.derived is not None
        return self.derived.model

    @property
    def family(self) -> dict[str, SimplifiedModel]:
        assert self.derived is not None
        return self.derived.family

    @property
    def specs(self) -> list[FunctionSpec]:
        assert self.derived is not None
        return self.derived.specs

    @cached_property
    def chain(self) -> KinematicChain:
        return KinematicChain(self.robot)

    def trajectory(self, name: str, time_scaling: str | None = None) -> Trajectory:
        """The test ``name`` timed as the study file says (or with another ``time_scaling``)."""
        key = self._trajectory_key(name, time_scaling)
        if key not in self._trajectories:
            self._trajectories[key] = make_trajectory(self.robot, name, self._trajectory_options(time_scaling))
        return self._trajectories[key]

    def _trajectory_options(self, time_scaling: str | None) -> TrajectoryOptions:
        options = self.study_plan.trajectory
        return options if time_scaling is None else options.with_scaling(time_scaling)

    def _trajectory_key(self, name: str, time_scaling: str | None) -> tuple[str, str]:
        return (name, self._trajectory_options(time_scaling).time_scaling)

    def controller(
        self, name: str, model: str = "simplified", model_scale: float = 1.0, gains: Gains | None = None
    ) -> Controller:
        return build_controller(
            self.robot,
            name,
            self.specs,
            self.family,
            gains or self.default_gains,
            model=model,
            model_scale=model_scale,
            symbolic_model=self.model,
        )

    def run(self, request: RunRequest, keep: bool = True, stepper: Stepper | None = None) -> SimulationResult:
        """One closed-loop simulation, memoised unless ``keep`` is false (the tables and reports reuse
        the same runs; a search's candidates are not kept). ``stepper``: the generated C step that
        computes the torques (never memoised)."""
        r = request
        gains = r.gains or self.default_gains
        plant = r.plant
        if plant is not None and plant.is_ideal and r.theta is None:
            plant = None  # the rigid plant: the generated forward dynamics
        traj = self.trajectory(r.test, r.time_scaling)
        # a run depends on its law's table only (the other tables and the file's name do not enter it)
        key = self._key(r)
        if key in self._runs and stepper is None:
            hit = self._runs[key]
            if hit.metrics["provenance"]["gains_sha256"] == gains.key:
                return hit
            # the same run under another file's name: its own provenance, the shared arrays
            engine = hit.metrics["provenance"]["engine"]
            provenance = run_provenance(r, gains, traj.time_scaling, hit.metrics["plant"], engine)
            return dataclasses.replace(hit, metrics={**hit.metrics, "provenance": provenance})
        ctl = self.controller(r.controller, r.model, r.model_scale, gains)
        if self.engine is Engine.C and stepper is None:
            from modelgen.analysis.c_engine import run_in_c, step_package, step_signature

            # the package's source is the law's step function: its gains' values go into the step's
            # parameter struct at run time, but a table's options (a zone measure, a Psi placement)
            # change the function, and a package of another table's function would run other code
            # on a parameter struct of another size
            pkey = (r.controller, r.model, r.model_scale, step_signature(ctl))
            if pkey not in self._step_packages:
                self._step_packages[pkey] = step_package(self, ctl)
            res = run_in_c(self, ctl, self._step_packages[pkey], dataclasses.replace(r, gains=gains, plant=plant))
        else:
            sim_plant = self.plant(plant, r.config.plant_dt)
            theta = None if r.theta is None else np.array(r.theta)
            res = simulate(self.robot, self.specs, ctl, traj, r.config, self.chain, sim_plant, theta, r.seed, stepper)
            res.metrics["plant"] = plant.name if plant is not None else "ideal"
            engine = "python" if stepper is None else str(getattr(stepper, "engine", type(stepper).__name__))
            res.metrics["provenance"] = run_provenance(r, gains, traj.time_scaling, res.metrics["plant"], engine)
        if keep and stepper is None:
            self._runs[key] = res
        return res

    def _key(self, r: RunRequest) -> tuple:
        gains = r.gains or self.default_gains
        plant = None if r.plant is not None and r.plant.is_ideal and r.theta is None else r.plant
        traj = self.trajectory(r.test, r.time_scaling)
        table = Gains("", {r.controller: gains.tables.get(r.controller)}).key
        return (r.controller, r.test, r.model, r.model_scale, r.config, table, traj.time_scaling, plant, r.theta,
                r.seed)  # fmt: skip

    def prefetch(
        self, requests: list[RunRequest], workers: int | None = None, progress: Callable[[], None] | None = None
    ) -> int:
        """Run the requests not yet memoised in ``workers`` forked processes (default: one per core),
        and memoise them as :meth:`run` would: each child runs the same code on a copy of this study,
        so the results are those of the serial loop, bit for bit (tests/test_closed_loop.py). Serial
        where fork is not available or one worker is asked for. Returns the runs computed."""
        import multiprocessing as mp
        import os
        from concurrent.futures import ProcessPoolExecutor, as_completed

        tick = progress or (lambda: None)
        parallel = (workers or os.cpu_count() or 1) > 1 and "fork" in mp.get_all_start_methods()
        demands = {self._trajectory_key(r.test, r.time_scaling): (r.test, r.time_scaling) for r in requests}
        missing = [d for k, d in demands.items() if k not in self._trajectories]
        global _FORKED
        if parallel and len(missing) > 1:
            # the demands first, in parallel too: each one's inverse kinematics is seconds of Python
            _FORKED = self
            try:
                with ProcessPoolExecutor(
                    min(workers or os.cpu_count() or 1, len(missing)), mp_context=mp.get_context("fork")
                ) as pool:
                    for (name, scaling), traj in zip(missing, pool.map(_trajectory_forked, missing)):
                        self._trajectories[self._trajectory_key(name, scaling)] = traj
            finally:
                _FORKED = None
        todo: dict[tuple, RunRequest] = {}
        for r in requests:
            k = self._key(r)
            if k not in self._runs and k not in todo:
                todo[k] = r
        for _ in range(len(requests) - len(todo)):
            tick()  # memoised already, or the same run twice
        n = min(workers or os.cpu_count() or 1, len(todo))
        if n <= 1 or "fork" not in mp.get_all_start_methods():
            for r in todo.values():
                self.run(r)
                tick()
            return len(todo)
        for r in todo.values():  # what the children share: the trajectories and the compiled plants
            self.trajectory(r.test, r.time_scaling)
            self.plant(
                None if r.plant is None or (r.plant.is_ideal and r.theta is None) else r.plant, r.config.plant_dt
            )
        _FORKED = self
        try:
            with ProcessPoolExecutor(n, mp_context=mp.get_context("fork")) as pool:
                futures = {pool.submit(_run_forked, r): k for k, r in todo.items()}
                for fut in as_completed(futures):
                    self._runs[futures[fut]] = fut.result()
                    tick()
        finally:
            _FORKED = None
        return len(todo)

    def forget(self, requests: list[RunRequest]) -> None:
        """Drop the memoised runs of ``requests`` (a search's candidates, once scored)."""
        for r in requests:
            self._runs.pop(self._key(r), None)

    @property
    def comparison_config(self) -> SimulationConfig:
        """The simulation settings of the study file's runs (sensing, stored samples)."""
        plan = self.study_plan
        return SimulationConfig(
            quantise_encoder=not plan.ideal_sensing, quantise_command=not plan.ideal_sensing, decimation=plan.decimation
        )

    def comparison_plan(self) -> list[PlannedRun]:
        """The runs of the robot's controller comparison (its study file), test by test; a run of a
        law the controller data file has no gains for is left out (:meth:`left_out`)."""
        plan = self.study_plan
        cfg = self.comparison_config
        return [
            PlannedRun(t, r.controller, r.model, plan.model_scale, cfg)
            for t in plan.tests
            for r in plan.runs
            if self._plans(r.controller)
        ]

    def _plans(self, controller: str) -> bool:
        """The study file's run of ``controller`` is made: the data file has its gains (or, with no
        data file, the question is not asked)."""
        gains = self._gains_if_any
        return gains is None or controller in gains

    @cached_property
    def _gains_if_any(self) -> Gains | None:
        # a file lookup, asked once per planned run otherwise
        return self.default_gains if self.gains is not None or has_gains(self.robot) else None

    def left_out(self) -> str | None:
        """What of the study file's comparison the data file's gains leave out (a data file of one's
        own, --gains, with other laws than the robot's), in one sentence; None: nothing."""
        plan = self.study_plan
        gains = self._gains_if_any
        if gains is None:
            return None
        sc = plan.scaling_comparison
        laws = [r.controller for r in plan.runs] + ([sc.controller] if sc is not None else [])
        missing = list(dict.fromkeys(law for law in laws if law not in gains))
        if not missing:
            return None
        return f"{plan.source} runs {', '.join(missing)}, which {gains.source} has no gains for: left out"

    def _planned_request(self, p: PlannedRun, footing: Footing | None = None) -> RunRequest:
        """A comparison run on the study plant, with the experiment's gains and time scaling there."""
        plant = self.study_plant
        return RunRequest(p.controller, p.test, p.feedforward, p.model_scale, p.config,
                          self.experiment_gains(plant, footing), self.experiment_scaling(plant), plant)  # fmt: skip

    def _planned_run(self, p: PlannedRun, footing: Footing | None = None) -> SimulationResult:
        return self.run(self._planned_request(p, footing))

    def _scaling_request(self, scaling: str, test: str) -> RunRequest:
        sc = self.study_plan.scaling_comparison
        assert sc is not None
        return RunRequest(sc.controller, test, sc.model.build_model, self.study_plan.model_scale,
                          self.comparison_config, self.experiment_gains(self.study_plant), scaling,
                          self.study_plant)  # fmt: skip

    def build_requests(self) -> list[RunRequest]:
        """Every run the build's tables and report read: the comparison, the time-scaling comparison
        and the comparison under the other footing (for :meth:`prefetch`)."""
        out = [self._planned_request(p) for p in self.comparison_plan()]
        sc = self.study_plan.scaling_comparison
        if sc is not None and self._plans(sc.controller):
            out += [self._scaling_request(s, t) for s in sc.scalings for t in self.study_plan.tests]
        other = self._other_footing()
        if other is not None:
            out += [self._planned_request(p, other) for p in self.comparison_plan() if p.model is not Feedforward.FULL]
        return out

    def comparison(
        self, progress: Progress | None = None, footing: Footing | None = None, full_model: bool = True
    ) -> list[ComparisonRow]:
        """One row per planned run with its metrics and, where the real robot was measured, its numbers
        (``footing``: the study's unless given; without the full-model runs unless ``full_model``)."""
        plan = self.study_plan
        rows: list[ComparisonRow] = []
        applied = self.applied_footing(self.study_plant, footing)
        for p in self.comparison_plan():
            if not full_model and p.model is Feedforward.FULL:
                continue
            res = self._planned_run(p, footing)
            if plan.has_measurements:
                measured = plan.measured[p.test]
                rows.append(
                    {
                        "test": p.test,
                        "controller": p.controller,
                        "model": p.model,
                        "metrics": res.metrics,
                        "thesis": {k: measured[k][p.controller] for k in ("max", "integral", "cartesian")},
                        "footing": applied,
                    }
                )
            else:
                rows.append(
                    {
                        "test": p.test,
                        "controller": p.controller,
                        "model": p.model,
                        "model_scale": p.model_scale,
                        "metrics": res.metrics,
                        "thesis": None,
                        "footing": applied,
                    }
                )
            if progress:
                progress(p.test, p.controller, p.model)
        return rows

    def footing_comparison(self, progress: Progress | None = None) -> list[ComparisonRow]:
        """The measured comparison's runs under the other footing, where a calibration predicts (no
        full-model runs): each law at its own gains beside the primary comparison's shared bandwidth
        (or the reverse). Empty on the ideal plant and without an experiment bandwidth."""
        other = self._other_footing()
        return [] if other is None else self.comparison(progress, footing=other, full_model=False)

    def _other_footing(self) -> Footing | None:
        """The footing the comparison is also run under, where a calibration predicts: the one the
        study does not apply; None on the ideal plant, without an experiment bandwidth or measurements."""
        plant = self.study_plant
        if plant.is_ideal or self.study_plan.experiment.bandwidth is None or not self.study_plan.has_measurements:
            return None
        return "own" if self.applied_footing(plant) == "shared" else "shared"

    def scaling_comparison(self, progress: Progress | None = None) -> list[dict[str, Any]]:
        """The study file's controller on every test under each time scaling (none: no rows)."""
        plan = self.study_plan
        sc = plan.scaling_comparison
        if sc is None or not self._plans(sc.controller):
            return []
        rows = []
        for scaling in sc.scalings:
            for test in plan.tests:
                res = self.run(self._scaling_request(scaling, test))
                rows.append(
                    {
                        "time_scaling": scaling,
                        "test": test,
                        "controller": sc.controller,
                        "model": sc.model,
                        "metrics": res.metrics,
                        "trajectory": self.trajectory(test, scaling).description,
                    }
                )
                if progress:
                    progress(test, sc.controller, scaling)
        return rows

    def result(self, row: dict[str, Any]) -> SimulationResult:
        """The memoised simulation behind a row of :meth:`comparison`."""
        for p in self.comparison_plan():
            if (p.test, p.controller, p.model) == (row["test"], row["controller"], Feedforward.parse(row["model"])):
                return self._planned_run(p)
        raise KeyError(row)

    def thesis_tables(self, progress: Progress | None = None) -> list[ComparisonRow]:
        """The comparison beside the real robot's measurements (the SPRINTA's tables 2-4)."""
        if not self.study_plan.has_measurements:
            from modelgen.errors import ModelgenError

            raise ModelgenError(f"{self.study_plan.source}: no measurements of the real robot to compare with")
        return self.comparison(progress)


_FORKED: Study | None = None  # the study a forked child of Study.prefetch runs on (set before the fork)


def _trajectory_forked(demand: tuple[str, str | None]) -> Trajectory:
    assert _FORKED is not None, "prefetch sets the study before it forks"
    return _FORKED.trajectory(*demand)


def _run_forked(request: RunRequest) -> SimulationResult:
    assert _FORKED is not None, "prefetch sets the study before it forks"
    return _FORKED.run(request, keep=False)


def format_tables(rows: list[ComparisonRow]) -> str:
    out = []
    if rows:
        prov = rows[0]["metrics"].get("provenance", {})
        ws = {
            Feedforward.parse(r["model"]).label(r["controller"]): r["metrics"]
            .get("provenance", {})
            .get("bandwidth_rad_s")
            for r in rows
        }
        out.append(
            f"plant {prov.get('plant')}, time scaling {prov.get('time_scaling')}, {rows[0].get('footing', 'own')} "
            "footing; feedback bandwidth w (rad/s, 2 kp / kd or lambda): "
            + ", ".join(f"{k} {'-' if w is None else f'{w:.2f}'}" for k, w in ws.items())
        )
    for test in dict.fromkeys(r["test"] for r in rows):
        out.append(f"\n{test}: |E|max (counts) and integral |E| dt (counts s) per motor, max Cartesian deviation (mm)")
        out.append(
            f"{'controller':26s} {'|E|max sim':>24s} {'thesis':>20s} {'int|E| sim':>24s} {'thesis':>18s} "
            f"{'mm sim':>7s} {'thesis':>6s}"
        )
        for r in (x for x in rows if x["test"] == test):
            m, th = r["metrics"], r["thesis"]
            assert th is not None, "format_tables formats the thesis tables: every row has its measurements"
            label = Feedforward.parse(r["model"]).label(r["controller"])
            fmt = lambda v: "/".join(f"{x:.0f}" for x in v)  # noqa: E731
            out.append(
                f"{label:26s} {fmt(m['abs_error_max_counts']):>24s} {fmt(th['max']):>20s} "
                f"{fmt(m['abs_error_integral_counts_s']):>24s} {fmt(th['integral']):>18s} "
                f"{m['cartesian_deviation_max_mm']:7.1f} {th['cartesian']:6.0f}"
            )
    return "\n".join(out)
