"""What the simplified models cost in torque: each against the full model, term by term.

Cases: the demand of each of the robot's tests (motor positions, velocities and accelerations
along the trajectory) and a random sample of the workspace (joint angles uniform in their ranges,
rates uniform within the velocity limits and ten times them for accelerations). On each case the
torque error tau_simplified - tau_full is split exactly into

    inertia   (M_s - M(q)) qdd
    Coriolis  c_s(q, qd) - C(q, qd) qd
    gravity   G_s(q) - G(q)       (G_s = 0 for the members without gravity)

and summarised per motor as RMS and max, in N m and as % of the motor's torque limit.

modelling notes, decision 10 leaves the eq. 96 sparsity pattern and the averaging sample selectable;
:func:`pattern_sample_study` refits eq. 96 for each combination and reports its error.
"""

from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from modelgen.description import Robot, TrajectoryOptions
from modelgen.model.interfaces import DynamicsModel, Reference
from modelgen.model.sampling import random_motor_states
from modelgen.model.simplified import Sample, SimplifiedModel, default_sample, fit_family
from modelgen.sim.trajectory import make_trajectory

WORKSPACE = "workspace"


@dataclass(frozen=True)
class Case:
    name: str
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    description: str


def evaluation_cases(
    robot: Robot,
    tests: tuple[str, ...],
    workspace_states: int = 2000,
    seed: int = 11,
    options: TrajectoryOptions | None = None,
) -> list[Case]:
    """The demands of the robot's ``tests`` (timed by ``options``, the study file's) and a random workspace sample."""
    cases = []
    for name in tests:
        tr = make_trajectory(robot, name, options)
        cases.append(Case(name, tr.q, tr.qd, tr.qdd, f"demand of the {name} test, {len(tr.t)} samples"))
    q, qd, qdd = random_motor_states(robot, workspace_states, seed=seed)
    cases.append(
        Case(
            WORKSPACE,
            q,
            qd,
            qdd,
            f"{workspace_states} random states: joint angles uniform in range, "
            f"|qd| <= velocity limit, |qdd| <= 10 x velocity limit (seed {seed})",
        )
    )
    return cases


def _stats(err: np.ndarray, limits: np.ndarray) -> dict:
    rms = np.sqrt(np.mean(err**2, axis=0))
    mx = np.max(np.abs(err), axis=0)
    return {
        "rms_Nm": rms.round(4).tolist(),
        "max_Nm": mx.round(4).tolist(),
        "rms_pct_limit": (100 * rms / limits).round(3).tolist(),
        "max_pct_limit": (100 * mx / limits).round(3).tolist(),
    }


@dataclass
class AccuracyRow:
    model: str
    case: str
    total: dict
    inertia: dict
    coriolis: dict
    gravity: dict


class _MemoizedReference:
    """The full model's numeric reference with its mass matrix, Coriolis and gravity kept per input:
    the assessment asks for the same terms on the same states once per simplified model and per
    refit (45 times on 3 cases and one sample); each is computed once. Results are read-only, so
    that a caller changing one in place fails instead of changing the next caller's."""

    def __init__(self, ref: Reference) -> None:
        self._ref = ref
        self._memo: dict[tuple, np.ndarray] = {}
        self.n = ref.n

    def _call(self, name: str, *arrays: ArrayLike) -> np.ndarray:
        blobs = [np.ascontiguousarray(a, dtype=float) for a in arrays]
        key = (name, *((b.shape, hashlib.sha1(b.tobytes()).digest()) for b in blobs))
        if key not in self._memo:
            out = np.asarray(getattr(self._ref, name)(*blobs))
            out.setflags(write=False)
            self._memo[key] = out
        return self._memo[key]

    def mass_matrix(self, q: ArrayLike) -> np.ndarray:
        return self._call("mass_matrix", q)

    def coriolis(self, q: ArrayLike, qd: ArrayLike) -> np.ndarray:
        return self._call("coriolis", q, qd)

    def gravity(self, q: ArrayLike) -> np.ndarray:
        return self._call("gravity", q)

    def __getattr__(self, name: str) -> Any:  # every other term, as the reference computes it
        return getattr(self._ref, name)


def model_errors(ref: Reference, simp: SimplifiedModel, case: Case, limits: np.ndarray) -> AccuracyRow:
    M = ref.mass_matrix(case.q)
    e_inertia = simp.inertia_torque(case.q, case.qdd) - np.einsum("kij,kj->ki", M, case.qdd)
    e_coriolis = simp.coriolis_torque(case.q, case.qd) - ref.coriolis(case.q, case.qd)
    e_gravity = simp.gravity_torque(case.q) - ref.gravity(case.q)
    total = e_inertia + e_coriolis + e_gravity
    return AccuracyRow(
        simp.name,
        case.name,
        _stats(total, limits),
        _stats(e_inertia, limits),
        _stats(e_coriolis, limits),
        _stats(e_gravity, limits),
    )


@dataclass
class StudyRow:
    pattern: str
    sample: str
    constants: dict
    errors: dict  # case -> total error stats


@dataclass
class AccuracyReport:
    robot: str
    cases: list[dict]
    models: dict  # name -> summary, fit sample
    rows: list[AccuracyRow]
    study: list[StudyRow]

    def row(self, model: str, case: str) -> AccuracyRow:
        return next(r for r in self.rows if r.model == model and r.case == case)

    def to_dict(self) -> dict:
        return asdict(self)

    def table(self) -> str:
        fmt = lambda v: "/".join(f"{x:.2f}" for x in v)  # noqa: E731
        out = [
            "torque error of each simplified model against the full model, per motor (N m; % of limit)",
            f"{'model':20s} {'case':14s} {'RMS':>22s} {'max':>22s} {'RMS % lim':>18s} "
            f"{'RMS inertia':>20s} {'RMS Coriolis':>20s} {'RMS gravity':>20s}",
        ]
        for r in self.rows:
            out.append(
                f"{r.model:20s} {r.case:14s} {fmt(r.total['rms_Nm']):>22s} {fmt(r.total['max_Nm']):>22s} "
                f"{fmt(r.total['rms_pct_limit']):>18s} {fmt(r.inertia['rms_Nm']):>20s} "
                f"{fmt(r.coriolis['rms_Nm']):>20s} {fmt(r.gravity['rms_Nm']):>20s}"
            )
        out.append("")
        out.append(
            "eq. 96 refitted per sparsity pattern and averaging sample (modelling notes, decision 10): "
            "RMS torque error per motor (N m)"
        )
        cases = [c["name"] for c in self.cases]
        out.append(f"{'pattern':28s} {'fitted on':22s} " + " ".join(f"{c:>20s}" for c in cases))
        for s in self.study:
            out.append(
                f"{s.pattern:28s} {s.sample:22s} " + " ".join(f"{fmt(s.errors[c]['rms_Nm']):>20s}" for c in cases)
            )
        return "\n".join(out)


def _patterns(model: DynamicsModel) -> list[tuple[str, list, list]]:
    n = model.n
    opts = model.robot.simplified
    diag_m = [[i, i] for i in range(1, n + 1)]
    dense_m = [[i, j] for i in range(1, n + 1) for j in range(1, n + 1)]
    diag_c = [[i, i, i] for i in range(1, n + 1)]
    all_c = [[r, j, k] for r in range(1, n + 1) for j in range(1, n + 1) for k in range(j, n + 1)]
    return [
        ("description (eq. 96)", opts.mass_pattern, opts.coriolis_monomials),
        ("diagonal M and C", diag_m, diag_c),
        ("dense M, eq. 96 C", dense_m, opts.coriolis_monomials),
        ("eq. 96 M, all products", opts.mass_pattern, all_c),
    ]


def _samples(model: DynamicsModel, cases: list[Case]) -> list[tuple[str, Sample]]:
    samples = [("workspace (default)", default_sample(model))]
    tests = [c for c in cases if c.name != WORKSPACE]
    if tests:  # a description without a study file has no test demands to fit on
        q = np.concatenate([c.q for c in tests])
        qd = np.concatenate([c.qd for c in tests])
        label = f"the demands of {', '.join(c.name for c in tests)} ({len(q)} states)"
        samples.append(("test trajectories", Sample(q, qd, label)))
    return samples


def pattern_sample_study(model: DynamicsModel, cases: list[Case], ref: Reference) -> list[StudyRow]:
    limits = model.robot.torque_limits
    rows = []
    for p_label, mass_pattern, monomials in _patterns(model):
        for s_label, sample in _samples(model, cases):
            eq96 = fit_family(model, sample, mass_pattern=mass_pattern, coriolis_monomials=monomials, ref=ref)["eq96"]
            rows.append(
                StudyRow(
                    p_label,
                    s_label,
                    eq96.thesis_constants(),
                    {c.name: model_errors(ref, eq96, c, limits).total for c in cases},
                )
            )
    return rows


def assess(
    model: DynamicsModel,
    family: dict[str, SimplifiedModel],
    tests: tuple[str, ...] = (),
    cases: list[Case] | None = None,
    with_study: bool = True,
    options: TrajectoryOptions | None = None,
) -> AccuracyReport:
    """Each simplified model of ``family`` against the full ``model`` along the ``tests`` and over
    the workspace (or on the given ``cases``)."""
    robot = model.robot
    cases = cases or evaluation_cases(robot, tests, options=options)
    ref: Reference = _MemoizedReference(model.reference)
    limits = robot.torque_limits
    rows = [model_errors(ref, simp, c, limits) for simp in family.values() for c in cases]
    study = pattern_sample_study(model, cases, ref) if with_study and family else []
    return AccuracyReport(
        robot.name,
        [{"name": c.name, "description": c.description, "states": len(c.q)} for c in cases],
        {k: {"summary": v.summary, "fitted_on": v.sample_label} for k, v in family.items()},
        rows,
        study,
    )


def pareto_front(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the (cost, error) points no other point beats on both (ties kept), cheapest first."""
    front = [
        i
        for i, (c, e) in enumerate(points)
        if not any((c2 <= c and e2 <= e) and (c2 < c or e2 < e) for c2, e2 in points)
    ]
    return sorted(front, key=lambda i: points[i][0])
