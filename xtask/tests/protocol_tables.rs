//! The generated tables of `docs/protocol.md` are what the frame table gives today.

use xtask::protocol_tables::{regenerate, RegenerateError};

const DOC: &str = include_str!("../../docs/protocol.md");

fn regen(doc: &str) -> Result<String, RegenerateError> {
    let mut s = String::new();
    regenerate(doc, &mut s).map(|()| s)
}

#[test]
fn protocol_md_tables_are_the_generated_ones() {
    let fresh = regen(DOC).unwrap_or_else(|e| panic!("docs/protocol.md: {e:?}"));
    assert!(
        fresh == DOC,
        "docs/protocol.md's generated tables are stale: run \
         `cargo xtask docs` (or scripts/update-figures)"
    );
}

#[test]
fn only_the_text_between_the_markers_is_replaced() {
    let doc = DOC.replacen("| `cycle` | 16 | 32 |", "| `cycle` | 16 | 31 |", 1);
    assert_ne!(doc, DOC, "the fixture line exists");
    assert_eq!(regen(&doc).unwrap(), DOC);
    let outside = format!("{DOC}\ntrailing text\n");
    assert_eq!(regen(&outside).unwrap(), outside);
}

#[test]
fn a_document_without_markers_is_an_error_naming_the_section() {
    assert_eq!(
        regen("no markers\n"),
        Err(RegenerateError::MissingMarkers("signal-tables"))
    );
    let no_bus_load = DOC.replace("<!-- end generated: bus-load -->", "");
    assert_eq!(
        regen(&no_bus_load),
        Err(RegenerateError::MissingMarkers("bus-load"))
    );
}
