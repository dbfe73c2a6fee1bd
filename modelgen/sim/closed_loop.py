"""The fast closed loop in C: generated plant and generated controller, driven from Python.

Renders ``templates/c/closed_loop.c.j2`` against a generated package, builds it with the
package's sources into a shared library and runs it. It mirrors ``modelgen.simulation`` step
for step so that the two can be compared; the metrics are computed by the same function.
"""

from __future__ import annotations

import ctypes
import hashlib
import subprocess
from pathlib import Path

import numpy as np

from modelgen import __version__
from modelgen.control import Controller
from modelgen.description import Robot
from modelgen.errors import ModelgenError
from modelgen.sim.simulation import SimulationConfig, SimulationResult, compute_metrics
from modelgen.sim.trajectory import Trajectory
from modelgen.templates import environment


class CClosedLoop:
    def __init__(self, robot: Robot, package: Path, controllers, build_dir: Path, opt: str = "-O2"):
        self.robot = robot
        names = sorted({c.c_name for c in controllers})
        src = (
            environment("c")
            .get_template("closed_loop.c.j2")
            .render(
                prefix=robot.name,
                n=robot.n,
                modelgen_version=__version__,
                controllers=names,
                limits=[repr(float(x)) for x in robot.torque_limits],
                full_scale=repr(float(robot.command_full_scale)),
            )
        )
        build_dir = Path(build_dir)
        build_dir.mkdir(parents=True, exist_ok=True)
        tag = hashlib.sha256((src + opt + str(package)).encode()).hexdigest()[:12]
        c_file = build_dir / f"closed_loop_{tag}.c"
        lib = build_dir / f"libclosed_loop_{tag}.so"
        if not lib.exists():
            c_file.write_text(src)
            sources = [str(p) for p in sorted(Path(package).glob("*.c")) if p.name != "bench_main.c"]
            cmd = [
                "gcc",
                "-std=c99",
                opt,
                "-shared",
                "-fPIC",
                f"-I{package}",
                str(c_file),
                *sources,
                "-o",
                str(lib),
                "-lm",
            ]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode:
                raise ModelgenError(f"building the C closed loop failed: {proc.stderr.strip()}")
        self.lib = ctypes.CDLL(str(lib))

    def simulate(
        self, controller: Controller, traj: Trajectory, config: SimulationConfig = SimulationConfig()
    ) -> SimulationResult:
        n = self.robot.n
        Ts = controller.sample_period
        steps = int(round(Ts / config.plant_dt))
        n_samples = int(np.floor(traj.t[-1] / Ts + 1e-9))
        demand = np.ascontiguousarray(np.array([np.concatenate(traj.at(k * Ts)) for k in range(n_samples)]))
        rows_max = n_samples * ((steps + config.decimation - 1) // config.decimation)
        out = np.zeros((rows_max, 5 * n))
        x0 = np.ascontiguousarray(np.concatenate([traj.q[0], np.zeros_like(traj.q[0])]))  # at rest
        v0 = np.ascontiguousarray(np.zeros_like(traj.q[0]))
        fn = getattr(self.lib, f"sim_{controller.c_name}")
        fn.restype = ctypes.c_long
        dp = ctypes.POINTER(ctypes.c_double)
        import time

        t0 = time.perf_counter()
        rows = fn(
            demand.ctypes.data_as(dp),
            ctypes.c_long(n_samples),
            ctypes.c_long(steps),
            ctypes.c_long(config.decimation),
            ctypes.c_double(config.plant_dt),
            ctypes.c_int(int(config.quantise_encoder)),
            ctypes.c_double(config.velocity_filter),
            ctypes.c_double(self.robot.counts_per_rad),
            x0.ctypes.data_as(dp),
            v0.ctypes.data_as(dp),
            out.ctypes.data_as(dp),
        )
        self.last_seconds = time.perf_counter() - t0  # the C loop alone, without Python's demand sampling
        if rows < 0:
            raise ModelgenError("the C closed loop stopped: the controller reported a non-finite input")
        out = out[:rows]
        t = np.array(
            [k * Ts + j * config.plant_dt for k in range(n_samples) for j in range(0, steps, config.decimation)]
        )
        dem = [traj.at(tj)[:2] for tj in t]
        res = SimulationResult(
            t,
            np.array([d[0] for d in dem]),
            np.array([d[1] for d in dem]),
            out[:, :n],
            out[:, n : 2 * n],
            out[:, 2 * n : 3 * n],
            out[:, 3 * n : 4 * n],
            out[:, 4 * n :],
        )
        res.metrics = compute_metrics(self.robot, traj, res, controller)
        return res
