"""Simplified models (thesis eq. 96 and a "rigid-average" family), fitted to the full model.

modelling notes, decision 10: the thesis gives the form of its controller-board model but not its
constants. They are computed here from the full model over a stated sample:

* constant inertia entries: the average of M(q) over the sample, kept only on the sparsity
  pattern (eq. 96: M11, M12 = M21, M22, M33);
* constant Coriolis coefficients: per row, least squares of the full C(q, q') q' against the
  chosen velocity products (eq. 96: row 1 C11 q1'^2 - C12 q2'^2, row 2 -C21 q1'^2 + C22 q2'^2,
  row 3 C33 q3'^2). Coefficients are stored as the signed multiplier of each product; the
  thesis's C12 and C21 are minus the stored ones;
* no gravity (eq. 96 has none); the gravity variants add either the exact G(q) or a least-squares
  fit of it as a trig polynomial in the transmission input angles (the description states the
  harmonics, whether products of two inputs are terms, and the random sample it is fitted on;
  terms the fit gives no weight are dropped and the rest refitted).

The family a report compares:

=====================  =========================================================
``eq96``               thesis sparsity, constant M and C coefficients, no gravity
``eq96_gravity``       eq. 96 plus the exact G(q)
``eq96_gravity_fit``   eq. 96 plus the fitted trig-polynomial G
``gravity_fit``        the fitted G alone (no inertia or Coriolis terms)
``constant_m``         dense average M only
``constant_mc``        dense average M and every velocity product, no gravity
``full_m_no_gravity``  the full M(q) and C(q, q') q', gravity dropped
=====================  =========================================================
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
import sympy as sp
from numpy.typing import ArrayLike

from modelgen.description.robot import sample_kind
from modelgen.model.interfaces import DynamicsModel, Reference
from modelgen.model.sampling import random_motor_states, workspace_grid
from modelgen.model.transmission import Transmissions

FAMILY = (
    "eq96",
    "eq96_gravity",
    "eq96_gravity_fit",
    "gravity_fit",
    "constant_m",
    "constant_mc",
    "full_m_no_gravity",
)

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


# A gravity term is ("1",) (constant), ("cos" | "sin", input, harmonic) or a first-harmonic product
# ("cc" | "cs" | "sc" | "ss", input_j, input_k) of two transmission inputs (0-based).
GravityTerm = tuple


@dataclass(frozen=True)
class GravityFit:
    """G(q) ~ sum_t coefficient[t] * basis_t(u), u = B q + offsets the transmission input angles."""

    B: np.ndarray
    offsets: np.ndarray
    terms: tuple[GravityTerm, ...]
    coefficients: np.ndarray  # (terms, n)
    rms: np.ndarray  # per-motor RMS residual on the fit sample (N m)
    label: str

    def torque(self, q: ArrayLike) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        return basis_matrix(self.terms, q @ self.B.T + self.offsets) @ self.coefficients

    def casadi(self, q: Any) -> Any:
        """The fitted G as a CasADi column of the motor angles ``q``."""
        n = self.coefficients.shape[1]
        u = [
            sum((float(self.B[k, j]) * q[j] for j in range(n) if self.B[k, j]), start=ca.SX(0)) + float(self.offsets[k])
            for k in range(len(self.offsets))
        ]
        parts = gravity_basis(self.terms, u, ca.cos, ca.sin)
        rows = []
        for i in range(n):
            acc: Any = ca.SX(0)
            for x, c in zip(parts, self.coefficients[:, i]):
                if c != 0.0:
                    acc = acc + (float(c) if x is None else float(c) * x)
            rows.append(acc)
        return ca.vertcat(*rows)


def gravity_basis(terms: tuple[GravityTerm, ...] | list[GravityTerm], u: Any, cos: Any, sin: Any) -> list[Any]:
    """Every term from cos and sin of each input ``u[k]`` (None for the constant). Higher harmonics
    come by the angle-sum recurrence, so a harmonic costs multiplications, not another
    transcendental call; ``cos``/``sin`` are NumPy's or CasADi's."""
    used = {t[1] for t in terms if t[0] in ("cos", "sin")}
    used |= {t[i] for t in terms if t[0] in ("cc", "cs", "sc", "ss") for i in (1, 2)}
    top = max([t[2] for t in terms if t[0] in ("cos", "sin")], default=1)
    harm: dict[tuple[str, int, int], Any] = {}
    for k in sorted(used):
        c1, s1 = cos(u[k]), sin(u[k])
        c, sn = c1, s1
        harm[("cos", k, 1)], harm[("sin", k, 1)] = c1, s1
        for h in range(2, top + 1):
            c, sn = c * c1 - sn * s1, sn * c1 + c * s1
            harm[("cos", k, h)], harm[("sin", k, h)] = c, sn
    out: list[Any] = []
    for t in terms:
        if t[0] == "1":
            out.append(None)
        elif t[0] in ("cos", "sin"):
            out.append(harm[t])
        else:
            a = harm[("cos" if t[0][0] == "c" else "sin", t[1], 1)]
            b = harm[("cos" if t[0][1] == "c" else "sin", t[2], 1)]
            out.append(a * b)
    return out


def basis_matrix(terms: tuple[GravityTerm, ...] | list[GravityTerm], u: np.ndarray) -> np.ndarray:
    """The terms at input angles ``u`` (..., inputs), stacked in the last axis (..., terms)."""
    u = np.asarray(u, dtype=float)
    if not terms:  # a robot whose gravity is identically zero: a fit of no terms
        return np.zeros((*u.shape[:-1], 0))
    parts = gravity_basis(terms, np.moveaxis(u, -1, 0), np.cos, np.sin)
    return np.stack([np.ones(u.shape[:-1]) if x is None else x for x in parts], axis=-1)


def gravity_terms(n_inputs: int, harmonics: int, cross_terms: bool) -> list[GravityTerm]:
    terms: list[GravityTerm] = [("1",)]
    for k in range(n_inputs):
        for h in range(1, harmonics + 1):
            terms += [("cos", k, h), ("sin", k, h)]
    if cross_terms:
        for j in range(n_inputs):
            for k in range(j + 1, n_inputs):
                terms += [(kind, j, k) for kind in ("cc", "cs", "sc", "ss")]
    return terms


def fit_gravity(model: DynamicsModel, ref: Reference) -> GravityFit:
    """Least squares of the full G(q) on the description's trig-polynomial basis (module docstring)."""
    robot = model.robot
    opts = robot.simplified
    trans = Transmissions(robot)
    q, _, _ = random_motor_states(robot, opts.gravity_fit_points, seed=opts.seed)
    G = ref.gravity(q)
    label = (
        f"{len(q)} uniform random joint-angle states (seed {opts.seed}); {opts.gravity_harmonics} harmonics "
        f"of each transmission input{', with first-harmonic products' if opts.gravity_cross_terms else ''}"
    )
    # an input gravity does not depend on (the waist's, on a vertical waist axis) gets no terms:
    # moving that input alone leaves G unchanged at every sample
    scale = max(float(np.max(np.abs(G))), 1e-12)
    B_inv = np.linalg.inv(trans.B)
    used = [
        k for k in range(len(trans.offsets)) if np.max(np.abs(ref.gravity(q + 1e-3 * B_inv[:, k]) - G)) > 1e-9 * scale
    ]
    terms = [
        t
        for t in gravity_terms(len(trans.offsets), opts.gravity_harmonics, opts.gravity_cross_terms)
        if all(k in used for k in t[1 : 2 if t[0] in ("cos", "sin") else 3])
    ]

    u = trans.inputs(q)

    def solve(terms: list[GravityTerm]) -> tuple[np.ndarray, np.ndarray]:
        A = basis_matrix(terms, u)
        if not terms:
            return A, np.zeros((0, G.shape[1]))
        return A, np.linalg.lstsq(A, G, rcond=None)[0]

    A, coef = solve(terms)
    # a term the fit gives a weight at rounding level (cos u1 sin u2 in an exact cos(u1 + u2)) is dropped
    contribution = np.max(np.abs(A[:, :, None] * coef[None, :, :]), axis=(0, 2))
    terms = [t for t, c in zip(terms, contribution) if c > 1e-9 * scale]
    A, coef = solve(terms)
    coef = _round(coef)
    rms = np.sqrt(np.mean((A @ coef - G) ** 2, axis=0))
    return GravityFit(trans.B, trans.offsets, tuple(terms), coef, rms, label)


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
    full_reference: Reference | None = None  # for full_m_no_gravity and the exact gravity
    gravity: str = "none"  # "none", "exact" (the full G(q)) or "fit" (gravity_fit)
    gravity_fit: GravityFit | None = None

    def gravity_torque(self, q: ArrayLike) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if self.gravity == "exact":
            assert self.full_reference is not None, "the exact gravity comes from the reference model"
            return self.full_reference.gravity(q)
        if self.gravity == "fit":
            assert self.gravity_fit is not None
            return self.gravity_fit.torque(q)
        return np.zeros(q.shape)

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
        """tau = inertia + Coriolis + gravity terms of the member."""
        return self.inertia_torque(q, qdd) + self.coriolis_torque(q, qd) + self.gravity_torque(q)

    def sympy_tau(self, qd_syms: list[sp.Symbol], qdd_syms: list[sp.Symbol]) -> sp.Matrix:
        """The inertia and Coriolis terms of a constant-coefficient member as SymPy expressions (the full-M
        member is generated from the full model; gravity is added by the function builder)."""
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


def default_sample(model: DynamicsModel) -> Sample:
    """The description's stated sample: a joint-angle grid or uniform random points, velocities
    uniform within the motors' velocity limits (seeded, so the constants are reproducible)."""
    robot = model.robot
    opts = robot.simplified
    rng = np.random.default_rng(opts.seed)
    if sample_kind(opts, robot.n) == "workspace_grid":
        q = workspace_grid(robot, opts.grid_points)
        label = f"joint-angle grid, {opts.grid_points} points per joint ({len(q)} states)"
    else:
        q, _, _ = random_motor_states(robot, opts.random_points, seed=opts.seed)
        label = f"{len(q)} uniform random joint-angle states (seed {opts.seed})"
    vmax = robot.velocity_limits
    qd = rng.uniform(-vmax, vmax, size=q.shape)
    return Sample(q, qd, label + f"; velocities uniform in +/-{vmax.tolist()} rad/s")


def _fit_coriolis(ref: Reference, sample: Sample, monomials):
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
    model: DynamicsModel,
    sample: Sample | None = None,
    mass_pattern: list[list[int]] | None = None,
    coriolis_monomials: list[list[int]] | None = None,
    ref: Reference | None = None,
) -> dict[str, SimplifiedModel]:
    """Fit every member of the family on one sample. Patterns default to the description's; a
    description without a [simplified] section has no family."""
    robot = model.robot
    if robot.data.simplified is None:
        return {}
    n = robot.n
    ref = ref if ref is not None else model.reference
    sample = sample or default_sample(model)
    opts = robot.simplified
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
    gfit = fit_gravity(model, ref)

    def eq96(name: str, summary: str, gravity: str = "none") -> SimplifiedModel:
        return SimplifiedModel(
            name,
            summary,
            n,
            M_avg * mask,
            mons96,
            c96,
            rms96,
            sample.label,
            full_reference=ref,
            gravity=gravity,
            gravity_fit=gfit if gravity == "fit" else None,
        )

    return {
        "eq96": eq96("eq96", "thesis eq. 96: sparse constant M and C coefficients, no gravity"),
        "eq96_gravity": eq96("eq96_gravity", "eq. 96 plus the exact gravity G(q)", "exact"),
        "eq96_gravity_fit": eq96("eq96_gravity_fit", f"eq. 96 plus G fitted with {len(gfit.terms)} trig terms", "fit"),
        "gravity_fit": SimplifiedModel(
            "gravity_fit",
            f"gravity only: G fitted with {len(gfit.terms)} trig terms, no inertia or Coriolis terms",
            n,
            np.zeros((n, n)),
            [],
            np.zeros(0),
            zero_rms,
            gfit.label,
            full_reference=ref,
            gravity="fit",
            gravity_fit=gfit,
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
