"""C printer for CasADi SX functions: one straight-line C function per CasADi function.

CasADi builds, shares and orders the computation (its SX instruction list, after its own
common-subexpression elimination); this printer writes that instruction list as C for a
target configuration. It exists because CasADi's own C generator, even with
``casadi_real=float``, still calls the double-precision ``sin``/``cos``/``sqrt`` and writes
double literals, which on a Cortex-M4F means software double arithmetic. Each target is a
:class:`CTarget` (real type, literal suffix, libm names); the printer is the same for all.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca

from modelgen.errors import ModelgenError
from modelgen.model.ops import CHEAP_OPS, SELECT_OPS, TRANSCENDENTAL_OPS, OpCount, count_casadi_operations

# straight-line C for the operations that need no library call
INFIX = {
    ca.OP_ASSIGN: "{a}",
    ca.OP_ADD: "{a} + {b}",
    ca.OP_SUB: "{a} - {b}",
    ca.OP_MUL: "{a} * {b}",
    ca.OP_DIV: "{a} / {b}",
    ca.OP_NEG: "-{a}",
    ca.OP_SQ: "{a} * {a}",
    ca.OP_TWICE: "{a} + {a}",
    ca.OP_INV: "{one} / {a}",
}


@dataclass(frozen=True)
class CTarget:
    """What differs between the double and the single-precision C."""

    precision: str  # "double" or "float"
    real: str  # C type
    suffix: str  # API function suffix
    literal_suffix: str
    libm_suffix: str  # "" for sin, "f" for sinf
    # sin and cos by the package's bounded-range kernel (templates/c/trig_f32.c.j2, trig_f64.c.j2)
    # instead of libm
    trig_kernel: bool = False

    @property
    def trig_header_tag(self) -> str:
        """The kernel header's name part: ``{prefix}_trig_{tag}.h``."""
        return "f32" if self.precision == "float" else "f64"

    def literal(self, value: float) -> str:
        if not math.isfinite(value):
            raise ValueError(f"non-finite constant {value} in generated code")
        if self.precision == "float":
            if abs(value) > FLT_MAX:
                raise ModelgenError(
                    f"a constant of the float32 code, {value:.6g}, is beyond float's range: the description's or "
                    "the gains' magnitudes are not representable in single precision"
                )
            if abs(value) < FLT_MIN:
                # below float's normal range (a fitted coefficient of 1e-57): zero, as the float
                # build would round it, and what a strict compiler accepts ("truncated to zero")
                value = 0.0
        text = repr(float(value))
        if "e" not in text and "." not in text:
            text += ".0"
        return text + self.literal_suffix

    def fn(self, name: str) -> str:
        if self.trig_kernel and name in ("sin", "cos", "sincos"):
            return f"modelgen_{name}{self.libm_suffix}"
        return name + self.libm_suffix


FLT_MAX = 3.4028234663852886e38
FLT_MIN = 1.1754943508222875e-38  # the smallest normal float

# The kernels' stated ranges and absolute error bounds (tests/test_trig.py sweeps each range;
# measured worst 9.3e-8 for float, 1.19e-16 for double against x87 sinl/cosl). Arguments beyond
# the range, and NaN, go to libm.
TRIG_RANGE_F32 = 256.0
TRIG_ABS_ERROR_F32 = 1.5e-7
TRIG_RANGE_F64 = 256.0
TRIG_ABS_ERROR_F64 = 2.5e-16

DOUBLE = CTarget("double", "double", "", "", "", trig_kernel=True)
DOUBLE_LIBM = CTarget("double", "double", "", "", "")
FLOAT = CTarget("float", "float", "_f32", "f", "f", trig_kernel=True)
FLOAT_LIBM = CTarget("float", "float", "_f32", "f", "f")
TARGETS = {"double": DOUBLE, "float": FLOAT}
LIBM_TARGETS = {"double": DOUBLE_LIBM, "float": FLOAT_LIBM}


@dataclass
class PrintedFunction:
    name: str
    signature: str  # C parameter list
    body: list[str]
    ops: OpCount


def _sin_cos_pairs(f: ca.Function) -> dict[int, int]:
    """Instruction index -> pair number, for each sin and cos of the same value (the same work slot
    between two writes to it: CasADi reuses slots, so the slot alone does not name a value)."""
    version: dict[int, int] = {}
    seen: dict[tuple[int, int], dict[int, int]] = {}  # (slot, version) -> op -> instruction
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        if op in (ca.OP_SIN, ca.OP_COS):
            a = f.instruction_input(k)[0]
            seen.setdefault((a, version.get(a, 0)), {}).setdefault(op, k)
        if op != ca.OP_OUTPUT:
            for o in f.instruction_output(k)[:1]:
                version[o] = version.get(o, 0) + 1
    out: dict[int, int] = {}
    for ops in seen.values():
        if ca.OP_SIN in ops and ca.OP_COS in ops:
            j = len(out) // 2
            out[ops[ca.OP_SIN]] = j
            out[ops[ca.OP_COS]] = j
    return out


def shared_reciprocals(f: ca.Function) -> dict[int, int]:
    """Instruction index -> group number, for each division (or reciprocal) by a value that two or
    more of them divide by. The printed code computes that reciprocal once and multiplies: CasADi
    folds x * (1/y) back into x / y, and a division costs 14 cycles on a Cortex-M4F, a multiply 1.
    (The same value is the same work slot between two writes to it, as in _sin_cos_pairs.)"""
    version: dict[int, int] = {}
    uses: dict[tuple[int, int], list[int]] = {}
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        if op in (ca.OP_DIV, ca.OP_INV):
            i = f.instruction_input(k)
            den = i[1] if op == ca.OP_DIV else i[0]
            uses.setdefault((den, version.get(den, 0)), []).append(k)
        if op != ca.OP_OUTPUT:
            for o in f.instruction_output(k)[:1]:
                version[o] = version.get(o, 0) + 1
    out: dict[int, int] = {}
    for ks in uses.values():
        if len(ks) > 1:
            j = len({g for g in out.values()})
            out.update({k: j for k in ks})
    return out


def shared_reciprocal_count(f: ca.Function, shared: dict[int, int]) -> OpCount:
    """The operations of ``f`` as printed with ``shared``: one reciprocal per group; each division
    becomes a multiply, each plain reciprocal a copy."""
    count = count_casadi_operations(f)
    count.arithmetic += len(set(shared.values())) - sum(f.instruction_id(k) == ca.OP_INV for k in shared)
    return count


def print_function(
    f: ca.Function,
    name: str,
    target: CTarget,
    arg_names: list[str],
    res_names: list[str],
    indent: str = "  ",
    inputs_as: dict[int, tuple[str, list[str]]] | None = None,
) -> PrintedFunction:
    """Print ``f`` as a static C function ``name(const real *arg..., real *res...)``.

    ``inputs_as`` maps an input's index to (C parameter declaration, C expression of each element):
    a controller's parameter vector is read straight from the caller's struct fields instead of
    being copied into an array first.
    """
    inputs_as = inputs_as or {}
    sparse = [j for j in range(f.n_out()) if not f.sparsity_out(j).is_dense()]
    if sparse:  # the C writes output elements by position: a sparse output would be misplaced
        raise ValueError(f"{name}: output {sparse[0]} is sparse; make it dense before printing")
    real = target.real
    n_w = f.sz_w()
    lines = []
    if n_w:
        names = [f"w{i}" for i in range(n_w)]
        for start in range(0, n_w, 12):
            lines.append(f"{real} {', '.join(names[start : start + 12])};")
    used_inputs = set()
    zero, one = target.literal(0.0), target.literal(1.0)
    pairs = _sin_cos_pairs(f) if target.trig_kernel else {}
    if pairs:
        lines.append(f"{real} {', '.join(f'sc{j}_s, sc{j}_c' for j in sorted(set(pairs.values())))};")
    paired_done: set[int] = set()
    recips = shared_reciprocals(f)
    if recips:
        lines.append(f"{real} {', '.join(f'r{j}' for j in sorted(set(recips.values())))};")
    recip_done: set[int] = set()
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        i = f.instruction_input(k)
        o = f.instruction_output(k)
        if k in pairs:
            # sin and cos of one value: one argument reduction for both (the kernel's sincos)
            j = pairs[k]
            if j not in paired_done:
                paired_done.add(j)
                lines.append(f"{target.fn('sincos')}(w{i[0]}, &sc{j}_s, &sc{j}_c);")
            lines.append(f"w{o[0]} = sc{j}_{'s' if op == ca.OP_SIN else 'c'};")
            continue
        if k in recips:
            j = recips[k]
            den = i[1] if op == ca.OP_DIV else i[0]
            if j not in recip_done:
                recip_done.add(j)
                lines.append(f"r{j} = {one} / w{den};")
            lines.append(f"w{o[0]} = w{i[0]} * r{j};" if op == ca.OP_DIV else f"w{o[0]} = r{j};")
            continue
        if op == ca.OP_INPUT:
            used_inputs.add(i[0])
            src = inputs_as[i[0]][1][i[1]] if i[0] in inputs_as else f"{arg_names[i[0]]}[{i[1]}]"
            lines.append(f"w{o[0]} = {src};")
            continue
        if op == ca.OP_OUTPUT:
            lines.append(f"{res_names[o[0]]}[{o[1]}] = w{i[0]};")
            continue
        w = f"w{o[0]}"
        a = f"w{i[0]}" if len(i) > 0 else None
        b = f"w{i[1]}" if len(i) > 1 else None
        if op == ca.OP_CONST:
            rhs = target.literal(f.instruction_constant(k))
        elif op in INFIX:
            rhs = INFIX[op].format(a=a, b=b, one=one)
        elif op in (
            ca.OP_SIN,
            ca.OP_COS,
            ca.OP_SQRT,
            ca.OP_TAN,
            ca.OP_ATAN,
            ca.OP_EXP,
            ca.OP_LOG,
            ca.OP_TANH,
            ca.OP_ASIN,
            ca.OP_ACOS,
            ca.OP_FABS,
            ca.OP_FLOOR,
            ca.OP_CEIL,
        ):
            rhs = f"{target.fn(TRANSCENDENTAL_OPS.get(op) or CHEAP_OPS[op])}({a})"
        elif op in (ca.OP_FMIN, ca.OP_FMAX):
            # A select, not the libm call: newlib's fminf/fmaxf classify both operands (about 40
            # Cortex-M4 instructions a call, 29 calls in Controller 2). Equal to fmin/fmax for every
            # non-NaN operand; inputs are checked finite and a non-finite result is reported.
            rhs = f"({a} {'<' if op == ca.OP_FMIN else '>'} {b}) ? {a} : {b}"
        elif op in (ca.OP_ATAN2, ca.OP_COPYSIGN, ca.OP_POW, ca.OP_CONSTPOW):
            fname = {ca.OP_ATAN2: "atan2", ca.OP_COPYSIGN: "copysign", ca.OP_POW: "pow", ca.OP_CONSTPOW: "pow"}[op]
            rhs = f"{target.fn(fname)}({a}, {b})"
        elif op == ca.OP_SIGN:
            rhs = f"({a} > {zero}) ? {one} : (({a} < {zero}) ? -{one} : {zero})"
        elif op == ca.OP_IF_ELSE_ZERO:
            rhs = f"({a} != {zero}) ? {b} : {zero}"
        elif op == ca.OP_NOT:
            rhs = f"({a} == {zero}) ? {one} : {zero}"
        elif op in SELECT_OPS:
            if op in (ca.OP_AND, ca.OP_OR):
                rhs = f"(({a} != {zero}) {SELECT_OPS[op]} ({b} != {zero})) ? {one} : {zero}"
            else:
                rhs = f"({a} {SELECT_OPS[op]} {b}) ? {one} : {zero}"
        else:
            raise NotImplementedError(f"CasADi operation {op} has no C printing")
        lines.append(f"{w} = {rhs};")
    # An input the computation does not read (e.g. q in a constant-inertia model) is still part
    # of the uniform API; say so to the compiler instead of silencing the warning globally.
    unused = [arg_names[j] for j in range(f.n_in()) if j not in used_inputs]
    lines = [f"(void){u};" for u in unused] + lines
    params = [inputs_as[j][0] if j in inputs_as else f"const {real} *{arg_names[j]}" for j in range(f.n_in())]
    params += [f"{real} *{res_names[j]}" for j in range(f.n_out())]
    return PrintedFunction(name, ", ".join(params), [indent + ln for ln in lines], shared_reciprocal_count(f, recips))
