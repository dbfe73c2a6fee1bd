"""Batches of independent closed-loop runs, serial or on a Dask cluster, stored on disk by content.

A :class:`RunSpec` says everything that determines a run: the robot description (its hash), the
controller table (its content), the plant profile and parameters, the test and its time
scaling, the feedforward model, the simulation settings and the noise seed. Its key is the
SHA-256 of that content, and its result (the run's metrics) is stored as ``<key>.json`` in a
:class:`ResultStore`, written atomically by whoever ran it. A batch runs only the specs whose
key is not yet stored, so a re-run or an interrupted study resumes without repeating work, and
a worker that dies mid-task loses nothing stored: Dask reruns its task elsewhere, and a second
write of a key replaces a file with identical content (one file per key, never two results).

Workers build their own model stages (once per process) and compile the plant's C themselves
(cached on disk by the hash of its source), so only the specs travel.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import tempfile
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from modelgen.description import Gains
from modelgen.description.plant_file import PlantProfile, profile_table
from modelgen.errors import ModelgenError
from modelgen.fileio import cache_root
from modelgen.sim.engines import BATCH_ENGINES, Engine
from modelgen.sim.simulation import SimulationConfig


@dataclass(frozen=True)
class RunSpec:
    robot: str  # a built-in name or a description path the workers can read
    robot_hash: str
    controller: str
    model: str  # feedforward model ("simplified" for a law without one)
    test: str
    time_scaling: str
    gains_source: str
    gains_table: str  # the controller's table as canonical JSON
    plant: PlantProfile
    seed: int = 0
    model_scale: float = 1.0
    config: SimulationConfig = SimulationConfig()
    engine: Engine = Engine.PYTHON  # BATCH_ENGINES: the CasADi step in Python, or the whole loop in C
    # the demand itself (sha256 of its samples): the study file's [trajectory] options, a CSV test's
    # content and the code that makes them, all at once; a worker checks it before running
    demand_sha: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "engine", Engine.parse(self.engine))  # a name as written or stored

    def request(self, gains: Gains) -> Any:
        """The in-process run of this spec (an analysis.study.RunRequest) with its gains loaded."""
        from modelgen.analysis.study import RunRequest

        return RunRequest(self.controller, self.test, self.model, self.model_scale, self.config, gains,
                          self.time_scaling, self.plant, None, self.seed)  # fmt: skip

    @property
    def key(self) -> str:
        content = {
            "robot_hash": self.robot_hash,
            "controller": self.controller,
            "model": self.model,
            "test": self.test,
            "time_scaling": self.time_scaling,
            "gains": self.gains_table,
            "plant": profile_table(self.plant),
            "seed": self.seed,
            "model_scale": self.model_scale,
            "config": dataclasses.asdict(self.config),
            "demand": self.demand_sha,
            "version": 2,  # bump when what a run computes changes (2: the demand's hash joined the key)
        }
        if self.engine is not Engine.PYTHON:  # keys of Python-engine runs stay those stored before engines
            content["engine"] = self.engine.value
        return hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()[:24]


def run_spec(
    study: Any,
    controller: str,
    test: str,
    plant: PlantProfile,
    *,
    model: str = "simplified",
    time_scaling: str | None = None,
    gains: Gains | None = None,
    seed: int = 0,
    config: SimulationConfig | None = None,
    engine: Engine | str | None = None,
) -> RunSpec:
    """A spec from a :class:`~modelgen.analysis.study.Study`'s robot and data files; the gains and the
    time scaling default to the experiment's on a calibrated plant (as the study's comparison runs),
    the engine to the study's."""
    gains = gains or study.experiment_gains(plant)
    time_scaling = time_scaling or study.experiment_scaling(plant)
    source = study.robot.source
    robot = source.builtin if source.builtin is not None else str(source.path)
    engine = Engine.parse(engine) if engine is not None else getattr(study, "engine", Engine.PYTHON)
    scaling = time_scaling or study.study_plan.trajectory.time_scaling
    return RunSpec(
        robot,
        study.robot.hash,
        controller,
        model,
        test,
        scaling,
        gains.source,
        json.dumps(gains.table(controller), sort_keys=True),
        plant,
        seed,
        study.study_plan.model_scale,
        config or study.comparison_config,
        engine,
        demand_hash(study.trajectory(test, scaling)),
    )


def demand_hash(traj: Any) -> str:
    """What a run tracks, as data: the demand's times, positions, velocities and accelerations."""
    h = hashlib.sha256()
    for a in (traj.t, traj.q, traj.qd, traj.qdd):
        h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    return h.hexdigest()[:24]


class ResultStore:
    """One JSON file of metrics per run key in ``folder``."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)

    def path(self, key: str) -> Path:
        return self.folder / f"{key}.json"

    def has(self, key: str) -> bool:
        """A whole stored result: an empty, truncated or tampered file (no checksum match) is not one,
        and is recomputed (:meth:`get` says why)."""
        return self._read(key) is not None

    def _read(self, key: str) -> dict[str, Any] | None:
        try:
            stored = json.loads(self.path(key).read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            return None
        if not isinstance(stored, dict) or set(stored) != {"sha256", "metrics"}:
            return None
        if stored["sha256"] != _checksum(stored["metrics"]):
            return None
        return stored["metrics"]

    def get(self, key: str) -> dict[str, Any]:
        metrics = self._read(key)
        if metrics is None:
            raise ValueError(f"{self.path(key)}: not a whole stored result (missing, truncated or changed)")
        return metrics

    def put(self, key: str, metrics: dict[str, Any]) -> None:
        fd, tmp = tempfile.mkstemp(dir=self.folder, prefix=".tmp-", suffix=".json")
        try:
            with os.fdopen(fd, "w") as f:
                json.dump({"sha256": _checksum(metrics), "metrics": metrics}, f, sort_keys=True)
            os.replace(tmp, self.path(key))  # atomic: a reader sees a whole result or none
        except BaseException:
            Path(tmp).unlink(missing_ok=True)  # a full disk or an interrupt leaves no temporary behind
            raise

    def keys(self) -> set[str]:
        return {p.stem for p in self.folder.glob("*.json")}


def _checksum(metrics: Any) -> str:
    return hashlib.sha256(json.dumps(metrics, sort_keys=True).encode()).hexdigest()


_STUDIES: dict[tuple[str, str], Any] = {}  # per process: the model stages of each robot, built once


def _study(spec: RunSpec):
    from modelgen.analysis.study import Study
    from modelgen.description import load_robot

    key = (spec.robot, spec.robot_hash)
    if key not in _STUDIES:
        robot = load_robot(spec.robot)
        if robot.hash != spec.robot_hash:
            raise RuntimeError(f"{spec.robot}: the description changed since the batch was planned")
        _STUDIES[key] = Study(robot)
    return _STUDIES[key]


def _gains(spec: RunSpec) -> Gains:
    return Gains(spec.gains_source, {spec.controller: json.loads(spec.gains_table)})


def step_package(spec: RunSpec) -> dict[str, bytes]:
    """The generated package a C-engine run steps (built where the batch is planned, shipped with it)."""
    from modelgen.analysis.c_engine import step_package as render

    study = _study(spec)
    return render(study, study.controller(spec.controller, spec.model, spec.model_scale, _gains(spec)))


def package_key(spec: RunSpec) -> tuple:
    return (spec.robot_hash, spec.controller, spec.model, spec.model_scale, spec.gains_table)


def execute(spec: RunSpec, package: dict[str, bytes] | None = None) -> dict[str, Any]:
    """One run, on whichever process calls it (the function a Dask worker runs); ``package``: the
    source of the generated step a C-engine run compiles (once per content) and steps."""
    study = _study(spec)
    gains = _gains(spec)
    if spec.demand_sha and demand_hash(study.trajectory(spec.test, spec.time_scaling)) != spec.demand_sha:
        raise RuntimeError(f"{spec.robot}: the study's demand for {spec.test} changed since the batch was planned")
    if spec.engine is Engine.C:
        from modelgen.analysis.c_engine import run_in_c

        if package is None:
            raise ValueError("a C-engine run needs its package's source")
        ctl = study.controller(spec.controller, spec.model, spec.model_scale, gains)
        res = run_in_c(study, ctl, package, spec.request(gains))
    elif spec.engine is Engine.PYTHON:
        res = study.run(spec.request(gains), keep=False)
    else:
        raise ValueError(f"a batch runs {', '.join(BATCH_ENGINES)}, not {spec.engine!r}")
    return json.loads(json.dumps(res.metrics))  # plain JSON types


def execute_and_store(spec: RunSpec, folder: str, package: dict[str, bytes] | None = None) -> str:
    store = ResultStore(folder)
    if not store.has(spec.key):
        store.put(spec.key, execute(spec, package))
    return spec.key


@dataclass
class BatchReport:
    results: list[dict[str, Any]]  # in the order of the specs
    ran: int  # runs computed now
    reused: int  # runs found in the store


def run_batch(
    specs: Iterable[RunSpec],
    store: ResultStore,
    client: Any = None,
    progress: Callable[[int, int], None] | None = None,
) -> BatchReport:
    """Every spec's metrics: from the store, or run serially (no ``client``) or on a Dask client."""
    specs = list(specs)
    todo: dict[str, RunSpec] = {}
    for s in specs:
        if not store.has(s.key):
            todo.setdefault(s.key, s)
    reused = len({s.key for s in specs}) - len(todo)
    # the C engine's packages: rendered here once each, shipped to the workers with the runs
    packages: dict[tuple, dict[str, bytes]] = {}
    for s in todo.values():
        if s.engine == "c" and package_key(s) not in packages:
            packages[package_key(s)] = step_package(s)
    done = 0
    if progress:
        progress(done, len(todo))
    if client is None:
        for spec in todo.values():
            execute_and_store(spec, str(store.folder), packages.get(package_key(spec)))
            done += 1
            if progress:
                progress(done, len(todo))
    else:
        from distributed import as_completed

        shipped = {key: client.scatter([files], broadcast=True)[0] for key, files in packages.items()}
        futures = [
            client.submit(
                # absolute: a worker's working folder is not the client's
                execute_and_store,
                s,
                str(store.folder.absolute()),
                shipped.get(package_key(s)),
                key=f"run-{k}",
                pure=True,
            )
            for k, s in todo.items()
        ]
        for fut in as_completed(futures):
            fut.result()
            done += 1
            if progress:
                progress(done, len(todo))
        unseen = [k for k in todo if not store.has(k)]
        if unseen:
            raise ModelgenError(
                f"--store {store.folder}: the workers stored {len(unseen)} of {len(todo)} runs where this "
                "machine does not see them: the store must be a folder every worker sees at the same path "
                "(a shared file system)"
            )
    return BatchReport([store.get(s.key) for s in specs], len(todo), reused)


@contextlib.contextmanager
def batch_session(
    workers: int | None = None, scheduler: str | None = None, store_dir: str | Path | None = None
) -> Iterator[tuple[ResultStore, Any]]:
    """The store (``store_dir``, default ``runs`` in the cache root) and the client a batch command
    runs on: serial for ``workers == 0`` without a scheduler, else :func:`local_client`; the client
    is closed on the way out."""
    store = ResultStore(Path(store_dir) if store_dir else cache_root() / "runs")
    client = None if workers == 0 and not scheduler else local_client(workers, scheduler)
    try:
        yield store, client
    finally:
        if client is not None:
            client.close()


SCHEDULER_TIMEOUT_S = 10


def local_client(workers: int | None = None, scheduler: str | None = None) -> Any:
    """A client of the cluster at ``scheduler``, or of an in-process LocalCluster of ``workers``
    processes (default: one per core), one thread each (a run is single-threaded)."""
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler, timeout=SCHEDULER_TIMEOUT_S)
        except (OSError, TimeoutError, ValueError, TypeError) as exc:
            from modelgen.errors import ModelgenError

            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise ModelgenError(
                f"--scheduler {scheduler}: no Dask scheduler answered within {SCHEDULER_TIMEOUT_S} s ({reason})"
            ) from None
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None)
    return Client(cluster)


__all__ = [
    "BatchReport",
    "ResultStore",
    "RunSpec",
    "batch_session",
    "execute",
    "local_client",
    "run_batch",
    "run_spec",
]
