//! Print the frame and signal tables as Markdown (the source of the tables in
//! docs/protocol.md): `cargo run -p can-protocol --example signal_table`.

use can_protocol::{Schedule, SignalKind, DEFS};

fn main() {
    for d in &DEFS {
        let when = match d.schedule {
            Schedule::EveryCycle => "every cycle (1 ms)".to_string(),
            Schedule::Slotted { period, offset } => {
                format!("cycles k with k mod {period} = {offset} ({} ms)", period)
            }
            Schedule::Event => "event".to_string(),
        };
        println!(
            "#### {} — id 0x{:03X}, {} bytes, sent by {:?}, {}, data ID 0x{:04X}\n",
            d.name, d.id, d.len, d.sender, when, d.data_id
        );
        println!("| signal | start bit | bits | signed | factor | offset | min | max | unit |");
        println!("|---|---|---|---|---|---|---|---|---|");
        for s in d.signals {
            let (min, max) = match s.kind {
                SignalKind::Crc => ("CRC-8".to_string(), String::new()),
                SignalKind::AliveCounter => ("0".to_string(), "255".to_string()),
                _ => (format!("{}", s.min), format!("{}", s.max)),
            };
            println!(
                "| `{}` | {} | {} | {} | {} | {} | {} | {} | {} |",
                s.name,
                s.start_bit,
                s.bits,
                if s.signed { "yes" } else { "no" },
                s.factor,
                s.offset,
                min,
                max,
                s.unit
            );
        }
        println!();
    }
}
