"""How well a calibration determines its parameters, and what that leaves of its predictions.

The calibration's misfit is a sum of squares: J = mean r_i^2 with r_i = log(simulated_i / measured_i)
over the N fitted numbers. Around a fit u (the search's unit-box coordinates) the residuals are
linearised, r(u + d) ~ r(u) + A d, with A by central differences (one-sided at a bound), and the
usual nonlinear least-squares covariance follows:

    s^2 = |r|^2 / (N - p),    Cov(u) = s^2 (A^T A)^+

(the pseudo-inverse drops directions whose singular value is below 1e-8 of the largest: those
parameters are not determined at all). Each parameter's 95 % interval is u +- 1.96 sd(u), clipped to
the box and mapped back to its units (log-spaced where the bounds are positive). A parameter is
*determined* by the fitted column when that interval spans less than half of its box; otherwise
the column leaves it open, and the note says so. The gradient A^T r / N says how far the fit is
from a stationary point (zero at a converged least-squares fit; the intervals assume it is small).

A prediction y(u) (another controller's entry) gets the same treatment: its log's gradient g by
central differences and sd(log y) = sqrt(g Cov g), so a 95 % interval y exp(+-1.96 sd). An
ordering of two predictions a < b is *decided* when the interval of log(a / b) (its gradient
g_a - g_b) excludes zero.

These are linearised intervals: they are as good as the linearisation over the interval, and the
entries are treated as independent with one spread s (the thesis's numbers carry no error bars).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

Z95 = 1.959963984540054  # the standard normal's 97.5th percentile
DETERMINED_SPAN = 0.5  # of the unit box: a 95 % interval narrower than this determines the parameter
SINGULAR_CUTOFF = 1e-8  # relative to the largest singular value


@dataclass
class ParameterInterval:
    label: str
    value: float
    low: float
    high: float
    sd_unit: float  # standard deviation in the unit box
    determined: bool

    def to_dict(self) -> dict[str, Any]:
        return self.__dict__.copy()


@dataclass
class FitUncertainty:
    """A fit's linearised uncertainty (see the module's docstring)."""

    parameters: list[ParameterInterval]
    residual_sd: float  # s: the typical log-error of one entry
    numbers: int  # N
    singular_values: list[float]
    gradient_norm: float  # |A^T r| / N, in the unit box
    covariance: np.ndarray  # in the unit box, p x p
    evaluations: int  # residual evaluations spent
    unit: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))  # the fit's unit-box point

    def to_dict(self) -> dict[str, Any]:
        return {
            "parameters": [p.to_dict() for p in self.parameters],
            "residual_sd": self.residual_sd,
            "numbers": self.numbers,
            "singular_values": self.singular_values,
            "gradient_norm": self.gradient_norm,
            "covariance_unit_box": self.covariance.tolist(),
            "evaluations": self.evaluations,
        }

    @property
    def undetermined(self) -> list[str]:
        return [p.label for p in self.parameters if not p.determined]


def _steps(u: np.ndarray, i: int, h: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Two points around u along axis i inside the unit box and their distance."""
    lo, hi = u.copy(), u.copy()
    lo[i] = max(0.0, u[i] - h)
    hi[i] = min(1.0, u[i] + h)
    return lo, hi, hi[i] - lo[i]


def jacobian(f: Callable[[np.ndarray], np.ndarray], u: np.ndarray, h: float) -> tuple[np.ndarray, int]:
    """df/du by central differences in the unit box (one-sided at a bound), and evaluations spent."""
    cols = []
    for i in range(len(u)):
        lo, hi, d = _steps(u, i, h)
        cols.append((np.asarray(f(hi), dtype=float) - np.asarray(f(lo), dtype=float)) / d)
    return np.column_stack(cols), 2 * len(u)


def fit_uncertainty(
    residuals: Callable[[np.ndarray], np.ndarray],
    unit: np.ndarray,
    labels: Sequence[str],
    to_value: Callable[[np.ndarray], list[float]],
    step: float = 0.02,
) -> FitUncertainty:
    """The linearised uncertainty of a least-squares fit at ``unit`` (unit-box coordinates);
    ``to_value`` maps unit-box points to the parameters' values."""
    u = np.asarray(unit, dtype=float)
    r = np.asarray(residuals(u), dtype=float)
    A, spent = jacobian(residuals, u, step)
    n, p = A.shape
    if n <= p:
        raise ValueError(f"{n} residuals for {p} parameters: no spread left to estimate")
    s2 = float(r @ r) / (n - p)
    U, sv, Vt = np.linalg.svd(A, full_matrices=False)
    keep = sv > SINGULAR_CUTOFF * (sv[0] if sv.size and sv[0] > 0 else 1.0)
    inv = (Vt[keep].T / sv[keep] ** 2) @ Vt[keep]
    cov = s2 * inv
    # a direction the residuals do not move at all: no information, infinite spread
    free = Vt[~keep]
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    if free.size:
        sd = np.where(np.any(np.abs(free) > 1e-6, axis=0), math.inf, sd)
    values = to_value(u)
    out = []
    for i, label in enumerate(labels):
        lo_u, hi_u = u.copy(), u.copy()
        half = Z95 * sd[i]
        lo_u[i] = max(0.0, u[i] - half) if math.isfinite(half) else 0.0
        hi_u[i] = min(1.0, u[i] + half) if math.isfinite(half) else 1.0
        out.append(
            ParameterInterval(
                label,
                values[i],
                to_value(lo_u)[i],
                to_value(hi_u)[i],
                float(sd[i]),
                bool(hi_u[i] - lo_u[i] < DETERMINED_SPAN),
            )
        )
    grad = A.T @ r / n
    return FitUncertainty(out, math.sqrt(s2), n, sv.tolist(), float(np.linalg.norm(grad)), cov, spent + 1, u)


@dataclass
class PredictionInterval:
    label: str
    value: float
    low: float
    high: float
    sd_log: float

    def to_dict(self) -> dict[str, Any]:
        return self.__dict__.copy()


def prediction_intervals(
    predictions: Callable[[np.ndarray], np.ndarray],
    labels: Sequence[str],
    fit: FitUncertainty,
    step: float = 0.02,
) -> tuple[list[PredictionInterval], np.ndarray, np.ndarray, int]:
    """Each prediction's 95 % interval from the fit's covariance (log scale, delta method); also the
    log-gradients and central values, for :func:`ordering_decided`, and the evaluations spent."""
    y = np.asarray(predictions(fit.unit), dtype=float)
    logs = lambda u: np.log(np.maximum(np.asarray(predictions(u), dtype=float), 1e-12))  # noqa: E731
    G, spent = jacobian(logs, fit.unit, step)
    var = np.einsum("ij,jk,ik->i", G, fit.covariance, G)
    sd = np.sqrt(np.clip(var, 0.0, None))
    out = [
        PredictionInterval(label, float(v), float(v * math.exp(-Z95 * s)), float(v * math.exp(Z95 * s)), float(s))
        for label, v, s in zip(labels, y, sd)
    ]
    return out, G, y, spent + 1


def ordering_decided(ga: np.ndarray, gb: np.ndarray, ya: float, yb: float, cov: np.ndarray) -> bool:
    """Whether a < b (or a > b) holds across the 95 % interval of log(a / b)."""
    g = ga - gb
    sd = math.sqrt(max(float(g @ cov @ g), 0.0))
    d = math.log(max(ya, 1e-12) / max(yb, 1e-12))
    return abs(d) > Z95 * sd


def paired_difference(ra: Sequence[float] | np.ndarray, rb: Sequence[float] | np.ndarray) -> tuple[float, float]:
    """The difference of two fits' misfits J = mean r^2 on the same entries, and its standard error
    (the entries paired: the mean of r_a^2 - r_b^2 and its spread over sqrt N)."""
    d = np.asarray(ra, dtype=float) ** 2 - np.asarray(rb, dtype=float) ** 2
    return float(d.mean()), float(d.std(ddof=1) / math.sqrt(len(d)))


__all__ = [
    "FitUncertainty",
    "ParameterInterval",
    "PredictionInterval",
    "fit_uncertainty",
    "jacobian",
    "ordering_decided",
    "paired_difference",
    "prediction_intervals",
]
