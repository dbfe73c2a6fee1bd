"""Timing budgets: deterministic instruction counts of the generated C, gated against the data file.

The Cortex-M4F counts come from the float32 build under qemu-system-arm (-icount, SysTick); they
are checked against a second, independent count (QEMU's per-instruction execution log) for a
branch-free function, against the static operation counts, and for repeatability.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import tomllib
from dataclasses import asdict
from pathlib import Path

import pytest
from codegen_support import GENERATED, MEASURED, need

import modelgen.description
from modelgen.description import load_budgets
from modelgen.errors import ModelgenError
from modelgen.verify.budgets import measure, measure_m4, render_harness, tightened_budgets

BUILTIN_DIR = Path(modelgen.description.__file__).parent / "robots"


@pytest.fixture(scope="module")
def tools():
    for t in ("arm-none-eabi-gcc", "qemu-system-arm", "valgrind"):
        need(t)


@pytest.fixture(scope="module")
def report(tools, sprinta):
    return measure(sprinta, GENERATED / "sprinta", with_ns=False)


def _limits():
    data = tomllib.loads((BUILTIN_DIR / "sprinta.budgets.toml").read_text())
    return [
        (name, measure_name, limit)
        for section in ("functions", "controllers")
        for name, table in data.get(section, {}).items()
        for measure_name, limit in table.items()
    ]


def test_m4_counting_method_measures_a_known_block_exactly(report):
    assert report.calibration == 1000
    assert not report.problems, report.problems


@pytest.mark.parametrize("name,measure_name,limit", _limits(), ids=[f"{a}-{b}" for a, b, _ in _limits()])
def test_budget(report, name, measure_name, limit):
    row = report.row(name)
    value = {
        "arithmetic": row.arithmetic,
        "transcendental": row.transcendental,
        "m4_instructions": row.m4_max,
        "m4_cycles": row.m4_cycles,
        "host_instructions": row.host_instructions,
    }[measure_name]
    MEASURED.append(f"sprinta {name}: {measure_name} = {value} (budget {limit})")
    assert value is not None, f"{name}: {measure_name} was not measured"
    assert value <= limit, f"{name}: {measure_name} = {value} exceeds its budget {limit}"


def test_issue_budgets_are_met(report):
    """The issue's initial budgets, whatever the data file's tightened ones say."""
    for name, limit in (("inverse_dynamics", 800), ("controller2_simplified", 600), ("controller2_full", 1500)):
        value = report.row(name).m4_max
        MEASURED.append(f"sprinta {name}: Cortex-M4F worst case {value} instructions (issue budget {limit})")
        assert value < limit


def test_every_function_and_step_is_measured_everywhere(report):
    for r in report.rows:
        assert r.m4_max is not None and r.m4_min is not None, r.name
        assert r.host_instructions is not None and r.host_instructions > 0, r.name
        assert r.m4_flash_bytes and r.m4_flash_bytes > 0, r.name
        # every arithmetic operation needs at least one instruction
        assert r.m4_min >= r.arithmetic, (r.name, r.m4_min, r.arithmetic)
        assert r.m4_min <= r.m4_mean <= r.m4_max
        if r.kind == "controller":
            assert 0 < r.period_share < 1


def test_branch_free_functions_cost_the_same_for_every_input(report):
    for name in (
        "simplified_eq96_inverse_dynamics",
        "simplified_constant_m_inverse_dynamics",
        "simplified_constant_mc_inverse_dynamics",
    ):
        r = report.row(name)
        assert r.m4_min == r.m4_max, name


def test_microseconds_follow_from_the_estimated_cycles_and_the_clock(report):
    t = report.target
    for r in report.rows:
        assert r.m4_us == pytest.approx(r.m4_cycles / t["clock_hz"] * 1e6, abs=1e-3)
        assert r.m4_us_wait == pytest.approx(r.m4_cycles_wait / t["clock_hz"] * 1e6, abs=1e-3)
        # every instruction takes at least a cycle, and wait states only add
        assert r.m4_max <= r.m4_cycles < r.m4_cycles_wait, r.name
    r = report.row("controller2_simplified")
    assert r.period_share == pytest.approx(r.m4_us * 1e-6 / 0.0015, abs=1e-5)
    MEASURED.append(
        f"sprinta: estimated Cortex-M4 cycles (zero wait / {t['flash_wait_states']} wait states) and us at "
        f"{t['clock_hz'] / 1e6:g} MHz: "
        + "; ".join(
            f"{n} {report.row(n).m4_cycles} / {report.row(n).m4_cycles_wait}, {report.row(n).m4_us:.2f} us"
            for n in ("inverse_dynamics", "controller2_simplified", "controller2_full", "pid")
        )
    )


def test_m4_counts_are_repeatable(tools, sprinta, tmp_path):
    manifest = json.loads((GENERATED / "sprinta" / "manifest.json").read_text())
    harness = render_harness(sprinta, manifest, 32, 9)
    a = measure_m4(GENERATED / "sprinta", harness, tmp_path / "a")[0]
    b = measure_m4(GENERATED / "sprinta", harness, tmp_path / "b")[0]
    assert a == b and len(a) == len(manifest["functions"]) + len(manifest["controllers"])


def test_m4_count_agrees_with_qemus_instruction_log(tools, sprinta, tmp_path):
    """Independent count: QEMU one instruction per block with -d exec logs every executed PC; the
    PCs inside a branch-free function, per call, are its instructions. The SysTick method counts
    them minus the 2 of the empty function it subtracts."""
    manifest = json.loads((GENERATED / "sprinta" / "manifest.json").read_text())
    one = {
        "robot": manifest["robot"],
        "functions": [f for f in manifest["functions"] if f["name"].endswith("_eq96_inverse_dynamics")],
    }
    calls = 3
    counts, _, _, problems = measure_m4(GENERATED / "sprinta", render_harness(sprinta, one, calls, 4), tmp_path)
    assert not problems
    systick = counts[one["functions"][0]["name"]]
    elf = tmp_path / "budget.elf"
    nm = subprocess.run(["arm-none-eabi-nm", "-S", str(elf)], capture_output=True, text=True, check=True).stdout
    sym = one["functions"][0]["name"] + "_f32"
    addr, size = next(
        (int(p[0], 16), int(p[1], 16)) for p in (ln.split() for ln in nm.splitlines()) if len(p) == 4 and p[3] == sym
    )
    log = tmp_path / "exec.log"
    subprocess.run(
        [
            "qemu-system-arm",
            "-M",
            "mps2-an386",
            "-cpu",
            "cortex-m4",
            "-nographic",
            "-monitor",
            "none",
            "-serial",
            "none",
            "-semihosting-config",
            "enable=on,target=native",
            "-singlestep",
            "-d",
            "exec,nochain",
            "-D",
            str(log),
            "-kernel",
            str(elf),
        ],
        capture_output=True,
        check=True,
        timeout=120,
    )
    pcs = [int(m.group(1), 16) for m in re.finditer(r"\[[0-9a-f]+/([0-9a-f]+)/", log.read_text())]
    inside = sum(1 for pc in pcs if addr <= pc < addr + size)
    MEASURED.append(f"{sym}: SysTick method {systick['max']} + 2, execution log {inside / calls:g} per call")
    assert inside == calls * (systick["max"] + 2)
    assert systick["min"] == systick["max"]


def test_a_budget_that_is_exceeded_fails_the_command(tools, tmp_path):
    text = (BUILTIN_DIR / "sprinta.budgets.toml").read_text()
    head, tail = text.split("[controllers.controller2_simplified]")
    text = (
        head
        + "[controllers.controller2_simplified]"
        + re.sub(r"m4_instructions = \d+", "m4_instructions = 100", tail, count=1)
    )
    assert "m4_instructions = 100" in text
    path = tmp_path / "tight.budgets.toml"
    path.write_text(text)
    out = tmp_path / "b.json"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "modelgen.cli",
            "budget",
            "sprinta",
            "--package",
            str(GENERATED / "sprinta"),
            "--budgets",
            str(path),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 1, proc.stderr
    assert "FAIL" in proc.stdout and "BUDGET CHECK FAILED" in proc.stdout
    data = json.loads(out.read_text())
    assert data["passed"] is False
    row = next(r for r in data["rows"] if r["name"] == "controller2_simplified")
    assert row["verdicts"]["m4_instructions"].startswith("FAIL")


@pytest.mark.parametrize(
    "text,field",
    [
        ("[functions.inverse_dynamics]\narithmetic = 300\n", "target"),
        ("[target]\nclock_hz = 1\n", "target.flash_wait_states"),
        ("[target]\nclock_hz = 1\ncycles_per_instruction = 1.3\n", "target.cycles_per_instruction"),
        (
            (BUILTIN_DIR / "sprinta.budgets.toml").read_text() + "\n[functions.extra]\nm4_seconds = 3\n",
            "functions.extra.m4_seconds",
        ),
        (
            (BUILTIN_DIR / "sprinta.budgets.toml").read_text() + "\n[functions.extra]\narithmetic = -1\n",
            "functions.extra.arithmetic",
        ),
    ],
    ids=["no-target", "target-incomplete", "old-cpi-field", "unknown-measure", "negative-limit"],
)
def test_bad_budget_file_is_a_clear_error(sprinta, tmp_path, text, field):
    path = tmp_path / "b.toml"
    path.write_text(text)
    with pytest.raises(ModelgenError) as info:
        load_budgets(sprinta, path)
    assert str(info.value).startswith(f"{path}: {field}: "), str(info.value)


def test_tightened_budget_file_round_trips_and_bounds_the_measurement(report, sprinta, tmp_path):
    path = tmp_path / "t.budgets.toml"
    path.write_text(tightened_budgets(report))
    b = load_budgets(sprinta, path)
    assert b.target.clock_hz == report.target["clock_hz"]
    for r in report.rows:
        lim = b.limits[r.name]
        assert lim["arithmetic"] == r.arithmetic and lim["transcendental"] == r.transcendental
        assert r.m4_max <= lim["m4_instructions"] <= r.m4_max * 1.03 + 1
        assert r.host_instructions <= lim["host_instructions"] <= r.host_instructions * 1.2 + 1


def test_a_budget_check_without_limits_says_not_gated():
    """Nothing to compare with is reported as such, never as a pass (issue 22: "timing budgets: pass,
    0 limits" and "All budgets met" for a robot without a budget file)."""
    from modelgen.verify.budgets import BudgetReport, Row

    def report(verdicts):
        row = Row("function", "inverse_dynamics", "x_inverse_dynamics", 10, 0, {}, 0, verdicts=verdicts)
        return BudgetReport("x", "pkg", "x.budgets.toml (absent)", {}, {}, None, [row], [])

    empty = report({})
    assert empty.passed and empty.limits_checked == 0
    assert empty.verdict_text().startswith("Not gated: x.budgets.toml (absent) gives no limit")
    gated = report({"m4_instructions": "pass", "arithmetic": "pass"})
    assert gated.limits_checked == 2 and gated.verdict_text() == "All 2 timing budgets met (x.budgets.toml (absent))."
    failed = report({"m4_instructions": "FAIL (700 > 600)"})
    failed.problems.append("inverse_dynamics: m4_instructions over")
    assert not failed.passed and failed.verdict_text().startswith("BUDGET CHECK FAILED")


def test_a_second_measurement_of_the_same_package_reuses_the_counts_and_says_so(tools, planar2, tmp_path, monkeypatch):
    """Issue 25: the deterministic counts (QEMU, callgrind) of a package are stored under the hash of
    everything they depend on; measuring the same package again reads them back (equal, and the
    report says they were reused), and any change to the package measures again."""
    import shutil

    from modelgen.verify.budgets import _counts_key

    monkeypatch.setenv("MODELGEN_CACHE", str(tmp_path / "cache"))
    first = measure(planar2, GENERATED / "planar2", with_ns=False)
    second = measure(planar2, GENERATED / "planar2", with_ns=False)
    assert first.method["counts"].startswith("measured in this run")
    assert second.method["counts"].startswith("reused from an earlier measurement")
    assert [asdict(r) for r in first.rows] == [
        asdict(r) for r in second.rows
    ] and first.calibration == second.calibration
    pkg = tmp_path / "pkg"
    shutil.copytree(GENERATED / "planar2", pkg)
    harness, target, tools_seen = "h", {"t": 1}, {"gcc": "x"}
    key = _counts_key(pkg, harness, target, tools_seen)
    (pkg / "planar2.c").write_text((pkg / "planar2.c").read_text() + "\n/* a changed byte */\n")
    assert _counts_key(pkg, harness, target, tools_seen) != key
    assert _counts_key(pkg, harness, target, {"gcc": "y"}) != _counts_key(pkg, harness, target, tools_seen)


def test_the_estimated_cycles_are_gated_like_the_instructions(tools, planar2, tmp_path):
    """Issue 25: a budget file's m4_cycles limit is a gate: the committed limits pass, and a limit
    one cycle below the estimate fails that row with a verdict naming the measure."""
    budgets = load_budgets(planar2)
    name = next(n for n, limits in budgets.limits.items() if "m4_cycles" in limits)
    report = measure(planar2, GENERATED / "planar2", budgets, with_ns=False)
    row = report.row(name)
    assert row.verdicts["m4_cycles"] == "pass" and row.m4_cycles is not None
    limit = budgets.limits[name]["m4_cycles"]
    text = (BUILTIN_DIR / "planar2.budgets.toml").read_text()
    section = text.index(f"[functions.{name}]" if f"[functions.{name}]" in text else f"[controllers.{name}]")
    at = text.index(f"m4_cycles = {limit}", section)
    tight = tmp_path / "planar2.budgets.toml"
    tight.write_text(text[:at] + f"m4_cycles = {row.m4_cycles - 1}" + text[at + len(f"m4_cycles = {limit}") :])
    failing = measure(planar2, GENERATED / "planar2", load_budgets(planar2, tight), with_ns=False)
    assert failing.row(name).verdicts["m4_cycles"].startswith("FAIL") and not failing.passed
