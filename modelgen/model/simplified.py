"""Simplified models (thesis eq. 96 and a "rigid-average" family), fitted to the full model.

MODELLING.md decision 10: the thesis gives the form of its controller-board model but not its
constants. They are computed here from the full model over a stated sample:

* constant inertia entries: the average of M(q) over the sample, kept only on the sparsity
  pattern (eq. 96: M11, M12 = M21, M22, M33);
* constant Coriolis coefficients: per row, least squares of the full C(q, q') q' against the
  chosen velocity products (eq. 96: row 1 C11 q1'^2 - C12 q2'^2, row 2 -C21 q1'^2 + C22 q2'^2,
  row 3 C33 q3'^2). Coefficients are stored as the signed multiplier of each product; the
  thesis's C12 and C21 are minus the stored ones;
* no gravity.

The family a report compares:

=====================  =========================================================
``eq96``               thesis sparsity, constant M and C coefficients, no gravity
``constant_m``         dense average M only
``constant_mc``        dense average M and every velocity product, no gravity
``full_m_no_gravity``  the full M(q) and C(q, q') q', gravity dropped
=====================  =========================================================
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import sympy as sp
from numpy.typing import ArrayLike

from modelgen.model.dynamics import Model
from modelgen.model.reference import ReferenceModel
from modelgen.model.sampling import workspace_grid

FAMILY = ("eq96", "constant_m", "constant_mc", "full_m_no_gravity")

# Fitted constants are statistics of a sample; 10 significant digits is far beyond their
# accuracy, and rounding makes the generated C byte-identical across BLAS and libm builds
# (whose last bits may differ).
SIGNIFICANT_DIGITS = 10


def _round(x: np.ndarray) -> np.ndarray:
    return np.array([float(f"{v:.{SIGNIFICANT_DIGITS}g}") for v in np.ravel(x)]).reshape(np.shape(x))


@dataclass
class Sample:
    """States the constants are fitted on."""

    q: np.ndarray
    qd: np.ndarray
    label: str


@dataclass
class SimplifiedModel:
    name: str
    summary: str
    n: int
    mass: np.ndarray | None  # constant M, or None for the full M(q)
    monomials: list[tuple[int, int, int]] = field(default_factory=list)  # 0-based (row, j, k)
    coefficients: np.ndarray = field(default_factory=lambda: np.zeros(0))
    fit_rms: np.ndarray | None = None  # per-row RMS residual of the Coriolis fit (N m)
    sample_label: str = ""
    full_reference: ReferenceModel | None = None  # for full_m_no_gravity

    def inertia_torque(self, q: ArrayLike, qdd: ArrayLike) -> np.ndarray:
        """The model's M qdd (constant M, or the full M(q))."""
        q, qdd = np.asarray(q, dtype=float), np.asarray(qdd, dtype=float)
        if self.mass is None:
            assert self.full_reference is not None, "a full-M member carries its reference model"
            return np.einsum("...ij,...j->...i", self.full_reference.mass_matrix(q), qdd)
        return qdd @ self.mass.T

    def coriolis_torque(self, q: ArrayLike, qd: ArrayLike) -> np.ndarray:
        """The model's Coriolis/centripetal torque (constant coefficients, or the full C(q, qd) qd)."""
        q, qd = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
        if self.mass is None:
            assert self.full_reference is not None, "a full-M member carries its reference model"
            return self.full_reference.coriolis(q, qd)
        tau = np.zeros(np.broadcast_shapes(q.shape, qd.shape))
        for (row, j, k), coef in zip(self.monomials, self.coefficients):
            tau[..., row] += coef * qd[..., j] * qd[..., k]
        return tau

    def inverse_dynamics(self, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike) -> np.ndarray:
        """No member has gravity: tau = inertia + Coriolis terms."""
        return self.inertia_torque(q, qdd) + self.coriolis_torque(q, qd)

    def sympy_tau(self, qd_syms: list[sp.Symbol], qdd_syms: list[sp.Symbol]) -> sp.Matrix:
        """Constant-coefficient models as SymPy expressions (the full-M member is generated from the full model)."""
        if self.mass is None:
            raise ValueError("full_m_no_gravity is generated from the full model with gravity set to zero")
        M = sp.Matrix(self.n, self.n, lambda i, j: sp.Float(float(self.mass[i, j]), 17))
        tau = M * sp.Matrix(qdd_syms)
        for (row, j, k), coef in zip(self.monomials, self.coefficients):
            tau[row] += sp.Float(float(coef), 17) * qd_syms[j] * qd_syms[k]
        return tau

    def thesis_constants(self) -> dict[str, float]:
        """Eq. 96's named constants (1-based), with its sign convention for C12 and C21."""
        out = {}
        if self.mass is not None:
            for i in range(self.n):
                for j in range(self.n):
                    if self.mass[i, j] != 0.0:
                        out[f"M{i + 1}{j + 1}"] = float(self.mass[i, j])
        for (row, j, k), coef in zip(self.monomials, self.coefficients):
            if j == k:
                name = f"C{row + 1}{j + 1}"
                out[name] = float(-coef if row != j else coef)
            else:
                out[f"C{row + 1}_{j + 1}{k + 1}"] = float(coef)
        return out


def default_sample(model: Model) -> Sample:
    """The description's stated sample: a joint-angle grid or uniform random points, velocities
    uniform within the motors' velocity limits (seeded, so the constants are reproducible)."""
    robot = model.robot
    opts = robot.data.simplified
    rng = np.random.default_rng(opts.seed)
    if opts.sample == "workspace_grid":
        q = workspace_grid(robot, opts.grid_points)
        label = f"joint-angle grid, {opts.grid_points} points per joint ({len(q)} states)"
    else:
        from modelgen.model.sampling import random_motor_states

        q, _, _ = random_motor_states(robot, opts.random_points, seed=opts.seed)
        label = f"{len(q)} uniform random joint-angle states (seed {opts.seed})"
    vmax = robot.velocity_limits
    qd = rng.uniform(-vmax, vmax, size=q.shape)
    return Sample(q, qd, label + f"; velocities uniform in +/-{vmax.tolist()} rad/s")


def _fit_coriolis(ref: ReferenceModel, sample: Sample, monomials):
    c = ref.coriolis(sample.q, sample.qd)
    coefs = np.zeros(len(monomials))
    rms = np.zeros(ref.n)
    for row in range(ref.n):
        idx = [t for t, (r, _, _) in enumerate(monomials) if r == row]
        if not idx:
            rms[row] = float(np.sqrt(np.mean(c[:, row] ** 2)))
            continue
        A = np.stack([sample.qd[:, monomials[t][1]] * sample.qd[:, monomials[t][2]] for t in idx], axis=1)
        sol, *_ = np.linalg.lstsq(A, c[:, row], rcond=None)
        coefs[idx] = _round(sol)
        sol = coefs[idx]
        rms[row] = float(np.sqrt(np.mean((A @ sol - c[:, row]) ** 2)))
    return coefs, rms


def fit_family(
    model: Model,
    sample: Sample | None = None,
    mass_pattern: list[list[int]] | None = None,
    coriolis_monomials: list[list[int]] | None = None,
    ref: ReferenceModel | None = None,
) -> dict[str, SimplifiedModel]:
    """Fit every member of the family on one sample. Patterns default to the description's."""
    robot = model.robot
    n = robot.n
    ref = ref or ReferenceModel(model)
    sample = sample or default_sample(model)
    opts = robot.data.simplified
    pattern = [tuple(x) for x in (mass_pattern or opts.mass_pattern)]
    monomials = [tuple(x) for x in (coriolis_monomials or opts.coriolis_monomials)]
    M_avg = ref.mass_matrix(sample.q).mean(axis=0)
    M_avg = _round(0.5 * (M_avg + M_avg.T))  # M12 and M21 come from different expressions: equal to rounding
    mask = np.zeros((n, n))
    for i, j in pattern:
        mask[i - 1, j - 1] = 1.0
    mons96 = [(r - 1, j - 1, k - 1) for r, j, k in monomials]
    c96, rms96 = _fit_coriolis(ref, sample, mons96)
    all_mons = [(r, j, k) for r in range(n) for j in range(n) for k in range(j, n)]
    call, rmsall = _fit_coriolis(ref, sample, all_mons)
    zero_rms = _fit_coriolis(ref, sample, [])[1]
    return {
        "eq96": SimplifiedModel(
            "eq96",
            "thesis eq. 96: sparse constant M and C coefficients, no gravity",
            n,
            M_avg * mask,
            mons96,
            c96,
            rms96,
            sample.label,
        ),
        "constant_m": SimplifiedModel(
            "constant_m", "dense average M only", n, M_avg, [], np.zeros(0), zero_rms, sample.label
        ),
        "constant_mc": SimplifiedModel(
            "constant_mc",
            "dense average M and all velocity products, no gravity",
            n,
            M_avg,
            all_mons,
            call,
            rmsall,
            sample.label,
        ),
        "full_m_no_gravity": SimplifiedModel(
            "full_m_no_gravity",
            "full M(q) and C(q, q') q', no gravity",
            n,
            None,
            sample_label=sample.label,
            full_reference=ref,
        ),
    }
