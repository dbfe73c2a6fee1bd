"""Controllers of the thesis as CasADi step functions (eq. numbers are the thesis's).

Every controller is one CasADi function

    step(q, qd, q_d, qd_d, qdd_d, z, p) -> (tau, z_next)

of the measured motor positions and velocities, the demand, its state z (integrators) and a
flat parameter vector p (gains from the controller data file). tau is saturated at the motor
torque limits. Sign conventions: E = q_d - q (eq. 28-33); theta~ = q - q_d = -E (eq. 63).

Where the thesis's printed sign would destabilise (the integral term of eq. 94-95 and 97 is
printed as + K_I int theta~ dt, which pushes the error further), the stabilising sign is used:
- K_I int theta~ dt. Computed torque (eq. 27) is printed with qdd_d - U; the usual + U is used.

Model-based controllers take their feedforward model (M^, C^, G^) as an option: the
simplified eq. 96 model (constant M and C coefficients, no gravity) or the full model, each
optionally scaled (a uniform error on the kinetic parameters scales M, C and G alike).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Any, Literal

import casadi as ca
import numpy as np
from pydantic import Field, ValidationError, create_model, model_validator

from modelgen.control.registry import ControllerSpec, Parameter, State, TuningRule, register, registry, spec
from modelgen.description import Gains, Robot
from modelgen.description.formats import Format, register_format
from modelgen.description.robot import GimbalDriveTransmission
from modelgen.description.schema import StrictModel, validation_error
from modelgen.errors import DescriptionError, did_you_mean
from modelgen.model.interfaces import DynamicsModel
from modelgen.model.simplified import SimplifiedModel
from modelgen.model.spec import FunctionSpec


@dataclass
class FeedforwardModel:
    """M^(q), C^(q, qd) (matrix) and G^(q) as CasADi expressions builders."""

    name: str  # "simplified" or "full"
    scale: float
    mass: Callable[[Any], Any]
    coriolis_matrix: Callable[[Any, Any], Any]
    gravity: Callable[[Any], Any]


def feedforward(
    kind: str, specs: dict[str, FunctionSpec], simplified: SimplifiedModel, n: int, scale: float = 1.0
) -> FeedforwardModel:
    """The full model, or the ``simplified`` member (constant M and C coefficients, with its gravity:
    none for eq. 96 as printed, the exact G(q) or the fitted trig polynomial)."""
    if kind == "full":
        fM, fC, fG = (specs[k].function for k in ("mass_matrix", "coriolis_matrix", "gravity"))
        return FeedforwardModel(
            "full",
            scale,
            lambda q: scale * ca.reshape(fM(q), n, n).T,
            lambda q, qd: scale * ca.reshape(fC(q, qd), n, n).T,
            lambda q: scale * fG(q),
        )
    if kind != "simplified":
        raise ValueError(f"unknown feedforward model {kind!r}")
    assert simplified.mass is not None, "the simplified feedforward model has a constant M"
    M = ca.DM(simplified.mass)

    def cmat(q, qd):
        # C^ as a matrix: the coefficient of qd_j qd_k is split over C^_ij qd_k and C^_ik qd_j (eq. 96 form)
        C = ca.SX.zeros(n, n)
        for (row, j, k), coef in zip(simplified.monomials, simplified.coefficients):
            if j == k:
                C[row, j] += float(coef) * qd[j]
            else:
                C[row, j] += 0.5 * float(coef) * qd[k]
                C[row, k] += 0.5 * float(coef) * qd[j]
        return scale * C

    def gravity(q):
        if simplified.gravity == "exact":
            return scale * specs["gravity"].function(q)
        if simplified.gravity == "fit":
            assert simplified.gravity_fit is not None
            return scale * simplified.gravity_fit.casadi(q)
        return ca.SX.zeros(n, 1)

    return FeedforwardModel("simplified", scale, lambda q: scale * M, cmat, gravity)


@dataclass
class Controller:
    """One law with its gains and feedforward model, as a CasADi step function."""

    name: str
    model: str | None
    n: int
    n_state: int
    sample_period: float
    step: ca.Function  # (q, qd, q_d, qd_d, qdd_d, z, p) -> (tau, z_next, tau_unsaturated)
    parameters: np.ndarray
    parameter_names: list[str]
    doc: str
    state_init: np.ndarray | None = None  # initial state (zeros, or the adaptive law's initial estimates)
    # zone controllers: (q, qd, q_d, qd_d, p) -> (zone per motor, Psi region), and the options read
    zone_map: ca.Function | None = None
    zone_options: ZoneOptions | None = None

    @property
    def spec(self) -> ControllerSpec:
        return spec(self.name)

    @property
    def c_name(self) -> str:
        return self.spec.c_name(self.model)

    def initial_state(self) -> np.ndarray:
        if self.state_init is not None:
            return self.state_init.copy()
        return np.zeros(max(self.n_state, 1))

    def evaluate(self, q: Any, qd: Any, q_d: Any, qd_d: Any, qdd_d: Any, z: Any) -> tuple[np.ndarray, np.ndarray]:
        """One step at numeric inputs: (tau, z_next)."""
        tau, z_next, _ = self.step(q, qd, q_d, qd_d, qdd_d, z, self.parameters)
        return np.array(tau).ravel(), np.array(z_next).ravel()


def _zone_gains(switched: bool, P, th_err, s_val, psi):
    """Controller 1 (switched) and 2 (gradual) bound coefficients K1, K2 per joint (eq. 98).

    ``s_val`` is the zone measure of S compared with Delta (|S| by default, see ZONE_MEASURES)."""
    gamma, delta = P["gamma"], P["delta"]
    k1, k2 = P["k1"], P["k2"]
    a = ca.fabs(th_err)
    s = s_val
    if switched:
        in_g = a < gamma
        in_d = s < delta
        k1z = ca.if_else(in_g, ca.if_else(in_d, P["k1_zone1"], P["k1_zone2"]), 1.0) * k1
        k2z = ca.if_else(in_g, ca.if_else(in_d, 0.0, 1.0), P["k2_zone3"]) * k2
    else:
        band = P["band"]  # half-width of each transition, as a fraction of the zone limit

        def ramp(x, edge):  # 0 inside edge (1 - band), 1 outside edge (1 + band), linear between
            return ca.fmin(1.0, ca.fmax(0.0, (x - edge * (1.0 - band)) / (2.0 * band * edge)))

        out_g = ramp(a, gamma)  # 1 in zone 3
        out_d = ramp(s, delta)  # 1 outside the Delta strip (zone 2 when inside Gamma)
        f1_inside = P["k1_zone1"] + (P["k1_zone2"] - P["k1_zone1"]) * out_d
        f2_inside = out_d
        k1z = (f1_inside + (1.0 - f1_inside) * out_g) * k1
        k2z = (f2_inside + (P["k2_zone3"] - f2_inside) * out_g) * k2
    # the workspace circle Psi in differential motor coordinates (counts): outside it the
    # coefficients are divided by per-joint amounts
    w = _psi_weight(switched, psi)
    d1 = 1.0 + (P["psi_k1_divisor"] - 1.0) * w
    d2 = 1.0 + (P["psi_k2_divisor"] - 1.0) * w
    return k1z / d1, k2z / d2


def _psi_radius(psi: dict) -> Any:
    da, db = psi["coords"]
    return ca.sqrt((da - psi["centre_a"]) ** 2 + (db - psi["centre_b"]) ** 2)


def _psi_weight(switched: bool, psi: dict) -> Any:
    """0 inside Psi, 1 outside (Controller 1); a linear ramp between Circle 1 and Circle 2 (Controller 2)."""
    radius = _psi_radius(psi)
    if switched:
        return ca.if_else(radius > psi["radius"], 1.0, 0.0)
    return ca.fmin(1.0, ca.fmax(0.0, (radius - psi["inner"]) / (psi["outer"] - psi["inner"])))


def regressor_full(model: DynamicsModel) -> tuple[ca.Function, np.ndarray, list[str]]:
    """Y(q, qd, v, a) with Y delta = M(q) a + C(q, qd) v + G(q) (eq. 20 with two velocities), by the
    model's derivation route; only the parameters that act on the motors are kept."""
    return model.parameter_regressor()


def regressor_simplified(simplified: SimplifiedModel, n: int) -> tuple[ca.Function, np.ndarray, list[str]]:
    """The eq. 96 structure as a regressor: constant M entries and Coriolis coefficients are the parameters."""
    q_sx, qd_sx, v_sx, a_sx = (ca.SX.sym(x, n) for x in ("q", "qd", "v", "a"))
    cols, delta0, names = [], [], []
    assert simplified.mass is not None, "eq. 96 has a constant M"
    for i in range(n):
        for j in range(i, n):
            if simplified.mass[i, j] != 0.0:
                col = ca.SX.zeros(n, 1)
                col[i] = a_sx[j]
                if i != j:
                    col[j] = a_sx[i]
                cols.append(col)
                delta0.append(float(simplified.mass[i, j]))
                names.append(f"M{i + 1}{j + 1}")
    for (row, j, k), coef in zip(simplified.monomials, simplified.coefficients):
        col = ca.SX.zeros(n, 1)
        col[row] = qd_sx[j] * v_sx[j] if j == k else 0.5 * (qd_sx[k] * v_sx[j] + qd_sx[j] * v_sx[k])
        cols.append(col)
        delta0.append(float(coef))
        names.append(f"C{row + 1}_{j + 1}{k + 1}")
    f = ca.Function("regressor", [q_sx, qd_sx, v_sx, a_sx], [ca.horzcat(*cols)])
    return f, np.array(delta0), names


# ---------------------------------------------------------------------------------------- laws


@dataclass
class LawContext:
    """What a law sees: the robot, its parameters, the symbolic inputs and the shared pieces."""

    robot: Robot
    name: str
    source: str  # the controller data file
    table: dict  # the controller's data table (zone coordinates and other non-gain fields)
    P: dict[str, Any]  # parameter name -> symbolic slice of p (per motor) or element (scalar)
    q: Any
    qd: Any
    q_d: Any
    qd_d: Any
    qdd_d: Any
    z: Any
    E: Any  # q_d - q
    Ed: Any
    integral: Any  # K_I int E dt with anti-windup (zero for a law without an integrator)
    ff: FeedforwardModel | None
    Ts: float
    regressor: Any = None  # adaptive law: Y(q, qd, v, a)
    delta0: np.ndarray | None = None  # adaptive law: the model's parameter values


@dataclass
class LawOutput:
    tau: Any  # before saturation
    z_next: Any = None  # None: the shared integrator update (or z unchanged)


def _need_ff(ctx: LawContext) -> FeedforwardModel:
    assert ctx.ff is not None, "a model-based law is always built with a feedforward model"
    return ctx.ff


def _pid(ctx: LawContext) -> LawOutput:
    P = ctx.P
    return LawOutput(P["kp"] * ctx.E + P["kd"] * ctx.Ed + ctx.integral)


def _pd_gravity(ctx: LawContext) -> LawOutput:
    P = ctx.P
    return LawOutput(P["kp"] * ctx.E + P["kd"] * ctx.Ed + _need_ff(ctx).gravity(ctx.q))


def _computed_torque(ctx: LawContext) -> LawOutput:
    P, ff = ctx.P, _need_ff(ctx)
    u = ctx.qdd_d + P["kd"] * ctx.Ed + P["kp"] * ctx.E + ctx.integral  # outer loop, eq. 29-30
    return LawOutput(
        ca.mtimes(ff.mass(ctx.q), u) + ca.mtimes(ff.coriolis_matrix(ctx.q, ctx.qd), ctx.qd) + ff.gravity(ctx.q)
    )


def _adaptive(ctx: LawContext) -> LawOutput:
    # Slotine-Li (eq. 35-38): qd_r = qd_d - lam (q - q_d), r = qd - qd_r,
    # tau = Y(q, qd, qd_r, qdd_r) delta^ - kr r,  delta^' = -Gamma^-1 Y^T r.
    # Gamma^-1 = gamma diag(delta0^2 + 1e-6): each estimate adapts relative to its own size.
    P = ctx.P
    assert ctx.delta0 is not None
    qd_r = ctx.qd_d + P["lam"] * ctx.E
    qdd_r = ctx.qdd_d + P["lam"] * ctx.Ed
    r = ctx.qd - qd_r
    Y = ctx.regressor(ctx.q, ctx.qd, qd_r, qdd_r)
    tau = ca.mtimes(Y, ctx.z) - P["kr"] * r
    if _need_ff(ctx).name == "simplified":
        tau = tau + _need_ff(ctx).gravity(ctx.q)  # the eq. 96 regressor has no gravity: the model's G^, not adapted
    weight = ca.DM(ctx.delta0**2 + 1e-6)
    return LawOutput(tau, ctx.z - ctx.Ts * P["gamma"] * weight * ca.mtimes(Y.T, r))


@dataclass(frozen=True)
class SlidingMode:
    """The variable-structure family (eq. 86-98): tau = -M^ e' - C^ e [+ G^] - K(theta~) switch(S)."""

    bound: Callable[[LawContext, Any, Any, Any], Any]  # (ctx, theta~, theta~', S) -> K per joint
    switch: Callable[[LawContext, Any], Any]  # (ctx, S) -> sgn(S) or a boundary-layer saturation
    has_gravity: bool = True  # eq. 86/92/95 have G^; eq. 97 (the zone laws) none, unless model_gravity asks
    integral: bool = False  # adds the integral action (eq. 94-95, 97)

    def __call__(self, ctx: LawContext) -> LawOutput:
        ff = _need_ff(ctx)
        th = -ctx.E  # theta~ = q - q_d
        thd = -ctx.Ed
        lam = ctx.P["lam"]
        S = thd + lam * th  # eq. 63
        e = -ctx.qd_d + lam * th  # eq. 69
        edot = -ctx.qdd_d + lam * thd  # eq. 70
        base = -ca.mtimes(ff.mass(ctx.q), edot) - ca.mtimes(ff.coriolis_matrix(ctx.q, ctx.qd), e)
        if self.has_gravity or (
            ff.name == "full" and ctx.table.get("model_gravity", _ZONE_DEFAULTS["model_gravity"]) == "full_model"
        ):
            base = base + ff.gravity(ctx.q)  # eq. 86/92/95 have G^; eq. 97 has none unless the table asks
        tau = base - self.bound(ctx, th, thd, S) * self.switch(ctx, S)
        if self.integral:
            tau = tau + ctx.integral  # - K_I int theta~ dt = + K_I int E dt
        return LawOutput(tau)


def _fixed_bound(ctx: LawContext, th: Any, thd: Any, S: Any) -> Any:
    return ctx.P["k"]


def _error_indexed_bound(ctx: LawContext, th: Any, thd: Any, S: Any) -> Any:
    return ctx.P["k1"] * ca.fabs(th) + ctx.P["k2"] * ca.fabs(thd)  # eq. 93


@dataclass(frozen=True)
class ZoneCoordinates:
    """The Psi circle's two coordinates: integer combinations of motor angles, in encoder counts."""

    terms: tuple[tuple[tuple[int, int], ...], tuple[tuple[int, int], ...]]  # ((motor index, coefficient), ...)
    labels: tuple[str, str]  # "q2 - q1"

    def of(self, q: np.ndarray, counts_per_unit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Both coordinates of motor angles ``q`` (rows of samples), in counts."""
        a, b = (np.asarray(sum(c * q[..., i] for i, c in combo)) * counts_per_unit[combo[0][0]] for combo in self.terms)
        return a, b


def zone_coordinates(robot: Robot, table: dict, source: str, controller: str) -> ZoneCoordinates:
    """Read a zone controller's ``psi_coordinates`` (e.g. ``[{q2 = 1, q1 = -1}, {q3 = 1, q1 = -1}]``)."""
    combos = table.get("psi_coordinates")
    motors = robot.motor_names
    where = f"{controller}.psi_coordinates"
    if not (isinstance(combos, list) and len(combos) == 2 and all(isinstance(c, dict) and c for c in combos)):
        raise DescriptionError(
            source,
            where,
            "must be two tables of integer motor coefficients, e.g. [{q2 = 1, q1 = -1}, {q3 = 1, q1 = -1}]",
        )
    terms, labels = [], []
    for combo in combos:
        row = []
        for motor, coef in combo.items():
            if motor not in motors or not isinstance(coef, int) or isinstance(coef, bool) or coef == 0:
                raise DescriptionError(
                    source,
                    where,
                    f"{motor!r} = {coef!r}: need a motor name ({', '.join(motors)}) and a non-zero integer",
                )
            row.append((motors.index(motor), coef))
        terms.append(tuple(row))
        resolutions = {float(robot.counts_per_unit[i]) for i, _ in row}
        if len(resolutions) > 1:
            raise DescriptionError(source, where, "a coordinate combines motors of different encoder resolutions")
        text = ""
        for idx, coef in row:
            mag = "" if abs(coef) == 1 else f"{abs(coef)} "
            text += (
                f"{'-' if coef < 0 else ''}{mag}{motors[idx]}"
                if not text
                else f" {'-' if coef < 0 else '+'} {mag}{motors[idx]}"
            )
        labels.append(text)
    return ZoneCoordinates((terms[0], terms[1]), (labels[0], labels[1]))


# How S is compared with Delta (modelling notes, section 6): the thesis explains eq. 98 with
# "zone2, i.e. |theta~_i| < Gamma_i and |S_i| > Delta_i"; its figure 33 speaks of lines "distant
# from the sliding surface by the length Delta", a phase-plane distance.
ZONE_MEASURES = {
    "sliding_variable": "|S_i| against Delta_i (the thesis's statement of the zones under eq. 98)",
    "phase_plane_distance": "|S_i| / sqrt(1 + lambda_i^2) against Delta_i (figure 33's distance from S = 0)",
}
# Where the Psi circle's centre is (modelling notes, section 6): figure 35's counts are read in the
# thesis's resolver zero, which need not be this model's motor-angle zero.
PSI_PLACEMENTS = {
    "drive_mid_travel": "centre at the gimbal inputs' mid-travel (the middle of each drive's branch), "
    "from the description's input offsets",
    "literal": "centre at figure 35's counts (psi_centre_a, psi_centre_b) in this model's motor coordinates",
}
MODEL_GRAVITY = {
    "as_printed": "eq. 97 as printed: no G^ with either feedforward model (the integral action carries gravity)",
    "full_model": "G^ added with the full model (modelgen's earlier default; a deviation from eq. 97)",
}
_ZONE_DEFAULTS = {
    "zone_measure": "sliding_variable",
    "psi_placement": "drive_mid_travel",
    "model_gravity": "as_printed",
}


@dataclass(frozen=True)
class ZoneOptions:
    """A zone controller's choices, read from its data table and checked against the description."""

    measure: str
    placement: str
    gravity: str  # MODEL_GRAVITY's key
    coordinates: ZoneCoordinates
    literal_centre: tuple[float, float]  # counts, figure 35
    mid_travel_centre: tuple[float, float] | None  # counts; None if a coordinate is not a drive's input

    @property
    def centre(self) -> tuple[float, float]:
        if self.placement == "literal":
            return self.literal_centre
        assert self.mid_travel_centre is not None
        return self.mid_travel_centre


def drive_mid_travel(robot: Robot, coords: ZoneCoordinates) -> tuple[float, float] | None:
    """The Psi coordinates at the mid-travel of the gimbal drives whose inputs they are (counts)."""
    motors = robot.motor_names
    centre = []
    for combo in coords.terms:
        wanted = {motors[i]: c for i, c in combo}
        drive = next(
            (t for t in robot.data.transmissions if isinstance(t, GimbalDriveTransmission) and dict(t.input) == wanted),
            None,
        )
        if drive is None:
            return None
        mid = 0.5 * (drive.branch_deg[0] + drive.branch_deg[1]) - drive.input_offset_deg
        centre.append(math.radians(mid) * float(robot.counts_per_unit[combo[0][0]]))
    return centre[0], centre[1]


def zone_options(robot: Robot, table: dict, source: str, controller: str) -> ZoneOptions:
    coords = zone_coordinates(robot, table, source, controller)
    chosen = {}
    for key, allowed in (
        ("zone_measure", ZONE_MEASURES),
        ("psi_placement", PSI_PLACEMENTS),
        ("model_gravity", MODEL_GRAVITY),
    ):
        value = table.get(key, _ZONE_DEFAULTS[key])
        if not isinstance(value, str) or value not in allowed:
            raise DescriptionError(
                source, f"{controller}.{key}", f"must be one of {', '.join(allowed)} (got {value!r})"
            )
        chosen[key] = value
    mid = drive_mid_travel(robot, coords)
    if chosen["psi_placement"] == "drive_mid_travel" and mid is None:
        raise DescriptionError(
            source,
            f"{controller}.psi_placement",
            "drive_mid_travel needs each psi coordinate to be the input of a gimbal_drive transmission "
            f"({' and '.join(coords.labels)} are not); use literal",
        )
    literal = (float(table.get("psi_centre_a", 0.0)), float(table.get("psi_centre_b", 0.0)))
    return ZoneOptions(chosen["zone_measure"], chosen["psi_placement"], chosen["model_gravity"], coords, literal, mid)


def _zone_coordinates(ctx: LawContext) -> tuple[Any, Any]:
    zc = zone_coordinates(ctx.robot, ctx.table, ctx.source, ctx.name)
    coords = []
    for combo in zc.terms:
        expr: Any = None
        for i, coef in combo:
            term = ctx.q[i] if abs(coef) == 1 else abs(coef) * ctx.q[i]
            if expr is None:
                expr = term if coef > 0 else -term
            else:
                expr = expr + term if coef > 0 else expr - term
        coords.append(expr * float(ctx.robot.counts_per_unit[combo[0][0]]))  # one resolution per combination
    return coords[0], coords[1]


def _zone_inputs(ctx: LawContext, switched: bool) -> tuple[Any, Any, Any, dict]:
    """theta~, theta~', the zone measure of S and the Psi circle of a zone law."""
    P = ctx.P
    th, thd = -ctx.E, -ctx.Ed
    S = thd + P["lam"] * th  # eq. 63
    measure = ctx.table.get("zone_measure", _ZONE_DEFAULTS["zone_measure"])
    s_val = ca.fabs(S) if measure == "sliding_variable" else ca.fabs(S) / ca.sqrt(1 + P["lam"] * P["lam"])
    psi = {
        "coords": _zone_coordinates(ctx),
        "centre_a": P["psi_centre_a"],
        "centre_b": P["psi_centre_b"],
        "radius": P["psi_radius"],
        "inner": P["psi_inner"] if not switched else P["psi_radius"],
        "outer": P["psi_outer"] if not switched else P["psi_radius"],
    }
    return th, thd, s_val, psi


def _zone_bound(switched: bool) -> Callable[[LawContext, Any, Any, Any], Any]:
    def bound(ctx: LawContext, th: Any, thd: Any, S: Any) -> Any:
        _, _, s_val, psi = _zone_inputs(ctx, switched)
        k1z, k2z = _zone_gains(switched, ctx.P, th, s_val, psi)
        return k1z * ca.fabs(th) + k2z * ca.fabs(thd)  # eq. 98

    return bound


def _zone_regions(switched: bool) -> Callable[[LawContext], tuple[Any, Any, Any, Any]]:
    """Zone 3 where |theta~| >= Gamma, else zone 2 where the measure of S >= Delta, else zone 1; the
    Psi region 0 inside the circle (Circle 1 for Controller 2), 2 outside it (Circle 2), 1 between;
    and the bound coefficients K1, K2 of eq. 98 there (the ones the step uses)."""

    def regions(ctx: LawContext) -> tuple[Any, Any, Any, Any]:
        th, _, s_val, psi = _zone_inputs(ctx, switched)
        P = ctx.P
        zone = ca.if_else(ca.fabs(th) < P["gamma"], ca.if_else(s_val < P["delta"], 1.0, 2.0), 3.0)
        radius = _psi_radius(psi)
        region = ca.if_else(radius <= psi["inner"], 0.0, ca.if_else(radius > psi["outer"], 2.0, 1.0))
        k1z, k2z = _zone_gains(switched, P, th, s_val, psi)
        return zone, region, k1z, k2z

    return regions


def _sign(ctx: LawContext, S: Any) -> Any:
    return ca.sign(S)


def _boundary_layer(ctx: LawContext, S: Any) -> Any:
    return ca.fmin(1.0, ca.fmax(-1.0, S / ctx.P["phi"]))  # eq. 47-48


def _yeung_layer(ctx: LawContext, S: Any) -> Any:
    return ca.fmin(1.0, ca.fmax(-1.0, S / (ctx.P["a"] + ca.fabs(ctx.E) / ctx.P["b"])))  # eq. 49


# ------------------------------------------------------------------------------- registrations
# Slotine's controller (eq. 52-57) is eq. 86 with theta_r' = -e (the thesis notes the identity), so
# "vsc_fixed" is also Slotine's sgn law; the two boundary-layer variants replace sgn(S) by
# sat(S / Phi) with a fixed layer (eq. 47-48) or Yeung's error-dependent Phi = a + |E| / b (eq. 49).

_KP = Parameter("kp", "N m/rad")
_KD = Parameter("kd", "N m s/rad")
_KI = Parameter("ki", "N m/(rad s)")
_WINDUP = Parameter("windup", "N m (bound on |ki z|)")
_LAM = Parameter("lam", "1/s")
_K1 = Parameter("k1", "N m/rad")
_K2 = Parameter("k2", "N m s/rad")
_ZONES = (
    Parameter("gamma", "rad", minimum=0.0, exclusive_minimum=True),
    Parameter("delta", "rad/s (the zone measure of S)", minimum=0.0, exclusive_minimum=True),
    Parameter("k1_zone2", "factor", maximum=1.0),
    Parameter("k1_zone1", "factor", maximum=1.0),
    Parameter("k2_zone3", "factor", maximum=1.0),
    Parameter("psi_k1_divisor", "divisor", minimum=1.0),
    Parameter("psi_k2_divisor", "divisor", minimum=1.0),
)
_PSI = (
    Parameter("psi_radius", "counts", per_motor=False, minimum=0.0, exclusive_minimum=True),
    Parameter(
        "psi_centre_a", "counts, first Psi coordinate (the data file's literal value; the placement decides)", False
    ),
    Parameter("psi_centre_b", "counts, second Psi coordinate", False),
)

register(
    ControllerSpec(
        "pid",
        "independent-joint PID (eq. 33)",
        (_KP, _KD, _KI, _WINDUP),
        _pid,
        State.INTEGRATOR,
        tuning=TuningRule.JOINT_PD,
    )
)
register(
    ControllerSpec(
        "pd_gravity",
        "PD with gravity compensation (eq. 34)",
        (_KP, _KD),
        _pd_gravity,
        feedforward=True,
        tuning=TuningRule.JOINT_PD,
    )
)
register(
    ControllerSpec(
        "computed_torque",
        "computed torque with a PID outer loop (eq. 27-30)",
        (_KP, _KD, _KI, _WINDUP),
        _computed_torque,
        State.INTEGRATOR,
        feedforward=True,
        tuning=TuningRule.OUTER_LOOP,
    )
)
register(
    ControllerSpec(
        "vsc_fixed",
        "sliding mode with a fixed bound, Slotine's sgn law (eq. 86)",
        (_LAM, Parameter("k", "N m")),
        SlidingMode(_fixed_bound, _sign),
        feedforward=True,
        second_axis=("k",),
    )
)
register(
    ControllerSpec(
        "slotine_boundary",
        "sliding mode with a fixed boundary layer (eq. 47-48)",
        (_LAM, Parameter("k", "N m"), Parameter("phi", "rad/s (boundary layer)")),
        SlidingMode(_fixed_bound, _boundary_layer),
        feedforward=True,
        second_axis=("k",),
    )
)
register(
    ControllerSpec(
        "slotine_yeung",
        "sliding mode with Yeung's error-dependent layer (eq. 49)",
        (_LAM, Parameter("k", "N m"), Parameter("a", "rad/s"), Parameter("b", "1/s")),
        SlidingMode(_fixed_bound, _yeung_layer),
        feedforward=True,
        second_axis=("k",),
    )
)
register(
    ControllerSpec(
        "adaptive",
        "Slotine-Li adaptive law (eq. 35-38)",
        (
            _LAM,
            Parameter("kr", "N m s/rad"),
            Parameter("gamma", "1/s (relative adaptation rate)", per_motor=False, minimum=0.0),
        ),
        _adaptive,
        State.ADAPTIVE,
        feedforward=True,
        second_axis=("gamma",),
    )
)
register(
    ControllerSpec(
        "vsc_indexed",
        "sliding mode with error-indexed bounds (eq. 92-93)",
        (_LAM, _K1, _K2),
        SlidingMode(_error_indexed_bound, _sign),
        feedforward=True,
    )
)
register(
    ControllerSpec(
        "vsc_integral",
        "error-indexed sliding mode with integral action (eq. 94-95)",
        (_LAM, _K1, _K2, _KI, _WINDUP),
        SlidingMode(_error_indexed_bound, _sign, integral=True),
        State.INTEGRATOR,
        feedforward=True,
    )
)
register(
    ControllerSpec(
        "controller1",
        "zones Delta, Gamma and the circle Psi, switched (the SPRINTA's Controller 1, eq. 97-98)",
        (_LAM, _K1, _K2, _KI, _WINDUP, *_ZONES, *_PSI),
        SlidingMode(_zone_bound(True), _sign, has_gravity=False, integral=True),
        State.INTEGRATOR,
        feedforward=True,
        zone_regions=_zone_regions(True),
        second_axis=("gamma", "delta", "psi_radius"),
    )
)
register(
    ControllerSpec(
        "controller2",
        "the zones of controller1 with gradual transitions (the SPRINTA's Controller 2, eq. 97-98)",
        (
            _LAM,
            _K1,
            _K2,
            _KI,
            _WINDUP,
            *_ZONES,
            Parameter("band", "fraction of each zone limit", minimum=0.0, maximum=1.0, exclusive_minimum=True),
            *_PSI,
            Parameter("psi_inner", "counts", False, minimum=0.0, exclusive_minimum=True),
            Parameter("psi_outer", "counts", False, minimum=0.0, exclusive_minimum=True),
        ),
        SlidingMode(_zone_bound(False), _sign, has_gravity=False, integral=True),
        State.INTEGRATOR,
        feedforward=True,
        zone_regions=_zone_regions(False),
        second_axis=("gamma", "delta", "psi_radius", "psi_inner", "psi_outer"),
    )
)

# fields of a data table that are not gains
_ZONE_DATA = ("psi_coordinates", "zone_measure", "psi_placement", "model_gravity")


# a gain the float32 build can hold with room to spare (float's largest is 3.4e38)
GAIN_MAX = 1e30
Gain = Annotated[float, Field(ge=0.0, le=GAIN_MAX, allow_inf_nan=False)]
Scalar = Annotated[float, Field(ge=-GAIN_MAX, le=GAIN_MAX, allow_inf_nan=False)]
Period = Annotated[float, Field(ge=1e-6, le=1.0, allow_inf_nan=False)]  # s


def _law_table(law: ControllerSpec, n: int | None, documented: bool = False) -> type[StrictModel]:
    """One law's table for ``n`` motors (None: any number, for the format's documentation, where the
    zone data is typed too; validation leaves it to zone_options, whose errors name the motors)."""
    length = Field(min_length=n, max_length=n) if n is not None else Field(min_length=1)

    def value_type(p: Parameter) -> Any:
        base = Gain if p.per_motor else Scalar
        if p.minimum is None and p.maximum is None:
            return base
        lower = p.minimum if p.minimum is not None and not p.exclusive_minimum else None
        above = p.minimum if p.minimum is not None and p.exclusive_minimum else None
        return Annotated[base, Field(ge=lower, gt=above, le=p.maximum)]

    fields: dict[str, Any] = {
        p.name: (Annotated[list[value_type(p)], length], Field(description=f"{p.unit}, one per motor"))  # type: ignore[misc]
        for p in law.parameters
        if p.per_motor
    }
    fields |= {p.name: (value_type(p), Field(description=p.unit)) for p in law.parameters if not p.per_motor}
    fields |= {
        "sample_period": (Period, Field(DEFAULT_SAMPLE_PERIOD, description="The step's sample period, s.")),
        "doc": (str, Field("", description="Free text for the generated header (filtered into a comment).")),
    }
    if law.zones and documented:
        fields |= {
            "psi_coordinates": (
                Annotated[list[dict[str, int]], Field(min_length=2, max_length=2)],
                Field(None, description="The Psi circle's two coordinates as integer motor combinations, in counts."),
            ),
            "zone_measure": (
                Literal[tuple(ZONE_MEASURES)],
                Field("sliding_variable", description="; ".join(f"{k}: {v}" for k, v in ZONE_MEASURES.items())),
            ),
            "psi_placement": (
                Literal[tuple(PSI_PLACEMENTS)],
                Field("drive_mid_travel", description="; ".join(f"{k}: {v}" for k, v in PSI_PLACEMENTS.items())),
            ),
            "model_gravity": (
                Literal[tuple(MODEL_GRAVITY)],
                Field("as_printed", description="; ".join(f"{k}: {v}" for k, v in MODEL_GRAVITY.items())),
            ),
        }
    elif law.zones:  # read by zone_options, which checks them
        fields |= {key: (Any, None) for key in _ZONE_DATA}
    model = create_model(f"{law.name}_gains", __base__=_LawTable, __doc__=f"[{law.name}]: {law.summary}.", **fields)
    return model


class _LawTable(StrictModel):
    """A law's table: the checks across fields (Controller 2's transition circles around the Psi radius)."""

    @model_validator(mode="after")
    def _circles_in_order(self) -> _LawTable:
        inner, radius, outer = (getattr(self, k, None) for k in ("psi_inner", "psi_radius", "psi_outer"))
        if inner is not None and outer is not None and not inner < outer:
            raise ValueError(f"psi_inner ({inner}) must be below psi_outer ({outer})")
        if inner is not None and radius is not None and outer is not None and not inner <= radius <= outer:
            raise ValueError(f"psi_radius ({radius}) must lie between psi_inner ({inner}) and psi_outer ({outer})")
        return self


@functools.cache
def gains_table_schema(law_name: str, n: int) -> type[StrictModel]:
    """The schema of one law's table in a controller data file for ``n`` motors, from the law's
    registered parameters: a file validated by it (wrapped by the law's name, so errors read
    ``pid.kp``), through the description's one error formatter."""
    law = spec(law_name)
    wrapper: dict[str, Any] = {law_name: (_law_table(law, n), ...)}
    return create_model(f"{law_name}_gains_file", __base__=StrictModel, **wrapper)


def controllers_file_schema() -> type[StrictModel]:
    """A whole controller data file, for any number of motors: one optional table per registered law."""
    fields: dict[str, Any] = {
        name: (_law_table(law, None, documented=True) | None, Field(None, description=law.summary))
        for name, law in registry().items()
    }
    return create_model(
        "ControllersFile",
        __base__=StrictModel,
        __doc__="A controller data file (``ROBOT.controllers.toml``): one table per law, SI units.",
        **fields,
    )


def _gain_vector(table: dict, law: ControllerSpec, robot: Robot, source: str) -> tuple[np.ndarray, list[str]]:
    n = robot.n
    name = law.name
    schema = gains_table_schema(name, n)
    try:
        schema.model_validate({name: table})
    except ValidationError as exc:
        raise validation_error(source, {name: table}, exc, schema) from None
    values: list[float] = []
    names: list[str] = []
    for key in law.per_motor:
        values += [float(x) for x in table[key]]
        names += [f"{key}[{i}]" for i in range(n)]
    for key in law.scalars:
        values.append(float(table[key]))
        names.append(key)
    return np.array(values), names


DEFAULT_SAMPLE_PERIOD = 1.5e-3  # s, the SPRINTA controller board's


def build_controller(
    robot: Robot,
    name: str,
    specs: list[FunctionSpec],
    simplified: dict[str, SimplifiedModel],
    gains: Gains,
    model: str = "simplified",
    model_scale: float = 1.0,
    symbolic_model: DynamicsModel | None = None,
) -> Controller:
    """The law ``name`` with its gains from ``gains`` and its feedforward model, as a CasADi step."""
    law = spec(name)
    table = gains.table(name)
    p_values, p_names = _gain_vector(table, law, robot, gains.source)
    n = robot.n
    spec_map = {s.name: s for s in specs}
    # only a law with a model reads the description's [simplified] (PID and PD need none)
    uses_simplified = law.feedforward or (law.state is State.ADAPTIVE and model != "full")
    member = simplified[robot.simplified.controller_model] if uses_simplified else None
    ff = feedforward(model, spec_map, member, n, model_scale) if law.feedforward and member is not None else None
    q, qd, q_d, qd_d, qdd_d = (ca.SX.sym(x, n) for x in ("q", "qd", "q_d", "qd_d", "qdd_d"))
    n_state = n if law.state is State.INTEGRATOR else 0
    state_init = None
    regressor, delta0 = None, None
    if law.state is State.ADAPTIVE:
        if model == "full":
            if symbolic_model is None:  # the caller derives; a law never derives behind its back
                raise ValueError("the adaptive law on the full model needs the derived model (symbolic_model)")
            regressor, delta0, _ = regressor_full(symbolic_model)
        else:
            assert member is not None
            regressor, delta0, _ = regressor_simplified(member, n)
        n_state = len(delta0)
        state_init = delta0 * model_scale
    z = ca.SX.sym("z", max(n_state, 1))
    p = ca.SX.sym("p", len(p_values))
    P, idx = {}, 0
    for key in law.per_motor:
        P[key] = p[idx : idx + n]
        idx += n
    for key in law.scalars:
        P[key] = p[idx]
        idx += 1
    zopts = zone_options(robot, table, gains.source, name) if law.zones else None
    if zopts is not None:
        # the parameter vector carries the centre the placement chose
        for key, value in zip(("psi_centre_a", "psi_centre_b"), zopts.centre):
            p_values[p_names.index(key)] = value
    Ts = float(table.get("sample_period", DEFAULT_SAMPLE_PERIOD))
    limit = ca.DM(robot.torque_limits)
    E, Ed = q_d - q, qd_d - qd
    z_next = z
    integral = ca.SX.zeros(n, 1)
    if law.state is State.INTEGRATOR:
        # integrator with anti-windup: |ki * z| is clamped to `windup` (N m) per motor
        cap = P["windup"] / ca.fmax(P["ki"], 1e-12)
        z_next = ca.fmin(cap, ca.fmax(-cap, z + Ts * E))
        integral = P["ki"] * z_next
    ctx = LawContext(
        robot, name, gains.source, table, P, q, qd, q_d, qd_d, qdd_d, z, E, Ed, integral, ff, Ts, regressor, delta0
    )
    out = law.law(ctx)
    tau = ca.fmin(limit, ca.fmax(-limit, out.tau))
    if out.z_next is not None:
        z_next = out.z_next
    # M^, C^ and G^ are three inlined functions that each recompute the transmission primitives;
    # common-subexpression elimination merges them (sin, cos and sqrt once per drive).
    # The torque before saturation is an output too: saturation would hide an overflow (inf is
    # clipped to the limit, NaN passes a select), so the C step checks it and reports the fault.
    tau, z_next, tau_demand = ca.cse([tau, z_next, out.tau])
    step = ca.Function(
        f"{name}_step",
        [q, qd, q_d, qd_d, qdd_d, z, p],
        [tau, z_next, tau_demand],
        ["q", "qd", "q_d", "qd_d", "qdd_d", "z", "p"],
        ["tau", "z_next", "tau_unsaturated"],
    )
    zone_map = None
    if law.zone_regions is not None:
        zone, region, k1z, k2z = law.zone_regions(ctx)
        zone_map = ca.Function(
            "zones",
            [q, qd, q_d, qd_d, p],
            [zone, region, k1z, k2z],
            ["q", "qd", "q_d", "qd_d", "p"],
            ["zone", "psi_region", "k1", "k2"],
        )
    doc = table.get("doc", name)
    return Controller(
        name, ff.name if ff else None, n, n_state, Ts, step, p_values, p_names, doc, state_init, zone_map, zopts
    )


def build_controllers(
    robot: Robot,
    specs: list[FunctionSpec],
    simplified: dict[str, SimplifiedModel],
    gains: Gains,
    symbolic_model: DynamicsModel | None = None,
) -> list[Controller]:
    """Every law of the registry that the data file has gains for, with each of its feedforward models
    (the order of the generated C package)."""
    out = []
    for name, law in registry().items():
        if name not in gains:
            continue
        for model in law.models:
            out.append(
                build_controller(
                    robot, name, specs, simplified, gains, model=model or "simplified", symbolic_model=symbolic_model
                )
            )
    return out


def check_gains(robot: Robot, gains: Gains) -> None:
    """Validate every controller table of ``gains`` that names a registered law, without building it:
    a bad data file fails when it is read, before any derivation. Controllers need the drive
    interface (encoder counts, command scale) and the simplified models, which a model-only
    description may leave out: that fails here too."""
    known = registry()
    if gains.controllers:
        needed = ["counts_per_unit", "command_full_scale"]
        laws = [known[name] for name in gains.controllers if name in known]
        if any(law.feedforward or law.state is State.ADAPTIVE for law in laws):
            needed.append("simplified")  # a model-free law (PID, PD) needs no simplified models
        for field in needed:
            getattr(robot, field)  # the description's one-line error where it is missing
    for name, value in gains.tables.items():
        if name in known and not isinstance(value, dict):
            raise DescriptionError(
                gains.source, name, f"must be a table of the law's fields (got {type(value).__name__})"
            )
    for name in gains.controllers:
        law = known.get(name)
        if law is None:
            hint = did_you_mean(name, known)
            raise DescriptionError(gains.source, name, "not a controller" + hint)
        table = gains.table(name)
        _gain_vector(table, law, robot, gains.source)
        if law.zones:
            zone_options(robot, table, gains.source, name)


register_format(
    Format(
        "controllers",
        "ROBOT.controllers.toml",
        controllers_file_schema(),
        "Controller data: one table per law, its gains (one per motor unless a field says otherwise) and "
        "sample period. The build generates a step for every table, with each feedforward model where "
        "the law has one. `modelgen init ROBOT` writes a first file by the laws' tuning rules.",
    )
)
