"""Numeric (numpy) evaluation of a derived model: the Python reference every backend is checked against.

Transmission primitives are evaluated with the literal atan laws (``Transmissions``), so this
reference does not share the closed forms that the generated C uses.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
import sympy as sp
from numpy.typing import ArrayLike

from modelgen.model.dynamics import Model
from modelgen.model.transmission import Transmissions


def _flat_fn(args, exprs):
    """lambdify a list of expressions; evaluating broadcasts constants to the batch shape."""
    fn = sp.lambdify(args, list(exprs), modules="numpy", cse=True)

    def call(*vals):
        out = fn(*vals)
        shape = np.broadcast(*vals).shape if vals else ()
        return np.stack([np.broadcast_to(np.asarray(o, dtype=float), shape) for o in out], axis=-1)

    return call


class ReferenceModel:
    def __init__(self, model: Model):
        self.model = model
        self.n = model.n
        self.trans = Transmissions(model.robot)
        mm = model.motor
        self._prim_syms = (
            mm.prim.s + mm.prim.c + [x if isinstance(x, sp.Symbol) else sp.Dummy() for x in mm.prim.r + mm.prim.dr]
        )
        self._motor_trig = [a.s for a in mm.motor_angles] + [a.c for a in mm.motor_angles]
        self._args = self._prim_syms + self._motor_trig + mm.qd + mm.qdd

    def primitives(self, q: ArrayLike) -> list[np.ndarray]:
        q = np.asarray(q, dtype=float)
        th = self.trans.joint_angles(q)
        r = self.trans.ratios(q)
        dr = self.trans.ratio_derivatives(q)
        return [
            *np.moveaxis(np.sin(th), -1, 0),
            *np.moveaxis(np.cos(th), -1, 0),
            *np.moveaxis(r, -1, 0),
            *np.moveaxis(dr, -1, 0),
            *np.moveaxis(np.sin(q), -1, 0),
            *np.moveaxis(np.cos(q), -1, 0),
        ]

    def _eval(self, fn, q, qd=None, qdd=None):
        q = np.asarray(q, dtype=float)
        zeros = np.zeros_like(q)
        qd = zeros if qd is None else np.asarray(qd, dtype=float)
        qdd = zeros if qdd is None else np.asarray(qdd, dtype=float)
        return fn(*self.primitives(q), *np.moveaxis(qd, -1, 0), *np.moveaxis(qdd, -1, 0))

    @cached_property
    def _fns(self):
        mm = self.model.motor
        n = self.n
        V = self.model.numeric(self.model.joint_part.V)
        if self.model.drive_part is not None:
            V = V + self.model.numeric(self.model.drive_part.V)
        flat = mm.flatten
        return {
            "M": _flat_fn(self._args, list(flat(mm.M))),
            "C": _flat_fn(self._args, list(flat(mm.C))),
            "c": _flat_fn(self._args, list(flat(mm.coriolis))),
            "G": _flat_fn(self._args, list(flat(mm.G))),
            "tau": _flat_fn(self._args, list(flat(mm.tau))),
            "V": _flat_fn(self._args, [V]),
            "n": n,
        }

    def mass_matrix(self, q: ArrayLike) -> np.ndarray:
        out = self._eval(self._fns["M"], q)
        return out.reshape(out.shape[:-1] + (self.n, self.n))

    def coriolis_matrix(self, q: ArrayLike, qd: ArrayLike) -> np.ndarray:
        out = self._eval(self._fns["C"], q, qd)
        return out.reshape(out.shape[:-1] + (self.n, self.n))

    def coriolis(self, q: ArrayLike, qd: ArrayLike) -> np.ndarray:
        return self._eval(self._fns["c"], q, qd)

    def gravity(self, q: ArrayLike) -> np.ndarray:
        return self._eval(self._fns["G"], q)

    def inverse_dynamics(self, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike) -> np.ndarray:
        return self._eval(self._fns["tau"], q, qd, qdd)

    def forward_dynamics(self, q: ArrayLike, qd: ArrayLike, tau: ArrayLike) -> np.ndarray:
        M = self.mass_matrix(q)
        rhs = np.asarray(tau, dtype=float) - self.coriolis(q, qd) - self.gravity(q)
        return np.linalg.solve(M, rhs[..., None])[..., 0]

    def potential_energy(self, q: ArrayLike) -> np.ndarray:
        return self._eval(self._fns["V"], q)[..., 0]

    def kinetic_energy(self, q: ArrayLike, qd: ArrayLike) -> np.ndarray:
        qd = np.asarray(qd, dtype=float)
        return 0.5 * np.einsum("...i,...ij,...j->...", qd, self.mass_matrix(q), qd)

    def energy(self, q: ArrayLike, qd: ArrayLike) -> np.ndarray:
        return self.kinetic_energy(q, qd) + self.potential_energy(q)

    def mass_matrix_dot(self, q: ArrayLike, qd: ArrayLike, h: float = 1e-6) -> np.ndarray:
        """dM/dt = sum_k dM/dq_k q'_k by central differences (for the skew-symmetry check)."""
        q = np.asarray(q, dtype=float)
        qd = np.asarray(qd, dtype=float)
        return (self.mass_matrix(q + h * qd) - self.mass_matrix(q - h * qd)) / (2 * h)
