"""Cortex-M cycles estimated from an executed-instruction trace, instead of an assumed CPI.

Three timing models (:class:`TimingModel`): the Cortex-M4's, described below, the M3's (its TRM's
table 18-1: the M4's integer timings but MLA/MLS 2 cycles and the long multiplies at their worst
case, 5 and 7; no FPU) and the M0's (its TRM's table 3-1: no load/store pipelining, BL 4, the
single-cycle multiplier; no IT, divide or FPU). A firmware target names its model, or none.

QEMU counts instructions exactly but models no pipeline. The estimate here takes the instructions
a call really executed, in order (``qemu-system-arm -singlestep -d exec,nochain``: one logged
translation block per instruction), classifies each one from the ELF's disassembly, and adds the
Cortex-M4 Technical Reference Manual's issue timings (ARM DDI 0439B, table 3-1, and the FPU's
table 7-1):

* data processing, multiply and multiply-accumulate (32 and 64 bit), IT, VMOV, VADD, VSUB, VMUL,
  VNMUL, VNEG, VABS, VCMP, VCVT, VMRS: 1 cycle;
* VMLA/VMLS/VNMLA/VNMLS and the fused VFMA/VFMS/VFNMA/VFNMS: 3; VDIV and VSQRT: 14;
  SDIV/UDIV: 12 (their worst case; early termination is not modelled);
* LDR/STR single: 2, or 1 when the previous instruction was also an integer load or store single
  (the TRM's pipelining of neighbouring loads and stores); LDRD/STRD 3; LDM/STM/PUSH/POP 1 + N;
  VLDR/VSTR 2 (no pipelining assumed); VLDM/VSTM/VPUSH/VPOP 1 + N with N the 32-bit words moved
  (two per double register); VMOV of two core registers 2;
* a taken branch or any write of the PC costs the pipeline refill P on top: B/BL/BX/CBZ 1 + P,
  POP/LDM with PC 1 + N + P, LDR PC 2 + P, TBB/TBH 2 + P. The TRM gives P as 1 to 3 by the
  target's width and alignment and whether the branch was speculated early; this model takes
  P = 2, and 3 for a 32-bit target that straddles a word (two fetches), i.e. no early speculation.

Not modelled, and so the limits of the estimate: data hazards (a VMLA's or a load's result used
by the next instruction can stall), VDIV/VSQRT overlapping later independent instructions (so
those are charged in full: an upper estimate if the FPU lets such instructions issue), IT folding
(charged 1), write-buffer stalls and bus contention. Memory is zero-wait-state (the mps2-an386's
SSRAM, and a Cortex-M4 running from SRAM or with a perfect flash accelerator); beside it the
estimate for ``W`` flash wait states charges W cycles to every pipeline refill and to every
PC-relative literal load, assuming sequential fetches are hidden by the flash's prefetch buffer
(an STM32F4-like 128-bit line buffer at 168 MHz with W = 5 and its instruction cache off).
"""

from __future__ import annotations

import re
import subprocess
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

REFILL = 2  # P of the TRM for a target fetched in one access
REFILL_SPLIT = 3  # a 32-bit target that straddles a word boundary

CONDITIONS = ("eq", "ne", "cs", "hs", "cc", "lo", "mi", "pl", "vs", "vc", "hi", "ls", "ge", "lt", "gt", "le", "al")

# timing class -> its base mnemonics (parsing tries the longest base first)
MNEMONICS = {
    "alu": "add adc sub sbc rsb rsc mov mvn cmp cmn and orr orn eor bic tst teq lsl lsr asr ror rrx neg "
    "sxtb sxth uxtb uxth sxtab sxtah uxtab uxtah bfc bfi ubfx sbfx clz rbit rev rev16 revsh movw movt "
    "adr addw subw nop ssat usat qadd qsub qdadd qdsub sel mul mla mls umull smull umlal smlal "
    "smulbb smulbt smultb smultt smlabb smlabt smlatb smlatt smmul smmla smuad smlad pkhbt pkhtb "
    "uadd8 usub8 sadd8 ssub8 uqadd8 uqsub8 cpsid cpsie mrs msr dmb dsb isb wfi wfe sev yield bkpt svc",
    "it": "it",  # with its then/else pattern (itete), parsed below
    "div": "sdiv udiv",
    "load": "ldr ldrb ldrh ldrsb ldrsh ldrex ldrexb ldrexh ldrt ldrbt ldrht",
    "store": "str strb strh strex strexb strexh strt strbt strht",
    "pair": "ldrd strd",
    "multiple": "ldm stm push pop",
    "branch": "b bl bx blx cbz cbnz",
    "table": "tbb tbh",
    "fpu": "vmov vadd vsub vmul vnmul vneg vabs vcmp vcmpe vcvt vcvtr vmrs vmsr vsel vmaxnm vminnm",
    "fpu_mac": "vmla vmls vnmla vnmls vfma vfms vfnma vfnms",
    "fpu_long": "vdiv vsqrt",
    "fpu_load": "vldr vstr",
    "fpu_multiple": "vldm vstm vpush vpop",
}
CLASSES = {m: kind for kind, names in MNEMONICS.items() for m in names.split()}

FIXED = {"alu": 1, "it": 1, "div": 12, "fpu": 1, "fpu_mac": 3, "fpu_long": 14, "fpu_load": 2, "pair": 3}


@dataclass(frozen=True)
class TimingModel:
    """One processor's reference-manual timings, as the estimate applies them.

    ``fixed``: cycles per timing class; ``by_mnemonic``: instructions that differ from their class
    (the M3's multiplies); ``branch``: cycles of a branch before the refill (the M0's BL is 2 + P);
    ``pipelined_loads``: neighbouring loads and stores overlap (M3, M4), or every one takes 2 (M0);
    ``split_refill``: the refill of a 32-bit branch target that straddles a word."""

    name: str
    source: str
    fixed: dict[str, int]
    by_mnemonic: dict[str, int]
    branch: dict[str, int]
    pipelined_loads: bool
    split_refill: int


CORTEX_M4 = TimingModel(
    "cortex-m4", "Cortex-M4 TRM (ARM DDI 0439B) tables 3-1 and 7-1", FIXED, {}, {}, True, REFILL_SPLIT
)
# Cortex-M3 TRM (ARM DDI 0337H) table 18-1: as the M4 but MLA/MLS 2, the long multiplies their worst
# case with early termination (UMULL/SMULL 3-5: 5; UMLAL/SMLAL 4-7: 7); no FPU
CORTEX_M3 = TimingModel(
    "cortex-m3",
    "Cortex-M3 TRM (ARM DDI 0337H) table 18-1, long multiplies at their worst case",
    {k: v for k, v in FIXED.items() if not k.startswith("fpu")},
    {"mla": 2, "mls": 2, "umull": 5, "smull": 5, "umlal": 7, "smlal": 7},
    {},
    True,
    REFILL_SPLIT,
)
# Cortex-M0 TRM (ARM DDI 0432C) table 3-1: data processing 1, MULS 1 (the fast multiplier; the small
# one takes 32), loads and stores 2 each, LDM/STM/PUSH/POP 1 + N, a taken branch 3 (1 + P with
# P = 2), BL 4, BX/BLX 3, POP with PC 4 + N, a data-processing write of the PC 3; no IT, divide or FPU
CORTEX_M0 = TimingModel(
    "cortex-m0",
    "Cortex-M0 TRM (ARM DDI 0432C) table 3-1, single-cycle multiplier",
    {"alu": 1},
    {},
    {"bl": 2},
    False,
    REFILL,
)
TIMING_MODELS = {m.name: m for m in (CORTEX_M4, CORTEX_M3, CORTEX_M0)}
# classes priced by their own rule (pipelining, register count, refill), not by the fixed table
STRUCTURAL = {"load", "store", "multiple", "fpu_multiple", "table", "branch"}
MULTIPLE_SUFFIXES = ("ia", "db", "fd", "ea")
NO_FLAGS = {"branch", "table", "it", "fpu", "fpu_mac", "fpu_long", "fpu_load", "fpu_multiple", "load", "store"}


class TraceError(Exception):
    pass


@dataclass(frozen=True)
class Instruction:
    address: int
    size: int  # bytes: 2 or 4
    mnemonic: str  # as disassembled: vmovgt.f32
    operands: str
    base: str  # vmov
    kind: str  # timing class

    @property
    def writes_pc(self) -> bool:
        ops = self.operands.replace(" ", "")
        if self.kind in ("branch", "table"):
            return True
        if self.kind == "multiple":
            return "pc" in _register_list(ops)
        first = ops.split(",", 1)[0]
        return first == "pc" and self.kind in ("alu", "load")

    @property
    def literal(self) -> bool:
        """A load from the literal pool next to the code: from flash on a flash-resident program."""
        return self.kind in ("load", "fpu_load", "pair") and "[pc" in self.operands.replace(" ", "")

    def words(self) -> int:
        """32-bit words moved by a load/store multiple: one per core or single register, two per
        double (VPUSH {d8-d15} moves 16, one a cycle)."""
        return sum(2 if r.startswith("d") else 1 for r in _register_list(self.operands.replace(" ", "")))


def _register_list(ops: str) -> list[str]:
    m = re.search(r"\{([^}]*)\}", ops)
    if not m:
        return []
    out = []
    for part in m.group(1).split(","):
        r = re.fullmatch(r"([a-z]+)(\d+)-([a-z]+)(\d+)", part)
        if r:
            out += [f"{r.group(1)}{k}" for k in range(int(r.group(2)), int(r.group(4)) + 1)]
        elif part:
            out.append(part)
    return out


def parse_mnemonic(mnemonic: str) -> tuple[str, str]:
    """(base, timing class) of a disassembled mnemonic: suffixes of flags, condition, addressing
    mode and width stripped (``bls.w`` is b + ls, ``vmovgt.f32`` vmov + gt, ``ldmia.w`` ldm + ia)."""
    stem = mnemonic.split(".", 1)[0]
    if re.fullmatch(r"it[te]{0,3}", stem):
        return "it", "it"
    for base in sorted(CLASSES, key=len, reverse=True):
        if not stem.startswith(base):
            continue
        rest = stem[len(base) :]
        kind = CLASSES[base]
        if kind in ("multiple", "fpu_multiple") and rest[:2] in MULTIPLE_SUFFIXES:
            rest = rest[2:]
        if kind not in NO_FLAGS and rest.startswith("s") and rest[1:] in ("", *CONDITIONS):
            rest = rest[1:]
        if rest == "" or rest in CONDITIONS:
            return base, kind
    raise TraceError(f"instruction '{mnemonic}' has no timing in the Cortex-M4 model")


_LINE = re.compile(r"^\s*([0-9a-f]+):\s+([0-9a-f]{4})(?: ([0-9a-f]{4}))?\s+(\S+)\s*(.*)$")


def disassemble(
    elf: Path, objdump: str = "arm-none-eabi-objdump"
) -> tuple[dict[int, Instruction], dict[str, tuple[int, int]]]:
    """Every instruction of the ELF by address, and each function symbol's [start, end)."""
    text = subprocess.run([objdump, "-d", str(elf)], capture_output=True, text=True, check=True).stdout
    code: dict[int, Instruction] = {}
    for line in text.splitlines():
        m = _LINE.match(line)
        if not m or m.group(4).startswith("."):  # .word: literal pool data
            continue
        mnemonic, operands = m.group(4), m.group(5).split(";")[0].split("@")[0].strip()
        try:
            base, kind = parse_mnemonic(mnemonic)
        except TraceError:
            base, kind = mnemonic, "unknown"
        addr = int(m.group(1), 16)
        code[addr] = Instruction(addr, 4 if m.group(3) else 2, mnemonic, operands, base, kind)
    nm = subprocess.run(
        [objdump.replace("objdump", "nm"), "-S", str(elf)], capture_output=True, text=True, check=True
    ).stdout
    symbols = {}
    for line in nm.splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[2] in "tT":
            start = int(parts[0], 16) & ~1
            symbols[parts[3]] = (start, start + int(parts[1], 16))
    return code, symbols


_TRACE = re.compile(r"^Trace \d+: 0x[0-9a-f]+ \[[0-9a-f]+/([0-9a-f]+)/")


def trace_addresses(log: Path) -> Iterator[int]:
    """The address of each executed instruction of a ``-singlestep -d exec,nochain`` log."""
    with open(log) as fh:
        for line in fh:
            m = _TRACE.match(line)
            if m:
                yield int(m.group(1), 16)


@dataclass(frozen=True)
class Estimate:
    instructions: int
    cycles: int  # zero-wait-state memory
    cycles_wait: int  # with the stated flash wait states
    refills: int
    literal_loads: int


def estimate(
    instructions: list[Instruction],
    next_address: int | None,
    wait_states: int,
    code: dict[int, Instruction],
    model: TimingModel = CORTEX_M4,
) -> Estimate:
    """Cycles of a run of executed instructions by ``model``'s timings; ``next_address`` is where
    execution went after the last one (its return address), so that a final taken branch is charged
    its refill; ``code`` gives each branch target's width."""
    cycles = refills = literals = 0
    previous: Instruction | None = None
    for k, ins in enumerate(instructions):
        nxt = instructions[k + 1].address if k + 1 < len(instructions) else next_address
        taken = nxt is not None and nxt != ins.address + ins.size
        kind = ins.kind
        if kind not in model.fixed and kind not in STRUCTURAL:
            raise TraceError(
                f"instruction '{ins.mnemonic}' at 0x{ins.address:x} has no timing in the {model.name} model"
            )
        if kind in ("load", "store"):
            pipelined = model.pipelined_loads and previous is not None and previous.kind in ("load", "store")
            c = 1 if pipelined else 2
        elif kind in ("multiple", "fpu_multiple"):
            c = 1 + ins.words()
        elif kind == "table":
            c = 2
        elif kind == "branch":
            c = model.branch.get(ins.base, 1)
        elif ins.base == "vmov" and ins.operands.count(",") >= 2:
            c = 2  # two core registers to or from two singles or a double
        else:
            c = model.by_mnemonic.get(ins.base, model.fixed[kind])
        if nxt is not None and taken:
            if not ins.writes_pc:
                raise TraceError(f"execution left '{ins.mnemonic}' at 0x{ins.address:x} for 0x{nxt:x} without a branch")
            c += REFILL
            target = code.get(nxt)
            if target is not None and target.size == 4 and nxt % 4 == 2:
                c += model.split_refill - REFILL
            refills += 1
        literals += ins.literal
        cycles += c
        previous = ins
    wait = cycles + wait_states * (refills + literals)
    return Estimate(len(instructions), cycles, wait, refills, literals)


@dataclass
class Call:
    entry: str
    index: int  # the how-many-th call of this entry in the trace
    estimate: Estimate


class CallTrace:
    """The calls of named entry functions in one execution trace, each with its cycle estimate.

    A call starts when execution reaches an entry's first instruction from a caller and ends when
    execution is back in one of the callers' ranges; everything in between (the entry's code and
    what it calls: libm, kernels) is the call's.
    """

    def __init__(
        self,
        elf: Path,
        entries: Iterable[str],
        callers: Iterable[str],
        objdump: str = "arm-none-eabi-objdump",
        model: TimingModel = CORTEX_M4,
    ):
        self.model = model
        self.code, self.symbols = disassemble(elf, objdump)
        missing = [e for e in entries if e not in self.symbols]
        if missing:
            raise TraceError(f"{elf}: no function symbol {', '.join(missing)}")
        self.entries = {self.symbols[e][0]: e for e in entries}
        self.callers = sorted(self.symbols[c] for c in callers if c in self.symbols)
        if not self.callers:
            raise TraceError(f"{elf}: none of the caller symbols is defined")

    def _in_caller(self, addr: int) -> bool:
        return any(lo <= addr < hi for lo, hi in self.callers)

    def calls(self, addresses: Iterable[int], wait_states: int) -> list[Call]:
        out: list[Call] = []
        counts: dict[str, int] = {}
        current: list[Instruction] | None = None
        name = ""
        for addr in addresses:
            if current is None:
                if addr in self.entries:
                    name, current = self.entries[addr], []
                else:
                    continue
            if self._in_caller(addr):
                out.append(Call(name, counts.get(name, 0), estimate(current, addr, wait_states, self.code, self.model)))
                counts[name] = counts.get(name, 0) + 1
                current = None
                continue
            ins = self.code.get(addr)
            if ins is None:
                raise TraceError(f"executed address 0x{addr:x} is not an instruction of the disassembly")
            current.append(ins)
        return out


MPS2_AN386 = ("-M", "mps2-an386", "-cpu", "cortex-m4")  # the default target's machine (FirmwareTarget.qemu_machine)


def run_semihosting(
    qemu: str,
    elf: Path,
    output: Path,
    options: tuple[str, ...],
    timeout: float = 600,
    machine: tuple[str, ...] = MPS2_AN386,
) -> tuple[subprocess.CompletedProcess, str]:
    """Run a bare-metal ELF under qemu-system-arm on ``machine`` (its -M and -cpu) with extra
    ``options``; QEMU's result and the program's semihosting output, which goes through a file
    chardev (on stdio QEMU drops what is still buffered at exit)."""
    proc = subprocess.run(
        [qemu, *machine, "-nographic", "-monitor", "none", "-serial", "none",
         "-chardev", f"file,id=semihosting,path={output}", "-semihosting-config",
         "enable=on,target=native,chardev=semihosting", *options, "-kernel", str(elf)],
        capture_output=True, text=True, timeout=timeout,
    )  # fmt: skip
    return proc, (output.read_text() if output.exists() else "")


def qemu_trace(elf: Path, log: Path, qemu: str = "qemu-system-arm", machine: tuple[str, ...] = MPS2_AN386) -> str:
    """Run a semihosting ELF with one logged translation block per instruction (the trace to
    ``log``); its semihosting output."""
    options = ("-singlestep", "-d", "exec,nochain", "-D", str(log))
    return run_semihosting(qemu, elf, log.with_suffix(".semihosting.txt"), options, machine=machine)[1]
