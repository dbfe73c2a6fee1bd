"""Batch runs whose torques come from the generated double-precision C controller step.

The client renders one package per law and feedforward model (:func:`step_package`) and ships its
source with the runs; each worker compiles it once per content (:func:`load_package`: a shared
library in the cache root's ``c-packages/<hash>/``, built in a temporary sibling and renamed into
place, so concurrent workers on one host see a whole build or none) and keeps it loaded. A run's
gains go into the step's parameter struct at run time (:class:`CStep`), so one build serves every
gain set of a tuning or Monte Carlo study.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from modelgen.codegen import package_files
from modelgen.control import Controller
from modelgen.errors import ModelgenError
from modelgen.fileio import cache_root
from modelgen.verify.c_library import compile_shared

ENGINES = ("casadi", "c")  # the controller step as the CasADi function in Python, or the generated C

_LOADED: dict[str, ctypes.CDLL] = {}  # per process: package hash -> loaded library


def package_hash(files: dict[str, bytes]) -> str:
    h = hashlib.sha256()
    for name in sorted(files):
        h.update(name.encode() + b"\0" + files[name] + b"\0")
    return h.hexdigest()[:20]


def step_package(study: Any, controller: Controller) -> dict[str, bytes]:
    """The package source of one controller (its law and feedforward model) and the model functions,
    double precision: what a worker compiles."""
    return package_files(study.robot, study.specs, [controller], study.default_gains.source, "double")


def load_package(files: dict[str, bytes], cache: Path | None = None) -> ctypes.CDLL:
    """The package's shared library, compiled once per content and host, loaded once per process."""
    key = package_hash(files)
    if key in _LOADED:
        return _LOADED[key]
    folder = (cache or cache_root() / "c-packages") / key
    lib = folder / "package.so"
    if not lib.exists():
        folder.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=folder.parent, prefix=f".{key}-") as tmp:
            src = Path(tmp) / "src"
            src.mkdir()
            for name, data in files.items():
                if "/" in name:  # the firmware example's subfolder: not part of the library
                    continue
                (src / name).write_bytes(data)
            built = compile_shared(src, Path(tmp) / "build")
            folder.mkdir(exist_ok=True)
            os.replace(built, lib)  # atomic
    _LOADED[key] = ctypes.CDLL(str(lib))
    return _LOADED[key]


class CStep:
    """simulate's controller protocol over the generated double step of ``controller``, with the
    controller's own parameter values (its gains) in the parameter struct."""

    def __init__(self, lib: ctypes.CDLL, prefix: str, controller: Controller):
        name = f"{prefix}_{controller.c_name}"
        self._step = getattr(lib, f"{name}_step")
        self._step.restype = ctypes.c_int
        values = np.asarray(controller.parameters, dtype=float).ravel()
        self.params = (ctypes.c_double * len(values))(*values)
        check = getattr(lib, f"{name}_check")
        check.restype = ctypes.c_int
        if check(self.params) != 0:
            raise ModelgenError(f"{controller.c_name}: the generated check refuses the run's parameters")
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
