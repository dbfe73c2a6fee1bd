"""Polynomials in sin/cos symbols of angles.

The derivation never calls SymPy's ``simplify``: every kinematic quantity is a polynomial in
``s_k = sin(x_k)``, ``c_k = cos(x_k)`` of the coordinates, rates and inertial parameters.
Derivatives follow the chain rule ``d/dx_k = c_k d/ds_k - s_k d/dc_k`` and the identity
``s_k^2 + c_k^2 = 1`` is applied by polynomial reduction, so results are deterministic and
fast to obtain, and the generated code only needs sin and cos of each angle.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

import sympy as sp


def exact(x: float) -> sp.Expr:
    """A description number as an exact rational when it is a short decimal, else a Float."""
    if x == int(x) and abs(x) < 1e15:
        return sp.Integer(int(x))
    text = repr(float(x))
    if "e" not in text and len(text) <= 12:
        return sp.Rational(text)
    frac = Fraction(x).limit_denominator(10**6)
    if abs(float(frac) - x) < 1e-15 * max(1.0, abs(x)):
        return sp.Rational(frac.numerator, frac.denominator)
    return sp.Float(x, 17)


@dataclass(frozen=True)
class AngleSymbols:
    """sin, cos, rate and acceleration symbols of one angle coordinate."""

    name: str
    s: sp.Symbol
    c: sp.Symbol
    rate: sp.Symbol
    accel: sp.Symbol

    @classmethod
    def make(cls, name: str, rate_prefix: str) -> AngleSymbols:
        return cls(
            name,
            sp.Symbol(f"s_{name}", real=True),
            sp.Symbol(f"c_{name}", real=True),
            sp.Symbol(f"{rate_prefix}d_{name}", real=True),
            sp.Symbol(f"{rate_prefix}dd_{name}", real=True),
        )


def sin_cos_multiple(n: int, a: AngleSymbols) -> tuple[sp.Expr, sp.Expr]:
    """sin(n x), cos(n x) as polynomials in sin x, cos x."""
    if n < 0:
        s, c = sin_cos_multiple(-n, a)
        return -s, c
    s, c = sp.Integer(0), sp.Integer(1)
    for _ in range(n):
        s, c = sp.expand(s * a.c + c * a.s), sp.expand(c * a.c - s * a.s)
    return s, c


def sin_cos_combination(coeffs: dict[str, int], angles: dict[str, AngleSymbols]) -> tuple[sp.Expr, sp.Expr]:
    """sin and cos of sum_k n_k x_k as polynomials."""
    s, c = sp.Integer(0), sp.Integer(1)
    for name, n in coeffs.items():
        sn, cn = sin_cos_multiple(n, angles[name])
        s, c = sp.expand(s * cn + c * sn), sp.expand(c * cn - s * sn)
    return s, c


def d_dangle(expr: sp.Expr, a: AngleSymbols) -> sp.Expr:
    return sp.expand(a.c * sp.diff(expr, a.s) - a.s * sp.diff(expr, a.c))


def reduce_pythagoras(expr: sp.Expr, angles: list[AngleSymbols]) -> sp.Expr:
    """Rewrite so no sin symbol appears with a power above 1 (s^2 -> 1 - c^2)."""
    expr = sp.expand(expr)
    for a in angles:
        if not expr.has(a.s):
            continue
        poly = sp.Poly(expr, a.s)
        out = sp.Integer(0)
        for (e,), coeff in poly.terms():
            out += coeff * a.s ** (e % 2) * (1 - a.c**2) ** (e // 2)
        expr = sp.expand(out)
    return expr


def reduce_matrix(m: sp.Matrix, angles: list[AngleSymbols]) -> sp.Matrix:
    return m.applyfunc(lambda e: reduce_pythagoras(e, angles))
