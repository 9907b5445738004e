//! Print the node's fault-class table (docs/protocol.md, "Fault classes"):
//! `cargo run -p ctrl-node --example fault_table`.

fn main() {
    let mut s = String::new();
    ctrl_node::faults::render(&ctrl_node::NodeConfig::default(), &mut s).expect("render");
    print!("{s}");
}
