"""Verification of a generated package against what it was printed from and an independent reference."""

from __future__ import annotations

import ctypes
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from modelgen.codegen.package import parameter_struct_size
from modelgen.control import Controller
from modelgen.description import Robot
from modelgen.model.interfaces import DynamicsModel
from modelgen.model.sampling import random_motor_states
from modelgen.model.spec import FunctionSpec
from modelgen.verify.c_library import CLibrary, compile_shared, rounding_error_bound


@dataclass
class Check:
    name: str
    passed: bool | None  # None: skipped, or nothing to gate (gated False)
    detail: str
    gated: bool = True  # False: it ran but had nothing to compare with (reported, never "pass")

    @property
    def verdict(self) -> str:
        """ "pass", "FAIL", "skipped" (not run) or "not gated" (ran with nothing to compare with)."""
        if self.passed is None:
            return "skipped" if self.gated else "not gated"
        return "pass" if self.passed else "FAIL"


VERDICTS = ("pass", "FAIL", "not gated", "skipped")


def verdict_counts(checks: list[Check]) -> dict[str, int]:
    """How many checks have each verdict, in VERDICTS order."""
    return {v: sum(c.verdict == v for c in checks) for v in VERDICTS}


def unchecked_text(counts: dict[str, int]) -> str:
    """ ", 1 not gated, 2 skipped": the checks that did not pass or fail, for a summary line."""
    return "".join(f", {counts[v]} {v}" for v in ("not gated", "skipped") if counts[v])


def verify_package(
    package: Path,
    robot: Robot,
    specs: list[FunctionSpec],
    model: DynamicsModel,
    controllers: list[Controller],
    count: int = 500,
    seed: int = 3,
) -> list[Check]:
    """The compiled package against CasADi (the functions it was printed from) and the independent
    SymPy-lambdified reference model, at random states inside the ranges."""
    checks = []
    with tempfile.TemporaryDirectory(prefix="modelgen-verify-") as tmp:
        lib_path = compile_shared(package, Path(tmp))
        lib = CLibrary(lib_path, package / "manifest.json")
        q, qd, qdd = random_motor_states(robot, count, seed=seed)
        tau = np.random.default_rng(seed).uniform(-1, 1, size=q.shape) * robot.torque_limits
        values = {"q": q, "qd": qd, "qdd": qdd, "tau": tau}
        worst = 0.0
        worst_name = ""
        for spec in specs:
            ins = [values[p.name] for p in spec.inputs]
            _, outs = lib.call_batch(f"{robot.name}_{spec.name}", "double", *ins)
            for k in range(count):
                ref = spec.function(*[x[k] for x in ins])
                ref = ref if isinstance(ref, tuple) else (ref,)
                for j, r in enumerate(ref):
                    r = np.array(r).ravel()
                    err = np.max(np.abs(outs[j][k] - r)) / max(1.0, np.max(np.abs(r)))
                    if err > worst:
                        worst, worst_name = err, spec.name
        checks.append(
            Check(
                "C double = CasADi functions",
                bool(worst <= 1e-12),
                f"{len(specs)} functions x {count} states: worst relative error {worst:.1e} "
                f"({worst_name or 'bit-identical: the C is their instruction list'}; limit 1e-12)",
            )
        )
        ref_model = model.reference
        _, (c_tau,) = lib.call_batch(f"{robot.name}_inverse_dynamics", "double", q, qd, qdd)
        r_tau = ref_model.inverse_dynamics(q, qd, qdd)
        rel = float(np.max(np.abs(c_tau - r_tau) / np.maximum(1.0, np.abs(r_tau))))
        checks.append(
            Check(
                f"C inverse dynamics = {model.reference_label}",
                bool(rel <= 1e-10),
                f"{count} states: worst relative error {rel:.1e} (limit 1e-10)",
            )
        )
        spec = next(s for s in specs if s.name == "inverse_dynamics")
        bound_fn = rounding_error_bound(spec.function)
        qf, qdf, qddf = (x.astype(np.float32).astype(float) for x in (q, qd, qdd))
        _, (f_tau,) = lib.call_batch(f"{robot.name}_inverse_dynamics", "float", qf, qdf, qddf)
        ratio = 0.0
        for k in range(count):
            exact = np.array(spec.function(qf[k], qdf[k], qddf[k])).ravel()
            bound = np.array(bound_fn(qf[k], qdf[k], qddf[k])).ravel()
            ratio = max(ratio, float(np.max(np.abs(f_tau[k] - exact) / np.maximum(bound, 1e-300))))
        checks.append(
            Check(
                "C float32 inverse dynamics within its rounding bound",
                bool(ratio <= 1.0),
                f"{count} states: worst error / derived first-order bound = {ratio:.3f} (limit 1)",
            )
        )
        if controllers:
            worst_c, name_c = 0.0, "-"
            rng = np.random.default_rng(seed + 1)
            q_d, qd_d, qdd_d = random_motor_states(robot, 50, seed=seed + 2)
            for ctl in controllers:
                cname = f"{robot.name}_{ctl.c_name}"
                step = getattr(lib.lib, cname + "_step")
                init = getattr(lib.lib, cname + "_init")
                n_par = parameter_struct_size(ctl)
                n_z = max(ctl.n_state, 1)
                params = (ctypes.c_double * n_par)()
                init(params)
                for k in range(50):
                    qm = q_d[k] + rng.normal(0, 0.01, robot.n)
                    qdm = qd_d[k] + rng.normal(0, 0.1, robot.n)
                    z = ctl.initial_state()
                    state = (ctypes.c_double * n_z)(*z)
                    vec = [np.ascontiguousarray(x, dtype=float) for x in (qm, qdm, q_d[k], qd_d[k], qdd_d[k])]
                    out = np.zeros(robot.n)
                    ptr = ctypes.POINTER(ctypes.c_double)
                    step(params, state, *[v.ctypes.data_as(ptr) for v in vec], out.ctypes.data_as(ptr))
                    ref_tau = ctl.step(*vec, z, ctl.parameters)[0]
                    ref_tau = np.array(ref_tau).ravel()
                    err = float(np.max(np.abs(out - ref_tau)) / max(1.0, np.max(np.abs(ref_tau))))
                    if err > worst_c:
                        worst_c, name_c = err, cname
            checks.append(
                Check(
                    "C controller steps = CasADi controllers",
                    bool(worst_c <= 1e-9),
                    f"{len(controllers)} controllers x 50 inputs: worst relative error {worst_c:.1e} "
                    f"({name_c if worst_c else 'bit-identical'}; limit 1e-9)",
                )
            )
    return checks
