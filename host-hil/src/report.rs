//! Printed reports: the bus-load budget (`hil bus-load`).

use can_protocol::bus_load::{budget, worst_cycle, DATA_BPS, MAX_LOAD, NOMINAL_BPS};
use can_protocol::Schedule;

/// Print every frame's worst-case bits and time and the worst 1 ms cycle.
pub fn print_bus_load() {
    println!(
        "CAN FD, 11-bit ids, BRS: {} kbit/s nominal, {} Mbit/s data; worst-case bit stuffing\n",
        NOMINAL_BPS / 1000,
        DATA_BPS / 1_000_000
    );
    println!(
        "{:<16} {:>5} {:>4} {:>12} {:>9} {:>9} {:>9}",
        "frame", "id", "len", "schedule", "nom bits", "data bits", "time µs"
    );
    for f in budget() {
        let sched = match f.schedule {
            Schedule::EveryCycle => "1 ms".to_string(),
            Schedule::Slotted { period, offset } => format!("{period} ms @{offset}"),
            Schedule::Event => "event".to_string(),
        };
        println!(
            "{:<16} 0x{:03X} {:>4} {:>12} {:>9} {:>9} {:>9.1}",
            f.name, f.id, f.len, sched, f.bits.nominal, f.bits.data, f.time_us
        );
    }
    let w = worst_cycle();
    println!(
        "\nworst cycle (k mod hyperperiod = {}): {:.1} µs of 1000 µs = {:.1} % (budget {:.0} %)",
        w.cycle,
        w.busy_us,
        100.0 * w.load(),
        100.0 * MAX_LOAD
    );
    let events: f64 = budget()
        .filter(|f| f.schedule == Schedule::Event)
        .map(|f| f.time_us)
        .sum();
    println!(
        "with every event frame in the same cycle too: {:.1} µs = {:.1} %",
        w.busy_us + events,
        (w.busy_us + events) / 10.0
    );
}
