"""Dynamic parameter identification from logged motion (issue 28): an excitation trajectory designed
for it, least squares on the base parameters, a physically consistent estimate, validation on a
held-out log, and the result as a description overlay.

The model is the identification regressor of :mod:`modelgen.model.base_parameters` (every body's
standard parameters that act on the motors, and per motor rotor inertia, viscous and Coulomb friction
and a torque offset), reduced to its base parameters.

* **Excitation** (:func:`design_excitation`): per motor a finite Fourier series of ``harmonics``
  harmonics of ``1 / period`` (Swevers et al. 1997) that starts and ends at rest; its coefficients
  minimise the condition number of the base regressor stacked over ``samples`` points of one period,
  subject to the joint ranges (less a margin), the motors' velocity limits and the torque limits (CAD
  model), each as a share, and optionally a lowest end-point height. SLSQP from several seeded starts.
* **Log processing** (:func:`prepare`): motor positions (and torques) through a zero-phase low-pass
  (Butterworth, run forward and backward), velocities and accelerations by central differences of the
  filtered positions, the filter's edges trimmed, then decimated to twice the cut-off so that the
  samples' noise is close to independent (what the standard deviations assume).
* **Estimates** (:func:`identify`): ordinary least squares on the base regressor with
  ``sigma^2 (W^T W)^-1`` covariances; weighted least squares with each motor's residual variance
  (Gautier's weighting); and a physically consistent estimate of the full parameter vector - every
  body's pseudo-inertia positive semidefinite (Wensing et al. 2017), masses positive, friction and
  rotor inertia not negative - as a semidefinite programme solved by Clarabel through cvxpy, with a
  small pull towards the CAD values that decides only what the data cannot see.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from collections import OrderedDict
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from modelgen.description import Robot
from modelgen.errors import DescriptionError, ModelgenError
from modelgen.model.base_parameters import (
    BaseParameters,
    IdentificationRegressor,
    base_parameters,
    description_lengths,
    identification_regressor,
)
from modelgen.model.dynamics import PARAMETER_NAMES, body_parameters
from modelgen.model.interfaces import DynamicsModel
from modelgen.model.transmission import Transmissions

# ----------------------------------------------------------------------------------- excitation


def compiled_regressor(reg: IdentificationRegressor) -> IdentificationRegressor:
    """``reg`` evaluated by its CasADi C compiled once per content (the cache's
    identification-regressors/), where a C compiler is there: 3.6 times faster than CasADi's virtual
    machine on the UR5's 75 columns, the same numbers (tests compare them); else ``reg`` itself."""
    import dataclasses
    import tempfile

    from modelgen.verify.c_library import cached_shared_library

    if not (shutil.which("gcc") or shutil.which("cc")) or reg.function.name() != "identification_regressor":
        return reg
    with tempfile.TemporaryDirectory() as folder:
        cg = ca.CodeGenerator("identification_regressor.c", {"with_header": False})
        cg.add(reg.function)
        cg.generate(folder + "/")
        source = (Path(folder) / "identification_regressor.c").read_bytes()
    lib = cached_shared_library({"identification_regressor.c": source}, "identification-regressors")
    return dataclasses.replace(reg, function=ca.external("identification_regressor", str(lib)))


@dataclass(frozen=True)
class ExcitationOptions:
    period_s: float = 10.0
    harmonics: int = 5
    samples: int = 200  # points of one period for the condition number and the limits
    range_margin: float = 0.05  # of each joint range, kept free at both ends
    velocity_share: float = 0.8  # of each motor's velocity limit
    torque_share: float = 0.8  # of each motor's torque limit (the CAD model's torque)
    min_end_height_m: float | None = None  # lowest end-point z in the base frame (the workspace)
    starts: int = 4
    seed: int = 0
    iterations: int = 150


@dataclass
class FourierTrajectory:
    """q_i(t) = c_i + sum_l a_il / (w l) sin(w l t) - b_il / (w l) cos(w l t), w = 2 pi / period."""

    period_s: float
    offset: np.ndarray  # (n,)
    a: np.ndarray  # (n, H)
    b: np.ndarray  # (n, H)

    @property
    def harmonics(self) -> int:
        return int(self.a.shape[1])

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        w = 2 * math.pi / self.period_s
        lw = w * np.arange(1, self.harmonics + 1)
        s, c = np.sin(np.outer(t, lw)), np.cos(np.outer(t, lw))
        q = self.offset + s @ (self.a / lw).T - c @ (self.b / lw).T
        qd = c @ self.a.T + s @ self.b.T
        qdd = -s @ (self.a * lw).T + c @ (self.b * lw).T
        return q, qd, qdd

    def to_dict(self) -> dict[str, Any]:
        return {"period_s": self.period_s, "offset": self.offset.tolist(), "a": self.a.tolist(), "b": self.b.tolist()}

    def csv(self, robot: Robot, dt: float = 1e-3, periods: int = 1) -> str:
        """Motor positions, velocities and accelerations every ``dt`` over ``periods`` periods: a user
        test (`modelgen simulate ROBOT --test FILE.csv`) and what to run on the robot."""
        t = np.round(np.arange(0.0, periods * self.period_s + dt / 2, dt), 12)
        q, qd, qdd = self.evaluate(t)
        names = robot.motor_names
        head = ["t", *names, *(f"{m}.vel" for m in names), *(f"{m}.acc" for m in names)]
        rows = ["# excitation trajectory designed by modelgen excite: " + self.describe(), ",".join(head)]
        for k in range(len(t)):
            rows.append(",".join(f"{v:.12g}" for v in (t[k], *q[k], *qd[k], *qdd[k])))
        return "\n".join(rows) + "\n"

    def describe(self) -> str:
        return (
            f"finite Fourier series, {self.harmonics} harmonics of {1 / self.period_s:g} Hz, period {self.period_s:g} s"
        )


def _coefficients(x: np.ndarray, n: int, H: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Offset and coefficients from the free vector; the last harmonic's a and b make the trajectory
    start at rest (qd(0) = sum a = 0, qdd(0) = w sum l b = 0)."""
    x = x.reshape(n, 2 * H - 1)
    c, a_free, b_free = x[:, 0], x[:, 1:H], x[:, H:]
    ls = np.arange(1, H)
    a = np.hstack([a_free, -a_free.sum(axis=1, keepdims=True)])
    b = np.hstack([b_free, -(b_free * ls).sum(axis=1, keepdims=True) / H])
    return c, a, b


@dataclass
class ExcitationDesign:
    trajectory: FourierTrajectory
    options: ExcitationOptions
    condition: float  # of the base regressor over one period
    random_condition: float  # median over random Fourier trajectories scaled to the same limits
    random_conditions: list[float]
    use: dict[str, float]  # the largest share of each limit used
    evaluations: int
    seconds: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "trajectory": self.trajectory.to_dict(),
            "description": self.trajectory.describe(),
            "options": asdict(self.options),
            "condition_number": self.condition,
            "random_condition_number_median": self.random_condition,
            "random_condition_numbers": self.random_conditions,
            "limit_use": self.use,
            "evaluations": self.evaluations,
            "seconds": self.seconds,
        }


class ExcitationProblem:
    """The condition number and the limits of a Fourier trajectory for one robot (see the module's doc)."""

    def __init__(self, model: DynamicsModel, options: ExcitationOptions, reg: IdentificationRegressor | None = None):
        self.model, self.options = model, options
        self.robot = model.robot
        self.reg = compiled_regressor(reg or identification_regressor(model))
        self.base = base_parameters(self.reg)
        self.n, self.H = self.robot.n, options.harmonics
        self.t = np.linspace(0.0, options.period_s, options.samples, endpoint=False)
        self.trans = Transmissions(self.robot)
        r = self.robot.joint_ranges
        span = r[:, 1] - r[:, 0]
        self.lo, self.hi = r[:, 0] + options.range_margin * span, r[:, 1] - options.range_margin * span
        self.vmax = options.velocity_share * self.robot.velocity_limits
        self.tmax = options.torque_share * self.robot.torque_limits
        self.center = self.trans.motor_angles(((self.lo + self.hi) / 2)[None, :])[0]
        e = model.expressions
        end_point: Any = e.end_point
        self._end = ca.Function("end_point", [e.q], [end_point]).map(options.samples, "serial")
        self.evaluations = 0
        # SLSQP asks for the objective and the constraints at the same points (and its finite
        # differences perturb both the same way): the regressor of the last few points is kept
        self._recent: OrderedDict[bytes, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = OrderedDict()

    def trajectory(self, x: np.ndarray) -> FourierTrajectory:
        c, a, b = _coefficients(x, self.n, self.H)
        return FourierTrajectory(self.options.period_s, c, a, b)

    def _states(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        key = np.asarray(x, dtype=float).tobytes()
        hit = self._recent.get(key)
        if hit is not None:
            self._recent.move_to_end(key)
            return hit
        q, qd, qdd = self.trajectory(x).evaluate(self.t)
        states = (q, qd, qdd, self.reg.evaluate(q, qd, qdd))
        self._recent[key] = states
        if len(self._recent) > 2 * np.size(x) + 4:  # one finite-difference sweep and its centre
            self._recent.popitem(last=False)
        return states

    def condition(self, x: np.ndarray) -> float:
        self.evaluations += 1
        W = self.base.regressor(self._states(x)[3])
        s = np.linalg.svd(W, compute_uv=False)
        return float(s[0] / s[-1]) if s[-1] > 0 else math.inf

    def margins(self, x: np.ndarray) -> np.ndarray:
        """Every limit as a margin (>= 0 inside), each relative to its limit."""
        q, qd, _, W = self._states(x)
        theta = self.trans.joint_angles(q)
        span = self.hi - self.lo
        tau = (W @ self.reg.cad).reshape(-1, self.n)
        parts = [
            ((theta - self.lo) / span).ravel(),
            ((self.hi - theta) / span).ravel(),
            (1 - np.abs(qd) / self.vmax).ravel(),
            (1 - np.abs(tau) / self.tmax).ravel(),
        ]
        if self.options.min_end_height_m is not None:
            z = np.array(self._end(q.T))[2]
            parts.append(z - self.options.min_end_height_m)
        return np.concatenate(parts)

    def use(self, x: np.ndarray) -> dict[str, float]:
        q, qd, _, W = self._states(x)
        theta = self.trans.joint_angles(q)
        r = self.robot.joint_ranges
        mid, half = (r[:, 0] + r[:, 1]) / 2, (r[:, 1] - r[:, 0]) / 2
        tau = (W @ self.reg.cad).reshape(-1, self.n)
        return {
            "joint_range": float(np.max(np.abs(theta - mid) / half)),
            "velocity_limit": float(np.max(np.abs(qd) / self.robot.velocity_limits)),
            "torque_limit": float(np.max(np.abs(tau) / self.robot.torque_limits)),
        }

    def random_point(self, rng: np.random.Generator) -> np.ndarray:
        """Random coefficients scaled down (about the range's centre) until every limit holds."""
        x = np.zeros((self.n, 2 * self.H - 1))
        x[:, 0] = self.center
        x[:, 1:] = rng.normal(size=(self.n, 2 * self.H - 2)) * self.vmax[:, None]
        return self._scaled_inside(x.ravel())

    def _scaled_inside(self, x: np.ndarray) -> np.ndarray:
        shape = x.reshape(self.n, -1).copy()
        lo, hi = 0.0, 1.0

        def at(s: float) -> np.ndarray:
            y = shape.copy()
            y[:, 1:] *= s
            return y.ravel()

        if np.min(self.margins(at(hi))) >= 0:
            return at(hi)
        for _ in range(40):
            mid = (lo + hi) / 2
            lo, hi = (mid, hi) if np.min(self.margins(at(mid))) >= 0 else (lo, mid)
        return at(lo)


def design_excitation(model: DynamicsModel, options: ExcitationOptions = ExcitationOptions()) -> ExcitationDesign:
    """The excitation trajectory (the module's doc), beside the median condition number of random
    Fourier trajectories of the same harmonics held to the same limits."""
    from scipy.optimize import minimize

    start = time.perf_counter()
    prob = ExcitationProblem(model, options)
    rng = np.random.default_rng(options.seed)
    randoms = [prob.random_point(rng) for _ in range(max(options.starts, 5))]
    random_conditions = [prob.condition(x) for x in randoms]
    best_x, best = None, math.inf
    for x0 in randoms[: options.starts]:
        res = minimize(
            lambda x: math.log(prob.condition(x)),
            x0,
            method="SLSQP",
            constraints=[{"type": "ineq", "fun": prob.margins}],
            options={"maxiter": options.iterations, "ftol": 1e-6},
        )
        x = res.x if np.min(prob.margins(res.x)) >= -1e-6 else prob._scaled_inside(res.x)
        k = prob.condition(x)
        if k < best:
            best_x, best = x, k
    assert best_x is not None
    return ExcitationDesign(
        prob.trajectory(best_x),
        options,
        best,
        float(np.median(random_conditions)),
        random_conditions,
        prob.use(best_x),
        prob.evaluations,
        time.perf_counter() - start,
    )


# ------------------------------------------------------------------------------------------- logs


@dataclass
class MotionLog:
    """Logged motion: time (s), motor positions and the torques the motors applied (motor units)."""

    label: str
    t: np.ndarray
    q: np.ndarray
    tau: np.ndarray
    qd: np.ndarray | None = None  # logged velocities (else differentiated from the filtered positions)
    qdd: np.ndarray | None = None  # logged accelerations (else differentiated)
    # a simulated log's torque before its measurement noise (None for a measured one)
    tau_applied: np.ndarray | None = None

    def csv(self, robot: Robot) -> str:
        names = robot.motor_names
        rows = [",".join(["t", *names, *(f"{m}.tau" for m in names)])]
        for k in range(len(self.t)):
            rows.append(",".join(f"{v:.12g}" for v in (self.t[k], *self.q[k], *self.tau[k])))
        return "\n".join(rows) + "\n"


def read_log(robot: Robot, path: str | Path) -> MotionLog:
    """A log CSV: ``t`` (s, increasing), a position column per motor (by its name) and a torque column
    per motor (``NAME.tau``, N m; or ``NAME.cmd``, command counts of full scale ``command_full_scale``
    at the torque limit), and optionally every motor's velocity ``NAME.vel`` and acceleration
    ``NAME.acc`` (used, filtered as the positions are, instead of differentiating). `modelgen
    simulate`'s result.csv (``t[s]``, ``q_measN[...]``, ``tauN[...]``) is read as well. Every problem
    names the file, row and column."""
    from modelgen.sim.user_trajectory import csv_rows

    label = str(path)
    rows = csv_rows(Path(path))
    header = [h.strip() for h in rows[0]]
    n, names = robot.n, robot.motor_names
    if header[0] == "t[s]":  # modelgen simulate's result.csv
        plain = [h.split("[")[0] for h in header]
        pos_cols = [f"q_meas{i + 1}" for i in range(n)]
        tau_cols = [f"tau{i + 1}" for i in range(n)]
        scale = np.ones(n)
    else:
        if header[0] != "t":
            raise DescriptionError(label, "row 1, column 1", f"must be t (time in s), got {header[0]!r}")
        plain = header
        pos_cols = names
        commanded = [f"{m}.cmd" in header for m in names]
        tau_cols = [f"{m}.cmd" if c else f"{m}.tau" for m, c in zip(names, commanded)]
        scale = np.where(commanded, robot.torque_limits / robot.command_full_scale, 1.0)
    extra: list[str] = []
    for suffix in (".vel", ".acc"):
        given = [f"{m}{suffix}" in plain for m in names]
        if any(given) and not all(given):
            raise DescriptionError(label, "row 1", f"give a {suffix[1:]} column for every motor or for none")
        extra += [f"{m}{suffix}" for m in names] if all(given) and header[0] == "t" else []
    for col in pos_cols + tau_cols:
        if col not in plain:
            raise DescriptionError(
                label, "row 1", f"no column {col!r} (give t, each motor's position {', '.join(names)} and its torque "
                "NAME.tau in N m or command NAME.cmd)",
            )  # fmt: skip
    idx = [0] + [plain.index(c) for c in pos_cols + tau_cols + extra]
    values = np.zeros((len(rows) - 1, len(idx)))
    for r, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise DescriptionError(label, f"row {r}", f"has {len(row)} values; the header has {len(header)} columns")
        for c, i in enumerate(idx):
            try:
                v = float(row[i])
            except ValueError:
                raise DescriptionError(label, f"row {r}, column {header[i]}", f"not a number ({row[i]!r})") from None
            if not math.isfinite(v):
                raise DescriptionError(label, f"row {r}, column {header[i]}", f"must be finite (got {row[i]})")
            values[r - 2, c] = v
    t = values[:, 0]
    bad = np.nonzero(np.diff(t) <= 0)[0]
    if bad.size:
        raise DescriptionError(label, f"row {int(bad[0]) + 3}, column t", "time must increase")
    dt = np.diff(t)
    if np.max(dt) > 1.01 * np.min(dt):
        raise DescriptionError(label, "column t", "the samples must be evenly spaced (the zero-phase filter needs it)")
    vel = values[:, 1 + 2 * n : 1 + 3 * n] if f"{names[0]}.vel" in extra else None
    acc_at = 1 + (3 if vel is not None else 2) * n
    acc = values[:, acc_at : acc_at + n] if f"{names[0]}.acc" in extra else None
    return MotionLog(label, t, values[:, 1 : 1 + n], values[:, 1 + n : 1 + 2 * n] * scale, vel, acc)


@dataclass(frozen=True)
class FilterOptions:
    cutoff_hz: float = 10.0  # the parallel low-pass of W and tau (and the decimation's)
    order: int = 4
    # the low-pass of the positions before differentiation; default 4 x cutoff_hz (at most 0.8 x the
    # log's Nyquist): W is nonlinear in q, so W of positions filtered at the parallel cut-off is not the
    # parallel-filtered W when the motion has content near it (a closed loop of 12 Hz bandwidth logged
    # through 10 Hz biased the SPRINTA shoulder drive's inertia by 4 standard deviations)
    differentiation_cutoff_hz: float | None = None
    decimate_to_hz: float | None = None  # default twice the cut-off
    trim_s: float | None = None  # dropped at each end; default 3 / cutoff
    # the logged torque acts this long after its time stamp: half a sample for a command the drive holds
    # over the sample (a zero-order hold), 0 for a torque measured at the sample instant
    torque_delay_s: float = 0.0
    # a motor's equations where it moves slower than this share of its velocity limit are not used
    min_speed_share: float = 0.1


def prepare(
    reg: IdentificationRegressor, log: MotionLog, options: FilterOptions = FilterOptions()
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, W, tau, qd) of a log: positions through a zero-phase low-pass (``differentiation_cutoff_hz``),
    velocities and accelerations by central differences of the filtered positions (or the logged ones,
    through the same filter),
    the regressor W of those states; then W's columns and the torques through the same filter
    (Gautier's parallel filtering: both sides of tau = W delta see the same attenuation, so a sharp
    Coulomb term is not compared with a smoothed torque), the edges trimmed, and every ``step``-th
    sample kept. W is stacked sample by sample (N n rows)."""
    from scipy.signal import butter, sosfiltfilt

    dt = float(np.mean(np.diff(log.t)))
    nyquist = 0.5 / dt
    if not 0 < options.cutoff_hz < nyquist:
        raise ModelgenError(
            f"{log.label}: the cut-off {options.cutoff_hz:g} Hz must be below the log's Nyquist {nyquist:g} Hz"
        )
    sos = butter(options.order, options.cutoff_hz / nyquist, output="sos")
    f_diff = options.differentiation_cutoff_hz or min(4.0 * options.cutoff_hz, 0.8 * nyquist)
    if not options.cutoff_hz <= f_diff < nyquist:
        raise ModelgenError(
            f"{log.label}: the differentiation cut-off {f_diff:g} Hz must lie between the cut-off "
            f"{options.cutoff_hz:g} Hz and the log's Nyquist {nyquist:g} Hz"
        )
    sos_diff = butter(options.order, f_diff / nyquist, output="sos")
    q = sosfiltfilt(sos_diff, log.q, axis=0)
    qd = sosfiltfilt(sos_diff, log.qd, axis=0) if log.qd is not None else np.gradient(q, dt, axis=0)
    qdd = sosfiltfilt(sos_diff, log.qdd, axis=0) if log.qdd is not None else np.gradient(qd, dt, axis=0)
    n, p = log.q.shape[1], len(reg.columns)
    W = sosfiltfilt(sos, reg.evaluate(q, qd, qdd).reshape(len(log.t), n, p), axis=0)
    tau = sosfiltfilt(sos, log.tau, axis=0)
    if options.torque_delay_s:
        tau = np.stack([np.interp(log.t - options.torque_delay_s, log.t, tau[:, i]) for i in range(n)], axis=1)
    trim = options.trim_s if options.trim_s is not None else 3.0 / options.cutoff_hz
    rate = options.decimate_to_hz or 2.0 * options.cutoff_hz
    step = max(1, int(round(1.0 / (rate * dt))))
    keep = np.nonzero((log.t >= log.t[0] + trim) & (log.t <= log.t[-1] - trim))[0][::step]
    if keep.size < 10:
        raise ModelgenError(f"{log.label}: too short: {keep.size} samples left after trimming {trim:g} s at each end")
    return log.t[keep], W[keep].reshape(-1, p), tau[keep], qd[keep]


@dataclass(frozen=True)
class SimulatedLogging:
    """How :func:`simulated_log` measures: the torque logged is what the drive applied plus Gaussian
    noise of ``torque_noise_share`` of each torque limit; positions are the loop's encoder readings
    (quantised, with the profile's encoder noise)."""

    torque_noise_share: float = 0.002
    # a row every this long (rounded to controller samples); None: every sample. Rows taken from a
    # noisier command without an anti-alias filter alias its noise (1 ms rows of planar2's 0.2 ms loop
    # covered rotor_inertia_q1 in 85 % of 20 seeds instead of 95 %+)
    log_period_s: float | None = None
    periods: int = 2
    controller: str = "computed_torque"
    plant_dt: float = 1e-4


def perturbed_parameters(robot: Robot, rng: np.random.Generator, share: float = 0.2) -> dict[str, float]:
    """Every body's standard parameters with a physically consistent error of up to ``share``: its mass,
    each coordinate of its COG and its inertia at the COG (the whole tensor) each scaled by
    U(1 - share, 1 + share); a drive body under cog_only keeps its COG at the origin. Keyed as the
    regressor's columns (``{parameter}_{body}``)."""
    from modelgen.description import rotation_matrix

    fixed_h = _cog_only(robot)
    out: dict[str, float] = {}
    for body in robot.data.bodies:
        R = rotation_matrix(body.rotation, str(robot.source), body.name)
        m = body.mass * rng.uniform(1 - share, 1 + share)
        c = (
            np.zeros(3)
            if body.name in fixed_h
            else (R @ np.array(body.cog, dtype=float)) * rng.uniform(1 - share, 1 + share, 3)
        )
        inertia = R @ np.array(body.inertia, dtype=float) @ R.T * rng.uniform(1 - share, 1 + share)
        I_o = inertia + m * (float(c @ c) * np.eye(3) - np.outer(c, c))
        values = [m, *(m * c), I_o[0, 0], I_o[0, 1], I_o[0, 2], I_o[1, 1], I_o[1, 2], I_o[2, 2]]
        out.update({f"{p}_{body.name}": float(v) for p, v in zip(PARAMETER_NAMES, values)})
    return out


def simulated_log(
    study: Any,
    trajectory: FourierTrajectory,
    profile: Any,
    truth: dict[str, float],
    seed: int,
    logging: SimulatedLogging = SimulatedLogging(),
) -> MotionLog:
    """A log of ``trajectory`` run in closed loop (``logging.controller`` on the CAD model, the study's
    default gains) on the reference plant under ``profile`` whose inertial parameters are ``truth``
    (regressor column name -> value; the others the description's) - the simulated identification of
    issue 28. The profile's amplifier, delay and torque drop are what a torque log cannot see: leave
    them out of ``profile`` for a log of the applied torque."""
    from modelgen.sim.plant import Plant
    from modelgen.sim.simulation import SimulationConfig, simulate
    from modelgen.sim.trajectory import Trajectory

    robot = study.robot
    dt = 5e-4
    t = np.round(np.arange(0.0, logging.periods * trajectory.period_s + dt / 2, dt), 12)
    q, qd, qdd = trajectory.evaluate(t)
    traj = Trajectory(
        "excitation", robot.name, t, q, qd, qdd, np.zeros((len(t), 3)), trajectory.period_s, 0.0, trajectory.describe()
    )
    plant = study.plant(profile, logging.plant_dt)  # the study's, compiled once
    if not isinstance(plant, Plant):  # the ideal profile's rigid plant has no parameters to set
        plant = Plant(robot, study.model, profile, logging.plant_dt)
    theta = plant.parameters_with(truth)
    ctl = study.controller(logging.controller, "full")
    config = SimulationConfig(plant_dt=logging.plant_dt, decimation=int(round(ctl.sample_period / logging.plant_dt)))
    if shutil.which("gcc") or shutil.which("cc"):  # the whole loop in C: the same numbers, no Python per sample
        from modelgen.analysis.c_engine import step_package
        from modelgen.sim.profile_loop import loop_library, run_profile_loop

        run = loop_library(step_package(study, ctl), robot.name, ctl, plant)
        res = run_profile_loop(run, robot, ctl, traj, config, plant, theta, seed)
    else:
        res = simulate(robot, study.specs, ctl, traj, config, plant=plant, theta=theta, seed=seed)
    every = 1 if logging.log_period_s is None else max(1, int(round(logging.log_period_s / ctl.sample_period)))
    rows = slice(None, None, every)
    t_log, q_log, tau_log = res.t[rows], res.q_measured[rows], res.tau[rows]
    rng = np.random.default_rng(10_000 + seed)
    noise = rng.normal(size=tau_log.shape) * logging.torque_noise_share * robot.torque_limits
    label = f"simulated {trajectory.describe()}, seed {seed}"
    return MotionLog(label, t_log, q_log, tau_log + noise, tau_applied=tau_log)


# -------------------------------------------------------------------------------------- estimates


@dataclass
class Estimate:
    method: str  # ols, wls, physical
    names: list[str]
    values: np.ndarray
    std: np.ndarray | None  # per parameter; None where the method gives none
    residual_rms: np.ndarray  # per motor, on the identification log
    full: dict[str, np.ndarray] | None = None  # physical: every body's ten parameters, by body

    def to_dict(self) -> dict[str, Any]:
        return {
            "method": self.method,
            "parameters": {
                name: {"value": float(v), **({"std": float(self.std[k])} if self.std is not None else {})}
                for k, (name, v) in enumerate(zip(self.names, self.values))
            },
            "residual_rms": self.residual_rms.tolist(),
        }


@dataclass
class Identification:
    robot: Robot
    regressor: IdentificationRegressor
    base: BaseParameters
    samples: int
    condition: float
    ols: Estimate
    wls: Estimate
    physical: Estimate  # the full parameter vector, in the regressor's column order
    cad_base: np.ndarray
    filter: FilterOptions
    log: str
    seconds: dict[str, float] = field(default_factory=dict)
    solver: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {
            "robot": self.robot.name,
            "description_sha256": self.robot.hash,
            "log": self.log,
            "samples": self.samples,
            "filter": asdict(self.filter),
            "rank": self.base.rank,
            "rank_tolerance": self.base.tolerance,
            "base_parameters": [
                {"name": name, "combination": comb, "in_lengths": sym, "cad": float(c)}
                for name, comb, sym, c in zip(
                    self.base.names,
                    self.base.combinations(),
                    self.base.symbolic_combinations(description_lengths(self.robot)),
                    self.cad_base,
                )
            ],
            "condition_number": self.condition,
            "ols": self.ols.to_dict(),
            "wls": self.wls.to_dict(),
            "physical": {**self.physical.to_dict(), "solver": self.solver},
            "physical_base": dict(zip(self.base.names, self.base.values(self.physical.values).tolist())),
            "written_as_zero": insignificant_motor_terms(self),
            "seconds": self.seconds,
        }


def _per_motor_rms(r: np.ndarray, motors: np.ndarray, n: int) -> np.ndarray:
    return np.array([np.sqrt(np.mean(r[motors == i] ** 2)) if np.any(motors == i) else 0.0 for i in range(n)])


def _least_squares(
    W: np.ndarray, y: np.ndarray, motors: np.ndarray, n: int, names: list[str], method: str, weights: np.ndarray | None
) -> Estimate:
    """Least squares over equation rows, each row one motor's (``motors``), weighted by its motor's weight."""
    w = np.ones(n) if weights is None else weights
    rw = w[motors]
    Wn, yn = W * rw[:, None], y * rw
    beta, *_ = np.linalg.lstsq(Wn, yn, rcond=None)
    r = yn - Wn @ beta
    dof = max(len(y) - W.shape[1], 1)
    s2 = float(r @ r) / dof
    cov = s2 * np.linalg.inv(Wn.T @ Wn)
    return Estimate(method, names, beta, np.sqrt(np.diag(cov)), _per_motor_rms(y - W @ beta, motors, n))


def full_cad(robot: Robot) -> dict[str, np.ndarray]:
    """Each body's ten standard parameters from the description (model/dynamics.py's order)."""
    return {b.name: np.array([float(v) for v in body_parameters(b, robot)]) for b in robot.data.bodies}


def _cog_only(robot: Robot) -> set[str]:
    """Bodies whose first moments the description cannot carry (a drive body under the cog_only variant)."""
    if robot.data.variants.drive_inertia != "cog_only":
        return set()
    return {b.name for b in robot.data.bodies if b.drive}


def physical_estimate(
    reg: IdentificationRegressor,
    W: np.ndarray,
    y: np.ndarray,
    motors: np.ndarray,
    weights: np.ndarray,
    pull: float = 1e-9,  # 1e-6 biased a weakly excited direction: the SPRINTA's motor 1 held out 35 % worse than OLS
) -> tuple[Estimate, str]:
    """The physically consistent estimate (the module's doc) as an SDP: every body's ten parameters
    free (those the regressor lacks stay at the CAD values through the pull), pseudo-inertia PSD,
    masses at least 1e-3 of the CAD's, friction and rotor inertia not negative. ``pull`` weighs
    |delta - delta_CAD|^2 against the weighted residuals, each normalised (sum of squares per sample
    and per column scale)."""
    import cvxpy as cp

    robot = reg.robot
    n = robot.n
    cad = full_cad(robot)
    bodies = list(cad)
    d = {b: cp.Variable(10, name=f"delta_{b}") for b in bodies}
    motor_cols = [k for k, c in enumerate(reg.columns) if c.motor is not None]
    m = cp.Variable(len(motor_cols), name="motor_terms")
    pieces = []
    for k, c in enumerate(reg.columns):
        if c.body is not None:
            pieces.append(d[c.body][PARAMETER_NAMES.index(c.kind)])
        else:
            pieces.append(m[motor_cols.index(k)])
    delta = cp.hstack(pieces)
    rw = weights[motors]
    Wn, yn = W * rw[:, None], y * rw
    col_scale = np.maximum(np.linalg.norm(Wn, axis=0), 1e-12)
    fit = cp.sum_squares(Wn @ delta - yn) / len(yn)
    prior = sum(cp.sum_squares(d[b] - cad[b]) for b in bodies) + cp.sum_squares(m - reg.cad[motor_cols])
    scale = float(np.mean(col_scale**2)) / len(yn)
    constraints = []
    fixed_h = _cog_only(robot)
    for b in bodies:
        v = d[b]
        mass, h = v[0], v[1:4]
        Ixx, Ixy, Ixz, Iyy, Iyz, Izz = (v[i] for i in range(4, 10))
        inertia = cp.bmat([[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]])
        sigma = 0.5 * cp.trace(inertia) * np.eye(3) - inertia
        P = cp.Variable((4, 4), PSD=True, name=f"pseudo_inertia_{b}")
        constraints += [P[:3, :3] == sigma, P[:3, 3] == h, P[3, 3] == mass, mass >= 1e-3 * max(cad[b][0], 1e-6)]
        if b in fixed_h:
            constraints.append(h == 0)
    for j, k in enumerate(motor_cols):
        if reg.columns[k].kind != "offset":
            constraints.append(m[j] >= 0)
    prob = cp.Problem(cp.Minimize(fit + pull * scale * prior), constraints)
    try:
        prob.solve(solver=cp.CLARABEL)
    except cp.SolverError as exc:
        raise ModelgenError(f"the physically consistent estimate failed: {exc}") from None
    if prob.status not in ("optimal", "optimal_inaccurate") or delta.value is None:
        raise ModelgenError(f"the physically consistent estimate did not solve: {prob.status}")
    values = np.array(delta.value, dtype=float)
    full = {b: np.array(d[b].value, dtype=float) for b in bodies}
    est = Estimate("physical", reg.names, values, None, _per_motor_rms(y - W @ values, motors, n), full)
    return est, f"Clarabel {prob.status} via cvxpy {cp.__version__}"


def identify(
    model: DynamicsModel,
    log: MotionLog,
    filter_options: FilterOptions = FilterOptions(),
    reg: IdentificationRegressor | None = None,
) -> Identification:
    """OLS, WLS and the physically consistent estimate from one log (the module's doc)."""
    t0 = time.perf_counter()
    reg = reg or identification_regressor(model)
    base = base_parameters(reg)
    t_s, W, tau, qd = prepare(compiled_regressor(reg), log, filter_options)
    n = model.n
    # a motor's equation at a sample where it moves slower than its floor is left out: there its
    # Coulomb term turns sign, and the velocity of quantised positions is least accurate (on the
    # SPRINTA's simulated logs a floor of 5 times the Coulomb smoothing left its motor 2 friction
    # biased by 3-4 standard deviations; 10 % of the velocity limit, by less than one)
    floor = filter_options.min_speed_share * model.robot.velocity_limits
    used = (np.abs(qd) >= floor).ravel()
    motors = np.tile(np.arange(n), len(t_s))[used]
    W, y = W[used], tau.ravel()[used]
    Wb = base.regressor(W)
    t1 = time.perf_counter()
    ols = _least_squares(Wb, y, motors, n, base.names, "ols", None)
    weights = 1.0 / np.maximum(ols.residual_rms, 1e-12 * max(float(np.max(ols.residual_rms)), 1e-300))
    wls = _least_squares(Wb, y, motors, n, base.names, "wls", weights)
    t2 = time.perf_counter()
    phys, solver = physical_estimate(reg, W, y, motors, weights)
    t3 = time.perf_counter()
    sv = np.linalg.svd(Wb, compute_uv=False)
    return Identification(
        model.robot, reg, base, len(t_s), float(sv[0] / sv[-1]), ols, wls, phys, base.values(reg.cad),
        filter_options, log.label, {"regressor": t1 - t0, "least_squares": t2 - t1, "physical": t3 - t2}, solver,
    )  # fmt: skip


# ------------------------------------------------------------------------------------- validation


SERIES_POINTS = 1500  # at most this many samples of the held-out torques kept for the report's figure


@dataclass
class Validation:
    log: str
    torque_limits: np.ndarray
    rms: dict[str, np.ndarray]  # model -> per motor RMS torque error (N m)
    series: dict[str, list[Any]] = field(default_factory=dict)  # t, measured and predicted torques (decimated)

    def percent(self, which: str) -> np.ndarray:
        return 100 * self.rms[which] / self.torque_limits

    def to_dict(self) -> dict[str, Any]:
        return {
            "log": self.log,
            "rms_torque_error": {k: v.tolist() for k, v in self.rms.items()},
            "rms_percent_of_limit": {k: self.percent(k).tolist() for k in self.rms},
            "series": self.series,
        }


def from_dict(model: DynamicsModel, data: dict[str, Any], where: str) -> Identification:
    """An identification read back from :meth:`Identification.to_dict` for the CAD ``model``: its
    regressor and base parameters are recomputed (deterministic) and must name the same parameters."""
    reg = identification_regressor(model)
    base = base_parameters(reg)
    try:
        if data["description_sha256"] != model.robot.hash:
            raise ModelgenError(
                f"{where}: identified on another description (sha256 {data['description_sha256'][:12]}...)"
            )
        names = [b["name"] for b in data["base_parameters"]]
        if names != base.names:
            raise ModelgenError(f"{where}: its base parameters are not this model's ({', '.join(names)})")

        def estimate(key: str, order: list[str]) -> Estimate:
            params = data[key]["parameters"]
            values = np.array([params[k]["value"] for k in order], dtype=float)
            std = np.array([params[k]["std"] for k in order], dtype=float) if "std" in params[order[0]] else None
            return Estimate(key, order, values, std, np.array(data[key]["residual_rms"], dtype=float))

        ols, wls, phys = estimate("ols", base.names), estimate("wls", base.names), estimate("physical", reg.names)
        filt = FilterOptions(**data["filter"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelgenError(f"{where}: not an identification written by modelgen identify ({exc!r})") from None
    return Identification(
        model.robot, reg, base, int(data["samples"]), float(data["condition_number"]), ols, wls, phys,
        base.values(reg.cad), filt, str(data["log"]), solver=str(data["physical"].get("solver", "")),
    )  # fmt: skip


def validate(ident: Identification, log: MotionLog) -> Validation:
    """Torque prediction error on a held-out log: the CAD model, OLS and WLS base parameters and the
    physically consistent estimate, through the same filtering as the identification."""
    reg, base = ident.regressor, ident.base
    t, W, tau, _ = prepare(compiled_regressor(reg), log, ident.filter)
    Wb = base.regressor(W)
    n = reg.robot.n
    pred = {
        "cad": W @ reg.cad,
        "ols": Wb @ ident.ols.values,
        "wls": Wb @ ident.wls.values,
        "physical": W @ ident.physical.values,
    }
    rms = {k: np.sqrt(np.mean((p.reshape(-1, n) - tau) ** 2, axis=0)) for k, p in pred.items()}
    every = max(1, int(math.ceil(len(t) / SERIES_POINTS)))
    series = {"t": t[::every].tolist(), "measured": tau[::every].tolist()}
    series.update({k: pred[k].reshape(-1, n)[::every].tolist() for k in ("cad", "physical")})
    return Validation(log.label, reg.robot.torque_limits, rms, series)


def record_paths(robot: Robot) -> tuple[Path, Path] | None:
    """The identification JSON and the validation JSON beside an overlay (None for a description)."""
    if robot.source.base is None or robot.source.path is None:
        return None
    overlay = Path(robot.source.path)
    return overlay.with_suffix(".json"), overlay.with_suffix(".validation.json")


def read_identification_record(robot: Robot) -> dict[str, Any] | None:
    """What `modelgen identify` and `modelgen validate` wrote beside an overlay, for the report: the
    identification (and its validation when there is one), or None when ``robot`` is not an overlay or
    nothing was written. A record that is there but unreadable is a one-line error."""
    paths = record_paths(robot)
    if paths is None or not paths[0].exists():
        return None
    out: dict[str, Any] = {}
    for key, path in zip(("identification", "validation"), paths):
        if not path.exists():
            continue
        try:
            out[key] = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise ModelgenError(f"{path}: cannot be read as an identification record ({exc})") from None
        out[f"{key}_path"] = path.name
    ident = out["identification"]
    needed = ("base_parameters", "ols", "wls", "physical_base", "condition_number", "samples", "rank", "log", "filter")
    missing = [k for k in needed if k not in ident]
    if missing:
        raise ModelgenError(f"{paths[0]}: not an identification written by modelgen identify (no {', '.join(missing)})")
    if "validation" in out and not {"rms_torque_error", "rms_percent_of_limit"} <= set(out["validation"]):
        raise ModelgenError(f"{paths[1]}: not a validation written by modelgen validate")
    return out


# ------------------------------------------------------------------------------------------ overlay


def insignificant_motor_terms(ident: Identification) -> list[str]:
    """Motor terms the data do not support: a base parameter that is the term alone (no other parameter
    in its combination) whose OLS estimate is within 3 standard deviations of 0, and any motor term
    the physically consistent estimate holds at its bound of 0 (below 1e-9 of the motor's torque
    limit). The overlay writes them as 0, so the generated C carries no friction or rotor inertia the
    log does not support."""
    base, ols = ident.base, ident.ols
    limits = ident.robot.torque_limits
    out = []
    for r, j in enumerate(base.base):
        col = base.columns[j]
        alone = not np.any(base.K[r])  # an empty row (every column a base one) is alone too
        if col.motor is not None and col.kind != "offset" and alone and ols.std is not None:
            if abs(ols.values[r]) < 3 * ols.std[r]:
                out.append(col.name)
    for k, col in enumerate(ident.regressor.columns):
        at_bound = (
            col.motor is not None and col.kind != "offset" and ident.physical.values[k] <= 1e-9 * limits[col.motor]
        )
        if at_bound and col.name not in out:
            out.append(col.name)
    return out


def overlay_text(ident: Identification, description: str, name: str | None = None) -> str:
    """The physically consistent estimate as a description overlay (description/overlay.py) of
    ``description`` (what the overlay names: a built-in robot or a path relative to the overlay)."""
    import tomli_w

    from modelgen.description import rotation_matrix

    robot = ident.robot
    full = ident.physical.full
    if full is None:
        raise ModelgenError("an overlay is written from a physically consistent estimate computed here, not read back")
    fixed_h = _cog_only(robot)
    info: dict[str, Any] = {"description": description}
    if name:
        info["name"] = name
    info["description_sha256"] = robot.hash
    info["note"] = (
        f"identified from {Path(ident.log).name}: {ident.samples} samples, condition number {ident.condition:.4g}"
    )
    bodies = []
    for body in robot.data.bodies:
        p = full[body.name]
        mass = float(p[0])
        if body.name in fixed_h:  # cog_only: the first moments are not the body's; keep its COG
            c = rotation_matrix(body.rotation, str(robot.source), body.name) @ np.array(body.cog, dtype=float)
            shift = np.zeros((3, 3))
        else:
            c = p[1:4] / mass
            shift = mass * (float(c @ c) * np.eye(3) - np.outer(c, c))
        Ixx, Ixy, Ixz, Iyy, Iyz, Izz = p[4:]
        I_c = np.array([[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]]) - shift
        bodies.append({"name": body.name, "mass": mass, "cog": [float(x) for x in c], "inertia": I_c.tolist()})
    by_motor: dict[int, dict[str, Any]] = {}
    zero = set(insignificant_motor_terms(ident))
    for col, v in zip(ident.regressor.columns, ident.physical.values):
        if col.motor is not None and col.kind != "offset":
            value = 0.0 if col.name in zero else max(float(v), 0.0)
            by_motor.setdefault(col.motor, {"name": robot.motor_names[col.motor]})[col.kind] = value
    motors = []
    for i, terms in sorted(by_motor.items()):
        if "coulomb_friction" in terms:
            terms["friction_smoothing"] = float(ident.regressor.smoothing[i])
        motors.append(terms)
    head = "# Identified by modelgen identify (the physically consistent estimate; the JSON beside it has the rest).\n"
    return head + tomli_w.dumps({"overlay": info, "bodies": bodies, "motors": motors})


__all__ = [
    "ExcitationDesign",
    "ExcitationOptions",
    "FilterOptions",
    "FourierTrajectory",
    "Identification",
    "MotionLog",
    "Validation",
    "design_excitation",
    "from_dict",
    "identify",
    "insignificant_motor_terms",
    "overlay_text",
    "prepare",
    "perturbed_parameters",
    "read_identification_record",
    "read_log",
    "record_paths",
    "simulated_log",
    "SimulatedLogging",
    "validate",
]
