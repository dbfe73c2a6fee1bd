"""Batch runs whose torques come from the generated double-precision C controller step.

The client renders one package per law and feedforward model (:func:`step_package`) and ships its
source with the runs; each worker compiles it once per content (:func:`load_package`: a shared
library in the cache root's ``c-packages/<hash>/``, see ``cached_shared_library``) and keeps it
loaded. A run's
gains go into the step's parameter struct at run time (:class:`CStep`), so one build serves every
gain set of a tuning or Monte Carlo study.
"""

from __future__ import annotations

import ctypes
from pathlib import Path
from typing import Any

import numpy as np

from modelgen.codegen import package_files
from modelgen.codegen.package import parameter_struct_size
from modelgen.control import Controller
from modelgen.errors import ModelgenError
from modelgen.fileio import content_hash
from modelgen.verify.c_library import cached_shared_library

_LOADED: dict[Path, ctypes.CDLL] = {}  # per process: library -> loaded


def step_package(study: Any, controller: Controller) -> dict[str, bytes]:
    """The package source of one controller (its law and feedforward model) and the model functions,
    double precision: what a worker compiles."""
    return package_files(study.robot, study.specs, [controller], study.default_gains.source, "double")


def step_signature(controller: Controller) -> str:
    """What of ``controller`` its generated package depends on beyond the study's robot and its
    law's name: the step function (and the zone map) as CasADi serialises them, the parameters'
    names and the sample period; not the parameters' values. Equal signatures, equal packages."""
    parts = {
        "step": controller.step.serialize(),
        "parameter_names": "\0".join(controller.parameter_names),
        "sample_period": repr(controller.sample_period),
        "zone_map": "" if controller.zone_map is None else controller.zone_map.serialize(),
    }
    return content_hash({name: text.encode() for name, text in parts.items()})


def load_package(files: dict[str, bytes]) -> ctypes.CDLL:
    """The package's shared library, compiled once per content and host, loaded once per process."""
    sources = {name: data for name, data in files.items() if "/" not in name}  # not the firmware example
    lib = cached_shared_library(sources, "c-packages")
    if lib not in _LOADED:
        _LOADED[lib] = ctypes.CDLL(str(lib))
    return _LOADED[lib]


class CStep:
    """simulate's controller protocol over the generated double step of ``controller``, with the
    controller's own parameter values (its gains) in the parameter struct."""

    engine = "python loop, generated double step"  # what a run's provenance names

    def __init__(self, lib: ctypes.CDLL, prefix: str, controller: Controller):
        name = f"{prefix}_{controller.c_name}"
        self._step = getattr(lib, f"{name}_step")
        self._step.restype = ctypes.c_int
        values = np.asarray(controller.parameters, dtype=float).ravel()
        # the fields, then room for the values _prepare derives from them
        self.params = (ctypes.c_double * parameter_struct_size(controller))(*values)
        prepare = getattr(lib, f"{name}_prepare")
        prepare.restype = ctypes.c_int
        if prepare(self.params) != 0:
            raise ModelgenError(
                f"{controller.c_name}: the generated _prepare refuses the run's parameters (not finite)"
            )
        self.state = (ctypes.c_double * max(controller.n_state, 1))()
        getattr(lib, f"{name}_reset")(self.state)

    def evaluate(
        self, q: np.ndarray, qd: np.ndarray, q_d: np.ndarray, qd_d: np.ndarray, qdd_d: np.ndarray, z: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The torques; the state lives in the C struct, so ``z`` comes back unchanged."""
        arrays = [np.ascontiguousarray(x, dtype=float) for x in (q, qd, q_d, qd_d, qdd_d)]
        tau = np.zeros(len(arrays[0]))
        ptr = ctypes.POINTER(ctypes.c_double)
        status = self._step(self.params, self.state, *[a.ctypes.data_as(ptr) for a in arrays], tau.ctypes.data_as(ptr))
        if status != 0:
            raise ModelgenError(f"the generated step returned status {status}")
        return tau, z


def run_in_c(study: Any, controller: Controller, package: dict[str, bytes], request: Any) -> Any:
    """One run with the whole loop in C (the one sample loop, sim/profile_loop.py): ``controller``'s
    generated double step from ``package`` on the study's plant of ``request`` (an
    analysis.study.RunRequest, as :meth:`Study.run` takes; the rigid plant when ideal); the numbers of
    the Python loop stepping the same C, without Python per sample."""
    from modelgen.analysis.study import run_provenance
    from modelgen.description.plant_file import IDEAL
    from modelgen.sim.profile_loop import loop_library, run_profile_loop

    profile = request.plant or IDEAL
    plant = study.plant(profile, request.config.plant_dt)
    run = loop_library(package, study.robot.name, controller, plant)
    traj = study.trajectory(request.test, request.time_scaling)
    theta = None if request.theta is None else np.array(request.theta)
    res = run_profile_loop(run, study.robot, controller, traj, request.config, plant, theta, request.seed, study.chain)
    res.metrics["plant"] = profile.name
    gains = request.gains or study.default_gains
    res.metrics["provenance"] = run_provenance(request, gains, traj.time_scaling, profile.name, "c")
    return res
