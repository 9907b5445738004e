//! `cargo xtask docs | check-docs` (see the crate's docs).

use anyhow::{bail, Result};

fn main() -> Result<()> {
    let root = xtask::root();
    match std::env::args().nth(1).as_deref() {
        Some("docs") => {
            for (path, fresh) in xtask::generated(&root)? {
                let p = root.join(path);
                if std::fs::read_to_string(&p)? != fresh {
                    std::fs::write(&p, fresh)?;
                    eprintln!("{path}: generated tables updated");
                }
            }
            Ok(())
        }
        Some("check-docs") => {
            let stale = xtask::stale(&root)?;
            if stale.is_empty() {
                eprintln!("every generated table is current");
                Ok(())
            } else {
                bail!(
                    "stale generated tables in {}: run `cargo xtask docs` (scripts/update-figures does)",
                    stale.join(", ")
                )
            }
        }
        other => bail!(
            "usage: cargo xtask docs | check-docs (got {:?})",
            other.unwrap_or("nothing")
        ),
    }
}
