//! `hil qemu-cmd`: the QEMU command line `hil` uses, printed or run for the scripts
//! (scripts/firmware-build --bench, firmware/runner), with the firmware told the same
//! `-icount` shift QEMU runs at, and QEMU's exit code as its own.

use std::path::PathBuf;
use std::process::Command;

mod support;
use support::{hil, text};

#[test]
fn print_gives_one_line_with_the_shift_from_the_firmware_words() {
    let o = hil(&[
        "qemu-cmd",
        "--print",
        "--kernel",
        "/fw/qemu.elf",
        "--qemu-arg=-S",
        "--",
        "icount_shift=0",
        "bench",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let out = text(&o.stdout);
    assert_eq!(out.lines().count(), 1, "{out}");
    for part in [
        "qemu-system-arm -machine mps2-an386 ",
        " -icount shift=0,sleep=off ",
        " -append 'icount_shift=0 bench' ",
        " -kernel /fw/qemu.elf -S",
    ] {
        assert!(out.contains(part), "{part:?} not in {out}");
    }
    // Without a word or flag: the shift `hil run --controller qemu` uses, told to the firmware.
    let o = hil(&["qemu-cmd", "--print", "--kernel", "/fw/qemu.elf"]);
    let out = text(&o.stdout);
    assert!(
        out.contains(" -icount shift=3,sleep=off -append icount_shift=3 "),
        "{out}"
    );
}

#[test]
fn a_shift_word_that_contradicts_the_flag_or_is_no_number_is_rejected() {
    let o = hil(&[
        "qemu-cmd",
        "--print",
        "--icount-shift",
        "1",
        "--",
        "icount_shift=2",
    ]);
    assert!(!o.status.success());
    let e = text(&o.stderr);
    assert!(
        e.contains("icount_shift=2") && e.contains("--icount-shift 1"),
        "{e}"
    );
    let o = hil(&["qemu-cmd", "--print", "--", "icount_shift=x"]);
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("icount_shift=x"));
}

#[test]
fn a_missing_image_is_named_with_how_to_build_it() {
    let o = hil(&["qemu-cmd", "--kernel", "/nonexistent/qemu.elf"]);
    assert!(!o.status.success());
    let e = text(&o.stderr);
    assert!(
        e.contains("/nonexistent/qemu.elf") && e.contains("scripts/firmware-build"),
        "{e}"
    );
}

/// Runs the image: the benchmark exits 0 with its step figure; a shift the firmware cannot
/// convert exits non-zero with the firmware's message. Skipped (passes with a note) when the
/// image or qemu-system-arm is missing.
#[test]
fn running_the_image_passes_on_the_firmwares_output_and_exit_code() {
    let image = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/firmware/qemu.elf");
    let qemu = Command::new("qemu-system-arm").arg("--version").output();
    if !image.is_file() || !qemu.is_ok_and(|o| o.status.success()) {
        // scripts/test builds the image and installs QEMU before the workspace's tests: in CI
        // a missing one is a failure, not a skip.
        assert!(
            std::env::var_os("CI").is_none(),
            "CI: needs {} and qemu-system-arm (scripts/test provides both)",
            image.display()
        );
        eprintln!("skipped: needs {} and qemu-system-arm", image.display());
        return;
    }
    let o = hil(&["qemu-cmd", "--icount-shift", "0", "--", "bench"]);
    let e = text(&o.stderr);
    assert!(o.status.success(), "{e}");
    assert!(e.contains("bench: ctrl_step steps=1000 "), "{e}");
    let o = hil(&["qemu-cmd", "--", "icount_shift=4"]);
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("bad icount_shift"));
}
