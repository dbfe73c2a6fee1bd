"""Generated controller C against the CasADi controllers it was printed from."""

from __future__ import annotations

import ctypes
import json
import subprocess

import numpy as np
import pytest
from codegen_support import GENERATED, MEASURED, need

from modelgen.control import build_controllers
from modelgen.description import load_gains, load_robot
from modelgen.model.catalogue import model_functions
from modelgen.model.lagrange import derive
from modelgen.model.sampling import random_motor_states
from modelgen.model.simplified import fit_family
from modelgen.verify.c_library import UNIT_ROUNDOFF_F32, compile_shared, rounding_error_bound


@pytest.fixture(scope="module", params=["sprinta", "planar2"])
def setup(request, tmp_path_factory):
    robot = load_robot(request.param)
    model = derive(robot)
    family = fit_family(model)
    specs = model_functions(model.expressions, family)
    controllers = build_controllers(robot, specs, family, load_gains(robot), model)
    folder = GENERATED / robot.name
    lib = ctypes.CDLL(str(compile_shared(folder, tmp_path_factory.mktemp("ctl"))))
    manifest = {c["name"]: c for c in json.loads((folder / "manifest.json").read_text())["controllers"]}
    return robot, controllers, lib, manifest


def _struct(manifest_entry, ctype):
    fields = [(p["name"], ctype * p["size"] if p["size"] > 1 else ctype) for p in manifest_entry["parameters"]]
    if manifest_entry["derived_size"]:
        fields.append(("derived", ctype * manifest_entry["derived_size"]))
    return type("Params", (ctypes.Structure,), {"_fields_": fields})


def _inputs(robot, count, seed):
    q, qd, qdd = random_motor_states(robot, count, seed=seed)
    rng = np.random.default_rng(seed)
    q_d = q + rng.normal(scale=0.01, size=q.shape)
    qd_d = qd + rng.normal(scale=0.2, size=q.shape)
    qdd_d = rng.uniform(-20, 20, size=q.shape)
    z = rng.normal(scale=1e-4, size=q.shape)
    return q, qd * 0.3, q_d, qd_d * 0.3, qdd_d, z


class CController:
    def __init__(self, lib, name, entry, precision):
        self.ctype = ctypes.c_double if precision == "double" else ctypes.c_float
        self.dtype = np.float64 if precision == "double" else np.float32
        sfx = "" if precision == "double" else "_f32"
        self.Params = _struct(entry, self.ctype)
        self.n_state = entry["state_size"]
        self.State = type("State", (ctypes.Structure,), {"_fields_": [("z", self.ctype * self.n_state)]})
        self.params = self.Params()
        getattr(lib, f"{name}_init{sfx}")(ctypes.byref(self.params))
        self.step_fn = getattr(lib, f"{name}_step{sfx}")
        self.step_fn.restype = ctypes.c_int

    def step(self, z, *vectors):
        state = self.State()
        for i in range(self.n_state):
            state.z[i] = z[i] if i < len(z) else 0.0
        arrs = [np.ascontiguousarray(v, dtype=self.dtype) for v in vectors]
        tau = np.zeros(len(vectors[0]), dtype=self.dtype)
        ptr = ctypes.POINTER(self.ctype)
        status = self.step_fn(
            ctypes.byref(self.params),
            ctypes.byref(state),
            *[a.ctypes.data_as(ptr) for a in arrs],
            tau.ctypes.data_as(ptr),
        )
        return status, tau.astype(float), np.array(state.z[:], dtype=float)


def _state(ctl, z):
    """States of the controller's size: integrators from z; adaptive estimates around the model's."""
    if ctl.state_init is not None:
        rng = np.random.default_rng(55)
        return ctl.state_init * (1 + 0.1 * rng.standard_normal((len(z), len(ctl.state_init))))
    return z if ctl.n_state else np.zeros((len(z), 1))


def _cname(robot, ctl):
    return f"{robot.name}_{ctl.c_name}"


def test_double_controllers_match_casadi_at_10000_inputs(setup):
    robot, controllers, lib, manifest = setup
    q, qd, q_d, qd_d, qdd_d, z = _inputs(robot, 10_000, seed=51)
    worst = {}
    for ctl in controllers:
        name = _cname(robot, ctl)
        c = CController(lib, name, manifest[name], "double")
        batch = ctl.step.map(len(q))
        zz = _state(ctl, z)
        tau_ref, z_ref = (np.array(x).T for x in batch(q.T, qd.T, q_d.T, qd_d.T, qdd_d.T, zz.T, ctl.parameters)[:2])
        taus, z_next = np.empty_like(tau_ref), np.empty((len(q), c.n_state))
        for k in range(len(q)):
            status, taus[k], z_next[k] = c.step(zz[k], q[k], qd[k], q_d[k], qd_d[k], qdd_d[k])
            assert status == 0, (name, k)
        scale = np.maximum(np.max(np.abs(tau_ref), axis=1), 1e-300)
        worst[name] = float(np.max(np.max(np.abs(taus - tau_ref), axis=1) / scale))
        if ctl.n_state:
            np.testing.assert_allclose(z_next, z_ref, rtol=1e-13, atol=1e-16)
    assert max(worst.values()) < 1e-12, worst


def test_float_controllers_within_derived_bound(setup):
    """Away from switching surfaces (sign(S), zone limits, saturation), float32 torque is within the
    first-order rounding bound. A state within 1e-7 relative (float rounding reach) of a switch or kink (where float
    rounding may take the other branch) is found by the symmetric second difference
    f(x + d) + f(x - d) - 2 f(x), which is O(d^2) where f is smooth and O(jump) at a switch;
    such states are excluded and counted (at most 2 %)."""
    robot, controllers, lib, manifest = setup
    count = 1000
    ins = [x.astype(np.float32).astype(np.float64) for x in _inputs(robot, count, seed=52)]
    q, qd, q_d, qd_d, qdd_d, z = ins
    rng = np.random.default_rng(53)
    for ctl in controllers:
        name = _cname(robot, ctl)
        c = CController(lib, name, manifest[name], "float")
        p32 = np.array(ctl.parameters, dtype=np.float32).astype(np.float64)
        # the CasADi step and its bound over all the states at once (map: the same kernel per state)
        step, bound_fn = (
            ctl.step.map(count),
            rounding_error_bound(ctl.step, parameters=ctl.step.index_in("p")).map(count),
        )
        zz = _state(ctl, z).astype(np.float32).astype(np.float64)
        args = [q, qd, q_d, qd_d, qdd_d, zz]

        def torques(a, step=step, p32=p32):
            return np.array(step(*[x.T for x in a], p32)[0]).T  # (count, n)

        ref = torques(args)
        # the bound covers (tau, z_next) stacked; tau is the first n entries
        bound = np.array(bound_fn(*[x.T for x in args], p32)).T[:, : robot.n] + np.abs(ref) * UNIT_ROUNDOFF_F32
        near_switch = np.zeros(count, dtype=bool)
        for _ in range(3):
            d = [a * 1e-7 * rng.standard_normal(a.shape) for a in args]
            plus = torques([a + e for a, e in zip(args, d)])
            minus = torques([a - e for a, e in zip(args, d)])
            scale = np.maximum(1.0, np.max(np.abs(ref), axis=1))
            near_switch |= np.max(np.abs(plus + minus - 2 * ref), axis=1) > 1e-7 * scale
        excluded = int(near_switch.sum())
        for k in range(count):
            status, tau, _ = c.step(zz[k], *(a[k] for a in args[:5]))
            assert status == 0
            if near_switch[k]:
                continue
            assert np.all(np.abs(tau - ref[k]) <= bound[k] + 1e-30), (name, k, np.max(np.abs(tau - ref[k]) / bound[k]))
        assert excluded <= 0.02 * count, (name, excluded)


def test_nonfinite_inputs_give_error_zero_torque_and_keep_state(setup):
    robot, controllers, lib, manifest = setup
    q, qd, q_d, qd_d, qdd_d, z0 = (x[0] for x in _inputs(robot, 1, seed=54))
    for ctl in controllers:
        z = _state(ctl, z0[None, :])[0]
        name = _cname(robot, ctl)
        for precision in ("double", "float"):
            c = CController(lib, name, manifest[name], precision)
            for bad in (np.nan, np.inf, -np.inf):
                vec = [q.copy(), qd.copy(), q_d.copy(), qd_d.copy(), qdd_d.copy()]
                vec[2][0] = bad
                status, tau, zn = c.step(z, *vec)
                assert status == 1 and np.all(tau == 0.0), name
                if ctl.n_state:
                    np.testing.assert_allclose(zn[: len(z)], z.astype(c.dtype), rtol=0)


def _set_last(params, entry, value):
    last = entry["parameters"][-1]
    field = getattr(params, last["name"])
    if last["size"] > 1:
        field[last["size"] - 1] = value
    else:
        setattr(params, last["name"], value)


def test_check_rejects_a_nonfinite_parameter_and_accepts_init(setup):
    robot, controllers, lib, manifest = setup
    for ctl in controllers:
        name = _cname(robot, ctl)
        for precision, sfx in (("double", ""), ("float", "_f32")):
            c = CController(lib, name, manifest[name], precision)
            check = getattr(lib, f"{name}_check{sfx}")
            prepare = getattr(lib, f"{name}_prepare{sfx}")
            check.restype = prepare.restype = ctypes.c_int
            assert check(ctypes.byref(c.params)) == 0, name
            for bad in (np.nan, np.inf):
                broken = c.Params.from_buffer_copy(c.params)
                _set_last(broken, manifest[name], bad)
                assert check(ctypes.byref(broken)) == 1, name
                assert prepare(ctypes.byref(broken)) == 1, name


def test_prepare_hoists_what_the_gains_alone_decide_and_check_sees_a_stale_struct(setup):
    """The step reads the struct's derived values (the zone laws' band reciprocals, the windup
    limits); a changed gain without _prepare is ERR_STALE_PARAMETERS (3) from _check, and after
    _prepare the step is the CasADi step at the new gains (the step's own test, 1e-12, above)."""
    robot, controllers, lib, manifest = setup
    hoisting = {_cname(robot, ctl): manifest[_cname(robot, ctl)]["derived_size"] for ctl in controllers}
    if robot.name == "sprinta":  # Controller 2's band reciprocals and windup limits, 10 divisions
        assert hoisting["sprinta_controller2_full"] >= 10, hoisting
    vec = [np.ascontiguousarray(x[0]) for x in _inputs(robot, 1, 31)]
    q, qd, q_d, qd_d, qdd_d, z = vec
    for ctl in controllers:
        name = _cname(robot, ctl)
        entry = manifest[name]
        c = CController(lib, name, entry, "double")
        check, prepare = getattr(lib, f"{name}_check"), getattr(lib, f"{name}_prepare")
        check.restype = prepare.restype = ctypes.c_int
        p = np.array(ctl.parameters, dtype=float).ravel()
        p = p * np.linspace(1.1, 1.3, len(p))  # every gain, factor and count, each its own way: still valid
        ctypes.memmove(ctypes.byref(c.params), p.ctypes.data, p.nbytes)  # the fields, not `derived`
        assert check(ctypes.byref(c.params)) == (3 if entry["derived_size"] else 0), name
        assert prepare(ctypes.byref(c.params)) == 0 and check(ctypes.byref(c.params)) == 0, name
        zs = _state(ctl, z[None, :])[0]
        status, tau, _ = c.step(zs, q, qd, q_d, qd_d, qdd_d)
        ref = np.array(ctl.step(q, qd, q_d, qd_d, qdd_d, zs, p)[0]).ravel()
        assert status == 0
        np.testing.assert_allclose(tau, ref, rtol=1e-12, atol=1e-12 * max(1.0, np.max(np.abs(ref))))


def test_encoder_and_command_helpers(setup):
    robot, controllers, lib, manifest = setup
    f = lib[f"{robot.name}_counts_to_position"]
    f.restype = None
    counts = (ctypes.c_long * robot.n)(*([robot.data.robot.encoder_counts_per_rev] * robot.n))
    q = (ctypes.c_double * robot.n)()
    f(counts, q)
    assert list(q) == pytest.approx([2 * np.pi] * robot.n, rel=1e-15)  # one revolution of every motor
    g = lib[f"{robot.name}_torque_to_command"]
    g.restype = ctypes.c_int
    n = robot.n
    fs = robot.data.robot.command_full_scale

    def command(tau):
        cmd = (ctypes.c_int * n)(*([7] * n))
        status = g(np.ascontiguousarray(tau, dtype=float).ctypes.data_as(ctypes.POINTER(ctypes.c_double)), cmd)
        return status, list(cmd)

    # finite torques: scaled, rounded, saturated at the full scale; status OK
    status, cmd = command([robot.torque_limits[0] * 0.5] + [1e9] * (n - 2) + [-1e300])
    assert status == 0 and cmd[0] == round(fs / 2) and cmd[n - 1] == -fs and all(c == fs for c in cmd[1 : n - 1])
    # issue 24: a non-finite torque is never full torque: status ERR_NONFINITE_INPUT, every command zero
    for bad in (np.nan, np.inf, -np.inf):
        status, cmd = command([1.0] * (n - 1) + [bad])
        assert status == 1 and cmd == [0] * n, (bad, status, cmd)


@pytest.mark.parametrize("precision,huge", [("double", 1e200), ("float", 1e20)])
def test_an_overflow_from_huge_finite_inputs_is_reported_not_saturated(setup, precision, huge):
    """A finite but huge measured velocity overflows inside the step: status ERR_NONFINITE_RESULT
    (2, as the model functions report it), zero torque and the state untouched, for every controller
    whose torque depends on the velocity; never a saturated torque with status OK."""
    robot, controllers, lib, manifest = setup
    q, qd, q_d, qd_d, qdd_d, z0 = (x[0] for x in _inputs(robot, 1, seed=57))
    reported = []
    for ctl in controllers:
        z = _state(ctl, z0[None, :])[0]
        name = _cname(robot, ctl)
        c = CController(lib, name, manifest[name], precision)
        vec = [q.copy(), qd.copy(), q_d.copy(), qd_d.copy(), qdd_d.copy()]
        vec[1][:] = huge
        status, tau, zn = c.step(z, *vec)
        # what the step computes, in the double arithmetic of its CasADi function
        outs = [np.array(x).ravel() for x in ctl.step(*[v.astype(float) for v in vec], z, ctl.parameters)]
        finite = all(np.all(np.isfinite(x)) for x in outs)
        if precision == "double":
            assert (status == 2) == (not finite), (name, status, outs[2])
        if status == 0:
            # no silent saturation of an overflow: the unsaturated torque is representable
            assert finite and np.max(np.abs(outs[2])) < np.finfo(c.dtype).max / 4, (name, outs[2])
            continue
        assert status == 2 and np.all(tau == 0.0), (name, status, tau)
        if ctl.n_state:
            np.testing.assert_array_equal(zn[: len(z)], z.astype(c.dtype))
        reported.append(name)
    MEASURED.append(
        f"{robot.name} {precision}: qd = {huge:g} overflows {len(reported)} of {len(controllers)} "
        "controller steps, each reported (status 2, zero torque, state kept)"
    )
    # computed torque feeds C(q, qd) qd forward, quadratic in the velocity: it overflows and must say so
    # (before the unsaturated torque was checked, saturation turned its inf into the limit, status OK)
    assert f"{robot.name}_computed_torque_full" in reported and f"{robot.name}_computed_torque_simplified" in reported


@pytest.mark.parametrize("precision,huge", [("double", 1e200), ("float", 1e20)])
def test_model_functions_report_an_overflow_the_same_way(setup, tmp_path, precision, huge):
    """Every model function at finite but huge velocities and accelerations: status 0 with finite
    outputs, or ERR_NONFINITE_RESULT (2) with every output zero; never a non-finite output."""
    from modelgen.verify.c_library import CLibrary

    robot, controllers, _, _ = setup
    folder = GENERATED / robot.name
    lib = CLibrary(compile_shared(folder, tmp_path), folder / "manifest.json")
    q, qd, qdd = (x[0] for x in random_motor_states(robot, 1, seed=58))
    values = {"q": q, "qd": np.full(robot.n, huge), "qdd": np.full(robot.n, huge), "tau": np.full(robot.n, huge)}
    statuses = {}
    for name, f in lib.functions.items():
        status, outs = lib.call(name, precision, *[values[p["name"]] for p in f.inputs])
        statuses[name] = status
        assert status in (0, 2), (name, status)
        if status == 2:
            assert all(np.all(o == 0.0) for o in outs), name
        else:
            assert all(np.all(np.isfinite(o)) for o in outs), name
    # C(q, qd) qd is quadratic in the velocity: it overflows in both precisions and says so
    assert statuses[f"{robot.name}_coriolis"] == 2 and statuses[f"{robot.name}_inverse_dynamics"] == 2


def _overflow_program(robot, manifest: dict, q: np.ndarray, huge: dict) -> str:
    """A C main that calls every model function and controller step, double and float, at finite but
    huge velocities and prints each status, for a run under ASan and UBSan."""
    n = robot.n
    lines = [
        f'#include "{robot.name}.h"',
        f'#include "{robot.name}_controllers.h"',
        "#include <stdio.h>",
        "#include <string.h>",
        "int main(void) {",
    ]
    for real, sfx in (("double", ""), ("float", "_f32")):
        big = huge[real]
        lines.append(f"  {{ const {real} q[{n}] = {{{', '.join(repr(float(x)) for x in q)}}};")
        lines.append(f"    const {real} big[{n}] = {{{', '.join([repr(big)] * n)}}};")
        lines.append(f"    const {real} zero[{n}] = {{0}};")
        for f in manifest["functions"]:
            args = []
            for p in f["inputs"]:
                args.append("q" if p["name"] == "q" else "big")
            outs = [f"o{k}" for k in range(len(f["outputs"]))]
            decl = " ".join(f"{real} o{k}[{p['size']}];" for k, p in enumerate(f["outputs"]))
            lines.append(f"    {{ {decl} int s = {f['name']}{sfx}({', '.join(args + outs)});")
            lines.append(f'      printf("{f["name"]}{sfx} %d\\n", s); }}')
        for c in manifest["controllers"]:
            name = c["name"]
            lines.append(f"    {{ {name}_params{sfx} p; {name}_state{sfx} st; {real} tau[{n}]; int s;")
            lines.append(f"      {name}_init{sfx}(&p); {name}_reset{sfx}(&st);")
            lines.append(f"      s = {name}_step{sfx}(&p, &st, q, big, q, zero, zero, tau);")
            lines.append(f'      printf("{name}{sfx} %d\\n", s); }}')
        lines.append("  }")
    lines += ["  return 0;", "}"]
    return "\n".join(lines) + "\n"


def test_every_function_and_step_at_huge_inputs_under_asan_and_ubsan(setup, tmp_path):
    """The statuses the ctypes tests check, from a sanitized build: no undefined behaviour (UBSan,
    which includes float-cast overflow) and no invalid access (ASan) on the overflow paths."""
    need("gcc")
    robot, controllers, lib, manifest = setup
    folder = GENERATED / robot.name
    full = json.loads((folder / "manifest.json").read_text())
    q = random_motor_states(robot, 1, seed=58)[0][0]
    src = tmp_path / "overflow_main.c"
    src.write_text(_overflow_program(robot, full, q, {"double": 1e200, "float": 1e20}))
    exe = tmp_path / "overflow"
    sources = [str(p) for p in sorted(folder.glob("*.c")) if p.name != "bench_main.c"]
    flags = [
        "-std=c99",
        "-O1",
        "-g",
        "-fsanitize=address,undefined",
        "-fsanitize=float-cast-overflow",
        "-fno-sanitize-recover=all",
        "-fno-omit-frame-pointer",
        f"-I{folder}",
    ]
    proc = subprocess.run(["gcc", *flags, str(src), *sources, "-o", str(exe), "-lm"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    run = subprocess.run([str(exe)], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "runtime error" not in run.stderr and "AddressSanitizer" not in run.stderr, run.stderr[-3000:]
    statuses = dict(line.split() for line in run.stdout.splitlines())
    expected = len(full["functions"]) * 2 + len(full["controllers"]) * 2
    assert len(statuses) == expected
    assert all(s in ("0", "2") for s in statuses.values()), statuses
    assert statuses[f"{robot.name}_coriolis"] == "2" and statuses[f"{robot.name}_computed_torque_full"] == "2"
    MEASURED.append(
        f"{robot.name}: {expected} functions and steps at huge inputs under ASan+UBSan: "
        f"{sum(s == '2' for s in statuses.values())} report an overflow, none misbehave"
    )


def test_torque_to_command_is_defined_behaviour_at_special_values(tmp_path):
    """Issue 24: the committed SPRINTA package's conversion under UBSan (-fno-sanitize-recover) at
    zero, subnormal, the limit, huge, DBL_MAX, +/-Inf and NaN in both precisions: no undefined
    behaviour (an out-of-range float-to-int cast would abort), and OK exactly for finite torques."""
    import shutil
    import subprocess
    from pathlib import Path

    if shutil.which("gcc") is None:
        pytest.skip("gcc not installed")
    pkg = Path(__file__).parent.parent / "generated" / "sprinta"
    main = tmp_path / "main.c"
    main.write_text(
        '#include <math.h>\n#include <float.h>\n#include <stdio.h>\n#include "sprinta_controllers.h"\n'
        "int main(void) {\n"
        "  const double v[] = {0.0, -0.0, 1e-310, 39.0, -39.0, 1e9, -1e9, 1e300, -1e300, DBL_MAX, -DBL_MAX,"
        " INFINITY, -INFINITY, NAN};\n"
        "  int n = sizeof v / sizeof v[0], i, j, bad = 0;\n"
        "  for (i = 0; i < n; ++i) for (j = 0; j < n; ++j) {\n"
        "    double t[3] = {v[i], v[j], 1.0}; float f[3] = {(float)v[i], (float)v[j], 1.0f}; int c[3], cf[3];\n"
        "    int s = sprinta_torque_to_command(t, c), sf = sprinta_torque_to_command_f32(f, cf);\n"
        "    int ok = isfinite(v[i]) && isfinite(v[j]), okf = isfinite(f[0]) && isfinite(f[1]);\n"
        "    if ((s == 0) != ok || (!ok && (c[0] | c[1] | c[2]))) bad++;\n"
        "    if ((sf == 0) != okf || (!okf && (cf[0] | cf[1] | cf[2]))) bad++;\n"
        "    if (ok && (c[0] < -2047 || c[0] > 2047)) bad++;\n"
        '  }\n  printf("%d\\n", bad);\n  return bad != 0;\n}\n'
    )
    exe = tmp_path / "ubsan"
    sources = [
        str(pkg / f) for f in ("sprinta_controllers.c", "sprinta_controllers_f32.c", "sprinta.c", "sprinta_f32.c")
    ]
    build = subprocess.run(
        [
            "gcc",
            "-std=c99",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-fsanitize=undefined",
            "-fno-sanitize-recover=all",
            f"-I{pkg}",
            str(main),
            *sources,
            "-lm",
            "-o",
            str(exe),
        ],  # fmt: skip
        capture_output=True,
        text=True,
    )
    assert build.returncode == 0, build.stderr
    run = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0 and run.stdout.strip() == "0" and "runtime error" not in run.stderr, (
        run.stdout + run.stderr
    )
