//! Printed reports: the bus-load budget (`hil bus-load`).

use can_protocol::bus_load::{
    budget, control_path_with_events, worst_cycle, worst_cycle_with_events, DATA_BPS, MAX_LOAD,
    NOMINAL_BPS,
};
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
    let c = control_path_with_events();
    println!(
        "control-loop frames + one Command + one Fault: {:.1} µs = {:.1} % (budget {:.0} %)",
        c.busy_us,
        100.0 * c.load(),
        100.0 * MAX_LOAD
    );
    let e = worst_cycle_with_events();
    println!(
        "worst cycle + one Command, one Fault and one CommandAck (rare; reported, not budgeted): {:.1} µs = {:.1} %",
        e.busy_us,
        100.0 * e.load()
    );
}
