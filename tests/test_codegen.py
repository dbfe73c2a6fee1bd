"""Generated C: up to date, strict-clean, real single precision, and equal to the Python reference."""

from __future__ import annotations

import ctypes
import subprocess

import numpy as np
import pytest
from codegen_support import CORTEX_M4F, GENERATED, STRICT, ExactReference, need, reference_functions

from modelgen import api
from modelgen.description import load_robot
from modelgen.fileio import MARKER
from modelgen.model.catalogue import model_functions
from modelgen.model.lagrange import derive
from modelgen.model.reference import ReferenceModel
from modelgen.model.sampling import random_motor_states
from modelgen.model.simplified import fit_family
from modelgen.model.transmission import Transmissions
from modelgen.verify.c_library import UNIT_ROUNDOFF_F64, CLibrary, compile_shared, rounding_error_bound

ROBOTS = ["sprinta", "planar2"]


@pytest.fixture(scope="module", params=ROBOTS)
def setup(request, tmp_path_factory):
    robot = load_robot(request.param)
    model = derive(robot)
    ref = ReferenceModel(model)
    family = fit_family(model, ref=ref)
    folder = GENERATED / robot.name
    lib = CLibrary(compile_shared(folder, tmp_path_factory.mktemp(robot.name)), folder / "manifest.json")
    specs = {s.name: s for s in model_functions(model.expressions, family)}
    return robot, model, ref, family, folder, lib, specs


@pytest.mark.parametrize("robot", ROBOTS)
def test_generated_folder_is_up_to_date(robot):
    """Regenerating from the same inputs gives the committed files byte for byte."""
    r = load_robot(robot)
    files = api.generate(api.derive(r), api.load_gains(r))
    folder = GENERATED / robot
    committed = {
        p.relative_to(folder).as_posix(): p.read_bytes() for p in folder.rglob("*") if p.is_file() and p.name != MARKER
    }
    assert sorted(files) == sorted(committed), "file list differs: run `modelgen generate " + robot + "`"
    stale = [name for name in files if files[name] != committed[name]]
    assert not stale, f"generated/{robot} is stale in {stale}: run `modelgen generate {robot}` and commit"


def test_regeneration_is_independent_of_hash_seed(tmp_path):
    """Byte-identical across processes with different string-hash seeds (no set-order leaks)."""
    import os
    import sys

    outs = []
    for seed in ("1", "2"):
        out = tmp_path / f"seed{seed}"
        env = {**os.environ, "PYTHONHASHSEED": seed}
        subprocess.run(
            [sys.executable, "-m", "modelgen.cli", "generate", "planar2", "--out", str(out)],
            check=True,
            env=env,
            capture_output=True,
        )
        outs.append({p.relative_to(out).as_posix(): p.read_bytes() for p in out.rglob("*") if p.is_file()})
    assert outs[0] == outs[1]


@pytest.mark.parametrize("robot", ROBOTS)
def test_strict_warnings_clean(robot, tmp_path):
    folder = GENERATED / robot
    for src, extra in (
        (f"{robot}.c", []),
        (f"{robot}_f32.c", ["-Wfloat-conversion"]),
        ("bench_main.c", []),
        (f"{robot}_controllers.c", []),
        (f"{robot}_controllers_f32.c", ["-Wfloat-conversion"]),
    ):
        proc = subprocess.run(
            ["gcc", *STRICT, *extra, "-c", str(folder / src), "-o", str(tmp_path / "x.o")],
            capture_output=True,
            text=True,
        )
        assert proc.returncode == 0, proc.stderr


@pytest.mark.parametrize("robot", ROBOTS)
def test_gcc_analyzer_clean(robot, tmp_path):
    folder = GENERATED / robot
    for src in (f"{robot}.c", f"{robot}_f32.c", f"{robot}_controllers.c", f"{robot}_controllers_f32.c"):
        proc = subprocess.run(
            ["gcc", *STRICT, "-fanalyzer", "-c", str(folder / src), "-o", str(tmp_path / "x.o")],
            capture_output=True,
            text=True,
        )
        assert proc.returncode == 0 and "warning" not in proc.stderr, proc.stderr


@pytest.mark.parametrize("robot", ROBOTS)
def test_cppcheck_clean(robot):
    need("cppcheck")
    proc = subprocess.run(
        ["cppcheck", "--enable=warning", "--std=c99", "--error-exitcode=1", "-q", str(GENERATED / robot)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0 and proc.stderr.strip() == "", proc.stderr


@pytest.mark.parametrize("robot", ROBOTS)
def test_make_and_cmake_build(robot, tmp_path):
    import shutil

    work = tmp_path / robot
    shutil.copytree(GENERATED / robot, work)
    proc = subprocess.run(["make", "-s", "bench"], cwd=work, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    run = subprocess.run(["./bench"], cwd=work, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0 and f"{robot}_inverse_dynamics" in run.stdout
    if shutil.which("cmake"):
        b = tmp_path / "cmake-build"
        proc = subprocess.run(
            ["cmake", "-S", str(work), "-B", str(b), f"-D{robot.upper()}_BENCH=ON"], capture_output=True, text=True
        )
        assert proc.returncode == 0, proc.stderr
        proc = subprocess.run(["cmake", "--build", str(b)], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stdout + proc.stderr


DOUBLE_LIBM = ["sin", "cos", "sqrt", "atan2", "atan", "tan", "fabs", "fmin", "fmax", "exp", "log", "pow"]


@pytest.mark.parametrize("robot", ROBOTS)
def test_cortex_m4f_float_build_is_single_precision(robot, tmp_path):
    cc = need("arm-none-eabi-gcc")
    nm = need("arm-none-eabi-nm")
    folder = GENERATED / robot
    objs = {}
    for src, extra in (
        (f"{robot}_f32.c", ["-Wfloat-conversion"]),
        (f"{robot}.c", []),
        (f"{robot}_controllers_f32.c", ["-Wfloat-conversion"]),
        (f"{robot}_controllers.c", []),
    ):
        obj = tmp_path / (src + ".o")
        proc = subprocess.run(
            [cc, *STRICT, *CORTEX_M4F, *extra, "-c", str(folder / src), "-o", str(obj)], capture_output=True, text=True
        )
        assert proc.returncode == 0, proc.stderr
        objs[src] = {
            line.split()[-1]
            for line in subprocess.run([nm, str(obj)], capture_output=True, text=True).stdout.splitlines()
            if " U " in line
        }
    for src in (f"{robot}_f32.c", f"{robot}_controllers_f32.c"):
        undefined = objs[src]
        assert not [s for s in undefined if s.startswith("__aeabi_d")], (src, undefined)
        assert not [s for s in undefined if s in DOUBLE_LIBM + ["round"]], (src, undefined)
    for syms in objs.values():
        assert not syms & {"malloc", "free", "calloc", "realloc"}, syms


# ---------------------------------------------------------------------------------------------
# numerical agreement with the Python reference
# ---------------------------------------------------------------------------------------------
def _states(robot, count, seed):
    q, qd, qdd = random_motor_states(robot, count, seed=seed, near_dead_points=0.2)
    return {"q": q, "qd": qd, "qdd": qdd}


def _inputs(spec, states, ref):
    out = []
    for p in spec.inputs:
        if p.name == "tau":  # forward dynamics: a torque that gives the sampled acceleration
            out.append(ref.inverse_dynamics(states["q"], states["qd"], states["qdd"]))
        else:
            out.append(states[p.name])
    return out


def _relative(c, r):
    scale = np.maximum(np.max(np.abs(r), axis=1), 1e-300)
    return np.max(np.abs(c - r), axis=1) / scale


def test_double_matches_reference_at_10000_states(setup):
    """Double C equals the Python reference to 1e-12 relative (to the output's own size).

    Within a hair of a dead point some outputs are tiny because r ~ sin(u) -> 0, and then one
    rounding of the input u already costs more than 1e-12 of them, in any double evaluation.
    Where C and reference differ by more, the C is compared with a 40-digit evaluation instead
    and must be within its derived double rounding bound; such states must be rare and all
    within 1e-3 rad of a dead point.
    """
    robot, model, ref, family, folder, lib, specs = setup
    states = _states(robot, 10_000, seed=31)
    refs = reference_functions(robot, ref, family)
    exact = ExactReference(model)
    u = model.chain.transmissions.inputs(states["q"])
    dead = np.full(len(u), np.inf)
    for i, it in enumerate(model.chain.transmissions.items):
        if hasattr(it.law, "branch"):
            dead = np.minimum(dead, np.min(np.abs(u[:, [i]] - np.array(it.law.branch)), axis=1))
    worst, ill = {}, {}
    for name, spec in specs.items():
        ins = _inputs(spec, states, ref)
        status, outs = lib.call_batch(f"{robot.name}_{name}", "double", *ins)
        assert np.all(status == 0), name
        expected = refs[name](*ins)
        rel = np.max([_relative(c, r) for c, r in zip(outs, expected)], axis=0)
        flagged = np.flatnonzero(rel >= 1e-12)
        worst[name] = float(np.max(np.delete(rel, flagged))) if len(flagged) < len(rel) else 0.0
        if len(flagged) == 0:
            continue
        ill[name] = len(flagged)
        assert len(flagged) <= 0.01 * len(rel), (name, len(flagged))
        assert np.all(dead[flagged] < 1e-3), (name, dead[flagged].max())
        bound_fn = rounding_error_bound(spec.function, UNIT_ROUNDOFF_F64)
        for k in flagged:
            args = [x[k] for x in ins]
            ex = exact.evaluate(name, *args)
            assert ex is not None, f"{name}: no exact evaluation for an ill-conditioned state"
            got = np.concatenate([o[k] for o in outs])
            ex = np.concatenate(ex)
            bound = np.array(bound_fn(*args)).ravel() + np.abs(ex) * UNIT_ROUNDOFF_F64
            assert np.all(np.abs(got - ex) <= 1e-12 * np.max(np.abs(ex)) + bound), (name, k)
    assert max(worst.values()) < 1e-12, {k: v for k, v in worst.items() if v >= 1e-12}
    print("worst relative difference (well-conditioned states):", worst)
    print("states checked against the 40-digit evaluation instead:", ill)


def dead_distance(robot, q):
    """Each state's distance (rad) of its gimbal-drive inputs from the nearest dead point."""
    tr = Transmissions(robot)
    u = tr.inputs(q)
    dead = np.full(len(u), np.inf)
    for i, it in enumerate(tr.items):
        if hasattr(it.law, "branch"):
            dead = np.minimum(dead, np.min(np.abs(u[:, [i]] - np.array(it.law.branch)), axis=1))
    return dead


def test_float_within_derived_bound(setup):
    """float32 error <= the first-order bound derived from the printed instruction list."""
    robot, model, ref, family, folder, lib, specs = setup
    count = 2000
    states = _states(robot, count, seed=32)
    states = {k: v.astype(np.float32).astype(np.float64) for k, v in states.items()}  # same inputs both sides
    refs = reference_functions(robot, ref, family)
    report = {}
    for name, spec in specs.items():
        ins = _inputs(spec, states, ref)
        ins = [x.astype(np.float32).astype(np.float64) for x in ins]
        status, outs = lib.call_batch(f"{robot.name}_{name}", "float", *ins)
        assert np.all(status == 0), name
        expected = np.concatenate(refs[name](*ins), axis=1)
        got = np.concatenate(outs, axis=1)
        bound_fn = rounding_error_bound(spec.function)
        bound = np.array([np.array(bound_fn(*[x[k] for x in ins])).ravel() for k in range(count)])
        # float32 output rounding of the result itself: half an ulp of float
        bound = bound + np.abs(expected) * 2.0**-24 + 1e-30
        err = np.abs(got - expected)
        over = np.argwhere(err > bound)
        if len(over):
            # outputs that are exactly zero only by the orthogonality of R (the end frame's angular
            # Jacobian, vee(dR R^T), within 1e-3 rad of a gimbal dead point): float leaves a residue of
            # second order, below any first-order bound. Allowed there only, and only that small.
            rows = np.unique(over[:, 0])
            assert len(rows) <= 0.01 * count, (name, len(rows), float(np.max(err / bound)))
            assert np.all(dead_distance(robot, states["q"][rows]) < 1e-3), (name, "away from a dead point")
            scale = np.max(np.abs(expected[rows]), axis=1)
            assert np.all(err[over[:, 0], over[:, 1]] <= 1e-15 * scale[np.searchsorted(rows, over[:, 0])]), name
            report[f"{name} second-order residues"] = len(over)
        report[name] = float(np.median(_relative(got, expected)))
    print("median float32 relative error:", report)


def test_float_relative_error_away_from_dead_points(setup):
    robot, model, ref, family, folder, lib, specs = setup
    q, qd, qdd = random_motor_states(robot, 2000, seed=33)
    q, qd, qdd = (x.astype(np.float32).astype(np.float64) for x in (q, qd, qdd))
    u = model.chain.transmissions.inputs(q)
    far = np.ones(len(q), bool)
    for i, it in enumerate(model.chain.transmissions.items):
        if hasattr(it.law, "branch"):
            lo, hi = it.law.branch
            far &= (u[:, i] > lo + 0.01) & (u[:, i] < hi - 0.01)
    status, (tau,) = lib.call_batch(f"{robot.name}_inverse_dynamics", "float", q[far], qd[far], qdd[far])
    rel = _relative(tau, ref.inverse_dynamics(q[far], qd[far], qdd[far]))
    assert np.all(status == 0)
    assert np.percentile(rel, 99) < 1e-5, np.percentile(rel, 99)


def test_nonfinite_inputs_return_error_and_zero_outputs(setup):
    robot, model, ref, family, folder, lib, specs = setup
    good = _states(robot, 1, seed=34)
    for name, spec in specs.items():
        for bad in (np.nan, np.inf, -np.inf):
            for precision in ("double", "float"):
                ins = [x[0].copy() for x in _inputs(spec, good, ref)]
                ins[-1][0] = bad
                status, outs = lib.call(f"{robot.name}_{name}", precision, *ins)
                assert status == 1, (name, bad, precision)
                assert all(np.all(o == 0.0) for o in outs), (name, outs)


def test_huge_and_denormal_inputs_do_not_crash(setup):
    robot, model, ref, family, folder, lib, specs = setup
    n = robot.n
    for name, spec in specs.items():
        for value in (1e300, -1e300, 1e-310, 5e-324, 1e30, 1e-40):
            for precision in ("double", "float"):
                v = value if precision == "double" or abs(value) < 3e38 else 3e38
                ins = [np.full(p.size, v) for p in spec.inputs]
                status, outs = lib.call(f"{robot.name}_{name}", precision, *ins)
                assert status in (0, 2)
                assert all(np.all(np.isfinite(o)) for o in outs)
                if status == 2:
                    assert all(np.all(o == 0.0) for o in outs)
    assert n > 0


def test_outputs_may_alias_inputs(setup):
    robot, model, ref, family, folder, lib, specs = setup
    st = _states(robot, 1, seed=35)
    q, qd, qdd = (st[k][0].copy() for k in ("q", "qd", "qdd"))
    _, (tau,) = lib.call(f"{robot.name}_inverse_dynamics", "double", q, qd, qdd)
    buf = np.ascontiguousarray(qdd, dtype=np.float64)
    fn = getattr(lib.lib, f"{robot.name}_inverse_dynamics")
    p = ctypes.POINTER(ctypes.c_double)
    qa, qda = np.ascontiguousarray(q), np.ascontiguousarray(qd)
    assert fn(qa.ctypes.data_as(p), qda.ctypes.data_as(p), buf.ctypes.data_as(p), buf.ctypes.data_as(p)) == 0
    np.testing.assert_array_equal(buf, tau)


def test_printer_matches_casadi_own_code_generator(setup, tmp_path):
    """Independent backend: CasADi's own C generator for the same functions, compiled and compared."""
    import casadi as ca

    robot, model, ref, family, folder, lib, specs = setup
    cg = ca.CodeGenerator("casadi_ref.c", {"with_header": False, "prefix": "cref_"})
    names = ["inverse_dynamics", "mass_matrix", "forward_dynamics", "coriolis_matrix"]
    for name in names:
        cg.add(specs[name].function)
    src = tmp_path / "casadi_ref.c"
    cg.generate(str(tmp_path) + "/")
    so = tmp_path / "casadi_ref.so"
    subprocess.run(["gcc", "-O2", "-shared", "-fPIC", str(src), "-o", str(so), "-lm"], check=True)
    cref = ctypes.CDLL(str(so))
    states = _states(robot, 300, seed=36)
    dp = ctypes.POINTER(ctypes.c_double)
    for name in names:
        spec = specs[name]
        fn = getattr(cref, name)
        f = spec.function
        ins = _inputs(spec, states, ref)
        for k in range(len(states["q"])):
            args = [np.ascontiguousarray(x[k]) for x in ins]
            outs = [np.zeros(f.nnz_out(j)) for j in range(f.n_out())]
            argv = (dp * len(args))(*[a.ctypes.data_as(dp) for a in args])
            resv = (dp * len(outs))(*[o.ctypes.data_as(dp) for o in outs])
            iw = (ctypes.c_longlong * max(1, f.sz_iw()))()
            w = (ctypes.c_double * max(1, f.sz_w()))()
            assert fn(argv, resv, iw, w, 0) == 0
            _, mine = lib.call(f"{robot.name}_{name}", "double", *args)
            for a, b in zip(outs, mine):
                np.testing.assert_allclose(b, a, rtol=1e-14, atol=1e-14 * max(1.0, np.max(np.abs(a))))


def test_divisions_by_one_value_share_one_reciprocal(tmp_path):
    """x/y + z/y - 1/y + w/v: y is inverted once and multiplied, v (one use) stays a division; the
    stated operation count is that of the printed code, and the C computes the same value."""
    import casadi as ca

    from modelgen.codegen.printer import DOUBLE, print_function, shared_reciprocals

    x, y, z, w, v = (ca.SX.sym(s) for s in "xyzwv")
    f = ca.Function("f", [ca.vertcat(x, y, z, w, v)], [x / y + z / y - 1 / y + w / v])
    groups = shared_reciprocals(f)
    assert len(groups) == 3 and len(set(groups.values())) == 1
    printed = print_function(f, "f", DOUBLE, ["in"], ["out"])
    body = "\n".join(printed.body)
    assert body.count(" / ") == 2, body  # 1.0 / y once, w / v
    # printed: 1/y, x*r, z*r, w/v, then the adds and the negation or subtraction CasADi chose
    ops_printed = sum(body.count(op) for op in (" + ", " - ", " * ", " / ", "= -"))
    assert printed.ops.arithmetic == ops_printed, (printed.ops, body)
    src = tmp_path / "f.c"
    src.write_text(f"double f(const double *in) {{ double out[1];\n{body}\n  return out[0]; }}\n")
    so = tmp_path / "f.so"
    subprocess.run(["cc", "-O2", "-shared", "-fPIC", str(src), "-o", str(so)], check=True)
    lib = ctypes.CDLL(str(so))
    lib.f.restype = ctypes.c_double
    vals = np.array([1.5, 3.0, -2.0, 7.0, 0.25])
    got = lib.f(vals.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))
    assert got == pytest.approx(float(f(vals)), rel=1e-15)


@pytest.mark.parametrize("robot", ["sprinta", "planar2"])
def test_every_name_the_generated_readme_documents_exists_in_its_headers(robot):
    """The package README names only the API that exists (issue 22: planar2's README showed a
    planar2_controller2_simplified_* API the package does not have)."""
    import re

    folder = GENERATED / robot
    readme = (folder / "README.md").read_text()
    headers = "".join(p.read_text() for p in folder.glob("*.h"))
    declared = set(re.findall(rf"\b({robot}_\w+)\b", headers)) | set(re.findall(rf"\b({robot.upper()}_\w+)\b", headers))
    named = set(re.findall(rf"\b({robot}_\w+|{robot.upper()}_\w+)\b", readme))
    # file names the README lists are not identifiers of the API
    named = {n for n in named if not re.search(r"_(f32|controllers|trig_f32)$", n) or n in declared}
    missing = sorted(n for n in named if n not in declared)
    assert named and not missing, missing
