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

Profile intervals (:func:`profile_intervals`) do without the linearisation. Parameter i is held at
points t of its box, stepping outwards from the fit, and the others refitted at each (bounded
least squares, warm-started from the previous point); the profile RSS_i(t) = min |r|^2 is compared
with the likelihood-ratio threshold of a fit whose spread is estimated from its own residuals,

    RSS_i(t) <= RSS_min (1 + F(0.95; 1, N - p) / (N - p)),

and the interval is every t that passes, the ends interpolated linearly between the last point
that passes and the first that fails (or the box's bound if none fails). RSS_min is the lowest
RSS seen anywhere, so a profile that finds a better fit than the fit's says so and moves the
threshold. A prediction's interval is the envelope of its values over the profile points that pass
(the confidence region along the profile paths: an inner estimate of the region's projection),
and an ordering is decided when every such point keeps it.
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
BETTER_FIT = 1e-3  # a profile's RSS this far (relative) below the fit's: the fit was not the minimum


@dataclass
class ParameterInterval:
    label: str
    value: float
    low: float
    high: float
    sd_unit: float  # standard deviation in the unit box
    determined: bool

    def to_dict(self) -> dict[str, Any]:
        # a profile interval has no standard deviation: null, not NaN, in JSON
        return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in self.__dict__.items()}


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
        # a profile interval has no standard deviation: null, not NaN, in JSON
        return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in self.__dict__.items()}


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


@dataclass
class ProfilePoint:
    """One point of a profile: parameter ``parameter`` held at ``unit[parameter]``, the others
    refitted (``parameter`` is -1 for the fit itself)."""

    parameter: int
    unit: np.ndarray
    rss: float
    converged: bool

    def to_dict(self) -> dict[str, Any]:
        return {"parameter": self.parameter, "unit": self.unit.tolist(), "rss": self.rss, "converged": self.converged}


@dataclass
class ProfileUncertainty:
    """A fit's profile intervals (see the module's docstring)."""

    parameters: list[ParameterInterval]
    residual_sd: float  # s at the lowest RSS seen
    numbers: int  # N
    rss_fit: float
    rss_min: float
    threshold: float
    points: list[ProfilePoint]
    evaluations: int  # distinct points whose residuals were evaluated (refits' finite differences included)
    step: float
    unit: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))

    @property
    def better_fit_found(self) -> bool:
        """A profile point fits better than the fit by more than BETTER_FIT of its RSS (less is the
        refits' own noise: the calibration stops on a relative change of 1e-3)."""
        return self.rss_min < self.rss_fit * (1 - BETTER_FIT)

    @property
    def accepted(self) -> list[ProfilePoint]:
        return [q for q in self.points if q.rss <= self.threshold]

    @property
    def undetermined(self) -> list[str]:
        return [p.label for p in self.parameters if not p.determined]

    def to_dict(self) -> dict[str, Any]:
        return {
            "method": "profile",
            "parameters": [p.to_dict() for p in self.parameters],
            "residual_sd": self.residual_sd,
            "numbers": self.numbers,
            "rss_fit": self.rss_fit,
            "rss_min": self.rss_min,
            "better_fit_found": self.better_fit_found,
            "threshold": self.threshold,
            "step_unit_box": self.step,
            "points": [q.to_dict() for q in self.points],
            "evaluations": self.evaluations,
        }


def forward_jacobian(
    residuals_many: Callable[[list[np.ndarray]], list[np.ndarray]],
    v: np.ndarray,
    step: float,
    embed: Callable[[np.ndarray], np.ndarray] = lambda v: v,
) -> np.ndarray:
    """dr/dv by forward differences in the unit box (backward at the upper bound), the 1 + len(v)
    points evaluated as one batch; ``embed`` maps v to the point the residuals take."""
    v = np.clip(v, 0.0, 1.0)
    hs = [step if v[k] + step <= 1.0 else -step for k in range(len(v))]
    r0, *rs = residuals_many([embed(v), *(embed(v + h * np.eye(len(v))[k]) for k, h in enumerate(hs))])
    return np.column_stack([(r - r0) / h for r, h in zip(rs, hs)])


def _refit(
    residuals_many: Callable[[list[np.ndarray]], list[np.ndarray]],
    u: np.ndarray,
    held: int,
    iterations: int,
    diff_step: float,
    tolerance: float,
) -> tuple[np.ndarray, float, bool]:
    """The other parameters refitted with parameter ``held`` fixed at u[held] (SciPy's bounded TRF,
    forward differences evaluated as one batch); the point, its RSS and whether TRF converged."""
    from scipy.optimize import least_squares

    free = [k for k in range(len(u)) if k != held]

    def full(v: np.ndarray) -> np.ndarray:
        x = u.copy()
        x[free] = np.clip(v, 0.0, 1.0)
        return x

    if not free:
        r = residuals_many([u])[0]
        return u, float(r @ r), True

    def fun(v: np.ndarray) -> np.ndarray:
        return residuals_many([full(v)])[0]

    def jac(v: np.ndarray) -> np.ndarray:
        return forward_jacobian(residuals_many, v, diff_step, full)

    res = least_squares(
        fun, u[free], jac=jac, bounds=(0.0, 1.0), method="trf", ftol=tolerance, xtol=tolerance, gtol=tolerance,
        max_nfev=iterations,
    )  # fmt: skip
    x = full(res.x)
    r = residuals_many([x])[0]
    return x, float(r @ r), bool(res.status > 0)


def profile_threshold(rss_min: float, numbers: int, parameters: int, level: float = 0.95) -> float:
    """The RSS a profile may reach inside the ``level`` interval (likelihood ratio, F form)."""
    from scipy.stats import f

    dof = numbers - parameters
    return rss_min * (1.0 + float(f.ppf(level, 1, dof)) / dof)


def profile_intervals(
    residuals_many: Callable[[list[np.ndarray]], list[np.ndarray]],
    unit: np.ndarray,
    labels: Sequence[str],
    to_value: Callable[[np.ndarray], list[float]],
    step: float = 0.1,
    iterations: int = 4,
    diff_step: float = 0.01,
    tolerance: float = 1e-3,
    progress: Callable[[str], None] | None = None,
) -> ProfileUncertainty:
    """Each parameter's 95 % profile interval around the fit ``unit`` (unit-box coordinates).
    ``residuals_many`` evaluates a batch of points (so a refit's finite differences run together);
    ``step`` is the profile's spacing in the unit box, ``iterations`` the TRF evaluations per refit."""
    asked: set[bytes] = set()  # the points evaluated (a refit asks for some twice: the memo answers)

    def counted(points: list[np.ndarray]) -> list[np.ndarray]:
        asked.update(np.asarray(u, dtype=float).tobytes() for u in points)
        return residuals_many(points)

    u0 = np.clip(np.asarray(unit, dtype=float), 0.0, 1.0)
    r0 = np.asarray(counted([u0])[0], dtype=float)
    n, p = len(r0), len(u0)
    if n <= p:
        raise ValueError(f"{n} residuals for {p} parameters: no spread left to estimate")
    rss0 = float(r0 @ r0)
    points = [ProfilePoint(-1, u0, rss0, True)]
    for i in range(p):
        for direction in (-1.0, 1.0):
            u, t = u0.copy(), float(u0[i])
            while t > 0.0 if direction < 0 else t < 1.0:
                t = float(np.clip(t + direction * step, 0.0, 1.0))
                u = u.copy()
                u[i] = t
                u, rss, ok = _refit(counted, u, i, iterations, diff_step, tolerance)
                points.append(ProfilePoint(i, u, rss, ok))
                if progress:
                    progress(f"{labels[i]} at {t:.2f} of its box: RSS {rss:.4g}")
                if rss > profile_threshold(min(q.rss for q in points), n, p):
                    break
    rss_min = min(q.rss for q in points)
    threshold = profile_threshold(rss_min, n, p)
    values = to_value(u0)
    out = []
    for i, label in enumerate(labels):
        passing = [float(q.unit[i]) for q in points if q.rss <= threshold]
        lo_u, hi_u = (min(passing), max(passing)) if passing else (float(u0[i]), float(u0[i]))
        # the ends: between the last passing point of i's own profile and the first failing one,
        # interpolated in sqrt(RSS - RSS_min), which is linear in t where the profile is quadratic
        own = sorted([q for q in points if q.parameter in (i, -1)], key=lambda q: float(q.unit[i]))
        g = lambda q: math.sqrt(max(q.rss - rss_min, 0.0))  # noqa: E731
        g_max = math.sqrt(threshold - rss_min)
        for a, b in zip(own, own[1:]):
            ta, tb = float(a.unit[i]), float(b.unit[i])
            if a.rss <= threshold < b.rss and ta == hi_u:
                hi_u = ta + (g_max - g(a)) / (g(b) - g(a)) * (tb - ta)
            if b.rss <= threshold < a.rss and tb == lo_u:
                lo_u = tb - (g_max - g(b)) / (g(a) - g(b)) * (tb - ta)
        lo_x, hi_x = u0.copy(), u0.copy()
        lo_x[i], hi_x[i] = lo_u, hi_u
        out.append(
            ParameterInterval(
                label, values[i], to_value(lo_x)[i], to_value(hi_x)[i], math.nan, bool(hi_u - lo_u < DETERMINED_SPAN)
            )
        )
    return ProfileUncertainty(
        out, math.sqrt(rss_min / (n - p)), n, rss0, rss_min, threshold, points, len(asked), step, u0
    )


def profile_predictions(
    predictions_many: Callable[[list[np.ndarray]], list[np.ndarray]],
    labels: Sequence[str],
    fit: ProfileUncertainty,
) -> tuple[list[PredictionInterval], np.ndarray, int]:
    """Each prediction's interval as its envelope over the profile points inside the threshold, and
    the predictions at every such point (rows; the fit's first), for :func:`profile_ordering_decided`;
    also the evaluations spent."""
    inside = [fit.unit] + [q.unit for q in fit.accepted if q.parameter >= 0]
    Y = np.array([np.asarray(y, dtype=float) for y in predictions_many(inside)])
    out = [
        PredictionInterval(label, float(Y[0, k]), float(Y[:, k].min()), float(Y[:, k].max()), math.nan)
        for k, label in enumerate(labels)
    ]
    return out, Y, len(inside)


def profile_ordering_decided(Y: np.ndarray, a: int, b: int) -> bool:
    """Whether prediction a stays on one side of prediction b at every profile point inside."""
    d = Y[:, a] - Y[:, b]
    return bool(np.all(d < 0) or np.all(d > 0))


__all__ = [
    "FitUncertainty",
    "ParameterInterval",
    "PredictionInterval",
    "ProfilePoint",
    "ProfileUncertainty",
    "fit_uncertainty",
    "forward_jacobian",
    "jacobian",
    "ordering_decided",
    "paired_difference",
    "prediction_intervals",
    "profile_intervals",
    "profile_ordering_decided",
    "profile_predictions",
    "profile_threshold",
]
