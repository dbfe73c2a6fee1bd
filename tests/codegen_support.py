"""Helpers shared by the generated-code tests: the Python reference of each generated function."""

from __future__ import annotations

import os
import re
import shlex
import shutil
from pathlib import Path

import numpy as np
import pytest

from modelgen.model.kinematics import KinematicChain
from modelgen.model.transmission import Transmissions

ROOT = Path(__file__).resolve().parents[1]
GENERATED = ROOT / "generated"
STRICT = [
    "-std=c99",
    "-O2",
    "-Wall",
    "-Wextra",
    "-Werror",
    "-pedantic",
    "-Wshadow",
    "-Wstrict-prototypes",
    "-Wdouble-promotion",
]
CORTEX_M4F = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-O2"]


def tree(folder: Path) -> dict[str, bytes]:
    """Every file below ``folder`` (relative POSIX path -> bytes), without modelgen's marker."""
    from modelgen.fileio import MARKER

    return {
        p.relative_to(folder).as_posix(): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.name != MARKER
    }


# extra flags for the generated C in tests that compare its numbers with an independent reference
# (Pinocchio, the SymPy model) to a tolerance: unoptimised, it compiles the recursions' large
# functions up to 8 times faster (the UR5's package: 4 s at -O0, 32 s at -O2), and the optimiser
# is not what those tests check. The shipped -O2 build is checked by test_codegen, test_controller_c
# and every `modelgen build`'s verify stage.
REFERENCE_BUILD = ("-O0",)


def tutorial_page(page: Path) -> tuple[dict[str, str], list[list[str]]]:
    """A tutorial's files (its titled code blocks, those of one title joined in order) and its
    commands (every line of its sh blocks, split as a shell would)."""
    text = page.read_text()
    files: dict[str, list[str]] = {}
    for title, body in re.findall(r'```\w+ title="([^"]+)"\n(.*?)\n```', text, re.S):
        files.setdefault(title, []).append(body)
    blocks = re.findall(r"```sh\n(.*?)\n```", text, re.S)
    commands = [shlex.split(line) for block in blocks for line in block.splitlines()]
    return {k: "\n\n".join(v) + "\n" for k, v in files.items()}, commands


def need(tool: str):
    """Skip where a tool is missing on a developer's machine; fail in CI, which must install it."""
    if shutil.which(tool) is None:
        if os.environ.get("CI"):
            pytest.fail(f"{tool} is not installed: .ci/run must install it")
        pytest.skip(f"{tool} is not installed (.ci/run installs it)")
    return tool


# measured counts reported at the end of the run (conftest's terminal summary)
MEASURED: list[str] = []


def _end(chain, tr, q, qd=None):
    """The end frame through the transmissions, per state: R, p, J_motor = J_theta dtheta/dq and
    J_motor' qd = J_theta' theta_rate + J_theta (Jt' qd), from the sympy chain's velocity expressions."""
    out = []
    for k in range(len(q)):
        Jt = tr.jacobian(q[k])
        rate = Jt @ qd[k] if qd is not None else np.zeros(len(q[k]))
        R, p, J, bias = chain.end_frame(tr.joint_angles(q[k]), rate)
        acc = bias + J @ tr.jacobian_dot_qd(q[k], qd[k]) if qd is not None else bias
        out.append((R, p, J @ Jt, acc))
    return out


def reference_functions(robot, ref, family):
    """name -> callable(*batched inputs) -> list of batched outputs, from the Python reference."""
    tr = Transmissions(robot)
    chain = KinematicChain(robot)
    n = robot.n

    def flat(m):
        return m.reshape(m.shape[0], n * n)

    out = {
        "inverse_dynamics": lambda q, qd, qdd: [ref.inverse_dynamics(q, qd, qdd)],
        "mass_matrix": lambda q: [flat(ref.mass_matrix(q))],
        "coriolis": lambda q, qd: [ref.coriolis(q, qd)],
        "coriolis_matrix": lambda q, qd: [flat(ref.coriolis_matrix(q, qd))],
        "gravity": lambda q: [ref.gravity(q)],
        "forward_dynamics": lambda q, qd, tau: [ref.forward_dynamics(q, qd, tau)],
        "transmission": lambda q: [tr.joint_angles(q), flat(tr.jacobian(q))],
        "forward_kinematics": lambda q: [np.array([chain.end_point_from_motors(x) for x in q])],
        "end_pose": lambda q: [np.array([c[0].ravel() for c in _end(chain, tr, q)]),
                               np.array([c[1] for c in _end(chain, tr, q)])],
        "end_jacobian": lambda q: [np.array([c[2].ravel() for c in _end(chain, tr, q)])],
        "end_jacobian_dot_qd": lambda q, qd: [np.array([c[3] for c in _end(chain, tr, q, qd)])],
    }  # fmt: skip
    for name, s in family.items():
        out[f"simplified_{name}_inverse_dynamics"] = lambda q, qd, qdd, s=s: [s.inverse_dynamics(q, qd, qdd)]
    return out


class ExactReference:
    """40-digit mpmath evaluation of the model for single states (slow; for the few ill-conditioned ones).

    Uses the same double constants as the generated code (so it defines the same model) and the
    literal atan laws for the transmissions.
    """

    def __init__(self, model):
        import mpmath
        import sympy as sp

        from modelgen.model.transmission import GimbalDrive

        self.mp = mpmath
        mpmath.mp.dps = 40
        self.model = model
        self.trans = Transmissions(model.robot)
        mm = model.motor
        self.prim_syms = [x for x in mm.prim.s + mm.prim.c] + [
            x if isinstance(x, sp.Symbol) else sp.Dummy() for x in mm.prim.r + mm.prim.dr
        ]
        trig = [a.s for a in mm.motor_angles] + [a.c for a in mm.motor_angles]
        args = self.prim_syms + trig + mm.qd + mm.qdd
        flat = mm.flatten
        self.fns = {
            k: sp.lambdify(args, list(flat(getattr(mm, k))), modules="mpmath", cse=True)
            for k in ("M", "C", "coriolis", "G", "tau")
        }
        self.GimbalDrive = GimbalDrive

    def _prims(self, q):
        mp = self.mp
        q = [mp.mpf(float(x)) for x in q]
        s, c, r, dr = [], [], [], []
        for it in self.trans.items:
            u = mp.fsum(int(b) * q[j] for j, b in enumerate(it.input_coefficients) if b) + mp.mpf(it.input_offset)
            law = it.law
            if isinstance(law, self.GimbalDrive):
                k, sg = mp.mpf(law.k), law.sign
                th = mp.mpf(law.output_offset) + mp.atan(sg * k * mp.cos(u))
                d = 1 + k * k * mp.cos(u) ** 2
                r.append(-sg * k * mp.sin(u) / d)
                dr.append(-sg * k * mp.cos(u) * (d + 2 * k * k * mp.sin(u) ** 2) / d**2)
            else:
                th = mp.mpf(law.output_offset) + u
                r.append(mp.mpf(1))
                dr.append(mp.mpf(0))
            s.append(mp.sin(th))
            c.append(mp.cos(th))
        return s + c + r + dr + [mp.sin(x) for x in q] + [mp.cos(x) for x in q]

    def evaluate(self, name, *inputs):
        """Outputs of the generated function ``name`` (no robot prefix) as float arrays, or None."""
        mp = self.mp
        n = self.model.n
        q = inputs[0]
        zeros = [mp.mpf(0)] * n
        qd = [mp.mpf(float(x)) for x in inputs[1]] if len(inputs) > 1 else zeros
        prims = self._prims(q)
        if name == "forward_dynamics":
            M = mp.matrix(n, n)
            vals = self.fns["M"](*prims, *qd, *zeros)
            for i in range(n):
                for j in range(n):
                    M[i, j] = vals[i * n + j]
            rhs = mp.matrix(
                [
                    mp.mpf(float(t)) - a - b
                    for t, a, b in zip(
                        inputs[2], self.fns["coriolis"](*prims, *qd, *zeros), self.fns["G"](*prims, *qd, *zeros)
                    )
                ]
            )
            return [np.array([float(x) for x in mp.lu_solve(M, rhs)])]
        key = {
            "mass_matrix": "M",
            "coriolis": "coriolis",
            "coriolis_matrix": "C",
            "gravity": "G",
            "inverse_dynamics": "tau",
        }.get(name)
        if key is None:
            return None
        qdd = [mp.mpf(float(x)) for x in inputs[2]] if len(inputs) > 2 else zeros
        return [np.array([float(x) for x in self.fns[key](*prims, *qd, *qdd)])]
