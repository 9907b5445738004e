//! README.md's table of the default run is the one generated from the recorded metrics
//! (`docs/figures/metrics_{on,off}.json`) and today's acceptance thresholds.

use std::path::Path;

#[test]
fn readme_run_table_is_the_generated_one() {
    let root = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."));
    let fresh = host_hil::readme::regenerate(root).expect("README.md has the markers");
    let now = std::fs::read_to_string(root.join("README.md")).unwrap();
    assert!(
        fresh == now,
        "README.md's run table is stale: run `cargo run -p host-hil --example update_readme` \
         (scripts/update-figures does)"
    );
}

#[test]
fn vcan_doc_real_time_table_is_the_generated_one() {
    let root = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."));
    let fresh = host_hil::readme::regenerate_vcan_doc(root).expect("docs/vcan.md has the markers");
    let now = std::fs::read_to_string(root.join(host_hil::readme::VCAN_DOC)).unwrap();
    assert!(
        fresh == now,
        "docs/vcan.md's real-time table is stale: run `cargo run -p host-hil --example \
         update_readme` (scripts/latency-figures does)"
    );
}
