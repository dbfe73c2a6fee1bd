"""`modelgen derive`: derive a robot's model and summarise it (terms, sizes after CSE, time)."""

from __future__ import annotations

import time

import sympy as sp

from modelgen.description import Robot
from modelgen.model.catalogue import model_functions
from modelgen.model.dynamics import Model, primitive_definitions
from modelgen.model.interfaces import DynamicsModel
from modelgen.model.ops import count_casadi_operations, count_sympy_operations
from modelgen.model.routes import derive_model
from modelgen.model.simplified import fit_family

ARITHMETIC = ("add", "mul", "div", "neg")


def cse_size(assignments: list[tuple[sp.Symbol, sp.Expr]], outputs: list[sp.Expr]) -> dict:
    """Operation counts of a staged computation after SymPy CSE.

    ``arithmetic`` counts +, -, *, / and negations; ``transcendental`` counts calls such as
    sin, cos, sqrt. Only the assignments that the outputs need are counted.
    """
    needed, stack = set(), [e for e in outputs]
    defs = dict(assignments)
    while stack:
        for s in stack.pop().free_symbols:
            if s in defs and s not in needed:
                needed.add(s)
                stack.append(defs[s])
    exprs = [v for k, v in assignments if k in needed] + list(outputs)
    replacements, reduced = sp.cse(exprs, order="none")
    counts: dict[str, int] = {}
    for e in [e for _, e in replacements] + list(reduced):
        count_sympy_operations(e, counts)
    arith = sum(v for k, v in counts.items() if k in ARITHMETIC)
    trans = {k: v for k, v in counts.items() if k not in ARITHMETIC}
    return {
        "arithmetic": arith,
        "transcendental": trans,
        "total": arith + sum(trans.values()),
        "cse_temporaries": len(replacements),
    }


def model_terms(model: Model) -> dict[str, list[sp.Expr]]:
    mm = model.motor
    return {
        "inverse_dynamics": list(mm.tau),
        "mass_matrix": list(mm.M),
        "coriolis": list(mm.coriolis),
        "coriolis_matrix": list(mm.C),
        "gravity": list(mm.G),
    }


def _lagrangian_terms(model: Model, family: dict) -> tuple[dict, dict]:
    """Term sizes after SymPy CSE of the staged Lagrangian model, and of each simplified model."""
    prims = [(k, model.numeric(v)) for k, v in primitive_definitions(model)]
    mm = model.motor
    assignments = prims + mm.definitions
    terms = {name: cse_size(assignments, exprs) for name, exprs in model_terms(model).items()}
    terms["joint_space_inverse_dynamics"] = cse_size(
        mm.definitions, [v for k, v in mm.definitions if k.name.startswith("x_")]
    )
    sizes = {}
    for name, s in family.items():
        if s.mass is None:
            zero_g = model.motor_symbolic.substituted({**model.values, model.g: sp.Integer(0)})
            sizes[name] = cse_size(prims + zero_g.definitions, list(zero_g.tau))
        else:
            sizes[name] = cse_size([], list(s.sympy_tau(mm.qd, mm.qdd)))
    return terms, sizes


def _function_terms(model: DynamicsModel, family: dict) -> tuple[dict, dict]:
    """Term sizes of a route without SymPy expressions: its CasADi functions' operations."""
    specs = {s.name: s for s in model_functions(model.expressions, family)}
    size = {k: count_casadi_operations(s.function).as_dict() for k, s in specs.items()}
    for v in size.values():
        v["total"] = v["arithmetic"] + sum(v["transcendental"].values())
        v.pop("other")
    terms = {k: size[k] for k in ("inverse_dynamics", "mass_matrix", "coriolis", "coriolis_matrix", "gravity")}
    return terms, {name: size[f"simplified_{name}_inverse_dynamics"] for name in family}


def summarise(robot: Robot, model: DynamicsModel | None = None, t_full: float | None = None) -> dict:
    """The derivation's summary; ``model`` (derived by the caller in ``t_full`` s) is derived here if
    not given."""
    t_start = time.perf_counter()
    if model is None:
        model = derive_model(robot)
        t_full = time.perf_counter() - t_start
    t_full = t_full or 0.0
    t0 = time.perf_counter()
    family = fit_family(model)
    t_simplified = time.perf_counter() - t0
    t0 = time.perf_counter()
    # the Lagrangian route's symbolic Y has a column per parameter; the Newton-Euler route's keeps
    # those that act on the motors
    regressor_shape = (
        list(model.regressor.shape) if isinstance(model, Model) else list(model.parameter_regressor()[0].size_out(0))
    )
    t_regressor = time.perf_counter() - t0
    terms, sizes = _lagrangian_terms(model, family) if isinstance(model, Model) else _function_terms(model, family)
    simplified = {
        name: {
            "summary": s.summary,
            "size": sizes[name],
            "sample": s.sample_label,
            "constants": s.thesis_constants() if s.mass is not None else {},
        }
        for name, s in family.items()
    }
    return {
        "robot": robot.name,
        "source": str(robot.source),
        "description_sha256": robot.hash,
        "variants": robot.data.variants.model_dump(),
        "route": model.route,
        "coordinates": {"motors": robot.motor_names, "joints": robot.joint_names},
        "parameters": 10 * len(robot.data.bodies),
        "regressor_shape": regressor_shape,
        "terms": terms,
        "simplified": simplified,
        "timings_s": {
            "full_model": round(t_full, 3),
            **{k: round(v, 3) for k, v in model.timings.items()},
            "simplified_fit": round(t_simplified, 3),
            "regressor": round(t_regressor, 3),
            "total": round(time.perf_counter() - t_start, 3),
        },
    }
