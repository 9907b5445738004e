//! The repository stands alone: no file in it (code, comments, scripts, docs) points at a
//! document a clone does not have — a design brief cited by section, a tracker's issue number,
//! or an absolute path on the machine it was written on. What the code relies on lives in
//! `docs/`.

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// Every file of the tree that git tracks or would track (untracked but not ignored).
fn tree_files(root: &Path) -> Vec<PathBuf> {
    let out = Command::new("git")
        .args([
            "ls-files",
            "-z",
            "--cached",
            "--others",
            "--exclude-standard",
        ])
        .current_dir(root)
        .output()
        .expect("run git ls-files");
    assert!(out.status.success(), "git ls-files failed");
    out.stdout
        .split(|&b| b == 0)
        .filter(|p| !p.is_empty())
        .map(|p| root.join(String::from_utf8_lossy(p).as_ref()))
        .filter(|p| p.is_file())
        .collect()
}

/// The references to outside the tree that `line` contains, as short descriptions.
fn outside_references(line: &str) -> Vec<&'static str> {
    // Assembled from parts so that this file does not match itself.
    let brief = ["SPEC", " section"].concat();
    let brief_sign = ["SPEC", " §"].concat();
    let shared = ["..", "/shared"].concat();
    let home = ["/wo", "rk/"].concat();
    let mut found = Vec::new();
    if line.contains(&brief) || line.contains(&brief_sign) {
        found.push("a section of a design brief the tree does not hold");
    }
    if line.contains(&shared) || line.contains(&home) {
        found.push("a path outside the repository");
    }
    let lower = line.to_lowercase();
    for (at, _) in lower.match_indices("issue") {
        let rest = lower[at + "issue".len()..].trim_start_matches(['s', ' ', '#']);
        if rest.starts_with(|c: char| c.is_ascii_digit()) {
            found.push("an issue number");
            break;
        }
    }
    found
}

#[test]
fn the_detector_finds_each_kind_of_outside_reference() {
    assert_eq!(outside_references("the inverse (SPEC section 2)").len(), 1);
    assert_eq!(outside_references("toolchain (SPEC §5)").len(), 1);
    assert_eq!(outside_references("see ../shared/SPEC.md").len(), 1);
    assert_eq!(outside_references("cd /work/main").len(), 1);
    assert_eq!(outside_references("of issue 3 item 8").len(), 1);
    assert_eq!(outside_references("(issue #12)").len(), 1);
    assert_eq!(outside_references("issues 2 and 3").len(), 1);
    assert!(
        outside_references("`docs/derivation.md` §6, tests/vcan/session.sh HIL SPEC.json")
            .is_empty()
    );
    assert!(outside_references("a known issue with QEMU 7").is_empty());
}

#[test]
fn no_file_in_the_tree_points_outside_it() {
    let root = root();
    let mut bad = Vec::new();
    // This file's fixtures above are the one place the patterns may appear.
    let this_file = root.join(file!());
    for path in tree_files(&root).into_iter().filter(|p| *p != this_file) {
        let Ok(text) = std::fs::read_to_string(&path) else {
            continue; // binary
        };
        for (n, line) in text.lines().enumerate() {
            for what in outside_references(line) {
                bad.push(format!(
                    "{}:{}: {what}: {}",
                    path.strip_prefix(&root).unwrap_or(&path).display(),
                    n + 1,
                    line.trim()
                ));
            }
        }
    }
    assert!(
        bad.is_empty(),
        "references to outside the repository (move what they say into docs/):\n{}",
        bad.join("\n")
    );
}
