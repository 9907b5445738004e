//! Print the DBC file generated from the frame table:
//! `cargo run -p can-protocol --example gen_dbc > can-protocol/protocol.dbc`.

fn main() {
    let mut s = String::new();
    can_protocol::dbc::write_dbc(&mut s).expect("writing to a String cannot fail");
    print!("{s}");
}
