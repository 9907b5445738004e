#!/usr/bin/env python3
"""Where the firmware's instructions go: attributes a QEMU instruction trace to functions.

Usage: step_profile.py TRACE ELF [--top N] [--callers NAME]... [--worst N]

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
    with open(trace, "rb") as f:
        for line in f:
            m = pat.search(line)
            if m:
                seq.append(int(m.group(1), 16))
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
    for pc in seq:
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
                step_windows.append(win_total)
                costly.append((win_total, window))
                for c, n in window.items():
                    steps[c] += n
            in_window = mk == 1
            window = collections.Counter()
            win_total = 0
            window_has_step = False
        elif in_window:
            window[ctx] += 1
            win_total += 1
            if callers_of and stack and stack[-1][0] >= 0:
                top_name = funcs[stack[-1][0]][2]
                for pat_name in callers_of:
                    if pat_name in top_name:
                        site = stack[-1][1]
                        where = " < ".join(short(n) for n in site[:4]) if site else "?"
                        callers[(pat_name, where)] += 1
        prev_pc = pc

    def report(title, counter, n):
        inc = collections.Counter()
        for ctx, c in counter.items():
            for name in ctx:
                inc[name] += c
        tot = sum(counter.values())
        print(f"== {title}: {tot / n:.0f} instructions per step (over {n})")
        # Names on every instruction (Reset, main, the loop) say nothing.
        for name, c in [kv for kv in inc.most_common() if kv[1] < tot][:top]:
            print(f"{c / n:9.1f} {100 * c / tot:5.1f}%  {short(name)[:140]}")

    n = len(step_windows)
    if n == 0:
        sys.exit("step_profile.py: no measured control step found in the trace")
    step_windows.sort()
    print(f"measured steps: {n}, instructions min {step_windows[0]} median "
          f"{step_windows[n // 2]} max {step_windows[-1]}")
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


if __name__ == "__main__":
    main()
