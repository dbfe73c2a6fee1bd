"""Firmware targets as data (modelgen/description/targets): for every target, the package cross-compiles
with strict warnings and its firmware example closes the loop under QEMU, the budget harness counts a
block of exactly 1,000 instructions as 1,000, every function and controller step computes on the
target what the host's build of the same precision computes (bit for bit; the one exception is libm's
double atan2, newlib's against glibc's, within a stated ulp), and PIL of Controller 2 matches the host
loop on every board (the Arm M profile's and RISC-V's). The default target's files are the ones committed."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from codegen_support import GENERATED, STRICT, need

from modelgen import api
from modelgen.cli import main
from modelgen.codegen.board import linker_script, linker_script_name, startup_source
from modelgen.description import DEFAULT_TARGET, firmware_target, targets
from modelgen.errors import ModelgenError
from modelgen.verify.budgets import package_sources
from modelgen.verify.cycles import TIMING_MODELS
from modelgen.verify.target_budgets import compare_outputs, measure_target

HOOKS = Path(__file__).parent / "data" / "firmware_hooks.c"
NAMES = list(targets())
# newlib's atan2 and atan2f (fdlibm: error below 1 ulp) against glibc's differ by at most 1 ulp (the
# SPRINTA's float joint angles at 1 of 16 inputs, since their closed form takes sqrt(1/d)); every
# other result of every target is bit for bit the host's
ATAN2_ULPS = 1


def need_tools(t):
    """The target's cross-compiler and emulator (skipped without them on a developer's machine)."""
    return need(t.table.compiler), need(t.qemu)


def test_the_registry_holds_the_issue_targets_with_the_m4f_first():
    assert NAMES[0] == DEFAULT_TARGET == "cortex-m4f"
    assert {"cortex-m4f", "cortex-m7-dp", "cortex-m33", "cortex-m3", "cortex-m0", "riscv32-imafc"} <= set(NAMES)
    rv = targets()["riscv32-imafc"]
    assert rv.is_riscv and rv.qemu == "qemu-system-riscv32" and rv.tool("nm") == "riscv64-unknown-elf-nm"
    fpus = {n: t.table.fpu for n, t in targets().items()}
    assert fpus["cortex-m7-dp"] == "double" and fpus["cortex-m3"] == fpus["cortex-m0"] == "none"
    assert "double" in targets()["cortex-m7-dp"].table.precisions
    # a cycle model only where one exists; elsewhere the reason, never an assumed CPI
    for t in targets().values():
        assert t.has_cycle_model == (t.table.cycle_model in TIMING_MODELS)
        assert t.has_cycle_model or t.table.cycle_model_note


def test_an_unknown_target_is_a_clear_error():
    with pytest.raises(ModelgenError, match="cortex-m4f") as err:
        firmware_target("cortex-m44")
    assert "did you mean" in str(err.value)
    result = CliRunner().invoke(main, ["generate", "planar2", "--target", "cortex-m9"])
    assert result.exit_code == 2 and "cortex-m9" in result.output and "Traceback" not in result.output


def test_the_default_targets_board_files_are_the_committed_ones():
    t = targets()[DEFAULT_TARGET]
    fw = GENERATED / "sprinta" / "firmware"
    assert startup_source(t) == (fw / "startup.c").read_text()
    assert linker_script_name(t) == "mps2_an386.ld"
    assert linker_script(t) == (fw / "mps2_an386.ld").read_text()


@pytest.fixture(scope="module")
def sprinta_derived(sprinta):
    return api.derive(sprinta), api.load_gains(sprinta)


def _package(derived_gains, name: str, folder: Path) -> Path:
    derived, gains = derived_gains
    return api.write_package(api.generate(derived, gains, target=name), folder / name)


@pytest.mark.parametrize("name", NAMES)
def test_the_package_for_each_target_cross_compiles_with_strict_warnings(sprinta_derived, tmp_path, name):
    t = targets()[name]
    cc = need(t.table.compiler)
    pkg = _package(sprinta_derived, name, tmp_path)
    if name == DEFAULT_TARGET:  # the default's package is the committed one, byte for byte
        from codegen_support import tree

        assert tree(pkg) == tree(GENERATED / "sprinta")
    makefile = (pkg / "Makefile").read_text()
    assert f"FIRMWARE_ARCH ?= {' '.join(t.processor_flags)}" in makefile and f"FIRMWARE_CC ?= {cc}" in makefile
    assert f"firmware/{linker_script_name(t)}" in makefile
    for precision in t.table.precisions:
        for src in package_sources(pkg, precision):
            extra = ["-Wfloat-conversion"] if precision == "float" else []
            proc = subprocess.run(
                [cc, *STRICT, *t.flags, *extra, f"-I{pkg}", "-c", src, "-o", str(tmp_path / "x.o")],
                capture_output=True,
                text=True,
            )
            assert proc.returncode == 0 and not proc.stderr, (name, src, proc.stderr[:2000])


@pytest.mark.parametrize("name", NAMES)
def test_the_firmware_example_closes_the_loop_on_each_target(sprinta_derived, tmp_path, name):
    t = targets()[name]
    _, qemu = need_tools(t)
    pkg = _package(sprinta_derived, name, tmp_path)
    # what paces the samples on QEMU's board: SysTick counts the processor clock, RISC-V's machine
    # timer its own rate
    clock = f"TIMER_HZ={t.table.emulator.timer_hz}" if t.is_riscv else f"CORE_HZ={t.table.emulator.systick_hz}"
    subprocess.run(
        ["make", "-s", "-C", str(pkg), "firmware", f"FIRMWARE_EXTRA={HOOKS}", clock],
        check=True,
        capture_output=True,
        text=True,
    )
    proc = subprocess.run(
        [qemu, *t.qemu_machine, "-nographic", "-monitor", "none", "-serial", "none", "-semihosting-config",
         "enable=on,target=native", "-icount", "shift=3,sleep=off", "-kernel", str(pkg / "firmware" / "firmware.elf")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    out = proc.stdout + proc.stderr
    m = re.search(r"samples (\d+) error_at_150_urad (-?\d+) error_end_urad (-?\d+) max_command (\d+)", out)
    assert m, (name, out)
    samples, at_ramp_end, at_end, max_command = map(int, m.groups())
    assert samples == 300 and at_end < 0.25 * at_ramp_end and 0 < max_command <= 2047, (name, m.groups())


@pytest.mark.parametrize("name", NAMES)
def test_the_budget_harness_counts_exactly_on_each_target(planar2, name):
    t = targets()[name]
    need_tools(t)
    # cycles off: a soft-float trace takes minutes (test_cycles checks each cycle model on hand counts,
    # test_budgets the default target's on the whole package)
    report = measure_target(planar2, GENERATED / "planar2", t, with_cycles=False)
    assert report.calibration == {p: 1000 for p in t.table.precisions}, report.problems
    assert report.passed, report.problems
    manifest = json.loads((GENERATED / "planar2" / "manifest.json").read_text())
    n_entries = len(manifest["functions"]) + len(manifest["controllers"])
    assert len(report.rows) == n_entries * len(t.table.precisions)
    for r in report.rows:
        assert 0 < r.instructions_min <= r.instructions_mean <= r.instructions_max
        assert r.cycles is None
    assert ("not modelled" if not t.has_cycle_model else "not asked for") in report.table()


@pytest.mark.parametrize("name", NAMES)
def test_every_function_computes_on_the_target_what_the_host_computes(sprinta, tmp_path, name):
    t = targets()[name]
    need_tools(t)
    manifest = json.loads((GENERATED / "sprinta" / "manifest.json").read_text())
    with_atan2 = {f["name"] for f in manifest["functions"] if f["operations"]["transcendental"].get("atan2")}
    entries = len(manifest["functions"]) + len(manifest["controllers"])
    for precision in t.table.precisions:
        c = compare_outputs(sprinta, GENERATED / "sprinta", t, precision, 16, tmp_path / precision)
        assert not c.problems and not c.missing, (c.problems, c.missing)
        outputs = sum(len(f["outputs"]) for f in manifest["functions"]) + len(manifest["controllers"])
        assert c.calls == 16 * outputs and entries > 30
        assert {e.rsplit(".", 1)[0] for e in c.differing} <= with_atan2, (precision, c.differing)
        assert max(c.max_ulps.values(), default=0) <= ATAN2_ULPS, (precision, c.max_ulps)


def test_the_comparison_sees_a_one_bit_difference(sprinta, tmp_path, monkeypatch):
    """The host/target comparison can fail: one output bit flipped in what the target printed is
    one differing call, one ulp."""
    need("arm-none-eabi-gcc")
    need("qemu-system-arm")
    from modelgen.verify import cycles

    original = cycles.run_semihosting

    def one_bit_off(*args, **kwargs):
        proc, out = original(*args, **kwargs)
        lines = out.splitlines()
        k = next(i for i, ln in enumerate(lines) if ln.startswith("sprinta_inverse_dynamics.0 "))
        last = lines[k][-1]
        lines[k] = lines[k][:-1] + format(int(last, 16) ^ 1, "x")
        return proc, "\n".join(lines) + "\n"

    monkeypatch.setattr(cycles, "run_semihosting", one_bit_off)
    c = compare_outputs(sprinta, GENERATED / "sprinta", targets()["cortex-m3"], "float", 4, tmp_path)
    assert c.calls - c.identical == 1
    assert c.differing == {"sprinta_inverse_dynamics.0": 1} and c.max_ulps == {"sprinta_inverse_dynamics.0": 1}


PIL_TARGETS = [n for n in targets() if n != DEFAULT_TARGET]


@pytest.mark.parametrize("name", PIL_TARGETS)
def test_pil_of_controller2_on_each_target_equals_the_host_loop(sprinta_study, name):
    """tests/test_pil.py runs the default target; here every other board, the soft-float micro:bit
    (whose UART is not the CMSDK one: the harness talks through semihosting) included."""
    need_tools(targets()[name])
    from modelgen.analysis.pil import generated_step_run

    cfg = sprinta_study.comparison_config
    host = generated_step_run(sprinta_study, "controller2", "straight_line", "host-f32", "simplified", cfg)
    pil = generated_step_run(sprinta_study, "controller2", "straight_line", "pil", "simplified", cfg, target=name)
    np.testing.assert_array_equal(pil.tau, host.tau)
    np.testing.assert_array_equal(pil.q, host.q)
    counts = pil.metrics.pop("pil_step_instructions")
    assert counts["target"] == name and pil.metrics["provenance"]["target"] == name
    assert counts["samples"] > 1000 and 0 < counts["min"] <= counts["max"]


def test_budget_on_another_target_writes_its_table_and_says_not_gated(tmp_path):
    need("arm-none-eabi-gcc")
    need("qemu-system-arm")
    out = tmp_path / "m33.json"
    args = ["budget", "planar2", "--package", str(GENERATED / "planar2"), "--target", "cortex-m33", "--out", str(out)]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    assert "not gated on this target" in result.output and "not modelled" in result.output
    data = json.loads(out.read_text())
    assert data["target"] == "cortex-m33" and data["calibration"] == {"float": 1000} and data["passed"]
    result = CliRunner().invoke(main, ["budget", "planar2", "--target", "cortex-m3", "--write-budgets", "x.toml"])
    assert result.exit_code == 2 and "default target" in result.output and not Path("x.toml").exists()


def test_the_report_has_one_column_group_per_target_and_build(planar2):
    need("arm-none-eabi-gcc")
    need("qemu-system-arm")
    from modelgen.report.document import _targets_section

    reports = [
        measure_target(planar2, GENERATED / "planar2", targets()[n], with_cycles=False)
        for n in ("cortex-m33", "cortex-m7-dp")
    ]
    sec = _targets_section(reports)
    (table,) = sec.tables
    groups = ["cortex-m33", "cortex-m7-dp", "cortex-m7-dp double"]
    assert table.header == ["function / controller step"] + [
        f"{g} {c}" for g in groups for c in ("instr", "cycles", "% Ts")
    ]
    pid = next(r for r in table.rows if r[0] == "pid")
    m33 = reports[0].find("pid")
    assert pid[1] == str(m33.instructions_max) and pid[2] == "-" and pid[3].startswith("≥ ")
    # the bound: instructions at one per cycle (the M33 issues one at a time) over its clock and period
    assert float(pid[3][2:]) == pytest.approx(100 * m33.instructions_max / 110e6 / m33.period_s, abs=0.006)
    assert all("self-check float 1000" in t for t in sec.text[1:])


def test_budget_files_gate_other_targets_by_name(tmp_path):
    """--write-budgets with --target all writes [targets.NAME] tables; read back they gate that
    target, a limit below the measurement fails the command, and a bad table is a clear error."""
    for t in targets().values():  # --target all: every one
        need_tools(t)
    package = str(GENERATED / "planar2")
    written = tmp_path / "planar2.budgets.toml"
    args = ["budget", "planar2", "--package", package, "--target", "all", "--no-cycles"]
    result = CliRunner().invoke(main, [*args, "--write-budgets", str(written), "--out", str(tmp_path / "x")])
    assert result.exit_code == 2  # --out names one file; with all the tables go to build/ROBOT/
    here = tmp_path / "cwd"  # build/ROBOT/ is written relative to the working folder
    here.mkdir()
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(here)
        result = CliRunner().invoke(main, [*args, "--write-budgets", str(written)])
    assert result.exit_code == 0, result.output
    text = written.read_text()
    assert '[targets.cortex-m7-dp]\nprecision = "float"' in text and "[targets.cortex-m3.controllers.pid]" in text
    m3 = ["budget", "planar2", "--package", package, "--target", "cortex-m3", "--no-cycles", "--budgets", str(written)]
    result = CliRunner().invoke(main, [*m3, "--out", str(tmp_path / "m3.json")])
    assert result.exit_code == 0 and "limits met" in result.output, result.output
    measured = int(
        re.search(r"\[targets\.cortex-m3\.controllers\.pid\]\ninstructions = \d+  # measured (\d+)", text)[1]
    )
    tight = text.replace(
        "[targets.cortex-m3.controllers.pid]\ninstructions = ",
        f"[targets.cortex-m3.controllers.pid]\ninstructions = {measured - 1}  # was ",
    )
    written.write_text(tight)
    result = CliRunner().invoke(main, [*m3, "--out", str(tmp_path / "m3.json")])
    assert result.exit_code == 1 and f"FAIL ({measured} > {measured - 1})" in result.output, result.output
    for bad, field in (
        ("[targets.cortex-m9]\n", "targets.cortex-m9"),
        ("[targets.cortex-m33.functions.pid]\ncycles = 5\n", "targets.cortex-m33.functions.pid.cycles"),
        ('[targets.cortex-m3]\nprecision = "double"\n', "targets.cortex-m3.precision"),
    ):
        path = tmp_path / "bad.budgets.toml"
        path.write_text(text.split("[targets.")[0] + bad)
        result = CliRunner().invoke(main, [*m3[:-1], str(path)])
        assert result.exit_code == 2 and field in result.output and "Traceback" not in result.output, result.output


def test_a_target_file_of_ones_own_works_like_a_shipped_one(tmp_path):
    """--target PATH.toml: a user's board, validated like the shipped files; its text cannot reach C
    or the build files (each field is held to what it needs), and a bad file is a clear error."""
    need("arm-none-eabi-gcc")
    need("qemu-system-arm")
    shipped = (
        Path(__file__).resolve().parents[1] / "modelgen" / "description" / "targets" / "cortex-m33.toml"
    ).read_text()
    own = tmp_path / "my-board.toml"
    own.write_text(shipped.replace('processor = "Cortex-M33"', 'processor = "Cortex-M33 (my board)"'))
    out = tmp_path / "pkg"
    result = CliRunner().invoke(main, ["generate", "planar2", "--target", str(own), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "the bare-metal Cortex-M33 (my board) example" in (out / "Makefile").read_text()
    assert (out / "firmware" / "mps2_an505.ld").is_file()
    result = CliRunner().invoke(
        main,
        [
            "budget",
            "planar2",
            "--package",
            str(GENERATED / "planar2"),
            "--target",
            str(own),
            "--out",
            str(tmp_path / "b.json"),
        ],
    )
    assert result.exit_code == 0 and "my-board: " in result.output, result.output
    assert json.loads((tmp_path / "b.json").read_text())["calibration"] == {"float": 1000}
    for text, field in (
        (shipped.replace('processor = "Cortex-M33"', 'processor = "M33 */ int evil; /*"'), "target.processor"),
        (shipped.replace('"-mthumb"', '"-mthumb; rm -rf /"'), "target.arch_flags"),
        (shipped.replace('board = "mps2-an505"', 'board = "../../etc"'), "target.board"),
        (shipped.replace("[target.emulator]", "[target.emulatr]"), "target.emulator"),
    ):
        bad = tmp_path / "bad.toml"
        bad.write_text(text)
        result = CliRunner().invoke(main, ["generate", "planar2", "--target", str(bad), "--out", str(tmp_path / "no")])
        assert result.exit_code == 2 and field in result.output and "Traceback" not in result.output, result.output
        assert not (tmp_path / "no").exists()
    clash = tmp_path / "cortex-m3.toml"
    clash.write_text(shipped)
    result = CliRunner().invoke(main, ["generate", "planar2", "--target", str(clash), "--out", str(tmp_path / "no")])
    assert result.exit_code == 2 and "shipped target" in result.output


def test_a_riscv32_target_file_needs_its_timer_and_no_cortex_cycle_model(tmp_path):
    """What the RISC-V code paths need is checked when the file is read, naming the field."""
    from modelgen.errors import DescriptionError

    shipped = (
        Path(__file__).resolve().parents[1] / "modelgen" / "description" / "targets" / "riscv32-imafc.toml"
    ).read_text()
    for old, new, field in (
        ("timer_hz = 10_000_000", "", "timer_hz"),
        ('cycle_model = "none"', 'cycle_model = "cortex-m4"', "cycle_model"),
        ('architecture = "riscv32"', 'architecture = "riscv64"', "target.architecture"),
    ):
        own = tmp_path / "my-rv.toml"
        own.write_text(shipped.replace(old, new))
        with pytest.raises(DescriptionError, match=field):
            firmware_target(str(own))
