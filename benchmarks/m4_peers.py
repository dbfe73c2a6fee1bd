"""The same model functions on the Cortex-M4F from three printers, counted by one harness.

Usage: python benchmarks/m4_peers.py [ROBOT]     (default: sprinta)

Each function is the CasADi graph modelgen prints its C from (``DerivedModel.specs``), printed by
- modelgen (the committed float32 package in generated/ROBOT),
- CasADi's own generator (``casadi_real=float``), once exactly as printed and once compiled as a
  float user would: ``-fsingle-precision-constant`` and a forced include of <math.h> that then
  defines ``sin``/``cos``/``sqrt``/``atan2`` as their float versions (newlib's <tgmath.h> does
  not compile there), so its double literals and calls become float ones (as printed they
  promote every operation beside a literal, and every sin and cos, to software double),
- SymPy: the graph rebuilt as SymPy expressions, ``sympy.cse`` and the C99 printer with float32
  types (``sinf``, ``f`` literals), the SymPyBotics-style flow; once as printed (``powf(x, 2)``)
  and once after SymPy's own rewritings (``create_expand_pow_optimization(4)``, ``optims_c99``).
All are cross-compiled with the package's flags (modelgen.verify.budgets.M4_FLAGS), called through
identical wrappers by the budget harness (templates/bare_metal/budget_main.c.j2) over the same float32
sweep, counted exactly under QEMU -icount and traced for estimated cycles (modelgen.verify.cycles).
The peers' sin and cos are newlib's sinf/cosf; modelgen's are its bounded-range kernel. Before it
is counted, each peer is compiled for the host and checked against CasADi's double evaluation.
"""

from __future__ import annotations

import ctypes
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np
import sympy as sp

from modelgen import api
from modelgen.verify.budgets import harness_source, measure_cycles, measure_m4, sweep_inputs, traced_rows

ROOT = Path(__file__).resolve().parents[1]
FUNCTIONS = ("inverse_dynamics", "mass_matrix", "gravity", "forward_dynamics")
PEER_FLAGS = {
    "casadi": (),
    "casadi_float": ("-fsingle-precision-constant", "-include", "float_math.h"),
    "sympy": (),
    "sympy_rewritten": (),
}
COUNT, SEED = 64, 7  # a smaller sweep than the budgets' (the counts barely vary with the input)


def sympy_outputs(f: ca.Function) -> tuple[list[list[sp.Symbol]], list[list[sp.Expr]]]:
    """The SX function's algorithm replayed in SymPy: its input symbols and output expressions."""
    ins = [[sp.Symbol(f"{f.name_in(i)}{k}", real=True) for k in range(f.nnz_in(i))] for i in range(f.n_in())]
    outs: list[list[sp.Expr]] = [[sp.Integer(0)] * f.nnz_out(i) for i in range(f.n_out())]
    w: dict[int, sp.Expr] = {}
    unary = {
        ca.OP_ASSIGN: lambda a: a,
        ca.OP_NEG: lambda a: -a,
        ca.OP_SQRT: sp.sqrt,
        ca.OP_SQ: lambda a: a**2,
        ca.OP_TWICE: lambda a: 2 * a,
        ca.OP_INV: lambda a: 1 / a,
        ca.OP_SIN: sp.sin,
        ca.OP_COS: sp.cos,
        ca.OP_TAN: sp.tan,
        ca.OP_ATAN: sp.atan,
        ca.OP_EXP: sp.exp,
        ca.OP_LOG: sp.log,
        ca.OP_FABS: sp.Abs,
    }
    binary = {
        ca.OP_ADD: lambda a, b: a + b,
        ca.OP_SUB: lambda a, b: a - b,
        ca.OP_MUL: lambda a, b: a * b,
        ca.OP_DIV: lambda a, b: a / b,
        ca.OP_POW: lambda a, b: a**b,
        ca.OP_CONSTPOW: lambda a, b: a**b,
        ca.OP_ATAN2: sp.atan2,
    }
    for k in range(f.n_instructions()):
        op, i, o = f.instruction_id(k), f.instruction_input(k), f.instruction_output(k)
        if op == ca.OP_INPUT:
            w[o[0]] = ins[i[0]][i[1]]
        elif op == ca.OP_OUTPUT:
            outs[o[0]][o[1]] = w[i[0]]
        elif op == ca.OP_CONST:
            c = f.instruction_constant(k)
            w[o[0]] = sp.Integer(int(c)) if float(c).is_integer() else sp.Float(c, 17)
        elif op in unary:
            w[o[0]] = unary[op](w[i[0]])
        elif op in binary:
            w[o[0]] = binary[op](w[i[0]], w[i[1]])
        else:
            raise NotImplementedError(f"CasADi operation {op} in {f.name()}")
    return ins, outs


def sympy_source(name: str, f: ca.Function, rewrite: bool = False) -> str:
    """``rewrite``: apply SymPy's own C rewritings first (small integer powers as products, and
    its C99 optimisations), as a user tuning SymPy's output would."""
    from sympy.codegen.ast import float32, real
    from sympy.codegen.rewriting import create_expand_pow_optimization, optimize, optims_c99
    from sympy.printing.c import C99CodePrinter

    printer = C99CodePrinter({"type_aliases": {real: float32}})
    ins, outs = sympy_outputs(f)
    flat = [e for out in outs for e in out]
    steps, reduced = sp.cse(flat)
    if rewrite:
        optims = [create_expand_pow_optimization(4), *optims_c99]
        steps = [(sym, optimize(value, optims)) for sym, value in steps]
        reduced = [optimize(e, optims) for e in reduced]
    args = ", ".join(f"const float *{f.name_in(i)}" for i in range(f.n_in()))
    res = ", ".join(f"float *{f.name_out(i)}" for i in range(f.n_out()))
    lines = [f"int sympy_{name}_f32({args}, {res})", "{"]
    rename = {s: sp.Symbol(f"{f.name_in(i)}[{k}]") for i, row in enumerate(ins) for k, s in enumerate(row)}
    for sym, value in steps:
        lines.append(f"  const float {sym} = {printer.doprint(value.xreplace(rename))};")
    pos = 0
    for i in range(f.n_out()):
        for k in range(f.nnz_out(i)):
            lines.append(f"  {f.name_out(i)}[{k}] = {printer.doprint(reduced[pos].xreplace(rename))};")
            pos += 1
    lines += ["  return 0;", "}", ""]
    return '#include <math.h>\n#include "peers.h"\n\n' + "\n".join(lines)


def casadi_sources(name: str, f: ca.Function, folder: Path) -> None:
    gen = ca.CodeGenerator(f"casadi_{name}_gen_f32.c", {"casadi_real": "float", "casadi_int": "int"})
    gen.add(ca.Function(f"casadi_{name}_raw", f.sx_in(), f.call(f.sx_in())))
    gen.generate(str(folder) + "/")
    args = ", ".join(f"const float *{f.name_in(i)}" for i in range(f.n_in()))
    res = ", ".join(f"float *{f.name_out(i)}" for i in range(f.n_out()))
    (folder / f"casadi_{name}_call_f32.c").write_text(
        f'#include "peers.h"\n'
        f"int casadi_{name}_raw(const float **arg, float **res, int *iw, float *w, int mem);\n"
        f"int casadi_{name}_f32({args}, {res})\n{{\n"
        f"  const float *arg[{max(f.sz_arg(), 1)}] = {{{', '.join(f.name_in(i) for i in range(f.n_in()))}}};\n"
        f"  float *res[{max(f.sz_res(), 1)}] = {{{', '.join(f.name_out(i) for i in range(f.n_out()))}}};\n"
        f"  int iw[{max(f.sz_iw(), 1)}];\n  float w[{max(f.sz_w(), 1)}];\n"
        f"  return casadi_{name}_raw(arg, res, iw, w, 0);\n}}\n"
    )


def peer_package(printer: str, specs: dict, folder: Path) -> dict:
    """A folder of one printer's float32 C for the functions, with the header and the manifest
    entries the harness reads."""
    folder.mkdir(parents=True)
    decls = []
    entries = []
    for name, spec in specs.items():
        f = spec.function
        args = ", ".join(f"const float *{f.name_in(i)}" for i in range(f.n_in()))
        res = ", ".join(f"float *{f.name_out(i)}" for i in range(f.n_out()))
        c_name = f"{printer.split('_')[0]}_{name}"
        decls.append(f"int {c_name}_f32({args}, {res});")
        entries.append(
            {
                "name": c_name,
                "inputs": [{"name": f.name_in(i)} for i in range(f.n_in())],
                "outputs": [{"size": f.nnz_out(i)} for i in range(f.n_out())],
            }
        )
        if printer.startswith("casadi"):
            casadi_sources(name, f, folder)
        else:
            (folder / f"sympy_{name}_f32.c").write_text(sympy_source(name, f, printer == "sympy_rewritten"))
    if printer == "casadi_float":
        (folder / "float_math.h").write_text(
            "#include <math.h>\n"
            + "".join(
                f"#define {m} {m}f\n" for m in ("sin", "cos", "tan", "sqrt", "atan2", "fabs", "pow", "exp", "log")
            )
        )
    (folder / "peers.h").write_text("#ifndef PEERS_H\n#define PEERS_H\n" + "\n".join(decls) + "\n#endif\n")
    return {"robot": "peers", "functions": entries}


def host_check(folder: Path, manifest: dict, specs: dict, extra: tuple[str, ...], sweep: dict) -> float:
    """Largest relative difference of the peer's float32 C (compiled for the host) from CasADi's
    double evaluation over the sweep."""
    lib = folder / "peers.so"
    sources = sorted(str(p) for p in folder.glob("*_f32.c"))
    subprocess.run(
        ["gcc", "-std=c99", "-O2", "-shared", "-fPIC", *extra, f"-I{folder}", *sources, "-lm", "-o", str(lib)],
        check=True,
    )
    dll = ctypes.CDLL(str(lib))
    worst = 0.0
    for entry, spec in zip(manifest["functions"], specs.values()):
        fn = getattr(dll, entry["name"] + "_f32")
        for row in range(len(sweep["q"])):
            args = [np.ascontiguousarray(sweep[p["name"]][row], dtype=np.float32) for p in entry["inputs"]]
            outs = [np.zeros(o["size"], dtype=np.float32) for o in entry["outputs"]]
            fn(*[a.ctypes.data_as(ctypes.c_void_p) for a in args + outs])
            ref = spec.function(*[a.astype(float) for a in args])
            ref = ref if isinstance(ref, tuple) else (ref,)
            for r, o in zip(ref, outs):
                r = np.array(r).ravel(order="F")
                worst = max(worst, float(np.max(np.abs(o - r)) / max(np.max(np.abs(r)), 1e-300)))
    return worst


def count(package: Path, manifest: dict, sweep: dict, work: Path, flags: tuple[str, ...] = ()) -> dict:
    """name -> worst instructions and worst estimated cycles (zero wait states) over the sweep."""
    harness = harness_source(manifest["robot"], manifest, sweep, COUNT)
    m4, calibration, _, problems = measure_m4(package, harness, work / "m4", flags)
    assert calibration == 1000 and not problems, problems
    est, problems = measure_cycles(package, manifest, sweep, traced_rows(m4), work / "cycles", 0, flags)
    assert not problems, problems
    return {name: (m4[name]["max"], max(e.cycles for e in est[name])) for name in m4}


def measure(robot_name: str = "sprinta") -> dict:
    """printer -> function -> (instructions, cycles), and each peer's host agreement."""
    robot = api.load_robot(robot_name)
    specs = {s.name: s for s in api.derive(robot).specs if s.name in FUNCTIONS}
    sweep = sweep_inputs(robot, COUNT, SEED)
    full = json.loads((ROOT / "generated" / robot.name / "manifest.json").read_text())
    ours_manifest = {
        "robot": robot.name,
        "functions": [f for f in full["functions"] if f["name"][len(robot.name) + 1 :] in FUNCTIONS],
    }
    out: dict = {"counts": {}, "agreement": {}}
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        ours = count(ROOT / "generated" / robot.name, ours_manifest, sweep, tmp / "ours")
        out["counts"]["modelgen"] = {k[len(robot.name) + 1 :]: v for k, v in ours.items()}
        for printer, extra in PEER_FLAGS.items():
            folder = tmp / printer
            manifest = peer_package(printer, specs, folder)
            out["agreement"][printer] = host_check(folder, manifest, specs, extra, sweep)
            counts = count(folder, manifest, sweep, tmp / f"{printer}-work", extra)
            prefix = printer.split("_")[0] + "_"
            out["counts"][printer] = {k[len(prefix) :]: v for k, v in counts.items()}
    return out


def main(argv: list[str]) -> None:
    robot = argv[0] if argv else "sprinta"
    m = measure(robot)
    printers = list(m["counts"])
    print(f"{robot}: Cortex-M4F worst over {COUNT} inputs, instructions / estimated cycles (0 wait states)")
    print(f"| function | {' | '.join(printers)} |")
    print("|---|" + "---|" * len(printers))
    for name in FUNCTIONS:
        cells = [f"{m['counts'][p][name][0]} / {m['counts'][p][name][1]}" for p in printers]
        print(f"| {name} | {' | '.join(cells)} |")
    for p, a in m["agreement"].items():
        print(f"{p}: float32 C on the host within {a:.1e} (relative) of CasADi's double evaluation")


if __name__ == "__main__":
    main(sys.argv[1:])
