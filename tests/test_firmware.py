"""The generated package's bare-metal firmware example, built by its own Makefile and CMake with
arm-none-eabi-gcc and run under QEMU (mps2-an386) for a few hundred samples with simulated encoder
hooks (tests/data/firmware_hooks.c): it closes the loop, and it stops the arm on a step error and
on an overrun."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest
from codegen_support import GENERATED, need

HOOKS = Path(__file__).parent / "data" / "firmware_hooks.c"
TUTORIAL = Path(__file__).resolve().parents[1] / "docs" / "tutorials" / "firmware-qemu.md"
QEMU_HZ = 25_000_000  # the mps2-an386's SysTick clock in QEMU


def _package(tmp_path: Path) -> Path:
    pkg = tmp_path / "sprinta"
    shutil.copytree(GENERATED / "sprinta", pkg)
    return pkg


def _run(pkg: Path, defines: str = "", controller: str | None = None) -> str:
    need("arm-none-eabi-gcc")
    qemu = need("qemu-system-arm")
    args = [
        "make",
        "-s",
        "-B",
        "-C",
        str(pkg),
        "firmware",
        f"FIRMWARE_EXTRA={HOOKS}",
        f"CORE_HZ={QEMU_HZ}",
        f"FIRMWARE_DEFINES={defines}",
    ]
    if controller:
        args.append(f"FIRMWARE_CONTROLLER={controller}")
    subprocess.run(args, check=True, capture_output=True, text=True)
    # 8 ns of virtual time per instruction (125 MIPS, near a 168 MHz part at 1.3 cycles each);
    # sleep=off: on wfi the virtual clock jumps to the next SysTick instead of following the host's
    # clock, which on a loaded host overshot a period and made the overrun check fire at random
    proc = subprocess.run(
        [
            qemu,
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
            "-icount",
            "shift=3,sleep=off",
            "-kernel",
            str(pkg / "firmware" / "firmware.elf"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    return proc.stdout + proc.stderr


@pytest.mark.parametrize("controller", [None, "sprinta_pid", "sprinta_controller2_full"])
def test_the_example_closes_the_loop_for_300_samples(tmp_path, controller):
    out = _run(_package(tmp_path), controller=controller)
    m = re.search(r"samples (\d+) error_at_150_urad (-?\d+) error_end_urad (-?\d+) max_command (\d+)", out)
    assert m, out
    samples, at_ramp_end, at_end, max_command = map(int, m.groups())
    assert samples == 300
    assert at_end < 0.25 * at_ramp_end, (at_ramp_end, at_end)  # the hold converges on the demand
    assert 0 < max_command <= 2047


def test_a_step_error_stops_the_arm(tmp_path):
    out = _run(_package(tmp_path), "-DNAN_AT=50u")
    assert "fault 1 at 50 command zero" in out, out  # SPRINTA_ERR_NONFINITE_INPUT, zero command written


def test_an_overrun_stops_the_arm(tmp_path):
    out = _run(_package(tmp_path), "-DBURN_AT=100u")
    assert re.search(r"fault -1 at 10[01] command zero", out), out


def test_cmake_builds_the_example(tmp_path):
    cc = need("arm-none-eabi-gcc")
    cmake = need("cmake")
    pkg = _package(tmp_path)
    build = tmp_path / "fw"
    subprocess.run(
        [
            cmake,
            "-S",
            str(pkg),
            "-B",
            str(build),
            "-DCMAKE_SYSTEM_NAME=Generic",
            f"-DCMAKE_C_COMPILER={cc}",
            "-DCMAKE_TRY_COMPILE_TARGET_TYPE=STATIC_LIBRARY",
            "-DSPRINTA_FIRMWARE=ON",
        ],
        check=True,
        capture_output=True,
    )
    subprocess.run([cmake, "--build", str(build)], check=True, capture_output=True)
    assert (build / "sprinta_firmware").is_file()


def test_the_tutorial_runs_as_written(tmp_path):
    """docs/tutorials/firmware-qemu.md: its board file is the hooks these tests use, and its
    commands, run in an empty folder, build the example and close the loop under QEMU."""
    import shlex
    import sys

    need("arm-none-eabi-gcc")
    need("qemu-system-arm")
    page = TUTORIAL.read_text()
    blocks: dict[str, list[str]] = {}
    for title, text in re.findall(r'```\w+ title="([^"]+)"\n(.*?)\n```', page, re.S):
        blocks.setdefault(title, []).append(text)
    board = "\n\n".join(blocks["board_sim.c"]) + "\n"
    assert board == HOOKS.read_text()
    (tmp_path / "board_sim.c").write_text(board)
    commands = [shlex.split(line) for b in re.findall(r"```sh\n(.*?)\n```", page, re.S) for line in b.splitlines()]
    # the M4F's example, then the same board file on the soft-float Cortex-M0 (section 4)
    assert [c[0] for c in commands] == ["modelgen", "make", "qemu-system-arm"] * 2
    runs = []
    for c in commands:
        argv = [sys.executable, "-m", "modelgen.cli", *c[1:]] if c[0] == "modelgen" else c
        proc = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, (c, proc.stdout[-2000:], proc.stderr[-2000:])
        if c[0] == "qemu-system-arm":
            runs.append(proc.stdout + proc.stderr)
    assert "-mcpu=cortex-m0" in (tmp_path / "sprinta_m0" / "Makefile").read_text()
    for out in runs:
        m = re.search(r"samples 300 error_at_150_urad (-?\d+) error_end_urad (-?\d+) max_command (\d+)", out)
        assert m, out
        at_ramp_end, at_end, max_command = map(int, m.groups())
        assert at_end < 0.25 * at_ramp_end and 0 < max_command <= 2047
