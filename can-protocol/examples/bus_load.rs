//! Print the worst-case bus-load budget: `cargo run -p can-protocol --example bus_load`.

use can_protocol::bus_load::*;
use can_protocol::Schedule;

fn main() {
    println!("| frame | id | bytes | schedule | nominal bits | data bits | worst-case µs |");
    println!("|---|---|---|---|---|---|---|");
    for f in budget() {
        let when = match f.schedule {
            Schedule::EveryCycle => "every cycle".to_string(),
            Schedule::Slotted { period, offset } => format!("k mod {period} = {offset}"),
            Schedule::Event => "event".to_string(),
        };
        println!(
            "| {} | 0x{:03X} | {} | {} | {} | {} | {:.1} |",
            f.name, f.id, f.len, when, f.bits.nominal, f.bits.data, f.time_us
        );
    }
    let w = worst_cycle();
    println!(
        "\nworst cycle (k mod 100 = {}): {:.1} µs = {:.1} %",
        w.cycle,
        w.busy_us,
        w.load() * 100.0
    );
    let c = control_path_with_events();
    println!(
        "control-loop frames + one Command + one Fault: {:.1} µs = {:.1} %",
        c.busy_us,
        c.load() * 100.0
    );
    let e = worst_cycle_with_events();
    println!(
        "worst cycle + one Command, one Fault and one CommandAck: {:.1} µs = {:.1} %",
        e.busy_us,
        e.load() * 100.0
    );
}
