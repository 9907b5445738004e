//! What the integration tests of `hil` share: the binary run with arguments, a fresh folder
//! under the system's temporary directory, a process's output as text, a JSON file read.
//! Each test file takes it with `mod support;` and uses only some of it.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// `hil ARGS`, its output captured (standard input is closed, as `Command::output` does).
pub fn hil(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hil"))
        .args(args)
        .output()
        .expect("hil runs")
}

/// `TMP/hil-GROUP-PID-TAG`, removed if an earlier run left it (not created). GROUP keeps the
/// test files' folders apart; PID the concurrent runs of one file.
pub fn tmp(group: &str, tag: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("hil-{group}-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    p
}

/// Bytes of a process's output as text.
pub fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// A process's standard error as text.
pub fn stderr(o: &Output) -> String {
    text(&o.stderr)
}

/// A process's standard output as text.
pub fn stdout(o: &Output) -> String {
    text(&o.stdout)
}

/// A JSON file, parsed; a missing or broken file fails the test naming it.
pub fn json(p: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}
