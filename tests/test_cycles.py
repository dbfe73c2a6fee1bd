"""The Cortex-M4 cycle estimator (modelgen.verify.cycles): hand-counted kernels run under QEMU, the
mnemonic parser, and its agreement with -icount on the generated package."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from modelgen.codegen.board import linker_script, startup_source
from modelgen.verify import cycles
from modelgen.verify.budgets import DEFAULT, M4_FLAGS

DATA = Path(__file__).parent / "data"

MAIN = r"""
void run_kernels(void);
static int semihost(int op, const void *arg)
{
  register int r0 __asm__("r0") = op;
  register const void *r1 __asm__("r1") = arg;
  __asm volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
  return r0;
}
int main(void)
{
  run_kernels();
  semihost(0x04, "done\n");
  semihost(0x18, (const void *)0x20026);
  return 0;
}
"""

# Hand counts from the TRM (tables 3-1 and 7-1) with P = 2, or 3 for a 32-bit target straddling a
# word: (instructions, cycles at zero wait states, refills, literal loads)
HAND = {
    # 10 adds (1 each), bx lr (1 + P)
    "k_alu": (11, 10 + 3, 1, 0),
    # vmov imm x2 (1), vadd x2 (1), vmul (1), vmla (3), vfma (3), vdiv (14), vsqrt (14), bx lr (3)
    "k_fpu": (10, 1 + 1 + 1 + 1 + 1 + 3 + 3 + 14 + 14 + 3, 1, 0),
    # ldr literal (2), ldr, ldr pipelined behind it (1, 1), adds (1), str after an ALU op (2),
    # vldr (2), vstr (2), bx lr (3)
    "k_loads": (8, 2 + 1 + 1 + 1 + 2 + 2 + 2 + 3, 1, 1),
    # movs (1), 5 x subs (1), bne taken 4 times (1 + P) and falling through once (1), bx lr (3)
    "k_loop": (12, 1 + 5 + 4 * 3 + 1 + 3, 5, 0),
    # push 5 registers (1 + 5), vpush {d8-d9} = 4 words (1 + 4), vpop the same, pop 5 with pc (1 + 5 + P)
    "k_stack": (4, 6 + 5 + 5 + 8, 1, 0),
    # b.w to a 32-bit add.w at word + 2 (1 + 3), add.w (1), bx lr (3)
    "k_split_target": (3, 4 + 1 + 3, 2, 0),
}


@pytest.fixture(scope="module")
def kernel_calls(tmp_path_factory):
    cc, qemu = shutil.which("arm-none-eabi-gcc"), shutil.which("qemu-system-arm")
    if cc is None or qemu is None:
        pytest.fail("arm-none-eabi-gcc and qemu-system-arm are installed by .ci/run (scripts/install-tools)")
    work = tmp_path_factory.mktemp("kernels")
    (work / "main.c").write_text(MAIN)
    (work / "startup.c").write_text(startup_source(DEFAULT))
    (work / "link.ld").write_text(linker_script(DEFAULT))
    elf = work / "kernels.elf"
    subprocess.run(
        [
            cc,
            *M4_FLAGS,
            str(work / "startup.c"),
            str(work / "main.c"),
            str(DATA / "cycle_kernels.S"),
            "-T",
            str(work / "link.ld"),
            "-nostartfiles",
            "--specs=nosys.specs",
            "-o",
            str(elf),
        ],
        check=True,
        capture_output=True,
    )
    out = cycles.qemu_trace(elf, work / "trace.log", qemu)
    assert "done" in out.split()
    trace = cycles.CallTrace(elf, HAND, ["run_kernels"])
    return {
        w: {c.entry: c.estimate for c in trace.calls(cycles.trace_addresses(work / "trace.log"), w)} for w in (0, 5)
    }


@pytest.mark.parametrize("kernel", sorted(HAND))
def test_estimate_equals_the_hand_count(kernel_calls, kernel):
    instructions, cyc, refills, literals = HAND[kernel]
    e = kernel_calls[0][kernel]
    assert (e.instructions, e.cycles, e.refills, e.literal_loads) == (instructions, cyc, refills, literals)
    assert e.cycles_wait == cyc


@pytest.mark.parametrize("kernel", sorted(HAND))
def test_wait_states_charge_every_refill_and_literal_load(kernel_calls, kernel):
    _, cyc, refills, literals = HAND[kernel]
    assert kernel_calls[5][kernel].cycles_wait == cyc + 5 * (refills + literals)


@pytest.mark.parametrize(
    "mnemonic,base",
    [
        ("bls.w", "b"),
        ("ble.n", "b"),
        ("bl", "bl"),
        ("blx", "blx"),
        ("bx", "bx"),
        ("vmovgt.f32", "vmov"),
        ("ldmia.w", "ldm"),
        ("vldmdb", "vldm"),
        ("adds", "add"),
        ("strbne.w", "strb"),
        ("itett", "it"),
        ("vcvtge.f32.s32", "vcvt"),
        ("ldrsh.w", "ldrsh"),
        ("movseq", "mov"),
        ("vnmla.f32", "vnmla"),
        ("vldreq", "vldr"),
        ("ands.w", "and"),
        ("bics.w", "bic"),
        ("vcmpe.f32", "vcmpe"),
        ("umull", "umull"),
    ],
)
def test_mnemonics_parse_to_their_base(mnemonic, base):
    assert cycles.parse_mnemonic(mnemonic)[0] == base


def test_an_untimed_instruction_is_an_error_not_a_guess():
    with pytest.raises(cycles.TraceError, match="no timing"):
        cycles.parse_mnemonic("vcvtb.f32.f16x")


# Hand counts for the other cycle models (the M0 TRM's table 3-1, the M3 TRM's table 18-1), over
# tests/data/cycle_kernels_v6m.S: (instructions, cycles)
HAND_V6 = {
    "cortex-m0": {
        "v6_alu": (11, 10 + 3),  # 10 adds, bx lr (3)
        "v6_loads": (6, 2 + 2 + 2 + 1 + 2 + 3),  # every load and store 2: no pipelining on the M0
        "v6_mul": (5, 1 + 1 + 1 + 1 + 3),  # movs x2, muls x2 (the single-cycle multiplier), bx lr
        "v6_loop": (12, 1 + 5 + 4 * 3 + 1 + 3),  # bne taken 4 times (3), once not (1)
        "v6_call": (4, 3 + 4 + 3 + 5),  # push {r4, lr} 1 + 2, bl 4, the leaf's bx 3, pop {r4, pc} 4 + 1
    },
    "cortex-m3": {
        "v6_alu": (11, 10 + 3),
        "v6_loads": (6, 2 + 1 + 1 + 1 + 2 + 3),  # the second load and the store after it pipelined
        "v6_mul": (5, 1 + 1 + 1 + 1 + 3),
        "v6_loop": (12, 1 + 5 + 4 * 3 + 1 + 3),
        "v6_call": (4, 3 + 3 + 3 + 5),  # bl 1 + P
        "v7_mul": (6, 1 + 1 + 2 + 5 + 7 + 3),  # mla 2, umull 5 and umlal 7 (their worst cases)
    },
}


@pytest.mark.parametrize("name", sorted(HAND_V6))
def test_the_m0_and_m3_models_equal_the_hand_counts(tmp_path, name):
    from modelgen.description import targets

    cc, qemu = shutil.which("arm-none-eabi-gcc"), shutil.which("qemu-system-arm")
    if cc is None or qemu is None:
        pytest.fail("arm-none-eabi-gcc and qemu-system-arm are installed by .ci/run (scripts/install-tools)")
    t = targets()[name]
    assert t.table.cycle_model == name
    (tmp_path / "main.c").write_text(MAIN)
    (tmp_path / "startup.c").write_text(startup_source(t))
    (tmp_path / "link.ld").write_text(linker_script(t))
    elf = tmp_path / "kernels.elf"
    subprocess.run(
        [cc, *t.flags, str(tmp_path / "startup.c"), str(tmp_path / "main.c"), str(DATA / "cycle_kernels_v6m.S"),
         "-T", str(tmp_path / "link.ld"), "-nostartfiles", "--specs=nosys.specs", "-o", str(elf)],
        check=True, capture_output=True,
    )  # fmt: skip
    assert "done" in cycles.qemu_trace(elf, tmp_path / "trace.log", qemu, t.qemu_machine).split()
    trace = cycles.CallTrace(elf, HAND_V6[name], ["run_kernels"], model=cycles.TIMING_MODELS[name])
    got = {
        c.entry: (c.estimate.instructions, c.estimate.cycles)
        for c in trace.calls(cycles.trace_addresses(tmp_path / "trace.log"), 0)
    }
    assert got == HAND_V6[name]


def test_an_instruction_the_processor_lacks_has_no_timing():
    """The M0 model prices no divide and no FPU instruction: a trace with one is an error."""
    ins = cycles.Instruction(0, 4, "sdiv", "r0, r1, r2", "sdiv", "div")
    with pytest.raises(cycles.TraceError, match="cortex-m0"):
        cycles.estimate([ins], None, 0, {}, cycles.CORTEX_M0)
    assert cycles.estimate([ins], None, 0, {}, cycles.CORTEX_M3).cycles == 12
