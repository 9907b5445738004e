//! The project's own tasks, kept out of the product crates: every generated table of README.md
//! and docs/ (from the frame table, the acceptance thresholds and the recorded figures of
//! `docs/figures/`), and the check that each is what its generator writes today.
//!
//! ```sh
//! cargo xtask docs          # rewrite every generated table
//! cargo xtask check-docs    # exit 1 naming the stale documents
//! ```

pub mod protocol_tables;
pub mod readme;

use anyhow::{Context, Result};
use std::path::{Path, PathBuf};

/// The workspace's root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Every generated document: its path under the root and its text as it should be.
pub fn generated(root: &Path) -> Result<Vec<(&'static str, String)>> {
    let protocol_path = "docs/protocol.md";
    let doc = std::fs::read_to_string(root.join(protocol_path))
        .with_context(|| format!("cannot read {protocol_path}"))?;
    let mut protocol = String::new();
    protocol_tables::regenerate(&doc, &mut protocol)
        .map_err(|e| anyhow::anyhow!("{protocol_path}: {e:?}"))?;
    Ok(vec![
        (protocol_path, protocol),
        ("README.md", readme::regenerate(root)?),
        (readme::VCAN_DOC, readme::regenerate_vcan_doc(root)?),
    ])
}

/// The generated documents whose text on disk is not what the generators write.
pub fn stale(root: &Path) -> Result<Vec<&'static str>> {
    let mut out = Vec::new();
    for (path, fresh) in generated(root)? {
        let now = std::fs::read_to_string(root.join(path))
            .with_context(|| format!("cannot read {path}"))?;
        if now != fresh {
            out.push(path);
        }
    }
    Ok(out)
}
