"""Instruction counts of a generated package on every firmware target (modelgen/description/targets).

The same budget harness as the default target's gated measurement (modelgen.verify.budgets),
rendered for each target and each precision it builds, cross-compiled with the target's flags,
linked with the start-up code and linker script rendered from its memory map and run on its QEMU
machine with ``-icount``: each call counted exactly, the 1,000-instruction block as the method's
self-check. Cycles only where the target has a cycle model (the Cortex-M4's timings); elsewhere the
table says "not modelled" and gives no assumed cycles per instruction. Microseconds and the share
of the sample period use the target's typical clock (stated), or the robot's board clock from its
budget file on the default target.
"""

from __future__ import annotations

import json
import re
import tempfile
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from modelgen.codegen.printer import TARGETS as BUILDS
from modelgen.description import DEFAULT_TARGET, Budgets, FirmwareTarget, Robot, firmware_target, load_budgets
from modelgen.errors import ModelgenError
from modelgen.verify.budgets import (
    ICOUNT_SHIFT,
    _counts_key,
    _store_counts,
    _stored_counts,
    compile_host_harness,
    count_on_target,
    harness_source,
    limit_verdict,
    report_json,
    sweep_inputs,
    tool_versions,
)
from modelgen.verify.cycles import TIMING_MODELS

LIBC = {"arm-m": "newlib", "riscv32": "picolibc"}  # the C library (libm) each architecture links


@dataclass
class TargetRow:
    kind: str  # function | controller
    name: str  # short name
    precision: str  # float | double
    instructions_min: int
    instructions_max: int
    instructions_mean: float
    worst_input: int
    flash_bytes: int | None
    cycles: int | None  # estimated at zero wait states, where the target has a cycle model
    us: float | None  # cycles at the clock, or None
    period_s: float | None
    period_share: float | None  # us / sample period (controllers with a cycle model)
    period_share_at_least: float | None  # without cycles: instructions / issue width / clock / period
    limits: dict[str, int] = field(default_factory=dict)  # the budget file's [targets.NAME] limits
    verdicts: dict[str, str] = field(default_factory=dict)  # measure -> "pass" | "FAIL (...)" | "not measured"


def _verdict_cell(r: TargetRow) -> str:
    if not r.verdicts:
        return "-"
    bad = [f"{k} {v}" for k, v in r.verdicts.items() if v != "pass"]
    return "; ".join(bad) if bad else "pass"


@dataclass
class TargetReport:
    robot: str
    target: str
    summary: str
    clock_hz: int
    clock_source: str
    cycle_model: str  # the model's name, or why there is none
    method: dict[str, str]
    calibration: dict[str, int | None]  # precision -> the 1,000-instruction block's count
    rows: list[TargetRow] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        """Every precision measured, the counting self-check exact and every limit of the budget
        file's [targets.NAME] met (none given: not gated)."""
        verdicts = (v for r in self.rows for v in r.verdicts.values())
        return (
            not self.problems
            and all(c == 1000 for c in self.calibration.values())
            and all(v == "pass" for v in verdicts)
        )

    @property
    def limits_checked(self) -> int:
        return sum(len(r.verdicts) for r in self.rows)

    def verdict_text(self) -> str:
        if self.limits_checked == 0:
            return f"not gated on this target: the budget file has no [targets.{self.target}] limits"
        failed = [f"{r.name} ({r.precision}) {k} {v}" for r in self.rows for k, v in r.verdicts.items() if v != "pass"]
        return f"{self.limits_checked - len(failed)} of {self.limits_checked} limits met" + (
            f"; BUDGET CHECK FAILED: {'; '.join(failed)}" if failed else ""
        )

    def find(self, name: str, precision: str = "float") -> TargetRow | None:
        return next((r for r in self.rows if r.name == name and r.precision == precision), None)

    def to_json(self) -> str:
        return report_json(self)

    def table(self) -> str:
        head = (
            f"{'function / controller step':40s} {'build':6s} {'instr max':>9s} {'mean':>9s} {'cycles':>7s} "
            f"{'us':>8s} {'% Ts':>6s} {'flash B':>7s}  verdict"
        )
        lines = [f"{self.target}: {self.summary}", head, "-" * len(head)]
        fmt = lambda v, f: "-" if v is None else format(v, f)  # noqa: E731
        for r in self.rows:
            share = None if r.period_share is None else 100 * r.period_share
            if share is None and r.period_share_at_least is not None:
                share = 100 * r.period_share_at_least  # a lower bound: no cycle model
            lines.append(
                f"{r.name:40s} {r.precision:6s} {r.instructions_max:9d} {r.instructions_mean:9.1f} "
                f"{fmt(r.cycles, 'd'):>7s} {fmt(r.us, '.2f'):>8s} {fmt(share, '.2f'):>6s} "
                f"{fmt(r.flash_bytes, 'd'):>7s}  {_verdict_cell(r)}"
            )
        lines.append("")
        lines.append(f"instructions: {self.method['instructions']}")
        lines.append(f"cycles: {self.cycle_model}")
        lines.append(
            f"us and % Ts at {self.clock_hz / 1e6:g} MHz ({self.clock_source}); without cycles % Ts is a lower "
            "bound (instructions / issue width)"
        )
        lines.append(f"budgets: {self.verdict_text()}")
        for precision, c in self.calibration.items():
            lines.append(f"counting self-check ({precision} build): a 1000-instruction block measured {c}")
        for p in self.problems:
            lines.append(f"problem: {p}")
        return "\n".join(lines)


def _counts(
    robot: Robot,
    package: Path,
    manifest: dict,
    target: FirmwareTarget,
    precision: str,
    budgets: Budgets,
    work: Path,
    with_cycles: bool,
) -> tuple[dict, int | None, dict, list[str], dict[str, list], list[int]]:
    t = budgets.target
    sweep = sweep_inputs(robot, t.sweep_count, t.seed)
    harness = harness_source(robot.name, manifest, sweep, t.sweep_count, target, precision)
    settings = {"target": target.table.model_dump(), "precision": precision, "cycles": with_cycles}
    key = _counts_key(package, harness, settings, tool_versions())
    stored = _stored_counts(key)
    if stored is not None:
        return stored[:6]
    # the default target traces the sweep's first inputs beside each entry's worst (as measure()
    # does); elsewhere the worst alone: a soft-float trace is 30 times longer
    traced = "none" if not with_cycles else ("sweep" if target.name == DEFAULT_TARGET else "worst")
    m4, calibration, flash, problems, estimates, rows = count_on_target(
        package, manifest, sweep, harness, work / precision, t.flash_wait_states, target, precision, traced
    )
    if m4 and not problems:
        _store_counts(key, (m4, calibration, flash, problems, estimates, rows, {}, []))
    return m4, calibration, flash, problems, estimates, rows


def measure_target(
    robot: Robot,
    package: Path,
    target: FirmwareTarget,
    budgets: Budgets | None = None,
    progress: Callable[[str], None] | None = None,
    with_cycles: bool = True,
) -> TargetReport:
    """Instructions (and cycles where modelled, unless ``with_cycles`` is false) of every function
    and controller step of the package on ``target``, for each precision the target builds."""
    budgets = budgets or load_budgets(robot)
    manifest_path = Path(package) / "manifest.json"
    if not manifest_path.exists():
        raise ModelgenError(f"{package}: not a generated package (no manifest.json)")
    manifest = json.loads(manifest_path.read_text())
    prefix = manifest["robot"] + "_"
    tt = target.table
    # the budget file's [target] is the default target's board (or modelgen's generic M4F without one)
    default_board = target.name == DEFAULT_TARGET
    clock = int(budgets.target.clock_hz) if default_board else tt.clock_hz
    report = TargetReport(
        robot.name,
        target.name,
        tt.summary,
        clock,
        f"the board of {budgets.source}" if default_board else tt.clock_source,
        f"{TIMING_MODELS[tt.cycle_model].source}, over QEMU's executed-instruction trace "
        "(modelgen.verify.cycles), zero wait states"
        if target.has_cycle_model and with_cycles
        else (f"not modelled: {tt.cycle_model_note}" if not target.has_cycle_model else "not asked for"),
        {
            "instructions": f"{tt.compiler} {' '.join(target.flags)}, {LIBC[tt.architecture]}; {target.qemu} "
            f"{' '.join(target.qemu_machine)} -icount shift={ICOUNT_SHIFT}, each call counted exactly, minus an "
            f"empty function of the same prototype; worst over {budgets.target.sweep_count} inputs",
        },
        {},
    )
    say = progress or (lambda msg: None)
    entries = [("function", f) for f in manifest["functions"]] + [
        ("controller", c) for c in manifest.get("controllers", [])
    ]
    limits = budgets.target_limits.get(target.name, {})
    with tempfile.TemporaryDirectory(prefix=f"modelgen-{target.name}-") as tmp:
        for precision in tt.precisions:
            say(f"{target.name}: counting the {precision} build under {target.qemu} {' '.join(target.qemu_machine)}")
            m4, calibration, flash, problems, estimates, _ = _counts(
                robot, Path(package), manifest, target, precision, budgets, Path(tmp), with_cycles
            )
            report.calibration[precision] = calibration
            report.problems += [f"{precision} build: {p}" for p in problems]
            suffix = BUILDS[precision].suffix
            for kind, e in entries:
                m = m4.get(e["name"])
                if m is None:
                    continue
                est = estimates.get(e["name"])
                cycles = max(x.cycles for x in est) if est else None
                us = None if cycles is None else round(cycles / clock * 1e6, 3)
                period = e.get("sample_period_s") if kind == "controller" else None
                sym = e["name"] + (suffix if kind == "function" else f"_step{suffix}")
                report.rows.append(
                    TargetRow(
                        kind,
                        e["name"][len(prefix) :],
                        precision,
                        m["min"],
                        m["max"],
                        round(m["mean"], 2),
                        m["worst_input"],
                        flash.get(sym),
                        cycles,
                        us,
                        period,
                        None if us is None or not period else round(us * 1e-6 / period, 5),
                        None
                        if cycles is not None or not period
                        else round(m["max"] / tt.issue_width / clock / period, 5),
                    )
                )
                row = report.rows[-1]
                row.limits = dict(limits.get((row.name, precision), {}))
                measured = {"instructions": row.instructions_max, "cycles": row.cycles}
                row.verdicts = {k: limit_verdict(measured[k], limit) for k, limit in row.limits.items()}
    unknown = sorted({f"{n} ({p})" for n, p in limits} - {f"{r.name} ({r.precision})" for r in report.rows})
    report.problems += [
        f"{budgets.source}: [targets.{target.name}] limit for {u}, which was not measured" for u in unknown
    ]
    return report


DUMP_LINE = re.compile(r"^(\S+) ([0-9a-f]{8}) (\d)((?: [0-9a-f]+)*)$")


def _dump_lines(text: str) -> dict[tuple[str, int], tuple[int, list[str]]]:
    out = {}
    for line in text.splitlines():
        m = DUMP_LINE.match(line.strip())
        if m:
            out[(m.group(1), int(m.group(2), 16))] = (int(m.group(3)), m.group(4).split())
    return out


def _ordered(word: str) -> int:
    """The bits of an IEEE value (hex) as an integer that orders like the value (-0 == +0)."""
    bits, top = int(word, 16), 1 << (4 * len(word) - 1)
    return top - bits if bits & top else top + bits


def _ulps(a: tuple[int, list[str]], b: tuple[int, list[str]]) -> int:
    """Units in the last place between two results, output by output (status differing: huge)."""
    if a[0] != b[0] or len(a[1]) != len(b[1]):
        return 2**63
    return max(abs(_ordered(x) - _ordered(y)) for x, y in zip(a[1], b[1]))


@dataclass
class OutputComparison:
    """Every call of every function and controller step on the target and on the host, same inputs."""

    target: str
    precision: str
    calls: int  # compared (entry, input) pairs
    identical: int  # status and every output bit equal
    differing: dict[str, int]  # entry -> calls whose bits differ
    max_ulps: dict[str, int]  # entry -> the largest difference in units of the last place among them
    missing: list[str]  # entries the target or the host did not report
    problems: list[str]


def compare_outputs(
    robot: Robot, package: Path, target: FirmwareTarget, precision: str, count: int, work: Path
) -> OutputComparison:
    """Run the budget harness in dump mode on ``target`` under QEMU and on the host (gcc -O2
    -std=c99, the package's sources of the same precision), over the first ``count`` sweep inputs,
    and compare every status and output bit for bit."""
    from modelgen.verify.budgets import _run, _tool, cross_compile_harness
    from modelgen.verify.cycles import run_semihosting  # at call time: a test replaces it

    manifest = json.loads((Path(package) / "manifest.json").read_text())
    budgets = load_budgets(robot)
    sweep = {k: v[:count] for k, v in sweep_inputs(robot, budgets.target.sweep_count, budgets.target.seed).items()}
    harness = harness_source(robot.name, manifest, sweep, count, target, precision, dump=True)
    result = OutputComparison(target.name, precision, 0, 0, {}, {}, [], [])
    cc, qemu = _tool(target.table.compiler), _tool(target.qemu)
    if cc is None or qemu is None:
        result.problems.append(target.compiler_missing if cc is None else target.emulator_missing)
        return result
    elf, error = cross_compile_harness(
        cc, package, harness, "budget_main.c", work / "target", ("-DMODELGEN_M4",), target, precision
    )
    if error:
        result.problems.append(f"cross-compiling the dump harness failed: {error}")
        return result
    _, on_target = run_semihosting(qemu, elf, work / "target" / "out.txt", (), machine=target.qemu_machine)
    exe, error = compile_host_harness(package, harness, work / "host", "dump", precision, ("-fno-math-errno",))
    if error:
        result.problems.append(f"compiling the host dump harness failed: {error}")
        return result
    on_host = _run([str(exe)]).stdout
    t, h = _dump_lines(on_target), _dump_lines(on_host)
    entries = {k[0] for k in t} | {k[0] for k in h}
    result.missing = sorted(e for e in entries if not any(k[0] == e for k in t) or not any(k[0] == e for k in h))
    for key in sorted(set(t) & set(h)):
        result.calls += 1
        if t[key] == h[key]:
            result.identical += 1
        else:
            result.differing[key[0]] = result.differing.get(key[0], 0) + 1
            result.max_ulps[key[0]] = max(result.max_ulps.get(key[0], 0), _ulps(t[key], h[key]))
    if not t:
        result.problems.append(f"the target printed no results: {on_target[:300]!r}")
    return result


def measure_targets(
    robot: Robot,
    package: Path,
    names: list[str],
    budgets: Budgets | None = None,
    progress: Callable[[str], None] | None = None,
    with_cycles: bool = True,
) -> list[TargetReport]:
    """measure_target on each named target, two QEMU runs at a time (separate processes: the
    counts do not depend on what else runs)."""
    resolved = [firmware_target(n) for n in names]
    with ThreadPoolExecutor(2) as pool:
        futures = [pool.submit(measure_target, robot, package, t, budgets, progress, with_cycles) for t in resolved]
        return [f.result() for f in futures]


__all__ = ["OutputComparison", "TargetReport", "TargetRow", "compare_outputs", "measure_target", "measure_targets"]
