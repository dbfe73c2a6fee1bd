"""Verification of generated C: build it, call it from Python, bound its float32 rounding error.

The float32 bound is derived, not tuned: the printed C is exactly CasADi's instruction list, so
that list is replayed symbolically with every result w_k replaced by w_k (1 + e_k). To first
order the float32 error of output i is then

    |y_i(float) - y_i| <= sum_k c_k u |dy_i/de_k|,      u = 2^-24 (unit roundoff of float32),

with c_k = 1 for + - * / and constants (correctly rounded in IEEE-754) and c_k = 2 for libm
calls (sinf, cosf, sqrtf, atan2f: within 1 ulp in glibc and newlib; sqrtf is exact-rounded, the
factor 2 covers the others). Inputs are given to both sides already rounded to float.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import json
import os
import re
import shutil
import subprocess
import tempfile
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from modelgen.errors import ModelgenError
from modelgen.fileio import cache_root, content_hash

UNIT_ROUNDOFF_F32 = 2.0**-24
UNIT_ROUNDOFF_F64 = 2.0**-53
LIBM_OPS = {
    ca.OP_SIN,
    ca.OP_COS,
    ca.OP_SQRT,
    ca.OP_ATAN2,
    ca.OP_TAN,
    ca.OP_ATAN,
    ca.OP_EXP,
    ca.OP_LOG,
    ca.OP_TANH,
    ca.OP_ASIN,
    ca.OP_ACOS,
    ca.OP_POW,
    ca.OP_CONSTPOW,
}
EXACT_OPS = {
    ca.OP_INPUT,
    ca.OP_OUTPUT,
    ca.OP_ASSIGN,
    ca.OP_NEG,
    ca.OP_FABS,
    ca.OP_FMIN,
    ca.OP_FMAX,
    ca.OP_SIGN,
    ca.OP_IF_ELSE_ZERO,
    ca.OP_LT,
    ca.OP_LE,
    ca.OP_EQ,
    ca.OP_NE,
    ca.OP_NOT,
    ca.OP_AND,
    ca.OP_OR,
    ca.OP_FLOOR,
    ca.OP_CEIL,
    ca.OP_COPYSIGN,
}

_UNARY: dict[int, Callable[[Any], Any]] = {
    ca.OP_SIN: ca.sin,
    ca.OP_COS: ca.cos,
    ca.OP_SQRT: ca.sqrt,
    ca.OP_TAN: ca.tan,
    ca.OP_ATAN: ca.atan,
    ca.OP_EXP: ca.exp,
    ca.OP_LOG: ca.log,
    ca.OP_TANH: ca.tanh,
    ca.OP_ASIN: ca.asin,
    ca.OP_ACOS: ca.acos,
    ca.OP_FABS: ca.fabs,
    ca.OP_NEG: lambda a: -a,
    ca.OP_SQ: lambda a: a * a,
    ca.OP_TWICE: lambda a: 2 * a,
    ca.OP_INV: lambda a: 1 / a,
    ca.OP_SIGN: ca.sign,
    ca.OP_FLOOR: ca.floor,
    ca.OP_CEIL: ca.ceil,
    ca.OP_NOT: ca.logic_not,
    ca.OP_ASSIGN: lambda a: a,
}
_BINARY: dict[int, Callable[[Any, Any], Any]] = {
    ca.OP_ADD: lambda a, b: a + b,
    ca.OP_SUB: lambda a, b: a - b,
    ca.OP_MUL: lambda a, b: a * b,
    ca.OP_DIV: lambda a, b: a / b,
    ca.OP_ATAN2: ca.atan2,
    ca.OP_FMIN: ca.fmin,
    ca.OP_FMAX: ca.fmax,
    ca.OP_POW: lambda a, b: a**b,
    ca.OP_CONSTPOW: lambda a, b: a**b,
    ca.OP_IF_ELSE_ZERO: lambda c, x: ca.if_else(c, x, 0),
    ca.OP_LT: lambda a, b: a < b,
    ca.OP_LE: lambda a, b: a <= b,
    ca.OP_EQ: lambda a, b: a == b,
    ca.OP_NE: lambda a, b: a != b,
    ca.OP_AND: ca.logic_and,
    ca.OP_OR: ca.logic_or,
    ca.OP_COPYSIGN: ca.copysign,
}


def rounding_error_bound(
    f: ca.Function,
    unit_roundoff: float = UNIT_ROUNDOFF_F32,
    trig_abs_error: float | None = None,
    parameters: int | None = None,
) -> ca.Function:
    """A function of f's inputs returning the first-order rounding error bound of each output.

    Each rounded operation is perturbed by (1 + e), |e| <= u (libm calls 2u); with
    ``trig_abs_error`` set (default for float32: the package's sin/cos kernel, whose error bound is
    absolute; the double build's kernel likewise), sin and cos are perturbed by + e instead,
    |e| <= that bound. ``parameters``: the input a controller's preparation hoists (see
    codegen.printer.parameter_hoisting): a division by a value of it alone is printed as a multiply
    by its rounded reciprocal, and bounded so."""
    if trig_abs_error is None:
        from modelgen.codegen.printer import TRIG_ABS_ERROR_F32, TRIG_ABS_ERROR_F64

        kernel_bounds = {UNIT_ROUNDOFF_F32: TRIG_ABS_ERROR_F32, UNIT_ROUNDOFF_F64: TRIG_ABS_ERROR_F64}
        trig_abs_error = kernel_bounds.get(unit_roundoff)
    from modelgen.codegen.printer import parameter_hoisting, shared_reciprocals

    hoisting = parameter_hoisting(f, parameters)
    # printed as one rounded reciprocal and a rounded multiply each
    recips: dict[int, Any] = dict(shared_reciprocals(f, hoisting))
    recips.update({k: ("derived", j) for k, j in hoisting.reciprocal_of.items()})
    recip_values: dict[Any, Any] = {}
    ins = [ca.SX.sym(f.name_in(j), f.size1_in(j)) for j in range(f.n_in())]
    w: list[Any] = [None] * f.sz_w()
    eps, weights = [], []
    outs: list[list[Any]] = [[None] * f.nnz_out(j) for j in range(f.n_out())]
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        i = f.instruction_input(k)
        o = f.instruction_output(k)
        if op == ca.OP_INPUT:
            w[o[0]] = ins[i[0]][i[1]]
            continue
        if op == ca.OP_OUTPUT:
            outs[o[0]][o[1]] = w[i[0]]
            continue
        if k in recips:
            j = recips[k]
            if j not in recip_values:
                e = ca.SX.sym(f"r{k}")
                eps.append(e)
                weights.append(1.0)
                recip_values[j] = (1.0 / w[i[1] if op == ca.OP_DIV else i[0]]) * (1 + e)
            if op == ca.OP_INV:
                w[o[0]] = recip_values[j]
                continue
            val = w[i[0]] * recip_values[j]
        elif op == ca.OP_CONST:
            val = ca.SX(f.instruction_constant(k))
        elif op in _UNARY:
            val = _UNARY[op](w[i[0]])
        elif op in _BINARY:
            val = _BINARY[op](w[i[0]], w[i[1]])
        else:
            raise NotImplementedError(f"operation {op}")
        if trig_abs_error is not None and op in (ca.OP_SIN, ca.OP_COS):
            e = ca.SX.sym(f"e{k}")
            eps.append(e)
            weights.append(trig_abs_error / unit_roundoff)
            val = val + e
        elif op not in EXACT_OPS and not (op == ca.OP_CONST and float(f.instruction_constant(k)).is_integer()):
            e = ca.SX.sym(f"e{k}")
            eps.append(e)
            weights.append(2.0 if op in LIBM_OPS else 1.0)
            val = val * (1 + e)
        w[o[0]] = val
    e_all = ca.vertcat(*eps)
    y = ca.vertcat(*[ca.vertcat(*o) for o in outs])
    jac = ca.jacobian(y, e_all)
    jac0 = ca.substitute(jac, e_all, ca.DM.zeros(e_all.shape))
    bound = ca.densify(unit_roundoff * ca.mtimes(ca.fabs(jac0), ca.DM(weights)))
    return ca.Function(f"{f.name()}_f32_bound", ins, [bound])


def cached_shared_library(sources: dict[str, bytes], kind: str) -> Path:
    """The shared library of these C sources (file name -> bytes), compiled once per content and
    host into ``cache_root()/kind/<hash>/lib.so``: built in a temporary sibling and renamed into
    place, so a concurrent process sees a whole build or none."""
    key = content_hash(sources)[:20]
    lib = cache_root() / kind / key / "lib.so"
    if not lib.exists():
        lib.parent.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=lib.parent.parent, prefix=f".{key}-") as tmp:
            src = Path(tmp) / "src"
            src.mkdir()
            for name, data in sources.items():
                (src / name).write_bytes(data)
            built = compile_shared(src, Path(tmp) / "build")
            lib.parent.mkdir(exist_ok=True)
            os.replace(built, lib)
    return lib


OBJECT_CACHE_FILES = 400  # compiled objects kept in cache_root()/objects, the oldest removed beyond


@functools.lru_cache(maxsize=8)
def _compiler_identity(cc: str) -> str:
    """The compiler a cached object was made by: its resolved path and its version line."""
    path = shutil.which(cc) or cc
    try:
        version = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise ModelgenError(f"{cc}: cannot run the C compiler ({exc})") from None
    return f"{os.path.realpath(path)}\0{version.splitlines()[0] if version else ''}"


def _object(cc: str, flags: list[str], source: Path, headers: bytes) -> Path:
    """``source`` compiled with ``flags`` into an object in cache_root()/objects, named by the hash of
    everything that determines it (compiler, flags, the source and the ``headers`` it includes), so the
    same package compiled again by any test or command reuses it; written under a temporary name
    and renamed, so a concurrent process sees a whole object or none. The source's folder is on the
    include path (a forced ``-include`` of a header beside it)."""
    blob = source.read_bytes()
    key = hashlib.sha256(
        "\0".join([_compiler_identity(cc), *flags, source.name]).encode() + b"\0" + headers + b"\0" + blob
    ).hexdigest()[:32]
    folder = cache_root() / "objects"
    obj = folder / f"{key}.o"
    if obj.exists():
        os.utime(obj)  # recently used: kept by the pruning below
        return obj
    folder.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{key}-", suffix=".o")
    os.close(fd)
    try:
        cmd = [cc, *flags, f"-I{source.parent}", "-c", str(source), "-o", tmp]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise ModelgenError(f"compiling {source} failed: {proc.stderr.strip()}")
        os.replace(tmp, obj)
    finally:
        Path(tmp).unlink(missing_ok=True)
    return obj


def _prune_objects() -> None:
    folder = cache_root() / "objects"
    try:
        objects = sorted(folder.glob("*.o"), key=lambda p: p.stat().st_mtime)
    except OSError:
        return
    for old in objects[:-OBJECT_CACHE_FILES]:
        old.unlink(missing_ok=True)


_LOCAL_INCLUDE = re.compile(rb'^[ \t]*#[ \t]*include[ \t]*"([^"]+)"', re.MULTILINE)


def local_headers(source: Path, forced: tuple[str, ...] = ()) -> bytes:
    """The headers beside ``source`` that it includes, directly or through one another (``#include
    "name"``, and the ``forced`` ones of ``-include``), each as name and bytes: what an object of it
    depends on besides its own bytes. A package's model source does not depend on its controllers'
    header, so the same model compiled in two packages is one object."""
    folder = source.parent
    seen: dict[str, bytes] = {}
    stack = [*forced, *(m.decode() for m in _LOCAL_INCLUDE.findall(source.read_bytes()))]
    while stack:
        name = stack.pop()
        path = folder / name
        if name in seen or not path.is_file():
            continue
        seen[name] = path.read_bytes()
        stack.extend(m.decode() for m in _LOCAL_INCLUDE.findall(seen[name]))
    return b"".join(n.encode() + b"\0" + seen[n] + b"\0" for n in sorted(seen))


def compile_objects(cc: str, flags: list[str], sources: list[Path]) -> list[Path]:
    """Each source compiled on its own core, or reused from the object cache (:func:`_object`: the
    same bytes, the headers it includes, flags and compiler); ModelgenError with the compiler's
    message when one fails."""
    forced = tuple(flags[i + 1] for i, f in enumerate(flags[:-1]) if f == "-include")

    def one(src: Path) -> Path:
        return _object(cc, flags, Path(src), local_headers(Path(src), forced))

    with ThreadPoolExecutor(max_workers=max(1, min(len(sources), os.cpu_count() or 1))) as pool:
        objects = list(pool.map(one, sources))
    _prune_objects()
    return objects


def compile_shared(folder: Path, build_dir: Path, cc: str = "gcc", extra: tuple[str, ...] = ()) -> Path:
    """Build the package's sources into one shared library for ctypes: each source compiled on its
    own core (or reused from the object cache: the same bytes, headers, flags and compiler), then
    linked."""
    folder, build_dir = Path(folder), Path(build_dir)
    build_dir.mkdir(parents=True, exist_ok=True)
    sources = sorted(p for p in folder.glob("*.c") if p.name != "bench_main.c")
    objects = compile_objects(cc, ["-std=c99", "-O2", "-fPIC", *extra], sources)
    out = build_dir / f"lib{folder.name}_{abs(hash(extra)) % 10**8}.so"
    cmd = [cc, "-shared", "-fPIC", *extra, *(str(o) for o in objects), "-o", str(out), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise ModelgenError(f"linking {folder} failed: {proc.stderr.strip()}")
    return out


@dataclass
class CFunction:
    name: str
    inputs: list[dict]
    outputs: list[dict]


class CLibrary:
    """Calls the generated API of a package through ctypes, looked up from its manifest.json."""

    def __init__(self, lib_path: Path, manifest_path: Path):
        self.lib = ctypes.CDLL(str(lib_path))
        manifest = json.loads(Path(manifest_path).read_text())
        self.manifest = manifest
        self.functions = {f["name"]: CFunction(f["name"], f["inputs"], f["outputs"]) for f in manifest["functions"]}

    def call(self, name: str, precision: str, *inputs: ArrayLike) -> tuple[int, list[np.ndarray]]:
        """One call: returns (status, [outputs as float64 arrays])."""
        f = self.functions[name]
        dtype, ctype = (np.float64, ctypes.c_double) if precision == "double" else (np.float32, ctypes.c_float)
        suffix = "" if precision == "double" else "_f32"
        fn = getattr(self.lib, name + suffix)
        args_in = [np.ascontiguousarray(x, dtype=dtype) for x in inputs]
        outs = [np.full(p["size"], np.nan, dtype=dtype) for p in f.outputs]
        ptr = ctypes.POINTER(ctype)
        fn.restype = ctypes.c_int
        status = fn(*[a.ctypes.data_as(ptr) for a in args_in + outs])
        return status, [o.astype(np.float64) for o in outs]

    def call_batch(self, name: str, precision: str, *inputs: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
        """Many calls: inputs of shape (count, size); returns (statuses, [outputs (count, size)])."""
        count = len(inputs[0])
        f = self.functions[name]
        statuses = np.zeros(count, dtype=int)
        outs = [np.zeros((count, p["size"])) for p in f.outputs]
        for k in range(count):
            s, o = self.call(name, precision, *[x[k] for x in inputs])
            statuses[k] = s
            for j, v in enumerate(o):
                outs[j][k] = v
        return statuses, outs
