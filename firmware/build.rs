//! Picks the board's memory map and link scripts.
//!
//! Exactly one board feature must be on; `memory/<board>.x` is copied to `OUT_DIR/memory.x`, where
//! cortex-m-rt's `link.x` finds it (`INCLUDE memory.x`).
use std::{env, fs, path::PathBuf};

fn main() {
    let stm32 = env::var_os("CARGO_FEATURE_STM32G474").is_some();
    let qemu = env::var_os("CARGO_FEATURE_QEMU").is_some();
    let board = match (stm32, qemu) {
        (true, false) => "stm32g474",
        (false, true) => "qemu",
        (false, false) => {
            // `cargo check` without a board (e.g. an IDE): nothing to link, nothing to pick.
            println!("cargo:rerun-if-changed=build.rs");
            return;
        }
        (true, true) => panic!("enable exactly one board feature: `stm32g474` or `qemu`"),
    };
    let out = PathBuf::from(env::var_os("OUT_DIR").expect("OUT_DIR"));
    let src = format!("memory/{board}.x");
    fs::copy(&src, out.join("memory.x")).expect("copy memory.x");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed={src}");
    println!("cargo:rerun-if-changed=build.rs");
    // cortex-m-rt's linker script (vector table, sections, stack).
    println!("cargo:rustc-link-arg-bins=-Tlink.x");
    if stm32 {
        // defmt's symbol table for the log decoder (probe-rs / defmt-print).
        println!("cargo:rustc-link-arg-bins=-Tdefmt.x");
    }
    // Fail the link instead of silently overlapping .data/.bss with the stack.
    println!("cargo:rustc-link-arg-bins=--nmagic");
}
