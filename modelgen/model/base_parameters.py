"""The identification model: the regressor with a column per motor for rotor inertia, friction and a
torque offset, and its base parameters.

``tau = W(q, qd, qdd) delta`` where delta is every body's standard parameters that act on the motors
(the route's parameter regressor, eq. 20 form, in motor coordinates through the transmissions) and,
per motor, its rotor inertia I_r (column qdd_i), viscous friction b (qd_i), Coulomb friction f_c
(tanh(qd_i / s), the plant file's regularisation) and a constant torque offset (1).

Not every column is identifiable: a body's first moment along a joint axis and the inertia of a link
about a parallel axis move the motors only in fixed combinations. :func:`base_parameters` finds them
numerically, as Gautier's method does: W stacked over random states, a QR factorisation with column
pivoting, rank r where |R_jj| > tolerance * |R_11|; the first r pivoted columns are the base columns
and every other column is a fixed combination of them, so

    beta = delta_base + K delta_rest,   W delta = W_base beta   at every state.

K's entries are numbers (functions of the description's lengths and transmission data), written as
combinations of the standard parameters' names (:meth:`BaseParameters.combinations`), and where a
coefficient is a product of the description's lengths of the dimension the units ask for, in those
lengths (:meth:`BaseParameters.symbolic_combinations`: Izz_link1 + link2.x^2 m_link2).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from modelgen.description import Robot
from modelgen.model.actuators import ActuatedModel
from modelgen.model.dynamics import PARAMETER_NAMES
from modelgen.model.interfaces import DynamicsModel
from modelgen.model.sampling import random_motor_states
from modelgen.model.spec import FunctionSpec, Port, row_major

# per-motor columns of the identification regressor, in this order per motor
MOTOR_COLUMNS = ("rotor_inertia", "viscous_friction", "coulomb_friction", "offset")
MOTOR_UNITS = {"rotor_inertia": "kg m^2", "viscous_friction": "N m s/rad", "coulomb_friction": "N m", "offset": "N m"}
BODY_UNITS = {"m": "kg", "mx": "kg m", "my": "kg m", "mz": "kg m"}  # the six inertias: kg m^2
RANK_TOLERANCE = 1e-9  # |R_jj| / |R_11| below this: the column is a combination of the ones before it
BASE_STATES = 400  # random states stacked for the rank and the combinations


@dataclass(frozen=True)
class Column:
    """One column of the identification regressor: a body's standard parameter or a motor's term."""

    name: str
    kind: str  # a PARAMETER_NAMES entry for a body, a MOTOR_COLUMNS entry for a motor
    body: str | None = None
    motor: int | None = None

    @property
    def unit(self) -> str:
        if self.body is not None:
            return BODY_UNITS.get(self.kind, "kg m^2")
        return MOTOR_UNITS[self.kind]


def column_of(name: str, motor_names: list[str]) -> Column:
    """A regressor column by its name: ``{parameter}_{body}`` or ``{term}_{motor}``."""
    for kind in MOTOR_COLUMNS:
        for i, motor in enumerate(motor_names):
            if name == f"{kind}_{motor}":
                return Column(name, kind, motor=i)
    kind, _, body = name.partition("_")
    if kind not in PARAMETER_NAMES or not body:
        raise ValueError(f"{name!r} is neither a body's standard parameter nor a motor term")
    return Column(name, kind, body=body)


@dataclass
class IdentificationRegressor:
    """W(q, qd, qdd): tau = W delta (the module's doc); ``cad`` is the description's delta (its
    motor terms as the description gives them, zero where it gives none)."""

    robot: Robot
    function: ca.Function  # (q, qd, qdd) -> n x p
    columns: tuple[Column, ...]
    cad: np.ndarray
    smoothing: np.ndarray  # rad/s per motor: Coulomb regularisation

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.columns]

    @cached_property
    def _mapped(self) -> dict[int, ca.Function]:
        return {}

    def evaluate(self, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike) -> np.ndarray:
        """W at every row of (q, qd, qdd) (arrays (N, n)), stacked sample by sample: (N n, p)."""
        q, qd, qdd = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (q, qd, qdd))
        count, n = q.shape
        f = self._mapped.get(count)
        if f is None:
            f = self._mapped[count] = self.function.map(count, "serial")
        out = np.array(f(q.T, qd.T, qdd.T))  # n x (p N), one block per sample
        return out.reshape(n, count, len(self.columns)).transpose(1, 0, 2).reshape(count * n, len(self.columns))


def _route_model(model: DynamicsModel) -> DynamicsModel:
    """The route's rigid-arm model (without the description's actuator columns, added here for every motor)."""
    return model.base if isinstance(model, ActuatedModel) else model


def identification_regressor(
    model: DynamicsModel,
    friction: bool = True,
    rotor_inertia: bool = True,
    offsets: bool = True,
    smoothing: ArrayLike | None = None,
) -> IdentificationRegressor:
    """The identification regressor of ``model`` (the module's doc); ``smoothing`` (rad/s per motor)
    defaults to the description's ``friction_smoothing``."""
    robot = model.robot
    n = model.n
    Y, delta, names = _route_model(model).parameter_regressor()
    motors = robot.data.motors
    s = np.array([m.friction_smoothing for m in motors], dtype=float) if smoothing is None else np.asarray(smoothing)
    s = np.broadcast_to(s, (n,)).astype(float)
    q, qd, qdd = (ca.SX.sym(x, n) for x in ("q", "qd", "qdd"))
    cols = [Y(q, qd, qd, qdd)]
    columns = [column_of(name, robot.motor_names) for name in names]
    cad = list(np.asarray(delta, dtype=float))
    wanted = {"rotor_inertia": rotor_inertia, "viscous_friction": friction, "coulomb_friction": friction}
    wanted["offset"] = offsets
    value = {
        "rotor_inertia": lambda m: m.rotor_inertia,
        "viscous_friction": lambda m: m.viscous_friction,
        "coulomb_friction": lambda m: m.coulomb_friction,
        "offset": lambda m: 0.0,
    }
    signal = {
        "rotor_inertia": lambda i: qdd[i],
        "viscous_friction": lambda i: qd[i],
        "coulomb_friction": lambda i: ca.tanh(qd[i] / s[i]),
        "offset": lambda i: ca.SX(1.0),
    }
    for i, motor in enumerate(motors):
        for kind in MOTOR_COLUMNS:
            if not wanted[kind]:
                continue
            col = ca.SX.zeros(n, 1)
            col[i] = signal[kind](i)
            cols.append(col)
            columns.append(Column(f"{kind}_{motor.name}", kind, motor=i))
            cad.append(float(value[kind](motor)))
    f = ca.Function("identification_regressor", [q, qd, qdd], [ca.horzcat(*cols)], ["q", "qd", "qdd"], ["W"])
    return IdentificationRegressor(robot, f, tuple(columns), np.array(cad), s)


@dataclass(frozen=True)
class BaseParameters:
    """The identifiable combinations of an identification regressor's parameters (the module's doc)."""

    columns: tuple[Column, ...]  # the regressor's
    base: tuple[int, ...]  # indices of the base columns, in pivot order
    rest: tuple[int, ...]  # every other column: a combination of the base columns
    K: np.ndarray  # (r, p - r): beta = delta[base] + K delta[rest]
    tolerance: float
    states: int
    singular_values: np.ndarray = field(repr=False)  # of the stacked, column-scaled regressor

    @property
    def rank(self) -> int:
        return len(self.base)

    @property
    def names(self) -> list[str]:
        """Each base parameter named by the standard parameter it starts from."""
        return [self.columns[j].name for j in self.base]

    def values(self, delta: ArrayLike) -> np.ndarray:
        """beta of a full parameter vector delta."""
        d = np.asarray(delta, dtype=float)
        return d[list(self.base)] + self.K @ d[list(self.rest)]

    def regressor(self, W: np.ndarray) -> np.ndarray:
        """The base regressor: W's base columns."""
        return W[:, list(self.base)]

    def _written(self, coefficient: Callable[[Column, Column, float], tuple[str, str]]) -> list[str]:
        """Each base parameter as its column's name and each other column's with its coefficient,
        ``coefficient(base column, other column, |K entry|)`` giving the text before and after the
        other column's name."""
        out = []
        for r, j in enumerate(self.base):
            terms = [self.columns[j].name]
            for c, k in enumerate(self.rest):
                coef = float(self.K[r, c])
                if abs(coef) < 1e-12:
                    continue
                up, down = coefficient(self.columns[j], self.columns[k], abs(coef))
                terms.append(f"{'-' if coef < 0 else '+'} {up + ' ' if up else ''}{self.columns[k].name}{down}")
            out.append(" ".join(terms))
        return out

    def combinations(self, digits: int = 6) -> list[str]:
        """Each base parameter as a combination of standard parameters, e.g. ``Izz_link1 + 1 m_link2``."""
        return self._written(lambda base, other, value: (f"{value:.{digits}g}", ""))

    def symbolic_combinations(self, lengths: dict[str, float], digits: int = 6) -> list[str]:
        """:meth:`combinations` with each coefficient written in the description's ``lengths`` (name
        -> m, e.g. :func:`description_lengths`) where one expression fits it: k a, k a b, k a^2,
        k / a, k a / b ... with k in 1..4 and at most two length factors, of the length dimension the
        two parameters' units leave for it (Izz_link1 + l^2 m_link2, mx_link1 + l m_link2), equal to
        the coefficient to 1e-9 relative, and the only such expression of its value. Any other
        coefficient (a transmission's ratio, a fixed rotation's cosine, or two equal lengths that
        fit alike) stays a number."""

        def coefficient(base: Column, other: Column, value: float) -> tuple[str, str]:
            power = _length_power(base, other)
            fit = _in_lengths(value, power, lengths) if power is not None else None
            return fit or (f"{value:.{digits}g}", "")

        return self._written(coefficient)

    def unidentifiable(self) -> list[str]:
        """Parameters that move nothing on their own: they appear only inside others' combinations."""
        return [self.columns[k].name for k in self.rest]


# (mass, length, time) exponents of each column kind's unit
_DIMENSIONS = {
    "m": (1, 0, 0),
    "mx": (1, 1, 0),
    "my": (1, 1, 0),
    "mz": (1, 1, 0),
    "rotor_inertia": (1, 2, 0),
    "viscous_friction": (1, 2, -1),
    "coulomb_friction": (1, 2, -2),
    "offset": (1, 2, -2),
}


def _length_power(base: Column, rest: Column) -> int | None:
    """The length dimension of the coefficient of ``rest`` in ``base``'s combination; None when mass
    or time do not cancel (no product of lengths can be the coefficient)."""
    a, b = (_DIMENSIONS.get(c.kind, (1, 2, 0)) for c in (base, rest))
    return a[1] - b[1] if a[0] == b[0] and a[2] == b[2] else None


def _in_lengths(value: float, power: int, lengths: dict[str, float]) -> tuple[str, str] | None:
    """The one expression k * (product of at most two of ``lengths``, each to the power +-1 or +-2,
    of total power ``power``) equal to ``value`` (1e-9 relative), k in 1..4, as the text before the
    parameter's name and after it ("2 a", " / b"); None if none or several."""
    names = sorted(lengths)
    monomials: list[tuple[dict[str, int], float]] = [({}, 1.0)]
    for i, a in enumerate(names):
        for ea in (-2, -1, 1, 2):
            monomials.append(({a: ea}, lengths[a] ** ea))
            for b in names[i + 1 :]:
                for eb in (-1, 1):
                    if abs(ea) == 1:
                        monomials.append(({a: ea, b: eb}, lengths[a] ** ea * lengths[b] ** eb))
    fits = set()
    for powers, v in monomials:
        if sum(powers.values()) != power:
            continue
        for k in (1, 2, 3, 4):
            if abs(k * v - value) <= 1e-9 * value:
                fits.add(_monomial_text(k, powers))
    return fits.pop() if len(fits) == 1 else None


def _monomial_text(k: int, powers: dict[str, int]) -> tuple[str, str]:
    up = [n + ("^2" if e == 2 else "") for n, e in sorted(powers.items()) if e > 0]
    down = [n + ("^2" if e == -2 else "") for n, e in sorted(powers.items()) if e < 0]
    return " ".join(([str(k)] if k != 1 else []) + up), "".join(f" / {d}" for d in down)


def description_lengths(robot: Robot) -> dict[str, float]:
    """The description's frame translations that are not zero, named ``frame.x`` (y, z): the
    lengths a base parameter's coefficients are products of."""
    return {
        f"{f.name}.{axis}": float(v) for f in robot.data.frames for axis, v in zip("xyz", f.translation) if v != 0.0
    }


def base_parameters(
    reg: IdentificationRegressor, states: int = BASE_STATES, seed: int = 0, tolerance: float = RANK_TOLERANCE
) -> BaseParameters:
    """The base parameters of ``reg`` from ``states`` random states in the joint ranges (velocities
    within the motors' limits, accelerations within 10 times them) - the module's doc."""
    q, qd, qdd = random_motor_states(reg.robot, states, seed=seed)
    W = reg.evaluate(q, qd, qdd)
    scale = np.linalg.norm(W, axis=0)
    if np.any(scale == 0.0):
        dead = [reg.columns[j].name for j in np.nonzero(scale == 0.0)[0]]
        raise ValueError(f"regressor columns that move nothing at any state: {', '.join(dead)}")
    Ws = W / scale  # scale-free pivoting: a parameter's unit does not decide whether it is a base one
    from scipy.linalg import qr

    _, R, piv = qr(Ws, mode="economic", pivoting=True)
    diag = np.abs(np.diag(R))
    rank = int(np.sum(diag > tolerance * diag[0]))
    base, rest = tuple(int(j) for j in piv[:rank]), tuple(int(j) for j in piv[rank:])
    # W_rest = W_base K: least squares on the unscaled columns (exact up to rounding when rank is right)
    K = np.linalg.lstsq(W[:, list(base)], W[:, list(rest)], rcond=None)[0] if rest else np.zeros((rank, 0))
    K[np.abs(K) < 1e-12 * max(1.0, float(np.max(np.abs(K), initial=0.0)))] = 0.0
    sv = np.linalg.svd(Ws, compute_uv=False)
    return BaseParameters(reg.columns, base, rest, K, tolerance, states, sv)


def base_regressor_spec(reg: IdentificationRegressor, base: BaseParameters) -> FunctionSpec:
    """The base regressor W_base(q, qd, qdd) as a generated function: tau = W_base beta, row-major
    n x rank, the columns in :attr:`BaseParameters.names` order (online identification and
    adaptive laws take beta from `modelgen identify`'s JSON)."""
    n = reg.robot.n
    q, qd, qdd = (ca.SX.sym(x, n) for x in ("q", "qd", "qdd"))
    W = reg.function(q, qd, qdd)[:, list(base.base)]
    f = ca.Function("base_regressor", [q, qd, qdd], [row_major(W)], ["q", "qd", "qdd"], ["W"])
    ports = [
        Port("q", n, "rad", "motor shaft angles"),
        Port("qd", n, "rad/s", "motor shaft velocities"),
        Port("qdd", n, "rad/s^2", "motor shaft accelerations"),
    ]
    out = Port("W", n * base.rank, "per column", f"base regressor, row-major {n} x {base.rank}: columns "
               + ", ".join(base.names))  # fmt: skip
    doc = (
        f"base regressor W(q, qd, qdd) with tau = W beta: {base.rank} base parameters (rank of the "
        f"{len(reg.columns)}-column identification regressor)"
    )
    return FunctionSpec("base_regressor", f, ports, [out], doc, "identification regressor (model/base_parameters.py)")


__all__ = [
    "MOTOR_COLUMNS",
    "BaseParameters",
    "Column",
    "IdentificationRegressor",
    "base_parameters",
    "base_regressor_spec",
    "column_of",
    "identification_regressor",
]
