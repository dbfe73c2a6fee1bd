"""What a generated function is, before any C exists: a CasADi graph and the ports the firmware
header documents. The model catalogue (model/catalogue.py) and the controller laws make these;
the code generator prints them."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca


@dataclass(frozen=True)
class Port:
    name: str
    size: int
    unit: str
    doc: str


@dataclass
class FunctionSpec:
    """One generated function: CasADi graph plus what the firmware header says about it."""

    name: str  # without the robot prefix
    function: ca.Function
    inputs: list[Port]
    outputs: list[Port]
    doc: str
    route: str = ""  # the derivation that produced it (the package manifest states it per function)

    def __post_init__(self) -> None:
        # The printed C writes every element of an output; an output with structural zeros (an
        # entry no path reaches, e.g. a Coriolis term two prismatic joints cancel) is made dense
        # with explicit zeros, or its nonzeros would land on the wrong elements.
        f = self.function
        if all(f.sparsity_out(j).is_dense() for j in range(f.n_out())):
            return
        ins = [ca.SX.sym(f.name_in(j), f.sparsity_in(j)) for j in range(f.n_in())]
        outs = f.call(ins)
        self.function = ca.Function(f.name(), ins, [ca.densify(o) for o in outs], f.name_in(), f.name_out())


def row_major(M: Any) -> ca.SX:
    """A matrix's entries as one column, row by row (the C API's layout)."""
    M = ca.SX(M)
    return ca.reshape(M.T, M.numel(), 1)


def ldlt_solve(M: Any, b: Any) -> Any:
    """Solve M x = b for a symmetric positive definite M by an unrolled LDL^T factorisation."""
    n = M.shape[0]
    L: list[list[Any]] = [[None] * n for _ in range(n)]
    D: list[Any] = [None] * n
    for j in range(n):
        d = M[j, j]
        for k in range(j):
            d = d - L[j][k] * L[j][k] * D[k]
        D[j] = d
        inv = 1.0 / d
        for i in range(j + 1, n):
            v = M[i, j]
            for k in range(j):
                v = v - L[i][k] * L[j][k] * D[k]
            L[i][j] = v * inv
    y: list[Any] = [None] * n
    for i in range(n):
        v = b[i]
        for k in range(i):
            v = v - L[i][k] * y[k]
        y[i] = v
    x: list[Any] = [None] * n
    for i in reversed(range(n)):
        v = y[i] / D[i]
        for k in range(i + 1, n):
            v = v - L[k][i] * x[k]
        x[i] = v
    return ca.vertcat(*x)


__all__ = ["FunctionSpec", "Port", "ldlt_solve", "row_major"]
