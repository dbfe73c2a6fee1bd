"""Operation counts: of a CasADi function's instruction list (what the printed C executes) and of
a SymPy expression as written (the derivation's summary), with one way of writing them."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import casadi as ca
import sympy as sp

ARITHMETIC_OPS = {
    ca.OP_ADD: "add",
    ca.OP_SUB: "sub",
    ca.OP_MUL: "mul",
    ca.OP_DIV: "div",
    ca.OP_NEG: "neg",
    ca.OP_SQ: "mul",
    ca.OP_TWICE: "add",
    ca.OP_INV: "div",
}
TRANSCENDENTAL_OPS = {
    ca.OP_SIN: "sin",
    ca.OP_COS: "cos",
    ca.OP_SQRT: "sqrt",
    ca.OP_TAN: "tan",
    ca.OP_ATAN: "atan",
    ca.OP_ATAN2: "atan2",
    ca.OP_EXP: "exp",
    ca.OP_LOG: "log",
    ca.OP_TANH: "tanh",
    ca.OP_ASIN: "asin",
    ca.OP_ACOS: "acos",
    ca.OP_POW: "pow",
    ca.OP_CONSTPOW: "pow",
}
SELECT_OPS = {ca.OP_LT: "<", ca.OP_LE: "<=", ca.OP_EQ: "==", ca.OP_NE: "!=", ca.OP_AND: "&&", ca.OP_OR: "||"}
CHEAP_OPS = {
    ca.OP_FABS: "fabs",
    ca.OP_FMIN: "fmin",
    ca.OP_FMAX: "fmax",
    ca.OP_SIGN: "sign",
    ca.OP_IF_ELSE_ZERO: "select",
    ca.OP_NOT: "not",
    ca.OP_FLOOR: "floor",
    ca.OP_CEIL: "ceil",
    ca.OP_COPYSIGN: "copysign",
    **{k: "compare" for k in SELECT_OPS},
}


def format_calls(counts: dict[str, int], empty: str = "none") -> str:
    """{"sin": 2, "cos": 2} -> "2 cos, 2 sin" (sorted by name)."""
    return ", ".join(f"{v} {k}" for k, v in sorted(counts.items())) or empty


@dataclass
class OpCount:
    arithmetic: int = 0
    transcendental: dict[str, int] = field(default_factory=dict)
    other: dict[str, int] = field(default_factory=dict)  # fabs, fmin, selects, comparisons

    def as_dict(self) -> dict:
        return {
            "arithmetic": self.arithmetic,
            "transcendental": dict(sorted(self.transcendental.items())),
            "other": dict(sorted(self.other.items())),
        }

    def summary(self) -> str:
        parts = [f"{self.arithmetic} arithmetic"]
        if self.transcendental:
            parts.append(format_calls(self.transcendental))
        if self.other:
            parts.append(f"{sum(self.other.values())} compare/select/abs")
        return ", ".join(parts)


def count_casadi_operations(f: ca.Function, among: Iterable[int] | None = None) -> OpCount:
    """Operations of a CasADi function's instruction list (or of its instructions ``among``): what
    its printed C executes."""
    count = OpCount()
    for k in range(f.n_instructions()) if among is None else sorted(among):
        op = f.instruction_id(k)
        if op in ARITHMETIC_OPS:
            count.arithmetic += 1
        elif op in TRANSCENDENTAL_OPS:
            name = TRANSCENDENTAL_OPS[op]
            count.transcendental[name] = count.transcendental.get(name, 0) + 1
        elif op in CHEAP_OPS:
            name = CHEAP_OPS[op]
            count.other[name] = count.other.get(name, 0) + 1
    return count


def count_sympy_operations(expr: sp.Expr, counts: dict[str, int]) -> None:
    """Add the floating-point operations of evaluating ``expr`` as written to ``counts``.

    +, - and * count one each (a leading -1 factor is a negation); an integer power x^e costs
    |e| - 1 multiplications plus a division when e < 0; x^(1/2) is a sqrt; functions count
    under their name.
    """
    if expr.is_Atom:
        return
    args = expr.args
    if expr.is_Add:
        counts["add"] = counts.get("add", 0) + len(args) - 1
    elif expr.is_Mul:
        coeff, rest = expr.as_coeff_Mul()
        factors = sp.Mul.make_args(rest)
        if coeff == -1:
            counts["neg"] = counts.get("neg", 0) + 1
        elif coeff != 1:
            counts["mul"] = counts.get("mul", 0) + 1
        counts["mul"] = counts.get("mul", 0) + len(factors) - 1
        for f in factors:
            count_sympy_operations(f, counts)
        return
    elif expr.is_Pow:
        base, e = args
        if e.is_Integer:
            k = abs(int(e))
            counts["mul"] = counts.get("mul", 0) + max(0, k - 1)
            if e < 0:
                counts["div"] = counts.get("div", 0) + 1
        elif e.is_Rational and e.q == 2:
            counts["sqrt"] = counts.get("sqrt", 0) + 1
            k = abs(int(e.p))
            counts["mul"] = counts.get("mul", 0) + max(0, k - 1)
            if e < 0:
                counts["div"] = counts.get("div", 0) + 1
        else:
            counts["pow"] = counts.get("pow", 0) + 1
        count_sympy_operations(base, counts)
        return
    elif isinstance(expr, sp.Function):
        name = type(expr).__name__.lower()
        counts[name] = counts.get(name, 0) + 1
    for a in args:
        count_sympy_operations(a, counts)
