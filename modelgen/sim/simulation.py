"""Closed-loop reference simulation (Python): full-model plant, sampled controller, what firmware sees.

The arm starts at rest on the demand's first point.

Plant: the full motor-coordinate model (or a description variant) integrated with RK4 at
``plant_dt`` (1e-5 s). Controller: evaluated every sample period with the torque held between
samples, quantised to the +/-2047 drive command and saturated. It sees encoder positions
quantised to the encoder resolution and a velocity estimated from them (backward difference
over one sample, optionally low-pass filtered), not the true state.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, TypedDict

import numpy as np

from modelgen.control import Controller
from modelgen.description import Robot
from modelgen.model.kinematics import KinematicChain
from modelgen.model.spec import FunctionSpec
from modelgen.sim.plant import RigidPlant, SimulatedPlant
from modelgen.sim.trajectory import Trajectory


@dataclass(frozen=True)
class SimulationConfig:
    plant_dt: float = 1e-5
    quantise_encoder: bool = True
    quantise_command: bool = True
    velocity_filter: float = 0.0  # 0: plain backward difference; a in (0, 1): v = a v_prev + (1 - a) v_new
    decimation: int = 10  # time-series rows: one every `decimation` plant steps


class Stepper(Protocol):
    """What computes a sample's torques: a controller's CasADi step (control.Controller), or the
    generated C step on the host (analysis.c_engine.CStep, verify.pil.HostStep) or on the target
    (verify.pil.PilStep). ``z`` is the law's state (a C step keeps its own and returns z unchanged)."""

    def evaluate(
        self, q: np.ndarray, qd: np.ndarray, q_d: np.ndarray, qd_d: np.ndarray, qdd_d: np.ndarray, z: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]: ...


class RunMetrics(TypedDict, total=False):
    """What a run measured, as stored in metrics.json and in every study record (the keys are this
    type's, checked by mypy wherever a run's metrics are read or written)."""

    controller: str
    model: str | None  # the feedforward model the step was built with (None: a law without one)
    trajectory: str
    plant: str  # the plant profile's name ("ideal": the rigid model)
    window_s: list[float]  # the window the error measures are taken over (s)
    abs_error_max_counts: list[float]  # |E|max per motor (counts)
    abs_error_max: list[float]  # |E|max per motor in its unit (position_units)
    position_units: list[str]  # each motor's: rad, or m for a linear motor
    abs_error_integral_counts_s: list[float]  # integral |E| dt per motor (counts s)
    steady_state_error_counts: list[float]
    end_of_motion_error_counts: list[float] | None
    cartesian_deviation_max_mm: float
    peak_torque_Nm: list[float]
    chattering_Nm_per_s: list[float]
    chattering_definition: str
    torque_saturation_pct: list[float]
    torque_saturation_definition: str
    zone_occupancy: dict[str, Any]  # zone laws only
    # what ran: plant, time scaling, gains file and its hash, model scale, plant step, seed and engine
    provenance: dict[str, Any]
    pil_step_instructions: dict[str, Any]  # the pil engine only


@dataclass
class SimulationResult:
    t: np.ndarray
    q_demand: np.ndarray
    qd_demand: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    q_measured: np.ndarray
    qd_measured: np.ndarray
    tau: np.ndarray
    metrics: RunMetrics = field(default_factory=lambda: RunMetrics())
    q_arm: np.ndarray | None = None  # the arm side's motor-coordinate angles where a torsional mode parts them

    def csv(self) -> str:
        """The time series, each column named with its unit: t[s], q_d1[rad] (m for a linear motor), ..."""
        n = self.q.shape[1]
        pos = self.metrics.get("position_units") or ["rad"] * n
        torque = ["N" if u == "m" else "N m" for u in pos]
        unit = {"q_d": pos, "q": pos, "q_meas": pos, "tau": torque}
        cols = ["t[s]"] + [
            f"{k}{i + 1}[{unit[k][i] if k in unit else pos[i] + '/s'}]"
            for k in ("q_d", "qd_d", "q", "qd", "q_meas", "qd_meas", "tau")
            for i in range(n)
        ]
        rows = [",".join(cols)]
        data = np.hstack(
            [
                self.t[:, None],
                self.q_demand,
                self.qd_demand,
                self.q,
                self.qd,
                self.q_measured,
                self.qd_measured,
                self.tau,
            ]
        )
        rows += [",".join(f"{v:.10g}" for v in row) for row in data]
        return "\n".join(rows) + "\n"


def simulate(
    robot: Robot,
    plant_specs: list[FunctionSpec],
    controller: Controller,
    traj: Trajectory,
    config: SimulationConfig = SimulationConfig(),
    chain: KinematicChain | None = None,
    plant: SimulatedPlant | None = None,
    theta: np.ndarray | None = None,
    seed: int = 0,
    stepper: Stepper | None = None,
) -> SimulationResult:
    """One closed-loop run of ``controller`` tracking ``traj``; ``chain`` (the robot's kinematic chain,
    for the Cartesian metrics) may be passed to spare rebuilding it.

    The plant is ``plant`` (a :class:`~modelgen.sim.plant.Plant` profile or the rigid model) or, by
    default, the rigid model of ``plant_specs`` (their forward dynamics, :class:`RigidPlant`), with
    parameters ``theta`` (default: the profile's) and encoder noise drawn from ``seed``. ``stepper``
    (an object with the controller's ``evaluate``) computes each sample's torque instead of
    ``controller``: the generated C on the host or on the target (:mod:`modelgen.verify.pil`);
    ``controller`` still names the law and its sample period for the metrics."""
    n = robot.n
    Ts = controller.sample_period
    steps = int(round(Ts / config.plant_dt))
    cpr = robot.counts_per_unit
    limit = robot.torque_limits
    full_scale = robot.command_full_scale
    n_samples = int(np.floor(traj.t[-1] / Ts + 1e-9))
    # the arm starts at rest on the first demand point; a demand that starts moving at once (constant
    # speed, the circle) is a velocity step, as on the real robot
    plant = plant if plant is not None else RigidPlant(robot, plant_specs, config.plant_dt)
    if abs(plant.plant_dt - config.plant_dt) > 1e-15:
        raise ValueError("the plant was built for another plant step")
    seg = plant.compiled_segment(steps)
    th = plant.parameters() if theta is None else np.asarray(theta, dtype=float)
    x = plant.static_deflection(plant.initial_state(traj.q[0]))
    delay = int(round(plant.profile.delay_fraction * steps))
    noise = plant.profile.encoder_noise_counts / cpr
    lay = plant.layout
    motor_q, motor_qd = lay.motor_q, lay.motor_qd
    arm_q = lay.arm_q if lay.torsion else None
    rng = np.random.default_rng(seed)
    z = controller.initial_state()
    q_prev_meas = None
    v_est = np.zeros(n)
    tau_prev = np.zeros(n)
    out_t: list[float] = []
    out: dict[str, list[np.ndarray]] = {k: [] for k in ("q", "qd", "qm", "qdm", "tau", "qa")}
    ticks = np.zeros((n_samples, 5, n))  # what the controller saw and commanded at each sample
    for k in range(n_samples):
        t = k * Ts
        q_true = motor_q(x)
        q_sensed = q_true + rng.normal(0.0, noise, n) if np.any(noise) else q_true
        q_meas = np.round(q_sensed * cpr) / cpr if config.quantise_encoder else q_sensed.copy()
        if q_prev_meas is not None:
            v_new = (q_meas - q_prev_meas) / Ts if config.quantise_encoder else motor_qd(x).copy()
            v_est = config.velocity_filter * v_est + (1 - config.velocity_filter) * v_new
        elif not config.quantise_encoder:
            v_est = motor_qd(x).copy()
        q_prev_meas = q_meas
        q_dem, qd_dem, qdd_dem = traj.at(t)
        tau, z = (stepper or controller).evaluate(q_meas, v_est, q_dem, qd_dem, qdd_dem, z)
        if config.quantise_command:
            cmd = np.clip(np.round(tau / limit * full_scale), -full_scale, full_scale)
            tau = cmd * limit / full_scale
        tau = np.clip(tau, -limit, limit)
        ticks[k] = (q_meas, v_est, q_dem, qd_dem, tau)
        # a delayed command: the previous one acts for the first `delay` plant steps of the sample
        tau_steps = np.tile(tau[:, None], (1, steps))
        if delay:
            tau_steps[:, :delay] = tau_prev[:, None]
        xs = np.array(seg(x, tau_steps, th))
        for j in range(0, steps, config.decimation):
            tj = t + j * config.plant_dt
            xj = x if j == 0 else xs[:, j - 1]
            out_t.append(tj)
            out["q"].append(motor_q(xj))
            out["qd"].append(motor_qd(xj))
            out["qm"].append(q_meas)
            out["qdm"].append(v_est)
            out["tau"].append(tau_steps[:, min(j, steps - 1)])
            if arm_q is not None:
                out["qa"].append(arm_q(xj))
        x = xs[:, -1]
        tau_prev = tau
    t_out = np.array(out_t)
    q_dem_out, qd_dem_out = traj.at_times(t_out)[:2]  # the demand at the recorded times, in one go
    res = SimulationResult(
        t_out,
        q_dem_out,
        qd_dem_out,
        np.array(out["q"]),
        np.array(out["qd"]),
        np.array(out["qm"]),
        np.array(out["qdm"]),
        np.array(out["tau"]),
        q_arm=np.array(out["qa"]) if arm_q is not None else None,
    )
    res.metrics = compute_metrics(robot, traj, res, controller, chain)
    res.metrics.update(tick_metrics(robot, controller, ticks))
    return res


def chattering(tau: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Total variation of the applied torque per second, per motor (N m/s).

    A smooth torque that follows the demand has a small total variation; a switching torque
    adds twice its switching amplitude at every switch.
    """
    return np.sum(np.abs(np.diff(tau, axis=0)), axis=0) / max(t[-1] - t[0], 1e-12)


def tick_metrics(robot: Robot, controller: Controller, ticks: np.ndarray) -> RunMetrics:
    """Measures of what the controller saw and commanded at its samples (rows of ``ticks``: measured
    q, estimated qd, demanded q and qd, applied torque): torque saturation and, for a zone law, the
    share of samples in each zone and Psi region (the whole run)."""
    limit = robot.torque_limits
    tau = ticks[:, 4]
    out: RunMetrics = {
        "torque_saturation_pct": (100 * np.mean(np.abs(tau) >= limit * (1 - 1e-9), axis=0)).round(1).tolist(),
        "torque_saturation_definition": "share of controller samples at which the applied torque is at its limit",
    }
    if controller.zone_map is not None and controller.zone_options is not None:
        zmap = controller.zone_map.map(len(ticks))
        zone, region, _, _ = zmap(ticks[:, 0].T, ticks[:, 1].T, ticks[:, 2].T, ticks[:, 3].T, controller.parameters)
        zone, region = np.array(zone), np.array(region).ravel()
        opts = controller.zone_options
        coords = np.stack(opts.coordinates.of(ticks[:, 0], robot.counts_per_unit), axis=1)
        radius = np.hypot(coords[:, 0] - opts.centre[0], coords[:, 1] - opts.centre[1])
        p = dict(zip(controller.parameter_names, controller.parameters))
        pct = lambda mask: round(float(100 * np.mean(mask)), 1)  # noqa: E731
        out["zone_occupancy"] = {
            "zone_pct": [[pct(zone[i] == z) for z in (1, 2, 3)] for i in range(robot.n)],
            "zone_pct_columns": ["zone 1", "zone 2", "zone 3"],
            "psi_region_pct": [pct(region == r) for r in (0, 1, 2)],
            "psi_region_columns": ["inside", "transition", "outside"],
            "inside_psi_pct": pct(radius < p["psi_radius"]),
            "psi_distance_counts": [round(float(radius.min())), round(float(radius.max()))],
            "zone_measure": opts.measure,
            "psi_placement": opts.placement,
            "psi_centre_counts": [round(c) for c in opts.centre],
            "samples": len(ticks),
        }
    return out


def nearest_distances(points: np.ndarray, path: np.ndarray, candidates: int = 4) -> np.ndarray:
    """Each point's distance to the nearest path point: the path points a k-d tree finds nearest,
    measured as sqrt(sum of squared differences), the least kept (what the all-pairs minimum gives,
    without its m x n array: a few candidates cover ties within rounding)."""
    from scipy.spatial import cKDTree

    if not np.array([5e-324])[0] > 0:
        # denormals-are-zero is set in this thread (a library built with -ffast-math was loaded):
        # scipy's tree splits a coordinate's exact zeros at nextafter(0), which then compares as 0,
        # and its build recurses until the stack overflows. Every pair instead, a block at a time
        return np.concatenate(
            [
                np.sqrt(((block[:, None, :] - path[None, :, :]) ** 2).sum(axis=2).min(axis=1))
                for block in np.array_split(points, max(1, len(points) * len(path) // 1_000_000))
            ]
        )
    k = min(candidates, len(path))
    _, idx = cKDTree(path).query(points, k=k)
    idx = np.asarray(idx).reshape(len(points), k)
    return np.sqrt(((points[:, None, :] - path[idx]) ** 2).sum(axis=2)).min(axis=1)


def compute_metrics(
    robot: Robot, traj: Trajectory, res: SimulationResult, controller: Controller, chain: KinematicChain | None = None
) -> RunMetrics:
    """The thesis's measures of a run (|E|max, integral |E| dt, Cartesian deviation) and ours."""
    cpr = robot.counts_per_unit
    E = (res.q_demand - res.q) * cpr  # counts
    t = res.t
    if traj.cycle is not None:
        window = (t >= traj.settle - 1e-12) & (t <= traj.settle + traj.cycle + 1e-12)
    else:
        window = np.ones_like(t, dtype=bool)
    tw = t[window]
    Ew = np.abs(E[window])
    integral = np.trapezoid(Ew, tw, axis=0)
    chain = chain or KinematicChain(robot)
    stride = max(1, len(t) // 1500)
    arm = res.q if res.q_arm is None else res.q_arm  # the end point moves with the arm side
    actual = chain.end_points_from_motors(arm[window][::stride])
    path = traj.point[(traj.t >= tw[0] - traj.cycle if traj.cycle else traj.t >= 0)][::2]
    d = nearest_distances(actual, path)
    if traj.motion_end is not None:
        # the thesis's straight-line measures: the error when the demand stops, and what it has
        # settled to by the end of the hold (the largest |E| over its last 0.1 s)
        at_end = np.abs(E[min(np.searchsorted(t, traj.motion_end - 1e-12), len(t) - 1)])
        steady = np.max(np.abs(E[t >= t[-1] - 0.1 - 1e-12]), axis=0)
    else:
        at_end, steady = None, np.abs(E[-1])
    return {
        "controller": controller.name,
        "model": controller.model,
        "trajectory": traj.name,
        "window_s": [float(tw[0]), float(tw[-1])],
        "abs_error_max_counts": np.max(Ew, axis=0).round(1).tolist(),
        "abs_error_max": [float(f"{v:.6g}") for v in np.max(Ew, axis=0) / cpr],
        "position_units": [robot.motor_units(i).position for i in range(robot.n)],
        "abs_error_integral_counts_s": integral.round(2).tolist(),
        "steady_state_error_counts": steady.round(1).tolist(),
        "end_of_motion_error_counts": None if at_end is None else at_end.round(1).tolist(),
        "cartesian_deviation_max_mm": round(float(np.max(d) * 1000), 3),
        "peak_torque_Nm": np.max(np.abs(res.tau), axis=0).round(3).tolist(),
        "chattering_Nm_per_s": chattering(res.tau[window], tw).round(2).tolist(),
        "chattering_definition": "total variation of the applied torque per second over the window",
    }


def write_result(res: SimulationResult, out_dir: str | Path) -> None:
    from modelgen.fileio import write_tree_atomically

    write_tree_atomically(
        {"metrics.json": (json.dumps(res.metrics, indent=2) + "\n").encode(), "timeseries.csv": res.csv().encode()},
        Path(out_dir),
    )


__all__ = ["RunMetrics", "SimulationConfig", "SimulationResult", "Stepper", "simulate", "write_result"]
