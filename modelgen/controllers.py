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

import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import casadi as ca
import numpy as np

from .description import Robot
from .errors import DescriptionError
from .functions import FunctionSpec
from .simplified import SimplifiedModel

CONTROLLERS = ("pid", "pd_gravity", "computed_torque", "vsc_fixed", "slotine_boundary", "slotine_yeung",
               "adaptive", "vsc_indexed", "vsc_integral", "controller1", "controller2")
MODEL_BASED = {"pd_gravity", "computed_torque", "vsc_fixed", "slotine_boundary", "slotine_yeung", "adaptive",
               "vsc_indexed", "vsc_integral", "controller1", "controller2"}
# Slotine's controller (eq. 52-57) is eq. 86 with theta_r' = -e (the thesis notes the identity), so
# "vsc_fixed" is also Slotine's sgn law; the two boundary-layer variants replace sgn(S) by
# sat(S / Phi) with a fixed layer (eq. 47-48) or Yeung's error-dependent Phi = a + |E| / b (eq. 49).

# parameters each controller reads from its data table, all per motor (arrays of length n)
PARAMETERS = {
    "pid": ("kp", "kd", "ki", "windup"),
    "pd_gravity": ("kp", "kd"),
    "computed_torque": ("kp", "kd", "ki", "windup"),
    "vsc_fixed": ("lam", "k"),
    "slotine_boundary": ("lam", "k", "phi"),
    "slotine_yeung": ("lam", "k", "a", "b"),
    "adaptive": ("lam", "kr"),
    "vsc_indexed": ("lam", "k1", "k2"),
    "vsc_integral": ("lam", "k1", "k2", "ki", "windup"),
    "controller1": ("lam", "k1", "k2", "ki", "windup", "gamma", "delta", "k1_zone2", "k1_zone1", "k2_zone3",
                    "psi_k1_divisor", "psi_k2_divisor"),
    "controller2": ("lam", "k1", "k2", "ki", "windup", "gamma", "delta", "k1_zone2", "k1_zone1", "k2_zone3",
                    "psi_k1_divisor", "psi_k2_divisor", "band"),
}
# scalars (not per motor)
SCALARS = {"adaptive": ("gamma",), "controller1": ("psi_radius", "psi_centre_a", "psi_centre_b"),
           "controller2": ("psi_radius", "psi_centre_a", "psi_centre_b", "psi_inner", "psi_outer")}
HAS_INTEGRATOR = {"pid", "computed_torque", "vsc_integral", "controller1", "controller2"}


@dataclass
class FeedforwardModel:
    """M^(q), C^(q, qd) (matrix) and G^(q) as CasADi expressions builders."""

    name: str  # "simplified" or "full"
    scale: float
    mass: callable
    coriolis_matrix: callable
    gravity: callable


def feedforward(kind: str, specs: dict[str, FunctionSpec], simplified: SimplifiedModel, n: int,
                scale: float = 1.0) -> FeedforwardModel:
    if kind == "full":
        fM, fC, fG = (specs[k].function for k in ("mass_matrix", "coriolis_matrix", "gravity"))
        return FeedforwardModel(
            "full", scale,
            lambda q: scale * ca.reshape(fM(q), n, n).T,
            lambda q, qd: scale * ca.reshape(fC(q, qd), n, n).T,
            lambda q: scale * fG(q))
    if kind != "simplified":
        raise ValueError(f"unknown feedforward model {kind!r}")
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

    return FeedforwardModel("simplified", scale, lambda q: scale * M, cmat, lambda q: ca.SX.zeros(n, 1))


@dataclass
class Controller:
    name: str
    model: str | None
    n: int
    n_state: int
    sample_period: float
    step: ca.Function  # (q, qd, q_d, qd_d, qdd_d, z, p) -> (tau, z_next)
    parameters: np.ndarray
    parameter_names: list[str]
    doc: str
    state_init: np.ndarray | None = None  # initial state (zeros, or the adaptive law's initial estimates)

    def initial_state(self) -> np.ndarray:
        if self.state_init is not None:
            return self.state_init.copy()
        return np.zeros(max(self.n_state, 1))

    def evaluate(self, q, qd, q_d, qd_d, qdd_d, z):
        tau, z_next = self.step(q, qd, q_d, qd_d, qdd_d, z, self.parameters)
        return np.array(tau).ravel(), np.array(z_next).ravel()


def load_gains(robot: Robot, path: str | Path | None = None) -> tuple[str, dict]:
    if path is None:
        res = resources.files("modelgen") / "robots" / f"{robot.name}.controllers.toml"
        source = f"<built-in {robot.name}.controllers>"
        try:
            text = res.read_text()
        except FileNotFoundError:
            raise DescriptionError(source, "(file)", f"no built-in controller data for robot {robot.name!r}") from None
    else:
        source = str(path)
        try:
            text = Path(path).read_text()
        except OSError as exc:
            raise DescriptionError(source, "(file)", f"cannot be read: {exc.strerror or exc}") from None
    try:
        return source, tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DescriptionError(source, "(file)", f"is not valid TOML: {exc}") from None


def _gain_vector(table: dict, name: str, robot: Robot, source: str) -> tuple[np.ndarray, list[str]]:
    n = robot.n
    values, names = [], []
    for key in PARAMETERS[name]:
        if key not in table:
            raise DescriptionError(source, f"{name}.{key}", "missing required field")
        v = table[key]
        if not (isinstance(v, list) and len(v) == n and all(isinstance(x, (int, float)) for x in v)):
            raise DescriptionError(source, f"{name}.{key}", f"must be a list of {n} numbers (one per motor)")
        if any(not np.isfinite(x) or x < 0 for x in v):
            raise DescriptionError(source, f"{name}.{key}", "gains must be finite and non-negative")
        values += [float(x) for x in v]
        names += [f"{key}[{i}]" for i in range(n)]
    for key in SCALARS.get(name, ()):
        if key not in table or not isinstance(table[key], (int, float)):
            raise DescriptionError(source, f"{name}.{key}", "missing or not a number")
        values.append(float(table[key]))
        names.append(key)
    for key in table:
        if key not in PARAMETERS[name] and key not in SCALARS.get(name, ()) and key not in ("sample_period", "doc"):
            raise DescriptionError(source, f"{name}.{key}", "unknown field")
    return np.array(values), names


def _zone_gains(name, P, th_err, s_dist, psi):
    """Controller 1 (switched) and 2 (gradual) bound coefficients K1, K2 per joint (eq. 98)."""
    gamma, delta = P["gamma"], P["delta"]
    k1, k2 = P["k1"], P["k2"]
    a = ca.fabs(th_err)
    s = s_dist
    if name == "controller1":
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
    da, db = psi["coords"]
    radius = ca.sqrt((da - psi["centre_a"]) ** 2 + (db - psi["centre_b"]) ** 2)
    if name == "controller1":
        outside = radius > psi["radius"]
        w = ca.if_else(outside, 1.0, 0.0)
    else:
        w = ca.fmin(1.0, ca.fmax(0.0, (radius - psi["inner"]) / (psi["outer"] - psi["inner"])))
    d1 = 1.0 + (P["psi_k1_divisor"] - 1.0) * w
    d2 = 1.0 + (P["psi_k2_divisor"] - 1.0) * w
    return k1z / d1, k2z / d2


def regressor_full(symbolic_model):
    """Y(q, qd, v, a) with Y delta = M(q) a + C(q, qd) v + G(q) (eq. 20 with two velocities), from the
    parameter-symbolic motor model; only the parameters that act on the motors are kept."""
    import sympy as sp

    from .casadi_export import Translator
    from .dynamics import primitive_definitions
    from .trigpoly import exact

    m = symbolic_model
    mm = m.motor_symbolic
    n = m.n
    v = [sp.Symbol(f"v{i}", real=True) for i in range(n)]
    expr = mm.flatten(mm.M) * sp.Matrix(mm.qdd) + mm.flatten(mm.C) * sp.Matrix(v) + mm.flatten(mm.G)
    expr = expr.xreplace({m.g: exact(m.robot.data.robot.gravity)}).applyfunc(sp.expand)
    delta = m.parameter_vector
    Y = expr.jacobian(delta)
    keep = [j for j in range(len(delta)) if any(Y[i, j] != 0 for i in range(n))]
    q_sx, qd_sx, v_sx, a_sx = (ca.SX.sym(x, n) for x in ("q", "qd", "v", "a"))
    inputs = {sp.Symbol(a.name, real=True): q_sx[i] for i, a in enumerate(mm.motor_angles)}
    inputs.update({s_: qd_sx[i] for i, s_ in enumerate(mm.qd)})
    inputs.update({s_: a_sx[i] for i, s_ in enumerate(mm.qdd)})
    inputs.update({s_: v_sx[i] for i, s_ in enumerate(v)})
    prims = [(k, m.numeric(val)) for k, val in primitive_definitions(m, include_all=True)]
    tr = Translator(inputs, prims)
    Ysx = ca.SX.zeros(n, len(keep))
    for i in range(n):
        for c, j in enumerate(keep):
            if Y[i, j] != 0:
                Ysx[i, c] = tr(Y[i, j])
    f = ca.Function("regressor", [q_sx, qd_sx, v_sx, a_sx], [Ysx])
    delta0 = np.array([float(m.param_values[delta[j]]) for j in keep])
    return f, delta0, [delta[j].name for j in keep]


def regressor_simplified(simplified: SimplifiedModel, n: int):
    """The eq. 96 structure as a regressor: constant M entries and Coriolis coefficients are the parameters."""
    q_sx, qd_sx, v_sx, a_sx = (ca.SX.sym(x, n) for x in ("q", "qd", "v", "a"))
    cols, delta0, names = [], [], []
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


def build_controller(robot: Robot, name: str, specs: list[FunctionSpec], simplified: dict[str, SimplifiedModel],
                     model: str = "simplified", model_scale: float = 1.0, gains_path=None,
                     symbolic_model=None) -> Controller:
    if name not in CONTROLLERS:
        raise DescriptionError("(command line)", "--controller", f"unknown controller {name!r} (known: {', '.join(CONTROLLERS)})")
    source, data = load_gains(robot, gains_path)
    if name not in data:
        raise DescriptionError(source, name, "no gains for this controller")
    table = data[name]
    p_values, p_names = _gain_vector(table, name, robot, source)
    n = robot.n
    spec_map = {s.name: s for s in specs}
    ff = feedforward(model, spec_map, simplified["eq96"], n, model_scale) if name in MODEL_BASED else None
    q, qd, q_d, qd_d, qdd_d = (ca.SX.sym(x, n) for x in ("q", "qd", "q_d", "qd_d", "qdd_d"))
    n_state = n if name in HAS_INTEGRATOR else 0
    state_init = None
    if name == "adaptive":
        if model == "full":
            if symbolic_model is None:
                from .dynamics import derive
                symbolic_model = derive(robot)
            Yf, delta0, _ = regressor_full(symbolic_model)
        else:
            Yf, delta0, _ = regressor_simplified(simplified["eq96"], n)
        n_state = len(delta0)
        state_init = delta0 * model_scale
    z = ca.SX.sym("z", max(n_state, 1))
    p = ca.SX.sym("p", len(p_values))
    P, idx = {}, 0
    for key in PARAMETERS[name]:
        P[key] = p[idx:idx + n]
        idx += n
    for key in SCALARS.get(name, ()):
        P[key] = p[idx]
        idx += 1
    Ts = float(table.get("sample_period", 1.5e-3))
    limit = ca.DM(robot.torque_limits)
    E, Ed = q_d - q, qd_d - qd
    z_next = z
    integral = ca.SX.zeros(n, 1)
    if name in HAS_INTEGRATOR:
        # integrator with anti-windup: |ki * z| is clamped to `windup` (N m) per motor
        cap = P["windup"] / ca.fmax(P["ki"], 1e-12)
        z_next = ca.fmin(cap, ca.fmax(-cap, z + Ts * E))
        integral = P["ki"] * z_next
    if name == "adaptive":
        # Slotine-Li (eq. 35-38): qd_r = qd_d - lam (q - q_d), r = qd - qd_r,
        # tau = Y(q, qd, qd_r, qdd_r) delta^ - kr r,  delta^' = -Gamma^-1 Y^T r.
        # Gamma^-1 = gamma diag(delta0^2 + 1e-6): each estimate adapts relative to its own size.
        qd_r = qd_d + P["lam"] * E
        qdd_r = qdd_d + P["lam"] * Ed
        r = qd - qd_r
        Y = Yf(q, qd, qd_r, qdd_r)
        tau = ca.mtimes(Y, z) - P["kr"] * r
        weight = ca.DM(delta0**2 + 1e-6)
        z_next = z - Ts * P["gamma"] * weight * ca.mtimes(Y.T, r)
    elif name == "pid":
        tau = P["kp"] * E + P["kd"] * Ed + integral
    elif name == "pd_gravity":
        tau = P["kp"] * E + P["kd"] * Ed + ff.gravity(q)
    elif name == "computed_torque":
        u = qdd_d + P["kd"] * Ed + P["kp"] * E + integral  # outer loop, eq. 29-30
        tau = ca.mtimes(ff.mass(q), u) + ca.mtimes(ff.coriolis_matrix(q, qd), qd) + ff.gravity(q)
    else:
        th = -E  # theta~ = q - q_d
        thd = -Ed
        lam = P["lam"]
        S = thd + lam * th  # eq. 63
        e = -qd_d + lam * th  # eq. 69
        edot = -qdd_d + lam * thd  # eq. 70
        base = -ca.mtimes(ff.mass(q), edot) - ca.mtimes(ff.coriolis_matrix(q, qd), e)
        if ff.name == "full" or name in ("vsc_fixed", "slotine_boundary", "slotine_yeung", "vsc_indexed",
                                         "vsc_integral"):
            base = base + ff.gravity(q)  # eq. 86/92/95 have G^; eq. 97 has none (its model has none)
        if name in ("vsc_fixed", "slotine_boundary", "slotine_yeung"):
            K = P["k"]
        elif name in ("vsc_indexed", "vsc_integral"):
            K = P["k1"] * ca.fabs(th) + P["k2"] * ca.fabs(thd)  # eq. 93
        else:
            cpr = robot.counts_per_rad
            psi = {"coords": ((q[1] - q[0]) * cpr, (q[2] - q[0]) * cpr) if n >= 3 else (q[0] * cpr, q[1] * cpr),
                   "centre_a": P["psi_centre_a"], "centre_b": P["psi_centre_b"], "radius": P["psi_radius"],
                   "inner": P.get("psi_inner"), "outer": P.get("psi_outer")}
            s_dist = ca.fabs(S) / ca.sqrt(1 + lam * lam)  # distance from the line S = 0 in the phase plane
            k1z, k2z = _zone_gains(name, P, th, s_dist, psi)
            K = k1z * ca.fabs(th) + k2z * ca.fabs(thd)  # eq. 98
        if name == "slotine_boundary":
            switch = ca.fmin(1.0, ca.fmax(-1.0, S / P["phi"]))  # eq. 47-48
        elif name == "slotine_yeung":
            switch = ca.fmin(1.0, ca.fmax(-1.0, S / (P["a"] + ca.fabs(E) / P["b"])))  # eq. 49
        else:
            switch = ca.sign(S)
        tau = base - K * switch
        if name in ("vsc_integral", "controller1", "controller2"):
            tau = tau + integral  # - K_I int theta~ dt = + K_I int E dt
    tau = ca.fmin(limit, ca.fmax(-limit, tau))
    # M^, C^ and G^ are three inlined functions that each recompute the transmission primitives;
    # common-subexpression elimination merges them (sin, cos and sqrt once per drive)
    tau, z_next = ca.cse([tau, z_next])
    step = ca.Function(f"{name}_step", [q, qd, q_d, qd_d, qdd_d, z, p], [tau, z_next],
                       ["q", "qd", "q_d", "qd_d", "qdd_d", "z", "p"], ["tau", "z_next"])
    doc = table.get("doc", name)
    return Controller(name, ff.name if ff else None, n, n_state, Ts, step, p_values, p_names, doc, state_init)
