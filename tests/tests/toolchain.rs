//! The rustc floor is declared once per lock file (the workspace's and the firmware's
//! `rust-version`), and `scripts/firmware-build` upgrades Debian's rustc-web to it. A
//! dependency update that raises a locked crate's own `rust-version` above the declared floor
//! must fail here, not on a fresh machine whose apt lists offer an older rustc.

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// "1.87" or "1.87.0" as (major, minor, patch).
fn parse_version(v: &str) -> (u32, u32, u32) {
    let mut it = v.split('.').map(|p| p.parse::<u32>().unwrap_or(0));
    (
        it.next().unwrap_or(0),
        it.next().unwrap_or(0),
        it.next().unwrap_or(0),
    )
}

/// The `rust-version = "…"` of a manifest's `[package]` or `[workspace.package]`.
fn declared_floor(manifest: &Path) -> (u32, u32, u32) {
    let text = std::fs::read_to_string(manifest).expect("read manifest");
    let line = text
        .lines()
        .find(|l| l.trim_start().starts_with("rust-version") && l.contains('"'))
        .unwrap_or_else(|| panic!("{} declares no rust-version", manifest.display()));
    let v = line.split('"').nth(1).expect("quoted version");
    parse_version(v)
}

/// The highest `rust-version` among the locked third-party packages of a manifest, and its name.
fn highest_locked(manifest: &Path) -> ((u32, u32, u32), String) {
    let out = Command::new(env!("CARGO"))
        .args([
            "metadata",
            "--format-version",
            "1",
            "--locked",
            "--manifest-path",
        ])
        .arg(manifest)
        .output()
        .expect("run cargo metadata");
    assert!(
        out.status.success(),
        "cargo metadata failed for {}: {}",
        manifest.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let meta: serde_json::Value = serde_json::from_slice(&out.stdout).expect("metadata json");
    meta["packages"]
        .as_array()
        .expect("packages")
        .iter()
        .filter(|p| !p["source"].is_null())
        .filter_map(|p| {
            let v = p["rust_version"].as_str()?;
            Some((
                parse_version(v),
                format!("{} {}", p["name"].as_str()?, p["version"].as_str()?),
            ))
        })
        .max()
        .expect("at least one locked dependency declares a rust-version")
}

#[test]
fn workspace_rust_version_is_at_least_every_locked_dependencys() {
    let manifest = root().join("Cargo.toml");
    let floor = declared_floor(&manifest);
    let (need, who) = highest_locked(&manifest);
    assert!(
        floor >= need,
        "workspace rust-version {floor:?} is below {who}'s {need:?}: raise it in Cargo.toml"
    );
}

#[test]
fn firmware_rust_version_is_at_least_every_locked_dependencys() {
    let manifest = root().join("firmware").join("Cargo.toml");
    let floor = declared_floor(&manifest);
    let (need, who) = highest_locked(&manifest);
    assert!(
        floor >= need,
        "firmware rust-version {floor:?} is below {who}'s {need:?}: raise it in firmware/Cargo.toml \
         (scripts/firmware-build installs Debian's rustc-web at that version or newer)"
    );
}

#[test]
fn version_parsing_orders_as_rustc_does() {
    assert!(parse_version("1.88") > parse_version("1.87.0"));
    assert_eq!(parse_version("1.87"), (1, 87, 0));
    assert!(parse_version("1.85.1") < parse_version("1.87"));
}
