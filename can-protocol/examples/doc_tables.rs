//! The generated tables of `docs/protocol.md` (signal tables, bus load):
//! `cargo run -p can-protocol --example doc_tables -- --write` rewrites them between their
//! markers; without `--write` it prints the tables.

use can_protocol::doc_tables::{regenerate, SECTIONS};

fn main() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/protocol.md");
    if std::env::args().any(|a| a == "--write") {
        let doc = std::fs::read_to_string(path).expect("read docs/protocol.md");
        let mut new = String::new();
        regenerate(&doc, &mut new).unwrap_or_else(|e| panic!("docs/protocol.md: {e:?}"));
        if new != doc {
            std::fs::write(path, new).expect("write docs/protocol.md");
            eprintln!("docs/protocol.md: generated tables updated");
        }
    } else {
        for (_, write) in SECTIONS {
            let mut s = String::new();
            write(&mut s).expect("write to a String");
            print!("{s}");
        }
    }
}
