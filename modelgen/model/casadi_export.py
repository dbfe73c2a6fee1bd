"""SymPy staged programs -> CasADi SX functions, without blowing the expressions up.

SymPy expressions are hash-consed, so translating each distinct node once (memoised) keeps
every common subexpression shared in the CasADi graph. Products are rebuilt as
``coefficient * (product of symbolic factors)`` so that a trig monomial such as
``c_elbow * c_shoulder`` is one node however many constants multiply it. CasADi's own ``cse``
runs last.
"""

from __future__ import annotations

from collections.abc import Sequence

import casadi as ca
import sympy as sp


class Translator:
    def __init__(self, inputs: dict[sp.Symbol, ca.SX], assignments: Sequence[tuple[sp.Symbol, sp.Expr]] = ()):
        self.memo: dict[sp.Basic, ca.SX] = dict(inputs)
        self.pending = dict(assignments)

    def __call__(self, expr: sp.Expr) -> ca.SX:
        hit = self.memo.get(expr)
        if hit is not None:
            return hit
        out = self._build(expr)
        self.memo[expr] = out
        return out

    def _build(self, e: sp.Expr) -> ca.SX:
        if e.is_Symbol:
            if e in self.pending:
                return self(self.pending[e])
            raise KeyError(f"free symbol {e} is neither an input nor an assignment")
        if e.is_Number:
            return ca.SX(float(e))
        if e.is_Add:
            terms = [self(a) for a in e.args]
            acc = terms[0]
            for t in terms[1:]:
                acc = acc + t
            return acc
        if e.is_Mul:
            coeff, rest = e.as_coeff_Mul()
            if coeff != 1:
                inner = self(rest)
                return -inner if coeff == -1 else float(coeff) * inner
            factors = [self(f) for f in sp.Mul.make_args(rest)]
            acc = factors[0]
            for f in factors[1:]:
                acc = acc * f
            return acc
        if e.is_Pow:
            base, p = e.args
            b = self(base)
            if p.is_Integer:
                k = abs(int(p))
                acc = self._power(base, k)
                return 1.0 / acc if p < 0 else acc
            if p.is_Rational and p.q == 2:
                root = ca.sqrt(b)
                k = abs(int(p.p))
                acc = root if k == 1 else root * self._power(base, (k - 1) // 2)
                return 1.0 / acc if p < 0 else acc
            return b ** float(p)
        fn = {
            sp.sin: ca.sin,
            sp.cos: ca.cos,
            sp.tan: ca.tan,
            sp.atan: ca.atan,
            sp.sqrt: ca.sqrt,
            sp.exp: ca.exp,
            sp.log: ca.log,
            sp.Abs: ca.fabs,
            sp.sign: ca.sign,
        }.get(type(e))
        if fn is not None:
            return fn(self(e.args[0]))
        if isinstance(e, sp.Max):
            return ca.fmax(self(e.args[0]), self(sp.Max(*e.args[1:])) if len(e.args) > 2 else self(e.args[1]))
        if isinstance(e, sp.Min):
            return ca.fmin(self(e.args[0]), self(sp.Min(*e.args[1:])) if len(e.args) > 2 else self(e.args[1]))
        raise NotImplementedError(f"no CasADi translation for {type(e).__name__}")

    def _power(self, base, k: int) -> ca.SX:
        if k == 1:
            return self(base)
        key = sp.Pow(base, k, evaluate=False)
        if key in self.memo:
            return self.memo[key]
        half = self._power(base, k // 2)
        out = half * half if k % 2 == 0 else half * half * self(base)
        self.memo[key] = out
        return out
