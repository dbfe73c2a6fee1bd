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
from collections.abc import Iterable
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


def producers(f: ca.Function) -> list[list[int]]:
    """For each instruction, the instructions whose results it reads. CasADi reuses work slots, so
    a slot alone does not name a value; the instruction that last wrote it does."""
    last: dict[int, int] = {}
    out: list[list[int]] = []
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        out.append([] if op in (ca.OP_INPUT, ca.OP_CONST) else [last[s] for s in f.instruction_input(k)])
        if op != ca.OP_OUTPUT:
            last[f.instruction_output(k)[0]] = k
    return out


def _sin_cos_pairs(f: ca.Function, among: set[int] | None = None) -> dict[int, int]:
    """Instruction index -> pair number, for each sin and cos of the same value (of the
    instructions ``among``, default all)."""
    reads = producers(f)
    seen: dict[int, dict[int, int]] = {}  # argument's producer -> op -> instruction
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        if op in (ca.OP_SIN, ca.OP_COS) and (among is None or k in among):
            seen.setdefault(reads[k][0], {}).setdefault(op, k)
    out: dict[int, int] = {}
    for ops in seen.values():
        if ca.OP_SIN in ops and ca.OP_COS in ops:
            j = len(out) // 2
            out[ops[ca.OP_SIN]] = j
            out[ops[ca.OP_COS]] = j
    return out


@dataclass(frozen=True)
class Hoisting:
    """The part of a function computed from one input alone (a controller's parameters), moved out
    of the function into a preparation run once per change of that input.

    ``hoisted``: the instructions the preparation computes instead; ``derived``: its results, in
    order, each (instruction, "value" or "reciprocal"): a value the function reads, or the
    reciprocal of a denominator it divides by (so the function multiplies instead of dividing:
    a division is 14 Cortex-M4F cycles, a multiply 1)."""

    hoisted: frozenset[int]
    derived: tuple[tuple[int, str], ...]
    reciprocal_of: dict[int, int]  # a division the function now multiplies -> its derived index

    @property
    def slot(self) -> dict[tuple[int, str], int]:
        return {d: j for j, d in enumerate(self.derived)}


NO_HOISTING = Hoisting(frozenset(), (), {})


def parameter_hoisting(f: ca.Function, parameters: int | None) -> Hoisting:
    """What of ``f`` depends on input ``parameters`` (and constants) alone; nothing if None."""
    if parameters is None:
        return NO_HOISTING
    reads = producers(f)
    n = f.n_instructions()
    kind: list[str] = []  # "const", "param" or "state" (anything else)
    for k in range(n):
        op = f.instruction_id(k)
        if op == ca.OP_CONST:
            kind.append("const")
        elif op == ca.OP_INPUT:
            kind.append("param" if f.instruction_input(k)[0] == parameters else "state")
        else:
            ks = {kind[r] for r in reads[k]}
            kind.append("state" if "state" in ks or op == ca.OP_OUTPUT else "param" if "param" in ks else "const")
    hoisted = {k for k in range(n) if kind[k] == "param" and f.instruction_id(k) != ca.OP_INPUT}
    # a state value divided by a parameter value: the preparation inverts the denominator
    divides = {k: reads[k][1] for k in range(n) if f.instruction_id(k) == ca.OP_DIV and kind[k] == "state"}
    divides = {k: d for k, d in divides.items() if kind[d] == "param"}
    used: set[int] = set()  # parameter values the function still reads
    for k in range(n):
        if k in hoisted:
            continue
        for pos, r in enumerate(reads[k]):
            if kind[r] == "param" and not (k in divides and pos == 1):
                used.add(r)
    need = sorted({(r, "value") for r in used if r in hoisted} | {(d, "reciprocal") for d in divides.values()})
    derived = tuple(need)
    slot = {d: j for j, d in enumerate(derived)}
    return Hoisting(frozenset(hoisted), derived, {k: slot[(d, "reciprocal")] for k, d in divides.items()})


def shared_reciprocals(f: ca.Function, hoisting: Hoisting = NO_HOISTING) -> dict[int, int]:
    """Instruction index -> group number, for each division (or reciprocal) by a value that two or
    more of them divide by. The printed code computes that reciprocal once and multiplies: CasADi
    folds x * (1/y) back into x / y, and a division costs 14 cycles on a Cortex-M4F, a multiply 1.
    Divisions by a hoisted parameter value are left out: their reciprocal is a derived value."""
    reads = producers(f)
    uses: dict[int, list[int]] = {}
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        if op in (ca.OP_DIV, ca.OP_INV) and k not in hoisting.hoisted and k not in hoisting.reciprocal_of:
            uses.setdefault(reads[k][1] if op == ca.OP_DIV else reads[k][0], []).append(k)
    out: dict[int, int] = {}
    for ks in uses.values():
        if len(ks) > 1:
            j = len({g for g in out.values()})
            out.update({k: j for k in ks})
    return out


def shared_reciprocal_count(
    f: ca.Function, shared: dict[int, int], among: Iterable[int] | None = None, reciprocals: int = 0
) -> OpCount:
    """The operations of ``f``'s instructions ``among`` (default all) as printed with ``shared``: one
    reciprocal per group; each division becomes a multiply, each plain reciprocal a copy; plus
    ``reciprocals`` divisions computed on top (a preparation's inverted denominators)."""
    count = count_casadi_operations(f, among)
    count.arithmetic += len(set(shared.values())) - sum(f.instruction_id(k) == ca.OP_INV for k in shared)
    count.arithmetic += reciprocals
    return count


def _rhs(f: ca.Function, k: int, target: CTarget) -> str:
    """The C expression of instruction ``k``, an arithmetic or library operation, in work slots."""
    op = f.instruction_id(k)
    i = f.instruction_input(k)
    a = f"w{i[0]}" if len(i) > 0 else None
    b = f"w{i[1]}" if len(i) > 1 else None
    zero, one = target.literal(0.0), target.literal(1.0)
    if op == ca.OP_CONST:
        return target.literal(f.instruction_constant(k))
    if op in INFIX:
        return INFIX[op].format(a=a, b=b, one=one)
    if op in (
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
        return f"{target.fn(TRANSCENDENTAL_OPS.get(op) or CHEAP_OPS[op])}({a})"
    if op in (ca.OP_FMIN, ca.OP_FMAX):
        # A select, not the libm call: newlib's fminf/fmaxf classify both operands (about 40
        # Cortex-M4 instructions a call, 29 calls in Controller 2). Equal to fmin/fmax for every
        # non-NaN operand; inputs are checked finite and a non-finite result is reported.
        return f"({a} {'<' if op == ca.OP_FMIN else '>'} {b}) ? {a} : {b}"
    if op in (ca.OP_ATAN2, ca.OP_COPYSIGN, ca.OP_POW, ca.OP_CONSTPOW):
        fname = {ca.OP_ATAN2: "atan2", ca.OP_COPYSIGN: "copysign", ca.OP_POW: "pow", ca.OP_CONSTPOW: "pow"}[op]
        return f"{target.fn(fname)}({a}, {b})"
    if op == ca.OP_SIGN:
        return f"({a} > {zero}) ? {one} : (({a} < {zero}) ? -{one} : {zero})"
    if op == ca.OP_IF_ELSE_ZERO:
        return f"({a} != {zero}) ? {b} : {zero}"
    if op == ca.OP_NOT:
        return f"({a} == {zero}) ? {one} : {zero}"
    if op in SELECT_OPS:
        if op in (ca.OP_AND, ca.OP_OR):
            return f"(({a} != {zero}) {SELECT_OPS[op]} ({b} != {zero})) ? {one} : {zero}"
        return f"({a} {SELECT_OPS[op]} {b}) ? {one} : {zero}"
    raise NotImplementedError(f"CasADi operation {op} has no C printing")


def _paired(target: CTarget, j: int, op: int, arg: int, out: int, done: set[int]) -> list[str]:
    """Pair ``j``'s sin or cos into work slot ``out``: sin and cos of one value are one argument
    reduction for both (the kernel's sincos), printed at the first of them."""
    lines = [] if j in done else [f"{target.fn('sincos')}(w{arg}, &sc{j}_s, &sc{j}_c);"]
    done.add(j)
    return [*lines, f"w{out} = sc{j}_{'s' if op == ca.OP_SIN else 'c'};"]


def _declarations(real: str, names: list[str]) -> list[str]:
    return [f"{real} {', '.join(names[start : start + 12])};" for start in range(0, len(names), 12)]


def print_function(
    f: ca.Function,
    name: str,
    target: CTarget,
    arg_names: list[str],
    res_names: list[str],
    indent: str = "  ",
    inputs_as: dict[int, tuple[str, list[str]]] | None = None,
    hoisting: Hoisting = NO_HOISTING,
    derived_as: str = "params->derived",
) -> PrintedFunction:
    """Print ``f`` as a static C function ``name(const real *arg..., real *res...)``.

    ``inputs_as`` maps an input's index to (C parameter declaration, C expression of each element):
    a controller's parameter vector is read straight from the caller's struct fields instead of
    being copied into an array first. With a ``hoisting``, the hoisted instructions are not
    printed: their results the function reads, and the reciprocals it multiplies by, are the
    elements of the array ``derived_as`` (written by :func:`print_preparation`).
    """
    inputs_as = inputs_as or {}
    sparse = [j for j in range(f.n_out()) if not f.sparsity_out(j).is_dense()]
    if sparse:  # the C writes output elements by position: a sparse output would be misplaced
        raise ValueError(f"{name}: output {sparse[0]} is sparse; make it dense before printing")
    real = target.real
    one = target.literal(1.0)
    slot = hoisting.slot
    reads = producers(f)
    among = [k for k in range(f.n_instructions()) if k not in hoisting.hoisted]
    read_here = {r for k in among for pos, r in enumerate(reads[k]) if not (k in hoisting.reciprocal_of and pos == 1)}
    # a parameter the step no longer reads (only the preparation did) is not loaded
    among = [k for k in among if f.instruction_id(k) != ca.OP_INPUT or k in read_here]
    among += [k for k in hoisting.hoisted if (k, "value") in slot]
    among.sort()
    printed = set(among)
    written = sorted({f.instruction_output(k)[0] for k in among if f.instruction_id(k) != ca.OP_OUTPUT})
    lines = _declarations(real, [f"w{i}" for i in written])
    used_inputs = set()
    pairs = _sin_cos_pairs(f, printed - hoisting.hoisted) if target.trig_kernel else {}
    if pairs:
        lines.append(f"{real} {', '.join(f'sc{j}_s, sc{j}_c' for j in sorted(set(pairs.values())))};")
    paired_done: set[int] = set()
    recips = shared_reciprocals(f, hoisting)
    if recips:
        lines.append(f"{real} {', '.join(f'r{j}' for j in sorted(set(recips.values())))};")
    recip_done: set[int] = set()
    for k in among:
        op = f.instruction_id(k)
        i = f.instruction_input(k)
        o = f.instruction_output(k)
        if k in hoisting.hoisted:
            lines.append(f"w{o[0]} = {derived_as}[{slot[(k, 'value')]}];")
            continue
        if k in hoisting.reciprocal_of:
            lines.append(f"w{o[0]} = w{i[0]} * {derived_as}[{hoisting.reciprocal_of[k]}];")
            continue
        if k in pairs:
            lines += _paired(target, pairs[k], op, i[0], o[0], paired_done)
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
        lines.append(f"w{o[0]} = {_rhs(f, k, target)};")
    if hoisting.derived:
        used_inputs |= set(inputs_as)  # the derived values are read through the parameter struct
    # An input the computation does not read (e.g. q in a constant-inertia model) is still part
    # of the uniform API; say so to the compiler instead of silencing the warning globally.
    unused = [arg_names[j] for j in range(f.n_in()) if j not in used_inputs]
    lines = [f"(void){u};" for u in unused] + lines
    params = [inputs_as[j][0] if j in inputs_as else f"const {real} *{arg_names[j]}" for j in range(f.n_in())]
    params += [f"{real} *{res_names[j]}" for j in range(f.n_out())]
    count = shared_reciprocal_count(f, recips, set(k for k in range(f.n_instructions()) if k not in hoisting.hoisted))
    return PrintedFunction(name, ", ".join(params), [indent + ln for ln in lines], count)


def print_preparation(
    f: ca.Function,
    name: str,
    target: CTarget,
    hoisting: Hoisting,
    parameters: int,
    parameter_as: tuple[str, list[str]],
    derived_name: str = "derived",
    indent: str = "  ",
) -> PrintedFunction:
    """Print the hoisted part of ``f`` as ``name(parameter declaration, real *derived)``: each
    derived value, or the reciprocal of each derived denominator, in the order of
    ``hoisting.derived``."""
    real = target.real
    one = target.literal(1.0)
    reads = producers(f)
    need: set[int] = set()
    stack = [k for k, _ in hoisting.derived]
    while stack:
        k = stack.pop()
        if k not in need:
            need.add(k)
            stack.extend(reads[k])
    among = sorted(need)
    written = sorted({f.instruction_output(k)[0] for k in among})
    lines = _declarations(real, [f"w{i}" for i in written])
    pairs = _sin_cos_pairs(f, need) if target.trig_kernel else {}
    if pairs:
        lines.append(f"{real} {', '.join(f'sc{j}_s, sc{j}_c' for j in sorted(set(pairs.values())))};")
    paired_done: set[int] = set()
    writes: dict[int, list[tuple[int, str]]] = {}
    for j, (k, what) in enumerate(hoisting.derived):
        writes.setdefault(k, []).append((j, what))
    for k in among:
        op = f.instruction_id(k)
        i = f.instruction_input(k)
        o = f.instruction_output(k)[0]
        if op == ca.OP_INPUT:
            if i[0] != parameters:
                raise ValueError(f"{name}: a hoisted instruction reads input {i[0]}, not the parameters")
            lines.append(f"w{o} = {parameter_as[1][i[1]]};")
        elif k in pairs:
            lines += _paired(target, pairs[k], op, i[0], o, paired_done)
        else:
            lines.append(f"w{o} = {_rhs(f, k, target)};")
        for j, what in writes.get(k, []):
            lines.append(f"{derived_name}[{j}] = {f'w{o}' if what == 'value' else f'{one} / w{o}'};")
    n_recip = sum(what == "reciprocal" for _, what in hoisting.derived)
    count = shared_reciprocal_count(f, {}, hoisting.hoisted, reciprocals=n_recip)
    signature = f"{parameter_as[0]}, {real} *{derived_name}"
    return PrintedFunction(name, signature, [indent + ln for ln in lines], count)
