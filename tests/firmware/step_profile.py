#!/usr/bin/env python3
"""Where the firmware's instructions go: attributes a QEMU instruction trace to functions.

Usage: step_profile.py TRACE ELF [--top N] [--callers NAME]... [--worst N] [--cycles] [--series]

TRACE is a `qemu-system-arm -singlestep -d exec,nochain -D TRACE` log of the QEMU image (one
line per executed instruction; tests/firmware/profile-step.sh records one from a HIL session).
ELF is the image (target/firmware/qemu.elf, with debug info).

Each instruction is attributed to its whole call context: the out-of-line functions on a shadow
call stack rebuilt from the trace (a jump to a function's first instruction is a call, a jump back
into a function on the stack a return), plus the functions inlined at every call site and at the
instruction itself (llvm-symbolizer --inlining). Two views:

- the measured control step: the instructions between the counter reads of
  `mark_step_begin` and `mark_step_end` (firmware/src/profile.rs) in `App::poll`
  (firmware/src/app.rs) whenever the node ran `Controller::step` in between: what
  `step mean=... max=...` of the firmware's log counts;
- the costliest tenth of the measured steps (or the costliest N, --worst N), the same way (what
  drives the maximum);
- the whole 1 ms cycle: every instruction of the session divided by the number of steps
  (includes decoding the other frames of a cycle, the UART, the idle loop's wake-ups).

Figures are inclusive (a function's count includes its callees) and per step.

--series prints the instruction count of every measured step in order (where in the run the
costly steps are).

--cycles adds an estimate of the Cortex-M4F *cycles* of every measured step from the same trace:
each executed instruction (disassembled with llvm-objdump) costs its cycles from the Cortex-M4
TRM (r0p1, table 3-1) and the FPv4-SP table 7-1: 1 for most data processing and VADD/VSUB/VMUL/
VCMP/VCVT/VMOV (one more when the next instruction uses the result of an FP arithmetic
instruction, the TRM's FPU note), 3 for VMLA/VMLS/VNMLA/VNMLS/VFMA, 14 for VDIV and VSQRT, 2 for a load (1 when it
follows another load or store it can pipeline with), 1 for STR with an immediate offset and 2
otherwise, 3 for LDRD/STRD, 1 + N for LDM/STM/PUSH/POP/VLDM/VSTM/VPUSH/VPOP (N registers),
2 for MLA/MLS, 7 for UDIV/SDIV (2-12), 0 for IT (folded), and 1 + P for a taken branch, a call, a
return or a load into PC (taken: the next PC of the trace is not the next instruction), with the
pipeline refill P = 2 (the TRM's range is 1-3; the estimate is also given for P = 1 and P = 3).
This is the core alone, as from zero-wait-state memory (the G474's CCM SRAM, or flash with every
fetch hitting the ART cache); the distinct code bytes a step executes are printed so the reader
can compare them with the 1 KiB ART cache.

With --cycles the same steps are also costed with their code in flash, 4 wait states at 170 MHz
behind the ART accelerator as RM0440 describes it ("Adaptive real-time memory accelerator"):
instructions come from flash in 64-bit lines (1 + 4 cycles each); the instruction cache keeps
1 KiB of them (modelled as 128 64-bit lines, least recently used out: the part's 32 lines of
4 x 64 bits, without their associativity); the prefetcher reads the next sequential line while
the current one executes. A fetch from a line neither cached nor prefetched stalls 4 cycles
(a branch target) or, falling through from the previous line, what the prefetch has not hidden
(5 minus the cycles the previous line took). The cache state runs through the whole trace, so
the work between steps evicts as it would. Data accesses are not modelled (the ART's 256-byte
data cache; with the code in CCM SRAM its literal-pool loads share the CCM with the
instruction fetches: their count per step is printed, at most a cycle of contention each).
"""
import collections
import json
import re
import subprocess
import sys


def symbols(elf):
    out = subprocess.run(
        ["llvm-nm", "--print-size", "--defined-only", "--demangle", elf],
        capture_output=True, text=True, check=True).stdout
    funcs = []
    for line in out.splitlines():
        parts = line.split(None, 3)
        if len(parts) < 4 or parts[2] not in "tTwW":
            continue
        start, size = int(parts[0], 16) & ~1, int(parts[1], 16)
        if size:
            funcs.append((start, size, clean(parts[3])))
    funcs.sort()
    return funcs


def clean(name):
    name = re.sub(r"::h[0-9a-f]{16}$", "", name)
    return name


def short(name):
    """`<ctrl_core::hysteresis::Backlash<f32>>::solve` -> `<Backlash<f32>>::solve`: generic
    arguments of functions (`::<...>`) dropped, paths cut to their last segment."""
    out, depth, i = [], 0, 0
    while i < len(name):
        if name.startswith("::<", i) and depth == 0 or depth > 0 and name[i] == "<":
            depth += 1
            i += 3 if name.startswith("::<", i) and depth == 1 else 1
            continue
        if depth > 0:
            depth -= name[i] == ">"
            i += 1
            continue
        out.append(name[i])
        i += 1
    return re.sub(r"\b(?:[A-Za-z_][A-Za-z0-9_]*::)+(?=[A-Za-z_<])", "", "".join(out))


COND = ("eq", "ne", "hs", "lo", "mi", "pl", "vs", "vc", "hi", "ls", "ge", "lt", "gt", "le",
        "cs", "cc", "al")


def disassemble(elf):
    """pc -> (size in bytes, mnemonic, operands) of every instruction of the image."""
    out = subprocess.run(["llvm-objdump", "-d", elf], capture_output=True, text=True,
                         check=True).stdout
    insns = {}
    line_re = re.compile(r"^\s*([0-9a-f]+):\s+((?:[0-9a-f]{2} )+)\s*\t(\S+)\s*(.*)$")
    for line in out.splitlines():
        m = line_re.match(line)
        if m:
            size = len(m.group(2).split())
            insns[int(m.group(1), 16)] = (size, m.group(3), m.group(4))
    return insns


def base_mnemonic(mn):
    """`ldrbne.w` -> `ldrb`, `vmovgt.f32` -> `vmov`, `popeq` -> `pop`: width, type and
    condition dropped (instructions in an IT block cost their cycles executed or not)."""
    mn = mn.split(".")[0]
    for known in ("bkpt", "bic", "bfc", "bfi", "blx", "bl", "bx", "b", "cbz", "cbnz"):
        if mn == known:
            return mn
    for c in COND:
        if len(mn) > len(c) and mn.endswith(c):
            stem = mn[:-len(c)]
            if stem in ("b", "bx", "bl") or stem in BASES:
                return stem
    return mn


BASES = {"add", "adds", "addw", "sub", "subs", "subw", "mov", "movs", "movw", "movt", "mvn",
         "mvns", "and", "ands", "orr", "orrs", "orrsne", "eor", "eors", "lsl", "lsls", "lsr",
         "lsrs", "asr", "asrs", "rsb", "rsbs", "cmp", "cmn", "teq", "tst", "clz", "ldr", "ldrb",
         "ldrh", "ldrd", "ldrsb", "ldrsh", "str", "strb", "strh", "strd", "pop", "push", "vmov",
         "vldr", "vstr", "vadd", "vsub", "vmul", "vmla", "vcmp", "vmrs", "vneg", "vcvt", "sxth",
         "uxtb", "uxth", "adc", "adcs", "sbc", "sbcs"}


FP_ARITH = {"vadd", "vsub", "vmul", "vnmul", "vdiv", "vsqrt", "vmla", "vmls", "vnmla", "vnmls",
            "vfma", "vfms", "vfnma", "vfnms", "vcvt", "vabs", "vneg"}


def fp_dest(insn):
    """The S/D register a floating-point arithmetic instruction writes, else None."""
    b = base_mnemonic(insn[1])
    if b not in FP_ARITH:
        return None
    first = insn[2].split(",")[0].strip()
    return first if re.fullmatch(r"[sd]\d+", first) else None


def reads_reg(insn, reg):
    """Whether `insn` reads the S/D register `reg` (its first operand is read too for stores,
    compares, moves out of the FPU and the accumulating forms)."""
    b = base_mnemonic(insn[1])
    ops = [o.strip() for o in re.split(r"[,{}\[\]]", insn[2]) if o.strip()]
    srcs = ops if b in ("vstr", "vcmp", "vmla", "vmls", "vnmla", "vnmls", "vfma", "vfms",
                        "vfnma", "vfnms", "vpush", "vstm", "vstmia") else ops[1:]
    if b == "vmov" and ops and ops[0].startswith("r"):
        srcs = ops
    return reg in srcs


def cycles_of(insn, taken, prev_ls, p):
    """Cycles of one executed instruction (see --cycles in the module doc); also whether it is
    a load/store single that a following load can pipeline with."""
    size, mn, ops = insn
    b = base_mnemonic(mn)
    nregs = 1
    if "{" in ops:
        inner = ops[ops.index("{") + 1:ops.index("}")]
        nregs = 0
        for part in inner.split(","):
            part = part.strip()
            if "-" in part:
                lo, hi = part.split("-")
                nregs += int(hi.strip()[1:]) - int(lo.strip()[1:]) + 1
            elif part:
                nregs += 1
    writes_pc = "pc" in ops.split(",")[0] or (b in ("pop", "ldm") and "pc" in ops)
    refill = 1 + p if taken else 1
    if b in ("b", "bl", "blx", "bx", "cbz", "cbnz", "tbb", "tbh"):
        return (refill + (1 if b in ("tbb", "tbh") else 0)), False
    if b.startswith("it") and len(b) <= 5 and set(b[2:]) <= {"t", "e"}:
        return 0, False
    if b in ("vdiv", "vsqrt"):
        return 14, False
    if b in ("vmla", "vmls", "vnmla", "vnmls", "vfma", "vfms", "vfnma", "vfnms"):
        return 3, False
    if b in ("vldm", "vldmia", "vstm", "vstmia", "vpush", "vpop"):
        return 1 + nregs, False
    if b in ("ldm", "stm", "push", "pop"):
        return 1 + nregs + (p if writes_pc else 0), False
    if b in ("ldrd", "strd"):
        return 3, False
    if b in ("vldr", "ldr", "ldrb", "ldrh", "ldrsb", "ldrsh"):
        if writes_pc:
            return 2 + p, False
        return (1 if prev_ls else 2), True
    if b in ("vstr", "str", "strb", "strh"):
        reg_offset = re.search(r"\[\w+, r\w+", ops) is not None
        return (2 if reg_offset else 1), True
    if b == "vmov":
        # Two core registers <-> a double or two singles: 2; the rest 1.
        return (2 if ops.count(",") >= 2 and ops.split(",")[0].strip().startswith("r") else 1), False
    if b in ("mla", "mls"):
        return 2, False
    if b in ("udiv", "sdiv"):
        return 7, False
    if writes_pc:
        return 1 + p, False
    return 1, False


def inline_chains(elf, pcs):
    inp = "".join(f"{p:#x}\n" for p in pcs)
    out = subprocess.run(
        ["llvm-symbolizer", "--obj=" + elf, "--inlining", "--functions=linkage", "--demangle",
         "--output-style=JSON"], input=inp, capture_output=True, text=True, check=True).stdout
    chains = {}
    for line in out.splitlines():
        d = json.loads(line)
        chain = tuple(clean(s["FunctionName"]) for s in d["Symbol"] if s["FunctionName"])
        chains[int(d["Address"], 16)] = chain or ("?",)
    return chains


def main():
    args = sys.argv[1:]
    top = 40
    callers_of = []
    worst_n = 0
    want_cycles = "--cycles" in args
    if want_cycles:
        args.remove("--cycles")
    want_series = "--series" in args
    if want_series:
        args.remove("--series")
    if "--worst" in args:
        i = args.index("--worst")
        worst_n = int(args[i + 1])
        del args[i:i + 2]
    while "--callers" in args:
        i = args.index("--callers")
        callers_of.append(args[i + 1])
        del args[i:i + 2]
    if "--top" in args:
        i = args.index("--top")
        top = int(args[i + 1])
        del args[i:i + 2]
    if len(args) != 2:
        sys.exit(__doc__)
    trace, elf = args
    pat = re.compile(rb"\[[0-9a-f]+/([0-9a-f]+)/")
    seq = []
    repeats = 0
    with open(trace, "rb") as f:
        for line in f:
            m = pat.search(line)
            if m:
                pc = int(m.group(1), 16)
                # The same PC twice in a row is one instruction logged twice: QEMU logs a block
                # when it enters it, and under -icount it re-enters one it left before executing
                # it (a timer deadline came due, or `cpu_io_recompile` rewound an I/O access).
                # The image has no branch to itself outside its panic loop.
                if seq and seq[-1] == pc:
                    repeats += 1
                    continue
                seq.append(pc)
    if not seq:
        sys.exit("step_profile.py: no instructions in the trace (was it recorded with -d exec,nochain?)")
    funcs = symbols(elf)
    starts = [s for s, _, _ in funcs]
    import bisect

    fn_cache = {}

    def func_of(pc):
        r = fn_cache.get(pc)
        if r is None:
            i = bisect.bisect_right(starts, pc) - 1
            r = i if i >= 0 and pc < funcs[i][0] + funcs[i][1] else -1
            fn_cache[pc] = r
        return r

    chains = inline_chains(elf, sorted(set(seq)))
    # The firmware reads the counter for the measured step in two out-of-line functions
    # (firmware/src/profile.rs); their own instructions are outside the window.
    mark = {pc: 1 if any("mark_step_begin" in c for c in ch) else
            2 if any("mark_step_end" in c for c in ch) else 0 for pc, ch in chains.items()}
    # A window is a control step when the controller ran in it, out of line or inlined
    # (`Controller::step_into` is inlined into the node).
    in_step = {pc for pc, ch in chains.items()
               if any("Controller>::step" in c for c in ch)}
    if not in_step:
        sys.exit("step_profile.py: no Controller::step code in the trace")

    # Shadow stack of (function index, inline chain at the call site).
    stack = []
    ctx_cache = {}
    total = collections.Counter()
    window = collections.Counter()
    win_total = 0
    callers = collections.Counter()
    steps = collections.Counter()
    step_windows = []
    costly = []  # (instructions, per-context counts) of every measured step
    in_window = False
    window_has_step = False
    prev_pc = None
    # --cycles: (first, last + 1) index into seq of every measured step.
    step_spans = []
    win_start = 0
    # --cycles: the same attribution weighted by estimated cycles (P = 2).
    insns = disassemble(elf) if want_cycles else {}
    cwindow = collections.Counter()
    csteps = collections.Counter()
    prev_ls, prev_dest = False, None
    for idx, pc in enumerate(seq):
        f = func_of(pc)
        if not stack or stack[-1][0] != f:
            if f >= 0 and pc == funcs[f][0]:
                stack.append((f, chains.get(prev_pc, ()) if prev_pc is not None else ()))
            else:
                pos = next((k for k in range(len(stack) - 1, -1, -1) if stack[k][0] == f), None)
                if pos is not None:
                    del stack[pos + 1:]
                elif stack:
                    stack[-1] = (f, stack[-1][1])
                else:
                    stack.append((f, ()))
            if len(stack) > 64:
                del stack[:-64]
        if pc in in_step:
            window_has_step = True
        key = (tuple(s[0] for s in stack), tuple(s[1] for s in stack), pc)
        ctx = ctx_cache.get(key)
        if ctx is None:
            names = set()
            for fi, site in stack:
                names.update(site)
                if fi >= 0:
                    names.add(funcs[fi][2])
            names.update(chains.get(pc, ()))
            ctx = frozenset(names)
            ctx_cache[key] = ctx
        total[ctx] += 1
        mk = mark.get(pc, 0)
        if mk:
            # mark_step_begin opens the window, mark_step_end closes it.
            if in_window and mk == 2 and window_has_step:
                step_spans.append((win_start, idx))
                step_windows.append(win_total)
                costly.append((win_total, window))
                for c, n in window.items():
                    steps[c] += n
                for c, n in cwindow.items():
                    csteps[c] += n
            in_window = mk == 1
            win_start = idx + 1
            window = collections.Counter()
            cwindow = collections.Counter()
            win_total = 0
            window_has_step = False
        elif in_window:
            window[ctx] += 1
            if want_cycles:
                insn = insns.get(pc)
                if insn is None:
                    c, prev_ls, prev_dest = 1, False, None
                else:
                    taken = idx + 1 < len(seq) and seq[idx + 1] != pc + insn[0]
                    c, prev_ls = cycles_of(insn, taken, prev_ls, 2)
                    if prev_dest is not None and reads_reg(insn, prev_dest):
                        c += 1
                    prev_dest = fp_dest(insn)
                cwindow[ctx] += c
            win_total += 1
            if callers_of and stack and stack[-1][0] >= 0:
                top_name = funcs[stack[-1][0]][2]
                for pat_name in callers_of:
                    if pat_name in top_name:
                        site = stack[-1][1]
                        where = " < ".join(short(n) for n in site[:4]) if site else "?"
                        callers[(pat_name, where)] += 1
        prev_pc = pc

    def report(title, counter, n, unit="instructions"):
        inc = collections.Counter()
        for ctx, c in counter.items():
            for name in ctx:
                inc[name] += c
        tot = sum(counter.values())
        print(f"== {title}: {tot / n:.0f} {unit} per step (over {n})")
        # Names on every instruction (Reset, main, the loop) say nothing.
        for name, c in [kv for kv in inc.most_common() if kv[1] < tot][:top]:
            print(f"{c / n:9.1f} {100 * c / tot:5.1f}%  {short(name)[:140]}")

    n = len(step_windows)
    if n == 0:
        sys.exit("step_profile.py: no measured control step found in the trace")
    if want_series:
        # Every measured step in order (the first is the session's first control step).
        print("instructions per measured step, in order: " + " ".join(map(str, step_windows)))
    step_windows.sort()
    print(f"measured steps: {n}, instructions min {step_windows[0]} median "
          f"{step_windows[n // 2]} max {step_windows[-1]} (trace lines repeating the previous "
          f"PC, dropped: {repeats})")
    report("measured control step", steps, n)
    # What the most expensive tenth of the steps spend their instructions on.
    costly.sort(key=lambda w: -w[0])
    top_tenth = costly[:max(1, worst_n or n // 10)]
    worst = collections.Counter()
    for _, w in top_tenth:
        worst.update(w)
    report(f"the costliest {len(top_tenth)} steps (from {top_tenth[-1][0]} instructions)",
           worst, len(top_tenth))
    for (pat_name, site), c in sorted(callers.items(), key=lambda kv: -kv[1]):
        print(f"  callers of {pat_name}: {c / n:8.1f}  from {site}")
    report("whole session per step (all cycle work, idle loop, start-up)", total, n)
    if want_cycles:
        report("measured control step in estimated cycles (P = 2; see --cycles)", csteps, n,
               "cycles")
        cycle_report(seq, step_spans, insns)


def cycle_report(seq, spans, insns):
    """Estimated Cortex-M4F cycles per measured step (module doc, --cycles)."""
    per_p = {}
    extra = collections.Counter()
    code = set()
    missing = 0
    for p in (1, 2, 3):
        costs = []
        for a, b in spans:
            cyc = 0
            prev_ls = False
            prev_dest = None
            for i in range(a, b):
                pc = seq[i]
                insn = insns.get(pc)
                if insn is None:
                    missing += p == 2
                    cyc += 1
                    prev_ls = False
                    continue
                taken = i + 1 < len(seq) and seq[i + 1] != pc + insn[0]
                c, prev_ls = cycles_of(insn, taken, prev_ls, p)
                if prev_dest is not None and reads_reg(insn, prev_dest):
                    # The TRM: an FP arithmetic result consumed by the next instruction costs
                    # one cycle more.
                    c += 1
                    if p == 2:
                        extra["(fp result used next)"] += 1
                prev_dest = fp_dest(insn)
                cyc += c
                if p == 2:
                    code.add((pc, insn[0]))
                    base_c, _ = cycles_of(insn, taken, False, p)
                    if c != 1:
                        extra[base_mnemonic(insn[1])] += min(c, base_c) - 1
            costs.append(cyc)
        per_p[p] = costs
    n = len(spans)
    insn_counts = sorted(b - a for a, b in spans)
    nom = sorted(per_p[2])
    print(f"== estimated Cortex-M4F cycles per measured step (core only, zero wait states; P = 2, "
          f"[P = 1 .. P = 3]), over {n} steps")
    for label, f in (("mean", lambda v: sum(v) / len(v)), ("median", lambda v: sorted(v)[len(v) // 2]),
                     ("max", max)):
        print(f"  {label:6} {f(per_p[2]):7.0f} cycles [{f(per_p[1]):.0f} .. {f(per_p[3]):.0f}], "
              f"{f(per_p[2]) / 170:.1f} us at 170 MHz; instructions {f(insn_counts):.0f}")
    ratio = sum(nom) / max(1, sum(insn_counts))
    print(f"  cycles per instruction (P = 2): {ratio:.3f}")
    print("  cycles above one per instruction, per step, by instruction (P = 2):")
    for mn, c in extra.most_common(12):
        print(f"    {c / n:8.1f}  {mn}")
    print(f"  distinct code executed by the measured steps: {sum(sz for _, sz in code)} bytes "
          f"(the G474's ART instruction cache: 1 KiB)")
    if missing:
        print(f"  ({missing / n:.0f} instructions per step not found in the disassembly, 1 cycle each)")
    stalls, literals = flash_stalls(seq, spans, insns)
    print("  with the code in flash (4 wait states, ART cache and prefetch; module doc), per step:")
    for label, f in (("mean", lambda v: sum(v) / len(v)), ("max", max)):
        tot = [c + s for c, s in zip(per_p[2], stalls)]
        print(f"    {label:6} {f(tot):7.0f} cycles ({f(tot) / 170:.1f} us at 170 MHz), of which "
              f"flash stalls {f(stalls):.0f}")
    print(f"  literal-pool loads (PC-relative) per step: {sum(literals) / n:.0f} mean, "
          f"{max(literals)} max (with the code in CCM SRAM, the loads that share its bus)")


def flash_stalls(seq, spans, insns, ws=4, lines=128):
    """Flash wait-state stalls of each measured step with the code in flash behind the ART
    (module doc), and its PC-relative loads."""
    cache = collections.OrderedDict()
    in_span = bytearray(len(seq))
    for a, b in spans:
        for i in range(a, b):
            in_span[i] = 1
    span_of = {}
    for k, (a, b) in enumerate(spans):
        for i in range(a, b):
            span_of[i] = k
    stalls = [0] * len(spans)
    literals = [0] * len(spans)
    cur = None          # the 64-bit line being executed
    cur_cycles = 0      # cycles spent in it so far
    prev_ls = False
    for i, pc in enumerate(seq):
        insn = insns.get(pc)
        size = insn[0] if insn else 2
        line = pc >> 3
        last = (pc + size - 1) >> 3
        k = span_of.get(i)
        for ln in range(line, last + 1):
            if ln == cur:
                continue
            if ln in cache:
                cache.move_to_end(ln)
                stall = 0
            elif cur is not None and ln == cur + 1:
                stall = max(0, 1 + ws - cur_cycles)
            else:
                stall = ws
            cache[ln] = True
            if len(cache) > lines:
                cache.popitem(last=False)
            if k is not None:
                stalls[k] += stall
            cur, cur_cycles = ln, 0
        if insn is None:
            cur_cycles += 1
            continue
        taken = i + 1 < len(seq) and seq[i + 1] != pc + insn[0]
        c, prev_ls = cycles_of(insn, taken, prev_ls, 2)
        cur_cycles += c
        if k is not None and "[pc" in insn[2]:
            literals[k] += 1
    return stalls, literals


if __name__ == "__main__":
    main()
