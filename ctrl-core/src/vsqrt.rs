//! √x for f32 on a Cortex-M with a single-precision FPU: the `VSQRT.F32` instruction.
//!
//! Why: without `std`, `f32::sqrt` does not exist and nalgebra/simba fall back to
//! `libm::sqrtf`, an integer algorithm of tens of instructions on the M4F (docs/firmware.md);
//! the FPU does it in one (14 cycles). Both are IEEE 754 correctly rounded, so the result is the
//! same bit pattern as `libm::sqrtf` and as the host's `sqrtss`: the SIL controller and the
//! firmware stay bit-identical.
//!
//! How: `asm!` cannot name S registers on `thumbv7em-none-eabihf` (the `sreg` class needs the
//! `vfp2` feature, which that target's `vfp4d16sp` does not imply), so the instruction lives in
//! a two-instruction leaf function in `global_asm!`, called through the hard-float AAPCS
//! (argument and result in s0).

core::arch::global_asm!(
    ".section .text.ctrl_core_vsqrt_f32,\"ax\",%progbits",
    ".global ctrl_core_vsqrt_f32",
    ".type ctrl_core_vsqrt_f32,%function",
    ".thumb_func",
    // The integrated assembler does not take the FPU from the target's features.
    ".fpu fpv4-sp-d16",
    "ctrl_core_vsqrt_f32:",
    "vsqrt.f32 s0, s0",
    "bx lr",
    ".size ctrl_core_vsqrt_f32, . - ctrl_core_vsqrt_f32",
);

extern "C" {
    fn ctrl_core_vsqrt_f32(x: f32) -> f32;
}

/// Correctly rounded √x (NaN for x < 0, as IEEE 754).
#[inline]
pub fn sqrt(x: f32) -> f32 {
    // SAFETY: the callee (above) reads s0, writes s0 and returns; it touches no memory and no
    // other register, and follows the AAPCS-VFP calling convention that `extern "C"` selects
    // on an eabihf target (the only configuration this module is compiled for, see lib.rs).
    unsafe { ctrl_core_vsqrt_f32(x) }
}
