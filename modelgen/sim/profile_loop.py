"""The whole closed loop in C: the generated controller step, the plant's RK4 step (CasADi's C of a
plant profile's step or of the rigid model's, :class:`~modelgen.sim.plant.SteppedPlant`) and the
sample loop of :func:`simulate`, compiled into one shared library per content and run in one call
(``templates/c/sample_loop.c.j2``, the one sample loop in C: the C engine of ``modelgen simulate``
and of the batches).

It computes what :func:`~modelgen.sim.simulation.simulate` computes with the same generated step
as its stepper, number for number: the noise is drawn here from the same generator in the same
order, the demand is the same interpolation, rounding is numpy's (half to even), and the metrics
are the same functions of the same arrays (tests/test_batch.py checks the equality). What it saves
is the Python work of every sample: a run is the plant's RK4 and little else.
"""

from __future__ import annotations

import ctypes
from typing import Any

import numpy as np

from modelgen import __version__
from modelgen.control import Controller
from modelgen.errors import ModelgenError
from modelgen.fileio import content_hash
from modelgen.sim.plant import SimulatedPlant
from modelgen.sim.simulation import SimulationConfig, SimulationResult, compute_metrics, tick_metrics
from modelgen.sim.trajectory import Trajectory
from modelgen.templates import environment
from modelgen.verify.c_library import cached_shared_library

_LOADED: dict[tuple, Any] = {}  # per process: what determines a loop library -> its run function

_DOUBLE_P = ctypes.POINTER(ctypes.c_double)


def loop_library(package: dict[str, bytes], prefix: str, controller: Controller, plant: SimulatedPlant) -> Any:
    """The compiled loop of ``controller`` (its package's source) on ``plant``'s step, cached on
    disk by the hash of everything compiled into it and loaded once per process."""
    robot = plant.robot
    # the plant step depends on the layout and the step, not on the profile's numbers (inputs)
    quick = (content_hash(package), controller.c_name, type(plant).__name__, plant.layout, plant.plant_dt, robot.hash)
    if quick in _LOADED:
        return _LOADED[quick]
    loop = (
        environment("c")
        .get_template("sample_loop.c.j2")
        .render(
            prefix=prefix,
            controller=controller.c_name,
            n_params=len(np.asarray(controller.parameters).ravel()),
            n=robot.n,
            nx=plant.layout.size,
            modelgen_version=__version__,
            limits=[repr(float(x)) for x in robot.torque_limits],
            full_scale=repr(float(robot.command_full_scale)),
        )
    )
    sources = {name: data for name, data in package.items() if "/" not in name and name != "bench_main.c"}
    sources["profile_loop.c"] = loop.encode()
    sources["plant_step.c"] = plant.step_source().encode()
    lib = cached_shared_library(sources, "profile-loops")
    run = ctypes.CDLL(str(lib)).run
    run.restype = ctypes.c_long
    _LOADED[quick] = run
    return run


def run_profile_loop(
    run: Any,
    robot: Any,
    controller: Controller,
    traj: Trajectory,
    config: SimulationConfig,
    plant: SimulatedPlant,
    theta: np.ndarray | None,
    seed: int,
    chain: Any = None,
) -> SimulationResult:
    """One run of a :func:`loop_library`; the result and metrics :func:`simulate` would give."""
    n = robot.n
    Ts = controller.sample_period
    steps = int(round(Ts / config.plant_dt))
    cpr = robot.counts_per_unit
    n_samples = int(np.floor(traj.t[-1] / Ts + 1e-9))
    th = plant.parameters() if theta is None else np.asarray(theta, dtype=float)
    x0 = plant.static_deflection(plant.initial_state(traj.q[0]))
    delay = int(round(plant.profile.delay_fraction * steps))
    noise_sd = plant.profile.encoder_noise_counts / cpr
    rng = np.random.default_rng(seed)
    # simulate draws n values a sample, in order: the same stream, drawn at once
    noise = rng.normal(0.0, noise_sd, (n_samples, n)) if np.any(noise_sd) else np.zeros((n_samples, n))
    t_samples = np.arange(n_samples) * Ts
    demand = np.ascontiguousarray(np.stack(traj.at_times(t_samples), axis=1).reshape(n_samples, 3 * n))
    arm = plant.layout.torsion
    width = (6 if arm else 5) * n
    rows_max = n_samples * len(range(0, steps, config.decimation))
    ticks = np.zeros((n_samples, 5, n))
    out = np.zeros((rows_max, width))
    params = np.ascontiguousarray(np.asarray(controller.parameters, dtype=float).ravel())
    arrays = [np.ascontiguousarray(a, dtype=float) for a in (th, noise, x0, cpr)]
    rows = run(
        params.ctypes.data_as(_DOUBLE_P),
        arrays[0].ctypes.data_as(_DOUBLE_P),
        demand.ctypes.data_as(_DOUBLE_P),
        arrays[1].ctypes.data_as(_DOUBLE_P),
        ctypes.c_long(n_samples),
        ctypes.c_long(steps),
        ctypes.c_long(delay),
        ctypes.c_long(config.decimation),
        ctypes.c_double(Ts),
        ctypes.c_int(int(config.quantise_encoder)),
        ctypes.c_int(int(config.quantise_command)),
        ctypes.c_double(config.velocity_filter),
        arrays[3].ctypes.data_as(_DOUBLE_P),
        arrays[2].ctypes.data_as(_DOUBLE_P),
        ctypes.c_int(int(arm)),
        ticks.ctypes.data_as(_DOUBLE_P),
        out.ctypes.data_as(_DOUBLE_P),
    )
    if rows < 0:
        why = {
            -1: "a controller error",
            -3: f"the plant's state became non-finite: its RK4 step of {config.plant_dt:g} s is too coarse for "
            "the plant's stiffest element, or the closed loop diverged",
        }.get(rows, "out of memory")
        raise ModelgenError(f"{controller.c_name}: the C loop stopped ({why})")
    out = out[:rows]
    sub = range(0, steps, config.decimation)
    t_out = np.array([k * Ts + j * config.plant_dt for k in range(n_samples) for j in sub])
    q_dem, qd_dem = traj.at_times(t_out)[:2]
    res = SimulationResult(
        t_out,
        q_dem,
        qd_dem,
        out[:, :n].copy(),
        out[:, n : 2 * n].copy(),
        out[:, 2 * n : 3 * n].copy(),
        out[:, 3 * n : 4 * n].copy(),
        out[:, 4 * n : 5 * n].copy(),
        q_arm=out[:, 5 * n : 6 * n].copy() if arm else None,
    )
    res.metrics = compute_metrics(robot, traj, res, controller, chain)
    res.metrics.update(tick_metrics(robot, controller, ticks))
    return res
