//! Rewrites README.md's generated table of the default run from `docs/figures/metrics_*.json`
//! (`scripts/update-figures` runs this after it records the run):
//! `cargo run -p host-hil --example update_readme`.

fn main() -> anyhow::Result<()> {
    let root = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."));
    let fresh = host_hil::readme::regenerate(root)?;
    let path = root.join("README.md");
    if std::fs::read_to_string(&path)? != fresh {
        std::fs::write(&path, fresh)?;
        eprintln!("README.md: generated table updated");
    }
    let fresh = host_hil::readme::regenerate_vcan_doc(root)?;
    let path = root.join(host_hil::readme::VCAN_DOC);
    if std::fs::read_to_string(&path)? != fresh {
        std::fs::write(&path, fresh)?;
        eprintln!("{}: generated table updated", host_hil::readme::VCAN_DOC);
    }
    Ok(())
}
