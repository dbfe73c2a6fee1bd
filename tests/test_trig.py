"""The float32 and double sin/cos kernels of the generated packages: each one's stated absolute
error bound over its whole range (a dense sweep, the range ends, multiples of pi/4), libm beyond the range and for NaN,
and sqrtf as one vsqrt.f32 on the Cortex-M4F."""

from __future__ import annotations

import ctypes
import re
import subprocess

import numpy as np
import pytest
from codegen_support import CORTEX_M4F, GENERATED, STRICT, need

from modelgen.codegen.package import _environment
from modelgen.codegen.printer import TRIG_ABS_ERROR_F32, TRIG_ABS_ERROR_F64, TRIG_RANGE_F32, TRIG_RANGE_F64

SWEEP = """#include <math.h>
{kernel}
void sweep(const {real} *x, {real} *s, {real} *c, {real} *s2, {real} *c2, {real} *ls, {real} *lc, long n)
{{
  long i;
  for (i = 0; i < n; ++i) {{
    s[i] = modelgen_sin{sfx}(x[i]);
    c[i] = modelgen_cos{sfx}(x[i]);
    modelgen_sincos{sfx}(x[i], &s2[i], &c2[i]);
    ls[i] = sin{sfx}(x[i]);
    lc[i] = cos{sfx}(x[i]);
  }}
}}
"""


def _compiled_kernel(folder, precision: str, extra: tuple[str, ...] = ()):
    """A kernel exactly as the packages include it, compiled with the packages' strict flags (and
    ``extra``); a function of an array of arguments returning (sin, cos, sincos's sin, sincos's
    cos, libm sin, libm cos)."""
    real, sfx, ctype, dtype = {
        "float": ("float", "f", ctypes.c_float, np.float32),
        "double": ("double", "", ctypes.c_double, np.float64),
    }[precision]
    text = _environment().get_template(f"trig_{'f32' if precision == 'float' else 'f64'}.c.j2").render()
    (folder / "sweep.c").write_text(SWEEP.format(kernel=text, real=real, sfx=sfx))
    obj, lib_path = folder / "sweep.o", folder / "libsweep.so"
    compile_cmd = ["gcc", *STRICT, "-Wfloat-conversion", "-fno-math-errno", *extra, "-fPIC", "-c"]
    subprocess.run([*compile_cmd, str(folder / "sweep.c"), "-o", str(obj)], check=True, capture_output=True, text=True)
    # linked without ``extra``: gcc 12 links crtfastmath.o into a -ffast-math shared library, whose
    # constructor sets the loading thread's flush-to-zero and denormals-are-zero bits for the rest of
    # the process (ci46 and the CI run of 9ea12e0: scipy's k-d tree, splitting at the subnormal
    # nextafter(0), then recursed until the worker's stack overflowed in a later test)
    subprocess.run(["gcc", "-shared", str(obj), "-o", str(lib_path), "-lm"], check=True, capture_output=True, text=True)
    lib = ctypes.CDLL(str(lib_path))

    def run(x: np.ndarray) -> list[np.ndarray]:
        x = np.ascontiguousarray(x, dtype=dtype)
        outs = [np.empty_like(x) for _ in range(6)]
        ptr = ctypes.POINTER(ctype)
        lib.sweep(x.ctypes.data_as(ptr), *[o.ctypes.data_as(ptr) for o in outs], ctypes.c_long(len(x)))
        return outs

    return run


@pytest.fixture(scope="module")
def kernel(tmp_path_factory):
    return _compiled_kernel(tmp_path_factory.mktemp("trig"), "float")


@pytest.fixture(scope="module")
def kernel_f64(tmp_path_factory):
    return _compiled_kernel(tmp_path_factory.mktemp("trig64"), "double")


def _sweep_points(R: float, n_random: int) -> np.ndarray:
    """Uniform and evenly spaced points over [-R, R], points around every multiple of pi/4 (where
    the reduction switches quadrant and polynomial), the range ends and signed zeros."""
    rng = np.random.default_rng(0)
    k = np.arange(-int(R / (np.pi / 4)), int(R / (np.pi / 4)) + 1)
    near = ((k * np.pi / 4)[:, None] + np.linspace(-1e-4, 1e-4, 41)[None, :]).ravel()
    return np.concatenate(
        [
            rng.uniform(-R, R, n_random),
            np.linspace(-R, R, n_random // 2),
            near[np.abs(near) <= R],
            [-R, R, np.nextafter(R, 0.0), -np.nextafter(R, 0.0), 0.0, -0.0, 1e-300, -1e-300],
        ]
    )


def test_error_bound_over_the_whole_range(kernel):
    R = TRIG_RANGE_F32
    x = _sweep_points(R, 1 << 22).astype(np.float32)
    x = np.concatenate([x, [np.nextafter(np.float32(R), np.float32(0)), np.float32(1e-30)]]).astype(np.float32)
    s, c, s2, c2, _, _ = kernel(x)
    xd = x.astype(float)
    err_s, err_c = np.abs(s - np.sin(xd)), np.abs(c - np.cos(xd))
    assert err_s.max() <= TRIG_ABS_ERROR_F32, (err_s.max(), xd[err_s.argmax()])
    assert err_c.max() <= TRIG_ABS_ERROR_F32, (err_c.max(), xd[err_c.argmax()])
    np.testing.assert_array_equal(s2, s)  # the paired kernel is the same computation
    np.testing.assert_array_equal(c2, c)


def test_double_kernel_error_bound_over_the_whole_range(kernel_f64):
    """Against x87 extended precision's sinl/cosl (64-bit significand): their own error, near
    1e-19, is far below the bound checked."""
    if np.finfo(np.longdouble).nmant < 63:
        pytest.skip("no extended-precision long double to compare with on this machine")
    x = _sweep_points(TRIG_RANGE_F64, 1 << 21)
    s, c, s2, c2, ls, lc = kernel_f64(x)
    xl = x.astype(np.longdouble)
    err_s = np.abs(s.astype(np.longdouble) - np.sin(xl)).astype(float)
    err_c = np.abs(c.astype(np.longdouble) - np.cos(xl)).astype(float)
    assert err_s.max() <= TRIG_ABS_ERROR_F64, (err_s.max(), x[err_s.argmax()])
    assert err_c.max() <= TRIG_ABS_ERROR_F64, (err_c.max(), x[err_c.argmax()])
    np.testing.assert_array_equal(s2, s)
    np.testing.assert_array_equal(c2, c)
    # no worse than libm's own rounding by more than the bound (libm is within one ulp here)
    assert np.abs(s - ls).max() <= 2 * TRIG_ABS_ERROR_F64 and np.abs(c - lc).max() <= 2 * TRIG_ABS_ERROR_F64


def test_double_kernel_under_fast_math_keeps_its_reduction(tmp_path):
    """The double kernel rounds k by adding and removing 1.5 * 2^52, which -ffast-math folds to
    nothing (gcc 12: k = 1 / (pi/2) for x = 1); a firmware build with -ffast-math or -Ofast takes
    the conversion path instead. Without the guard x = 1 is reduced by 0.64 * pi/2: sin off by 0.8."""
    if np.finfo(np.longdouble).nmant < 63:
        pytest.skip("no extended-precision long double to compare with on this machine")
    kernel_fast = _compiled_kernel(tmp_path, "double", ("-ffast-math",))
    x = _sweep_points(TRIG_RANGE_F64, 1 << 18)
    s, c, s2, c2, _, _ = kernel_fast(x)
    xl = x.astype(np.longdouble)
    # not the stated bound: -ffast-math also re-associates the two-part reduction's x - k*p1 - k*p2
    # (measured 2.4e-14 over the range); what is checked is that no argument is mis-reduced
    for got, want in ((s, np.sin(xl)), (s2, np.sin(xl)), (c, np.cos(xl)), (c2, np.cos(xl))):
        assert np.abs(got.astype(np.longdouble) - want).astype(float).max() <= 1e-13


def test_beyond_the_range_and_nan_is_libm(kernel):
    R = np.float32(TRIG_RANGE_F32)
    x = np.array(
        [np.nextafter(R, np.float32(np.inf)), -np.nextafter(R, np.float32(np.inf)), 1e4, -3e7, np.nan, np.inf],
        dtype=np.float32,
    )
    s, c, s2, c2, ls, lc = kernel(x)
    for got, want in ((s, ls), (c, lc), (s2, ls), (c2, lc)):
        np.testing.assert_array_equal(got, want)  # NaN == NaN here: a non-finite input stays non-finite


def test_double_kernel_beyond_the_range_and_nan_is_libm(kernel_f64):
    R = TRIG_RANGE_F64
    x = np.array([np.nextafter(R, np.inf), -np.nextafter(R, np.inf), 1e4, -3e17, np.nan, np.inf])
    s, c, s2, c2, ls, lc = kernel_f64(x)
    for got, want in ((s, ls), (c, lc), (s2, ls), (c2, lc)):
        np.testing.assert_array_equal(got, want)


def test_sqrtf_is_one_vsqrt_on_the_cortex_m4f(tmp_path):
    """With the package's -fno-math-errno the float build calls no libm sqrtf (and its sin/cos calls
    are only the out-of-range fallbacks)."""
    cc, objdump = need("arm-none-eabi-gcc"), need("arm-none-eabi-objdump")
    src = GENERATED / "sprinta" / "sprinta_f32.c"
    obj = tmp_path / "f32.o"
    subprocess.run(
        [cc, *CORTEX_M4F, "-std=c99", "-fno-math-errno", f"-I{src.parent}", "-c", str(src), "-o", str(obj)],
        check=True,
        capture_output=True,
    )
    text = subprocess.run([objdump, "-d", str(obj)], check=True, capture_output=True, text=True).stdout
    calls = re.findall(r"\bbl\s+[0-9a-f]+ <(\w+)>", text)
    assert "vsqrt.f32" in text
    assert "sqrtf" not in calls and "__errno" not in calls, sorted(set(calls))
    assert text.count("vsqrt.f32") >= 1


def test_the_libm_path_stays_selectable(sprinta_study, tmp_path):
    from modelgen.codegen import package_files

    files = package_files(sprinta_study.robot, sprinta_study.specs[:2], trig="libm")
    f32 = files["sprinta_f32.c"].decode()
    assert "modelgen_sinf" not in f32 and "modelgen_sincosf" not in f32 and "sinf(" in f32
    assert "libm's sinf/cosf" in files["sprinta.h"].decode()
    for name, data in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_bytes(data)
    subprocess.run(["make", "-s", "-C", str(tmp_path)], check=True, capture_output=True)
