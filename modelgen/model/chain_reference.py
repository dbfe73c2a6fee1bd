"""A numeric reference for the Newton-Euler route: Featherstone's spatial-vector recursive
Newton-Euler and composite-rigid-body algorithms in numpy, batched over states, on the link chain,
mapped to motor coordinates with the transmissions' numeric laws (numpy atan forms, not the closed
forms the C evaluates).

It shares no code with the route it checks (model/newton_euler_model.py: 3-vector recursion in
CasADi, closed-form transmission primitives), so the generated C is compared with something
computed another way, as the Lagrangian route's C is compared with its lambdified SymPy model.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike

from modelgen.description import Robot
from modelgen.description.link_chain import LinkChain, link_chain
from modelgen.model.transmission import Transmissions


def _skew(v: np.ndarray) -> np.ndarray:
    """[v]x of vectors (..., 3) -> (..., 3, 3)."""
    z = np.zeros(v.shape[:-1])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([np.stack([z, -w, y], -1), np.stack([w, z, -x], -1), np.stack([-y, x, z], -1)], -2)


def _axis_rotation(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    K = _skew(np.asarray(axis, dtype=float))
    s, c = np.sin(angle)[..., None, None], np.cos(angle)[..., None, None]
    return np.eye(3) + s * K + (1 - c) * (K @ K)


def _motion_cross(v: np.ndarray, m: np.ndarray) -> np.ndarray:
    """v x m for spatial motion vectors (..., 6) = (angular, linear)."""
    w, u = v[..., :3], v[..., 3:]
    return np.concatenate([np.cross(w, m[..., :3]), np.cross(u, m[..., :3]) + np.cross(w, m[..., 3:])], -1)


def _force_cross(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """v x* f for a spatial force f (..., 6) = (moment, force)."""
    w, u = v[..., :3], v[..., 3:]
    return np.concatenate([np.cross(w, f[..., :3]) + np.cross(u, f[..., 3:]), np.cross(w, f[..., 3:])], -1)


class ChainReference:
    """The motor-coordinate M, C q', G and inverse dynamics of a description's link chain."""

    def __init__(self, robot: Robot, links: LinkChain | None = None):
        self.robot = robot
        self.links = links or link_chain(robot)
        self.trans = Transmissions(robot)
        self.n = robot.n

    @cached_property
    def _inertias(self) -> list[np.ndarray]:
        """Each body's 6x6 spatial inertia about its frame origin."""
        out = []
        for body in self.links.chain.bodies:
            m, c, Ic = body.mass, np.array(body.com), np.array(body.inertia)
            C = _skew(c)
            out.append(np.block([[Ic + m * C @ C.T, m * C], [m * C.T, m * np.eye(3)]]))
        return out

    def _pose(self, i: int, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joint i's frame in its parent's: (child axes in parent coordinates, origin), at chain coordinates x."""
        j = self.links.chain.joints[i]
        R0, axis, t = np.array(j.rotation), np.array(j.axis, dtype=float), np.array(j.translation, dtype=float)
        if j.kind == "prismatic":
            E = np.broadcast_to(R0, x.shape[:-1] + (3, 3))
            return E, t + (R0 @ axis) * x[..., i, None]
        E = R0 @ _axis_rotation(axis, x[..., i])
        return E, np.broadcast_to(t, E.shape[:-1])

    def _transforms(self, x: np.ndarray) -> list[np.ndarray]:
        """Plücker transforms (..., 6, 6) from each joint's parent frame to its frame, at chain coordinates x."""
        out = []
        for i in range(self.n):
            E, origin = self._pose(i, x)
            Et = np.swapaxes(E, -1, -2)
            rx = _skew(origin)
            zero = np.zeros_like(E)
            out.append(np.concatenate([np.concatenate([Et, zero], -1), np.concatenate([-Et @ rx, Et], -1)], -2))
        return out

    def _subspaces(self) -> list[np.ndarray]:
        """Each joint's motion subspace: a rotation about, or a translation along, its axis."""
        out = []
        for j in self.links.chain.joints:
            axis, zero = np.array(j.axis, dtype=float), np.zeros(3)
            out.append(np.concatenate([zero, axis] if j.kind == "prismatic" else [axis, zero]))
        return out

    def _chain_rnea(self, x, xd, xdd, gravity: bool) -> np.ndarray:
        X, S, inertia = self._transforms(x), self._subspaces(), self._inertias
        shape = x.shape[:-1]
        g = np.array(self.links.chain.gravity, dtype=float)
        a = np.broadcast_to(np.concatenate([np.zeros(3), -g if gravity else np.zeros(3)]), shape + (6,))
        v = np.zeros(shape + (6,))
        forces = []
        for i in range(self.n):
            vj = S[i] * xd[..., i, None]
            v = np.einsum("...ij,...j->...i", X[i], v) + vj
            a = np.einsum("...ij,...j->...i", X[i], a) + S[i] * xdd[..., i, None] + _motion_cross(v, vj)
            forces.append(a @ inertia[i].T + _force_cross(v, v @ inertia[i].T))
        tau = np.zeros(shape + (self.n,))
        f = np.zeros(shape + (6,))
        for i in reversed(range(self.n)):
            f = f + forces[i]
            tau[..., i] = f @ S[i]
            f = np.einsum("...ji,...j->...i", X[i], f)  # X^T f: into the parent frame
        return tau

    def _chain_crba(self, x: np.ndarray) -> np.ndarray:
        X, S = self._transforms(x), self._subspaces()
        shape = x.shape[:-1]
        Ic = [np.broadcast_to(body, shape + (6, 6)).copy() for body in self._inertias]
        for i in reversed(range(1, self.n)):
            Ic[i - 1] = Ic[i - 1] + np.swapaxes(X[i], -1, -2) @ Ic[i] @ X[i]
        M = np.zeros(shape + (self.n, self.n))
        for i in range(self.n):
            F = Ic[i] @ S[i]
            M[..., i, i] = F @ S[i]
            for j in reversed(range(i)):
                F = np.einsum("...ji,...j->...i", X[j + 1], F)
                M[..., i, j] = M[..., j, i] = F @ S[j]
        return M

    # motor coordinates ---------------------------------------------------------------------
    def _map(self, q, qd=None, qdd=None):
        """Chain angles, rates, accelerations and the total Jacobian A J (chain per motor)."""
        q = np.asarray(q, dtype=float)
        A = self.links.coordinates
        theta = self.trans.joint_angles(q)
        J = self.trans.jacobian(q)
        AJ = A @ J
        out = [theta @ A.T, AJ]
        if qd is not None:
            qd = np.asarray(qd, dtype=float)
            jdot_qd = self.trans.jacobian_dot_qd(q, qd)
            out += [np.einsum("...ij,...j->...i", AJ, qd), jdot_qd @ A.T]
            if qdd is not None:
                qdd = np.asarray(qdd, dtype=float)
                out[-1] = out[-1] + np.einsum("...ij,...j->...i", AJ, qdd)
        return out

    def _to_motors(self, AJ: np.ndarray, tau_chain: np.ndarray) -> np.ndarray:
        return np.einsum("...ji,...j->...i", AJ, tau_chain)

    def inverse_dynamics(self, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike) -> np.ndarray:
        x, AJ, xd, xdd = self._map(q, qd, qdd)
        return self._to_motors(AJ, self._chain_rnea(x, xd, xdd, True))

    def gravity(self, q: ArrayLike) -> np.ndarray:
        x, AJ = self._map(q)
        zero = np.zeros_like(x)
        return self._to_motors(AJ, self._chain_rnea(x, zero, zero, True))

    def coriolis(self, q: ArrayLike, qd: ArrayLike) -> np.ndarray:
        x, AJ, xd, jdot_qd = self._map(q, qd)
        return self._to_motors(AJ, self._chain_rnea(x, xd, jdot_qd, False))

    def mass_matrix(self, q: ArrayLike) -> np.ndarray:
        x, AJ = self._map(q)
        return np.swapaxes(AJ, -1, -2) @ self._chain_crba(x) @ AJ

    def forward_dynamics(self, q: ArrayLike, qd: ArrayLike, tau: ArrayLike) -> np.ndarray:
        rhs = np.asarray(tau, dtype=float) - self.coriolis(q, qd) - self.gravity(q)
        return np.linalg.solve(self.mass_matrix(q), rhs[..., None])[..., 0]

    def mass_matrix_dot(self, q: ArrayLike, qd: ArrayLike, h: float = 1e-6) -> np.ndarray:
        """dM/dt by central differences along q'."""
        q, qd = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
        return (self.mass_matrix(q + h * qd) - self.mass_matrix(q - h * qd)) / (2 * h)

    def kinetic_energy(self, q: ArrayLike, qd: ArrayLike) -> np.ndarray:
        qd = np.asarray(qd, dtype=float)
        return 0.5 * np.einsum("...i,...ij,...j->...", qd, self.mass_matrix(q), qd)

    def potential_energy(self, q: ArrayLike) -> np.ndarray:
        """-sum m g . (p + R c) over the bodies, from the chain's frames."""
        x, _ = self._map(q)
        g = np.array(self.links.chain.gravity, dtype=float)
        R = np.broadcast_to(np.eye(3), x.shape[:-1] + (3, 3))
        p = np.zeros(x.shape[:-1] + (3,))
        V = np.zeros(x.shape[:-1])
        for i, body in enumerate(self.links.chain.bodies):
            E, origin = self._pose(i, x)
            p = p + np.einsum("...ij,...j->...i", R, origin)
            R = R @ E
            V = V - body.mass * ((p + R @ np.array(body.com, dtype=float)) @ g)
        return V

    def energy(self, q: ArrayLike, qd: ArrayLike) -> np.ndarray:
        return self.kinetic_energy(q, qd) + self.potential_energy(q)


__all__ = ["ChainReference"]
