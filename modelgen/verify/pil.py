"""Processor-in-the-loop: a generated float32 controller step, cross-compiled for a firmware target
(the Cortex-M4F on ``qemu-system-arm -M mps2-an386`` by default), run bare-metal under QEMU in closed
loop with the host's plant.

Each sample the host writes the measured positions and velocities and the demand to the target's
semihosting console (QEMU's stdio, a pipe here) as the bits of float32 values; the target runs
``<prefix>_<controller>_step_f32`` and answers with its status, the torques' bits and the step's
instruction count (SysTick under ``-icount``, as in the budget harness). :class:`HostStep` calls the
same float32 source compiled for the host, through ctypes, for the comparison: both are IEEE single
precision throughout (``-std=c99`` turns floating-point contraction off, so neither fuses a multiply
and an add), so the two agree bit for bit and so do the closed loops built on them.

Both have ``evaluate(q, qd, q_d, qd_d, qdd_d, z) -> (tau, z)``, what
:func:`modelgen.sim.simulation.simulate` calls each sample.
"""

from __future__ import annotations

import ctypes
import subprocess
from pathlib import Path
from typing import Any

import numpy as np

from modelgen.description import FirmwareTarget
from modelgen.errors import ModelgenError
from modelgen.templates import environment
from modelgen.verify.budgets import DEFAULT, ICOUNT_SHIFT, _tool, cross_compile_harness, tick_scale
from modelgen.verify.c_library import compile_shared


def _bits(x: np.ndarray) -> list[str]:
    return [f"{b:08x}" for b in np.asarray(x, dtype=np.float32).view(np.uint32)]


def build_pil(package: Path, prefix: str, c_name: str, n: int, work: Path, target: FirmwareTarget = DEFAULT) -> Path:
    """The PIL harness of controller ``c_name`` for ``target``, linked with the package's float32 sources."""
    cc = _tool(target.table.compiler)
    if cc is None:
        raise ModelgenError(target.compiler_missing)
    from modelgen import __version__

    text = (
        environment("bare_metal")
        .get_template("pil_main.c.j2")
        .render(
            prefix=prefix,
            c_name=f"{prefix}_{c_name}",
            n=n,
            version=__version__,
            shift=ICOUNT_SHIFT,
            processor=target.table.processor,
            board=target.table.board,
            riscv=target.is_riscv,
            qemu=target.qemu,
            **tick_scale(target),
        )
    )
    elf, error = cross_compile_harness(cc, package, text, "pil_main.c", work, (), target)
    if error:
        raise ModelgenError(f"cross-compiling the PIL harness failed: {error}")
    return elf


class PilStep:
    """The target in the loop (a context manager: it starts and stops QEMU)."""

    engine = "pil"  # what a run's provenance names

    def __init__(self, elf: Path, n: int, target: FirmwareTarget = DEFAULT):
        self.elf, self.n, self.target = elf, n, target
        self.instructions: list[int] = []
        self.proc: subprocess.Popen[bytes] | None = None

    def __enter__(self) -> PilStep:
        qemu = _tool(self.target.qemu)
        if qemu is None:
            raise ModelgenError(self.target.emulator_missing)
        self.proc = subprocess.Popen(
            [
                qemu,
                *self.target.qemu_machine,
                "-display",
                "none",
                "-monitor",
                "none",
                "-serial",
                "none",
                "-semihosting-config",  # its console is QEMU's stdin and stdout (through a chardev, output is lost)
                "enable=on,target=native",
                "-icount",
                f"shift={ICOUNT_SHIFT}",
                "-kernel",
                str(self.elf),
            ],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            bufsize=0,
        )
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.proc is not None:
            try:  # 'q': the target leaves its loop and stops QEMU (semihosting SYS_EXIT)
                assert self.proc.stdin is not None
                self.proc.stdin.write(b"q")
                self.proc.wait(timeout=10)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()
            self.proc = None

    def step(self, *inputs: np.ndarray) -> tuple[int, np.ndarray, int]:
        assert self.proc is not None and self.proc.stdin is not None and self.proc.stdout is not None
        words = [w for x in inputs for w in _bits(x)]
        self.proc.stdin.write(("s " + " ".join(words) + "\n").encode())
        line = self.proc.stdout.readline().decode().split()
        if len(line) != self.n + 2:
            err = self.proc.stderr.read().decode() if self.proc.poll() is not None and self.proc.stderr else ""
            raise ModelgenError(f"the PIL target answered {line!r} {err[:300]}")
        tau = np.array([int(w, 16) for w in line[1 : 1 + self.n]], dtype=np.uint32).view(np.float32)
        return int(line[0]), tau.astype(float), int(line[-1])

    def evaluate(
        self, q: np.ndarray, qd: np.ndarray, q_d: np.ndarray, qd_d: np.ndarray, qdd_d: np.ndarray, z: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """simulate's controller protocol: the torques, and the state (kept on the target) unchanged."""
        status, tau, count = self.step(q, qd, q_d, qd_d, qdd_d)
        self.instructions.append(count)
        if status != 0:
            raise ModelgenError(f"the PIL step returned status {status} at sample {len(self.instructions) - 1}")
        return tau, z


class HostStep:
    """The same float32 step compiled for the host (the comparison for :class:`PilStep`)."""

    engine = "host-f32"

    def __init__(self, package: Path, prefix: str, c_name: str, n: int, n_params: int, n_state: int, work: Path):
        lib = ctypes.CDLL(str(compile_shared(package, work)))
        name = f"{prefix}_{c_name}"
        self._step = getattr(lib, f"{name}_step_f32")
        self._step.restype = ctypes.c_int
        self.params = (ctypes.c_float * n_params)()
        self.state = (ctypes.c_float * max(n_state, 1))()
        getattr(lib, f"{name}_init_f32")(self.params)
        getattr(lib, f"{name}_reset_f32")(self.state)
        self.n = n

    def evaluate(
        self, q: np.ndarray, qd: np.ndarray, q_d: np.ndarray, qd_d: np.ndarray, qdd_d: np.ndarray, z: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """simulate's controller protocol: the torques, and the state (kept in the C struct) unchanged."""
        arrays = [np.ascontiguousarray(x, dtype=np.float32) for x in (q, qd, q_d, qd_d, qdd_d)]
        tau = np.zeros(self.n, dtype=np.float32)
        ptr = ctypes.POINTER(ctypes.c_float)
        status = self._step(self.params, self.state, *[a.ctypes.data_as(ptr) for a in arrays], tau.ctypes.data_as(ptr))
        if status != 0:
            raise ModelgenError(f"the host float32 step returned status {status}")
        return tau.astype(float), z


__all__ = ["HostStep", "PilStep", "build_pil"]
