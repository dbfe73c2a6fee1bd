"""Timing budgets of a generated package: deterministic counts, gated against data.

Three measures per function and controller step, all from the package folder (its manifest and
sources), never from the model:

* static: arithmetic operations and transcendental calls of the printed straight-line code
  (the manifest's counts, made by the printer);
* Cortex-M4F: instructions per call of the float32 build, cross-compiled with arm-none-eabi-gcc
  and run bare-metal on qemu-system-arm's mps2-an386 with ``-icount``: each call of a sweep of
  inputs is counted exactly (templates/bare_metal/budget_main.c.j2 says how); the worst case is gated;
* Cortex-M4 cycles: the same harness re-run on each function's worst input (and the sweep's first
  few) with every executed instruction logged, the trace priced with the Technical Reference
  Manual's timings (modelgen.verify.cycles), at zero wait states and at the stated flash wait
  states, and converted to microseconds at the stated clock;
* host: instructions per call under ``valgrind --tool=callgrind`` (regression tracking) and
  nanoseconds per call from the package's bench main (reported, never gated: wall-clock).

Budgets live in ``robots/<robot>.budgets.toml`` (or ``<description>.budgets.toml`` beside a
description file); a measure without a budget is reported and not gated.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import tempfile
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from modelgen.codegen.board import linker_script, startup_source
from modelgen.codegen.printer import TARGETS as BUILDS
from modelgen.description import Budgets, FirmwareTarget, Robot, default_target, load_budgets
from modelgen.errors import DescriptionError, ModelgenError
from modelgen.templates import environment, resource
from modelgen.verify.c_library import compile_objects
from modelgen.verify.cycles import run_semihosting

DEFAULT = default_target()  # cortex-m4f: what measure() gates
M4_FLAGS = DEFAULT.flags
ICOUNT_SHIFT = 10  # 1024 ns of virtual time per instruction: 25.6 SysTick ticks, so rounding is exact
SYSTICK_HZ = DEFAULT.table.emulator.systick_hz  # the MPS2 boards' processor clock in QEMU


# --------------------------------------------------------------------------------------------
# input sweep


def sweep_inputs(robot: Robot, count: int, seed: int) -> dict[str, np.ndarray]:
    """Inputs of every function and controller step, as float32 rows.

    Model functions: joint angles uniform in their ranges (a tenth within 0.01 rad of a gimbal
    drive's dead point), rates up to the velocity limits. Controllers: demands on the robot's
    workspace, measured states off them by errors spread log-uniformly from 1 count to 20,000
    counts, so every zone of the switching controllers is visited.
    """
    from modelgen.model.sampling import random_motor_states

    q, qd, qdd = random_motor_states(robot, count, seed=seed, near_dead_points=0.1)
    rng = np.random.default_rng(seed + 1)
    tau = rng.uniform(-1, 1, size=q.shape) * robot.torque_limits
    q_d, qd_d, qdd_d = random_motor_states(robot, count, seed=seed + 2)
    # without an encoder there are no controllers: the rows are drawn all the same (one stream)
    try:
        cpr = robot.counts_per_unit
    except DescriptionError:  # a model-only description: errors of 1 to 20 000 rad or m
        cpr = np.ones(robot.n)
    err = np.exp(rng.uniform(0, np.log(20000), size=q.shape)) / cpr * rng.choice([-1, 1], size=q.shape)
    derr = np.exp(rng.uniform(np.log(1e-3), np.log(5), size=q.shape)) * rng.choice([-1, 1], size=q.shape)
    inputs = {"q": q, "qd": qd, "qdd": qdd, "tau": tau, "q_d": q_d, "qd_d": qd_d * 0.3, "qdd_d": qdd_d * 0.1}
    # a controller is stepped at measured states near its demand, not at the model sweep's states
    inputs["q_ctl"] = q_d + err
    inputs["qd_ctl"] = qd_d * 0.3 + derr
    return {k: v.astype(np.float32) for k, v in inputs.items()}


def _literal(x: np.float32) -> str:
    s = f"{float(x):.9g}"
    if "e" not in s and "." not in s:
        s += ".0"
    return s + "f"


# --------------------------------------------------------------------------------------------
# measurement


@dataclass
class Row:
    kind: str  # function | controller
    name: str  # short name: inverse_dynamics, controller2_simplified
    c_name: str
    arithmetic: int
    transcendental: int
    transcendental_calls: dict
    other: int
    m4_min: int | None = None
    m4_max: int | None = None
    m4_mean: float | None = None
    m4_worst_input: int | None = None
    m4_flash_bytes: int | None = None
    host_instructions: float | None = None
    ns_double: float | None = None
    ns_float: float | None = None
    m4_cycles: int | None = None  # estimated, zero-wait-state memory, worst over the traced inputs
    m4_cycles_wait: int | None = None  # the same with target.flash_wait_states
    m4_us: float | None = None  # m4_cycles at the clock
    m4_us_wait: float | None = None
    period_s: float | None = None
    period_share: float | None = None
    limits: dict = field(default_factory=dict)
    verdicts: dict = field(default_factory=dict)  # measure -> "pass" | "FAIL" | reason not measured

    @property
    def passed(self) -> bool:
        return all(v == "pass" for v in self.verdicts.values())

    # one formatting of a row for the printed table and the report's table
    COLUMNS = (
        "function / controller step",
        "arith",
        "trans",
        "M4 max",
        "budget",
        "M4 mean",
        "cycles",
        "cyc WS",
        "us",
        "% Ts",
        "flash B",
        "host Ir",
        "ns f64",
        "ns f32",
        "verdict",
    )

    def cells(self) -> list[str]:
        fmt = lambda v, f: "-" if v is None else format(v, f)  # noqa: E731
        if not self.verdicts:
            verdict = "(no budget)"
        elif self.passed:
            verdict = "pass"
        else:
            verdict = "; ".join(f"{k} {v}" for k, v in self.verdicts.items() if v != "pass")
        share = None if self.period_share is None else 100 * self.period_share
        return [
            self.name,
            str(self.arithmetic),
            str(self.transcendental),
            fmt(self.m4_max, "d"),
            fmt(self.limits.get("m4_instructions"), "d"),
            fmt(self.m4_mean, ".1f"),
            fmt(self.m4_cycles, "d"),
            fmt(self.m4_cycles_wait, "d"),
            fmt(self.m4_us, ".2f"),
            fmt(share, ".2f"),
            fmt(self.m4_flash_bytes, "d"),
            fmt(self.host_instructions, ".0f"),
            fmt(self.ns_double, ".0f"),
            fmt(self.ns_float, ".0f"),
            verdict,
        ]


@dataclass
class BudgetReport:
    robot: str
    package: str
    budgets_source: str
    target: dict
    method: dict
    calibration: int | None
    rows: list[Row]
    problems: list[str]

    @property
    def passed(self) -> bool:
        return not self.problems and all(r.passed for r in self.rows)

    @property
    def limits_checked(self) -> int:
        """How many limits were compared with a measurement (0: nothing was gated)."""
        return sum(len(r.verdicts) for r in self.rows)

    def verdict_text(self) -> str:
        """One sentence on what the budget check found, "not gated" when there were no limits."""
        if not self.passed:
            return "BUDGET CHECK FAILED: " + "; ".join(self.problems)
        if self.limits_checked == 0:
            return f"Not gated: {self.budgets_source} gives no limit; the measurements are reported only."
        return f"All {self.limits_checked} timing budgets met ({self.budgets_source})."

    def row(self, name: str) -> Row:
        return next(r for r in self.rows if r.name == name)

    def find(self, name: str) -> Row | None:
        return next((r for r in self.rows if r.name == name), None)

    def to_json(self) -> str:
        return report_json(self)

    def table(self) -> str:
        widths = (36, 5, 5, 7, 7, 8, 6, 6, 6, 6, 7, 8, 7, 7)
        head = " ".join(f"{c:{w}s}" if k == 0 else f"{c:>{w}s}" for k, (c, w) in enumerate(zip(Row.COLUMNS, widths)))
        head += "  " + Row.COLUMNS[-1]
        lines = [head, "-" * len(head)]
        for r in self.rows:
            c = r.cells()
            lines.append(
                " ".join(f"{v:{w}s}" if k == 0 else f"{v:>{w}s}" for k, (v, w) in enumerate(zip(c, widths)))
                + "  "
                + c[-1]
            )
        t = self.target
        lines.append("")
        lines.append(f"M4: worst case over {t['sweep_count']} inputs, float32 build, {self.method['m4']}")
        lines.append(
            f"cycles: {self.method['cycles']}; cyc WS: with {t['flash_wait_states']} flash wait states; "
            f"us = cycles / {t['clock_hz'] / 1e6:g} MHz; % Ts = share of the sample period"
        )
        lines.append(f"host Ir: {self.method['host']}; ns: bench main, reported, not gated")
        lines.append(f"budgets: {self.budgets_source}")
        for p in self.problems:
            lines.append(f"problem: {p}")
        lines.append("all budgets met" if self.passed else "BUDGET CHECK FAILED")
        return "\n".join(lines)


HEADER = """# Timing budgets of the {robot} package (checked by `modelgen budget {robot}`, `modelgen build`
# and tests/test_budgets.py). Limits are maxima per call: arithmetic operations and transcendental
# calls of the printed code, Cortex-M4F instructions and estimated cycles (zero wait states) of the
# float32 build (worst case over the sweep; the cycles over the traced inputs) and host instructions
# under callgrind (mean over the sweep, regression tracking).
#
# Written by `modelgen budget {robot} --write-budgets FILE`: the measured counts plus {m4:g} % (M4)
# and {host:g} % (host: glibc picks its libm code path by the CPU, so host counts may differ between
# machines), so that a regression of the generated code shows. Raise a limit only with a reason.
"""


def report_json(report: Any) -> str:
    """A budget table (BudgetReport, TargetReport) as the JSON file modelgen writes: its fields and
    whether it passed."""
    d = asdict(report)
    d["passed"] = report.passed
    return json.dumps(d, indent=2, sort_keys=True) + "\n"


def tightened_budgets(
    report: BudgetReport,
    m4_margin: float = 0.03,
    host_margin: float = 0.20,
    note: str = "",
    others: list[Any] | tuple[Any, ...] = (),
) -> str:
    """A budget data file from a measurement: every measure of every row, with the margins; with
    ``others`` (TargetReports of other firmware targets) their [targets.NAME] tables too, for each
    target's first precision, with the M4 margin."""
    import math

    t = report.target
    lines = [
        HEADER.format(robot=report.robot, m4=100 * m4_margin, host=100 * host_margin) + note,
        "[target]",
        f"clock_hz = {int(t['clock_hz']):_}  # Hz, the controller board's Cortex-M4F",
        f"flash_wait_states = {t['flash_wait_states']}  # beside the zero-wait-state estimate",
        f"sweep_count = {t['sweep_count']}",
        f"seed = {t['seed']}",
        "",
    ]
    for kind, section in (("function", "functions"), ("controller", "controllers")):
        for r in (x for x in report.rows if x.kind == kind):
            lines += [f"[{section}.{r.name}]", f"arithmetic = {r.arithmetic}", f"transcendental = {r.transcendental}"]
            if r.m4_max is not None:
                lines.append(f"m4_instructions = {math.ceil(r.m4_max * (1 + m4_margin))}  # measured {r.m4_max}")
            if r.m4_cycles is not None:
                lines.append(f"m4_cycles = {math.ceil(r.m4_cycles * (1 + m4_margin))}  # estimated {r.m4_cycles}")
            if r.host_instructions is not None:
                lines.append(
                    f"host_instructions = {math.ceil(r.host_instructions * (1 + host_margin))}  "
                    f"# measured {r.host_instructions:g}"
                )
            lines.append("")
    for other in others:
        precision = next((r.precision for r in other.rows), "float")
        lines += [f"[targets.{other.target}]", f'precision = "{precision}"', ""]
        for kind, section in (("function", "functions"), ("controller", "controllers")):
            for r in (x for x in other.rows if x.kind == kind and x.precision == precision):
                limit = math.ceil(r.instructions_max * (1 + m4_margin))
                lines += [
                    f"[targets.{other.target}.{section}.{r.name}]",
                    f"instructions = {limit}  # measured {r.instructions_max}",
                ]
                if r.cycles is not None:
                    lines.append(f"cycles = {math.ceil(r.cycles * (1 + m4_margin))}  # estimated {r.cycles}")
                lines.append("")
    return "\n".join(lines)


def _tool(name: str) -> str | None:
    return shutil.which(name)


def _run(cmd, cwd=None, timeout=600) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout)


def render_harness(robot: Robot, manifest: dict, count: int, seed: int) -> str:
    return harness_source(robot.name, manifest, sweep_inputs(robot, count, seed), count)


def tick_scale(target: FirmwareTarget) -> dict[str, int]:
    """Nanoseconds per SysTick tick as an exact fraction (62.5 ns at 16 MHz) and per instruction
    under -icount: what the harnesses convert a tick count to instructions with."""
    from fractions import Fraction

    ns = Fraction(10**9, target.table.emulator.systick_hz)
    return {"tick_num": ns.numerator, "tick_den": ns.denominator, "ns_per_insn": 2**ICOUNT_SHIFT}


def harness_source(
    prefix: str,
    manifest: dict,
    sw: dict[str, np.ndarray],
    count: int,
    target: FirmwareTarget = DEFAULT,
    precision: str = "float",
    dump: bool = False,
) -> str:
    """The budget main of the package ``prefix`` for ``target``, calling the ``precision`` build
    over the float32 input rows ``sw`` (the double build gets the same values, widened); with
    ``dump`` every call's status and outputs are printed as bits (counting unchanged)."""
    env = environment("bare_metal")
    functions = [
        {"c_name": f["name"], "inputs": [p["name"] for p in f["inputs"]], "outputs": [p["size"] for p in f["outputs"]]}
        for f in manifest["functions"]
    ]
    used = {a for f in functions for a in f["inputs"]}
    controllers = [c["name"] for c in manifest.get("controllers", [])]
    sweep = {k: sw[k] for k in ("q", "qd", "qdd", "tau") if k in used}
    if controllers:
        sweep.update(
            {"q_d": sw["q_d"], "qd_d": sw["qd_d"], "qdd_d": sw["qdd_d"], "q_ctl": sw["q_ctl"], "qd_ctl": sw["qd_ctl"]}
        )
    from modelgen import __version__

    # controllers are stepped at measured states near the demand (sweep_q_ctl), not the model sweep
    text = env.get_template("budget_main.c.j2").render(
        header=f"{prefix}.h",
        controllers_header=f"{prefix}_controllers.h",
        version=__version__,
        count=count,
        processor=target.table.processor,
        board=target.table.board,
        real=BUILDS[precision].real,
        real_name="float32" if precision == "float" else "double",
        suffix=BUILDS[precision].suffix,
        shift=ICOUNT_SHIFT,
        systick_hz=target.table.emulator.systick_hz,
        riscv=target.is_riscv,
        qemu=target.qemu,
        **tick_scale(target),
        functions=functions,
        controllers=controllers,
        sweep={k: [[_literal(x) for x in row] for row in v] for k, v in sweep.items()},
        n_outputs=max(len(f["outputs"]) for f in functions),
        n_joints=len(sw["q"][0]),
        dump=dump,
        max_output=max(max(f["outputs"]) for f in functions),
    )
    return text


_RESULT = re.compile(r"^(function|controller) (\S+) (\d+) (\d+) (\d+) (\d+) (\d+)$")


def package_sources(package: Path, precision: str) -> list[str]:
    """The package's C sources of one precision's build (the model and controllers)."""
    float_suffix = BUILDS["float"].suffix + ".c"  # the double build's sources have no suffix
    if precision == "float":
        return sorted(str(p) for p in Path(package).glob("*" + float_suffix))
    return sorted(
        str(p) for p in Path(package).glob("*.c") if not p.name.endswith(float_suffix) and p.name != "bench_main.c"
    )


def compile_host_harness(
    package: Path, harness: str, work: Path, exe_name: str, precision: str = "float", flags: tuple[str, ...] = ()
) -> tuple[Path, str | None]:
    """The harness built for this machine (gcc -std=c99 -O2 and ``flags``) with the package's
    ``precision`` sources; the compiler's message when it fails."""
    work.mkdir(parents=True, exist_ok=True)
    (work / "host_main.c").write_text(harness)
    exe = work / exe_name
    try:  # the package's objects are the same for every harness: compiled once (object cache)
        objects = compile_objects(
            "gcc", ["-std=c99", "-O2", *flags], [Path(s) for s in package_sources(package, precision)]
        )
    except ModelgenError as exc:
        return exe, str(exc)[:2000]
    proc = _run(
        ["gcc", "-std=c99", "-O2", *flags, f"-I{package}", str(work / "host_main.c"),
         *(str(o) for o in objects), "-o", str(exe), "-lm"]
    )  # fmt: skip
    return exe, (proc.stderr.strip()[:2000] if proc.returncode != 0 else None)


def limit_verdict(value: float | None, limit: int) -> str:
    """One measure against its budget: "pass", "FAIL (value > limit)" or "not measured"."""
    return "not measured" if value is None else ("pass" if value <= limit else f"FAIL ({value:g} > {limit})")


def cross_compile_harness(
    cc: str,
    package: Path,
    harness: str,
    name: str,
    work: Path,
    defines: tuple[str, ...] = (),
    target: FirmwareTarget = DEFAULT,
    precision: str = "float",
) -> tuple[Path, str | None]:
    """A bare-metal ELF for ``target`` of the harness source ``harness`` (written to ``work/name``)
    with the package's ``precision`` sources and the start-up code and linker script rendered from
    the target (modelgen.codegen.board); the compiler's message when it fails."""
    work.mkdir(parents=True, exist_ok=True)
    (work / name).write_text(harness)
    (work / "startup.c").write_text(startup_source(target))
    (work / "link.ld").write_text(linker_script(target))
    elf = work / (Path(name).stem.removesuffix("_main") + ".elf")  # budget.elf, pil.elf
    try:  # the package's objects are the same for every harness: compiled once (object cache)
        objects = compile_objects(cc, [*target.flags, *defines], [Path(s) for s in package_sources(package, precision)])
    except ModelgenError as exc:
        return elf, str(exc)[:2000]
    cmd = [
        cc,
        *target.flags,
        *defines,
        f"-I{package}",
        str(work / "startup.c"),
        str(work / name),
        *(str(o) for o in objects),
        "-T",
        str(work / "link.ld"),
        *target.link_flags,
        "-Wl,--gc-sections",
        "-lm",
        "-o",
        str(elf),
    ]
    proc = _run(cmd)
    return elf, (proc.stderr.strip()[:2000] if proc.returncode != 0 else None)


def measure_m4(
    package: Path,
    harness: str,
    work: Path,
    flags: tuple[str, ...] = (),
    target: FirmwareTarget = DEFAULT,
    precision: str = "float",
) -> tuple[dict, int | None, dict, list[str]]:
    """Cross-compile the ``precision`` sources with the harness (and ``flags`` beside the target's)
    for ``target`` and count instructions under QEMU on the target's machine."""
    problems = []
    cc, qemu = _tool(target.table.compiler), _tool(target.qemu)
    if cc is None:
        return {}, None, {}, [target.compiler_missing]
    if qemu is None:
        return {}, None, {}, [target.emulator_missing]
    elf, error = cross_compile_harness(
        cc, package, harness, "budget_main.c", work, ("-DMODELGEN_M4", *flags), target, precision
    )
    if error:
        return {}, None, {}, [f"cross-compiling the {target.name} harness failed: {error}"]
    proc, out = run_semihosting(
        qemu, elf, work / "semihosting.txt", ("-icount", f"shift={ICOUNT_SHIFT}"), machine=target.qemu_machine
    )
    if "done" not in out.split():
        return (
            {},
            None,
            {},
            [
                f"the {target.name} harness did not finish under QEMU (exit {proc.returncode}): "
                f"{(proc.stderr or out).strip()[:500]}"
            ],
        )
    results, calibration = {}, None
    for line in out.splitlines():
        m = _RESULT.match(line.strip())
        if m:
            n, lo, hi, total, arg = map(int, m.groups()[2:])
            results[m.group(2)] = {"min": lo, "max": hi, "mean": total / n, "worst_input": arg}
        elif line.startswith("calibration "):
            calibration = int(line.split()[1])
    if calibration != 1000:
        problems.append(f"{target.name} counting self-check: a 1000-instruction block measured {calibration}")
    return results, calibration, _flash_sizes(elf, target), problems


TRACED_FIRST = 8  # the sweep's first inputs, traced beside each function's instruction-worst one


def count_on_target(
    package: Path,
    manifest: dict,
    sweep: dict[str, np.ndarray],
    harness: str,
    work: Path,
    wait_states: int,
    target: FirmwareTarget = DEFAULT,
    precision: str = "float",
    traced: str = "sweep",
) -> tuple[dict, int | None, dict, list[str], dict[str, list], list[int]]:
    """Instructions of every call under QEMU (measure_m4), then the cycle estimates of the traced
    rows where the target has a cycle model: ``traced`` "sweep" (each entry's worst input and the
    sweep's first TRACED_FIRST), "worst" (the worst alone: a soft-float trace is long) or "none"."""
    m4, calibration, flash, problems = measure_m4(package, harness, work / "count", (), target, precision)
    estimates: dict[str, list] = {}
    rows: list[int] = []
    if m4 and target.has_cycle_model and traced != "none":
        rows = traced_rows(m4) if traced == "sweep" else sorted({r["worst_input"] for r in m4.values()})
        estimates, cycle_problems = measure_cycles(
            package, manifest, sweep, rows, work / "cycles", wait_states, (), target
        )
        problems = problems + cycle_problems
    return m4, calibration, flash, problems, estimates, rows


def traced_rows(m4: dict) -> list[int]:
    """The sweep rows whose calls are traced for cycles: each entry's worst, and the first few."""
    return sorted({r["worst_input"] for r in m4.values()} | set(range(TRACED_FIRST)))


def measure_cycles(
    package: Path,
    manifest: dict,
    sweep: dict[str, np.ndarray],
    rows: list[int],
    work: Path,
    wait_states: int,
    flags: tuple[str, ...] = (),
    target: FirmwareTarget = DEFAULT,
) -> tuple[dict[str, list], list[str]]:
    """Estimated Cortex-M4 cycles of every call of the budget harness run on the sweep rows
    ``rows``: entry C name -> one Estimate per row, in order (modelgen.verify.cycles)."""
    from modelgen.verify import cycles

    cc, qemu = _tool(target.table.compiler), _tool(target.qemu)
    if cc is None or qemu is None:
        return {}, []  # measure_m4 has said so
    sub = {k: v[rows] for k, v in sweep.items()}
    harness = harness_source(manifest["robot"], manifest, sub, len(rows), target)
    elf, error = cross_compile_harness(cc, package, harness, "budget_main.c", work, ("-DMODELGEN_M4", *flags), target)
    if error:
        return {}, [f"cross-compiling the cycle-trace harness failed: {error}"]
    log = work / "trace.log"
    if "done" not in cycles.qemu_trace(elf, log, qemu, target.qemu_machine).split():
        return {}, ["the cycle-trace harness did not finish under QEMU"]
    names = {f["name"]: f["name"] + "_f32" for f in manifest["functions"]}
    names.update({c["name"]: c["name"] + "_step_f32" for c in manifest.get("controllers", [])})
    wrappers = ["main"] + [f"{w}_{k}" for w in ("call", "step") for k in range(1, len(names) + 1)]
    try:
        model = cycles.TIMING_MODELS[target.table.cycle_model]
        trace = cycles.CallTrace(elf, names.values(), wrappers, target.tool("objdump"), model)
        calls = trace.calls(cycles.trace_addresses(log), wait_states)
    except cycles.TraceError as exc:
        return {}, [f"cycle estimate: {exc}"]
    finally:
        log.unlink(missing_ok=True)  # tens of MB
    by_entry: dict[str, list] = {}
    symbol_of = {v: k for k, v in names.items()}
    for call in calls:
        by_entry.setdefault(symbol_of[call.entry], []).append(call.estimate)
    problems = [
        f"cycle trace: {name} called {len(v)} times, expected {len(rows)}"
        for name, v in by_entry.items()
        if len(v) != len(rows)
    ]
    return by_entry, problems


def _flash_sizes(elf: Path, target: FirmwareTarget) -> dict[str, int]:
    nm = _tool(target.tool("nm"))
    return symbol_sizes(elf, nm) if nm else {}


def symbol_sizes(obj: Path, nm: str = "nm") -> dict[str, int]:
    """Bytes of code of each function symbol of an object or executable."""
    out = _run([nm, "-S", str(obj)]).stdout
    sizes = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[2] in "tT":
            sizes[parts[3]] = int(parts[1], 16)
    return sizes


def measure_host(package: Path, harness: str, work: Path, names: list[str], count: int) -> tuple[dict, list[str]]:
    """Instructions per call on this machine's CPU, counted by callgrind (inclusive of libm)."""
    valgrind = _tool("valgrind")
    if valgrind is None:
        return {}, ["valgrind not found (Debian: valgrind)"]
    exe, error = compile_host_harness(package, harness, work, "host_budget", flags=("-DMODELGEN_HOST",))
    if error:
        return {}, [f"compiling the host harness failed: {error}"]
    out_file = work / "callgrind.out"
    proc = _run([valgrind, "--tool=callgrind", f"--callgrind-out-file={out_file}", str(exe)], timeout=600)
    if proc.returncode != 0:
        return {}, [f"callgrind failed: {proc.stderr.strip()[-500:]}"]
    ann = _run(["callgrind_annotate", "--inclusive=yes", "--threshold=100", str(out_file)]).stdout
    totals: dict[str, float] = {}
    for line in ann.splitlines():
        m = re.match(r"^\s*([\d,]+)\s+\([^)]*\)\s+\S*:(\w+)", line) or re.match(r"^\s*([\d,]+)\s+\S*:(\w+)", line)
        if m:
            totals.setdefault(m.group(2), int(m.group(1).replace(",", "")))
    res = {}
    for n in names:
        key = n + "_f32" if n + "_f32" in totals else n + "_step_f32"
        if key in totals:
            res[n] = totals[key] / count
    return res, []


def build_bench(package: Path, work: Path, cflags: str | None = None) -> Path | None:
    """The package's own bench main built by its Makefile (with its CFLAGS or ``cflags``), in a copy
    of the package under ``work``; None when make fails."""
    dst = work / ("bench" if cflags is None else f"bench_{abs(hash(cflags)) % 10**6}")
    shutil.copytree(package, dst)
    jobs = f"-j{os.cpu_count() or 1}"
    proc = _run(["make", "-s", jobs, "bench", *([] if cflags is None else [f"CFLAGS={cflags}"])], cwd=dst)
    return dst if proc.returncode == 0 else None


def measure_ns(
    package: Path, work: Path, cflags: str | None = None, built: Path | None = None
) -> dict[str, tuple[float, float]]:
    """The package's own bench main (wall-clock: reported, never gated), built with the package's
    CFLAGS or ``cflags`` (or ``built`` by :func:`build_bench` already)."""
    dst = built or build_bench(package, work, cflags)
    if dst is None:
        return {}
    proc = _run(["./bench"], cwd=dst)
    ns = {}
    for line in proc.stdout.splitlines()[1:]:
        parts = line.split()
        if len(parts) == 3:
            try:
                ns[parts[0]] = (float(parts[1]), float(parts[2]))
            except ValueError:
                pass
    return ns


def measure(
    robot: Robot,
    package: Path,
    budgets: Budgets | None = None,
    with_ns: bool = True,
    progress: Callable[[str], None] | None = None,
) -> BudgetReport:
    """Every measure of every function and controller step of the package, checked against the budgets."""
    budgets = budgets or load_budgets(robot)
    package = Path(package)
    manifest_path = package / "manifest.json"
    if not manifest_path.exists():
        raise ModelgenError(f"{package}: not a generated package (no manifest.json)")
    manifest = json.loads(manifest_path.read_text())
    t = budgets.target
    prefix = manifest["robot"] + "_"
    entries = [("function", f) for f in manifest["functions"]] + [
        ("controller", c) for c in manifest.get("controllers", [])
    ]
    say = progress or (lambda msg: None)
    tools = tool_versions()
    with tempfile.TemporaryDirectory(prefix="modelgen-budget-") as tmp_name:
        tmp = Path(tmp_name)
        say("rendering the measurement harness")
        sweep = sweep_inputs(robot, t.sweep_count, t.seed)
        harness = harness_source(robot.name, manifest, sweep, t.sweep_count)
        key = _counts_key(package, harness, asdict(t), tools)
        stored = _stored_counts(key)
        from concurrent.futures import ThreadPoolExecutor

        def target_counts() -> tuple[dict, int | None, dict, list[str], dict[str, list], list[int]]:
            return count_on_target(package, manifest, sweep, harness, tmp, t.flash_wait_states)

        # the deterministic counts side by side (QEMU, then its traces; callgrind) and the bench's
        # build: separate processes whose counts do not depend on what else runs; the wall-clock
        # bench afterwards, alone
        with ThreadPoolExecutor(3) as pool:
            bench = pool.submit(build_bench, package, tmp) if with_ns else None
            if stored is not None:
                say(f"reusing the counts measured for this package, harness and tools (cache {key[:12]})")
                m4, calibration, flash, problems, estimates, rows_traced, host, host_problems = stored
            else:
                say("counting Cortex-M4 instructions and cycles under QEMU, host instructions under callgrind")
                on_target = pool.submit(target_counts)
                on_host = pool.submit(
                    measure_host, package, harness, tmp / "host", [e[1]["name"] for e in entries], t.sweep_count
                )
                m4, calibration, flash, problems, estimates, rows_traced = on_target.result()
                host, host_problems = on_host.result()
                if m4 and host and not problems and not host_problems:  # only a whole, clean measurement is kept
                    _store_counts(key, (m4, calibration, flash, problems, estimates, rows_traced, host, host_problems))
            built = bench.result() if bench else None
        problems = problems + host_problems
        ns = {}
        if with_ns:
            say("timing the bench main")
            ns = measure_ns(package, tmp, built=built) if built else {}
    rows = []
    for kind, e in entries:
        ops = e["operations"]
        short = e["name"][len(prefix) :]
        r = Row(
            kind,
            short,
            e["name"],
            ops["arithmetic"],
            sum(ops["transcendental"].values()),
            dict(ops["transcendental"]),
            sum(ops.get("other", {}).values()),
        )
        if e["name"] in m4:
            mm = m4[e["name"]]
            r.m4_min, r.m4_max, r.m4_mean, r.m4_worst_input = (
                mm["min"],
                mm["max"],
                round(mm["mean"], 2),
                mm["worst_input"],
            )
        if e["name"] in estimates:
            est = estimates[e["name"]]
            r.m4_cycles = max(x.cycles for x in est)
            r.m4_cycles_wait = max(x.cycles_wait for x in est)
            r.m4_us = round(r.m4_cycles / t.clock_hz * 1e6, 3)
            r.m4_us_wait = round(r.m4_cycles_wait / t.clock_hz * 1e6, 3)
            if kind == "controller":
                r.period_s = e["sample_period_s"]
                r.period_share = round(r.m4_us * 1e-6 / r.period_s, 5)
            elif r.m4_max is not None and r.m4_worst_input is not None:
                # a function has no state: its worst input, traced, must execute what -icount counted
                # (the call beyond an empty function, whose two instructions the trace includes)
                traced = est[rows_traced.index(r.m4_worst_input)].instructions - 2
                if traced != r.m4_max:
                    problems.append(
                        f"{short}: the cycle trace executed {traced} instructions at the worst input, "
                        f"-icount counted {r.m4_max}"
                    )
        sym = e["name"] + ("_f32" if kind == "function" else "_step_f32")
        r.m4_flash_bytes = flash.get(sym)
        if e["name"] in host:
            r.host_instructions = round(host[e["name"]], 1)
        if e["name"] in ns:
            r.ns_double, r.ns_float = ns[e["name"]]
        r.limits = dict(budgets.limits.get(short, {}))
        measured = {
            "arithmetic": r.arithmetic,
            "transcendental": r.transcendental,
            "m4_instructions": r.m4_max,
            "m4_cycles": r.m4_cycles,
            "host_instructions": r.host_instructions,
        }
        for k, limit in r.limits.items():
            v = measured[k]
            r.verdicts[k] = limit_verdict(v, limit)
        rows.append(r)
    unknown = set(budgets.limits) - {r.name for r in rows}
    problems += [f"{budgets.source}: budget for '{u}', which the package does not have" for u in sorted(unknown)]
    method: dict[str, Any] = {
        "m4": f"arm-none-eabi-gcc {' '.join(M4_FLAGS)}, newlib libm; qemu-system-arm -M mps2-an386 "
        f"-icount shift={ICOUNT_SHIFT}, SysTick at {SYSTICK_HZ / 1e6:g} MHz, each call counted exactly, "
        f"minus an empty function of the same prototype",
        "host": "gcc -O2 float32 build, valgrind --tool=callgrind inclusive Ir / calls (mean over the sweep)",
        "cycles": f"estimated from QEMU's executed-instruction trace with the Cortex-M4 TRM's timings "
        f"(modelgen.verify.cycles), zero-wait-state memory, worst over {len(rows_traced)} traced inputs "
        f"(each function's instruction-worst and the sweep's first {TRACED_FIRST})",
    }
    method["tools"] = tools
    # the deterministic counts depend only on what the key hashes: a second measurement of the same
    # package with the same harness and tools is read back, and the report says so
    method["counts"] = (
        f"reused from an earlier measurement of the same package, harness and tools (cache {key[:12]})"
        if stored is not None
        else f"measured in this run (cache {key[:12]})"
    )
    return BudgetReport(robot.name, str(package), budgets.source, asdict(t), method, calibration, rows, problems)


def _counts_key(package: Path, harness: str, target: dict, tools: dict[str, str]) -> str:
    """The hash of everything the deterministic counts depend on: every file of the package, the
    rendered harness, the target's settings, the tools' versions, and the measuring code and the
    harness files it ships (this module, the cycle model, templates/bare_metal)."""
    from modelgen.verify import cycles

    h = hashlib.sha256()
    for path in sorted(p for p in package.rglob("*") if p.is_file()):
        h.update(path.relative_to(package).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    h.update(harness.encode() + b"\0" + json.dumps([target, tools], sort_keys=True, default=str).encode())
    for source in (Path(__file__), Path(cycles.__file__)):
        h.update(source.read_bytes())
    for name in ("budget_main.c.j2", "link.ld.j2", "startup.c.j2"):
        h.update(resource("bare_metal", name).read_bytes())
    return h.hexdigest()


def _stored_counts(key: str) -> tuple | None:
    """The counts stored under ``key``, or None (absent, or unreadable: then measured again)."""
    from modelgen.fileio import stored_value

    data = stored_value("budget-counts", key)
    return data if isinstance(data, tuple) and len(data) == 8 else None


def _store_counts(key: str, counts: tuple) -> None:
    from modelgen.fileio import store_value

    store_value("budget-counts", key, counts)


def tool_versions() -> dict[str, str]:
    out = {}
    for tool in ("arm-none-eabi-gcc", "qemu-system-arm", "gcc", "valgrind"):
        path = _tool(tool)
        if path:
            first = _run([path, "--version"]).stdout.splitlines()
            out[tool] = first[0].strip() if first else "?"
    return out
