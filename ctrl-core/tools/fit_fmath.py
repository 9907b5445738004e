#!/usr/bin/env python3
"""Derives the polynomial coefficients and reduction constants of ctrl-core/src/fmath.rs.

Run once: `python3 ctrl-core/tools/fit_fmath.py` (needs only mpmath, which downloads nothing;
about one minute). It prints the Rust constants that fmath.rs contains, each with its f32 bit
pattern, and for every kernel the weighted minimax error before and after rounding the
coefficients to f32, in units of 2^-24 (an f32 ulp is 2^-24..2^-23 relative).

Method: Remez exchange (mpmath, 50 digits) for a polynomial in the powers listed, weighted so
that the error is the *relative* error of the whole function, e.g. for sin
    sin r ~ r + r^3 S(r^2),  weight r^3 / sin r  on  r^2 in [0, (pi/4 (1 + 1e-4))^2].
The small margins beyond the nominal intervals cover the reduction picking a quadrant off by
one near a half-way point (|r| then exceeds pi/4 by < 1e-4 relative).
"""
import struct

import mpmath as mp

mp.mp.dps = 50


def f32(x):
    """The f32 nearest to the mpf x (round to nearest; exact tie-break is irrelevant here)."""
    d = float(x)
    c = struct.unpack('<f', struct.pack('<f', d))[0]
    b = struct.unpack('<I', struct.pack('<f', c))[0]
    cands = [c] + [struct.unpack('<f', struct.pack('<I', (b + db) & 0xFFFFFFFF))[0] for db in (-1, 1)]
    return min(cands, key=lambda v: abs(mp.mpf(v) - x))


def bits(v):
    return struct.unpack('<I', struct.pack('<f', v))[0]


def lit(v):
    """Shortest decimal literal that parses back to the f32 v."""
    for n in range(1, 12):
        s = f"{v:.{n}e}"
        if struct.unpack('<f', struct.pack('<f', float(s)))[0] == v:
            m, e = s.split('e')
            e = int(e)
            return f"{float(s)!r}" if -5 <= e < 8 else f"{m}e{e}"
    raise ValueError(v)


def remez(F, W, powers, a, b, iters=40, grid=3001):
    n = len(powers)
    ref = [(a + b) / 2 - (b - a) / 2 * mp.cos(mp.pi * (i + mp.mpf('0.01') * (i == n // 2)) / n)
           for i in range(n + 1)]
    xs = [a + (b - a) * (1 - mp.cos(mp.pi * i / grid)) / 2 for i in range(grid + 1)]
    for _ in range(iters):
        A = mp.matrix(n + 1, n + 1)
        y = mp.matrix(n + 1, 1)
        for i, x in enumerate(ref):
            for j, p in enumerate(powers):
                A[i, j] = x ** p
            A[i, n] = (-1) ** i / W(x)
            y[i] = F(x)
        sol = mp.lu_solve(A, y)
        c = [sol[j] for j in range(n)]
        E = sol[n]
        es = [W(x) * (sum(cj * x ** p for cj, p in zip(c, powers)) - F(x)) for x in xs]
        ext, start = [], 0
        for i in range(1, len(xs) + 1):
            if i == len(xs) or mp.sign(es[i]) != mp.sign(es[start]):
                k = max(range(start, i), key=lambda j: abs(es[j]))
                ext.append((xs[k], es[k]))
                start = i
        while len(ext) > n + 1:
            ext.pop(0 if abs(ext[0][1]) < abs(ext[-1][1]) else -1)
        if len(ext) < n + 1:
            break
        ref = [x for x, _ in ext]
        if max(abs(e) for _, e in ext) - abs(E) < abs(E) * mp.mpf('1e-6'):
            break
    return c, abs(E)


def kernel(name, F, W, powers, a, b):
    c, E = remez(F, W, powers, a, b)
    c32 = [f32(x) for x in c]
    xs = [x for x in (a + (b - a) * i / 20000 for i in range(20001)) if x != 0]
    err = max(abs(W(x) * (sum(mp.mpf(cj) * x ** p for cj, p in zip(c32, powers)) - F(x))) for x in xs)
    print(f"// {name}: powers {powers} of t on [{mp.nstr(a, 6)}, {mp.nstr(b, 8)}]; relative error "
          f"{mp.nstr(E * 2**24, 3)} x 2^-24 (minimax), {mp.nstr(err * 2**24, 3)} x 2^-24 (f32 coefficients)")
    for p, x in zip(powers, c32):
        print(f"const {name.upper()}_{p}: f32 = {lit(x)}; // {bits(x):#010x}")


sq = mp.sqrt
tiny = mp.mpf('1e-20')
m3 = lambda t: t ** mp.mpf(1.5)

print("// ---- reduction constants ----")
pio2 = mp.pi / 2
rest, unit = pio2, mp.mpf(2) ** -14
for i in range(3):  # 15 significant bits each: k * PIO2_i is exact for |k| <= 511
    p = mp.floor(rest / unit) * unit
    rest -= p
    unit /= 2 ** 15
    print(f"const PIO2_{i + 1}: f32 = {lit(f32(p))}; // {bits(f32(p)):#010x}")
p4 = f32(rest)
print(f"const PIO2_4: f32 = {lit(p4)}; // {bits(p4):#010x}, pi/2 - PIO2_1..4 = {mp.nstr(rest - p4, 3)}")
print(f"const FRAC_2_PI: f32 = {lit(f32(2 / mp.pi))}; // {bits(f32(2 / mp.pi)):#010x}")
with mp.workdps(120):  # 256 bits of 2/pi need more than the 50 digits used elsewhere
    t = 2 / mp.pi
    words = []
    for _ in range(8):
        t *= 2 ** 32
        words.append(int(mp.floor(t)))
        t -= words[-1]
print("const TWO_OVER_PI: [u32; 8] = [" + ", ".join(f"{w:#010x}" for w in words) + "];")
print(f"const PIO2_Q63: u64 = {int(mp.nint(pio2 * 2 ** 63)):#x};")
for name, v in [("PI", mp.pi), ("PI_2", pio2), ("PI_4", mp.pi / 4), ("PI_3_4", 3 * mp.pi / 4)]:
    hi = f32(v)
    lo = f32(v - hi)
    print(f"const {name}_HI: f32 = {lit(hi)}; // {bits(hi):#010x}\nconst {name}_LO: f32 = {lit(lo)}; // {bits(lo):#010x}")
ln2 = mp.log(2)
hi = mp.mpf(355) / 512  # 9 significant bits: k * LN2_HI exact for |k| < 2^15
lo = f32(ln2 - hi)
print(f"const LN2_HI: f32 = {lit(f32(hi))}; // {bits(f32(hi)):#010x}\nconst LN2_LO: f32 = {lit(lo)}; "
      f"// {bits(lo):#010x}, ln 2 - LN2_HI - LN2_LO = {mp.nstr(ln2 - hi - lo, 3)}")
print(f"const LOG2_E: f32 = {lit(f32(1 / ln2))}; // {bits(f32(1 / ln2)):#010x}")
print(f"const TAN_PI_8: f32 = {lit(f32(mp.tan(mp.pi / 8)))}; // {bits(f32(mp.tan(mp.pi / 8))):#010x}")
print(f"const SQRT_2: f32 = {lit(f32(sq(2)))}; // {bits(f32(sq(2))):#010x}")

print("// ---- kernels ----")
rmax = (mp.pi / 4) * (1 + mp.mpf('1e-4'))
kernel("sin", lambda t: (mp.sin(sq(t)) - sq(t)) / m3(t), lambda t: m3(t) / mp.sin(sq(t)), [0, 1, 2], tiny, rmax ** 2)
kernel("cos", lambda t: (mp.cos(sq(t)) - 1 + t / 2) / t ** 2, lambda t: t ** 2 / mp.cos(sq(t)), [0, 1, 2], tiny, rmax ** 2)
kernel("tan", lambda t: (mp.tan(sq(t)) - sq(t)) / m3(t), lambda t: m3(t) / mp.tan(sq(t)), list(range(6)), tiny, rmax ** 2)
h = mp.log(2) / 2 * mp.mpf('1.01')
kernel("exp", lambda r: (mp.exp(r) - 1 - r) / r ** 2, lambda r: r ** 2 / mp.exp(r), list(range(5)), -h, h)
lo_f, hi_f = (sq(mp.mpf(0.5)) - 1) * mp.mpf('1.0001'), (sq(2) - 1) * mp.mpf('1.0001')
kernel("log", lambda f: (mp.log1p(f) - f + f ** 2 / 2) / f ** 3, lambda f: f ** 3 / mp.log1p(f), list(range(8)), lo_f, hi_f)
kernel("atan", lambda u: (mp.atan(sq(u)) - sq(u)) / m3(u), lambda u: m3(u) / mp.atan(sq(u)), list(range(5)),
       tiny, mp.tan(mp.pi / 8) ** 2 * mp.mpf('1.0001'))
kernel("asin", lambda u: (mp.asin(sq(u)) - sq(u)) / m3(u), lambda u: m3(u) / mp.asin(sq(u)), list(range(5)),
       tiny, mp.mpf(0.25))
