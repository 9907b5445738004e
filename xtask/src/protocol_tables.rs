//! The Markdown tables of `docs/protocol.md` ("Signal tables", "Bus load"), generated from the
//! frame table so that the document cannot drift from the code. Each table sits between
//! `<!-- generated: NAME -->` and `<!-- end generated: NAME -->` markers; the test
//! `xtask/tests/docs.rs` (and `cargo xtask check-docs`) fails when the text between them is not
//! what these functions write, and `cargo xtask docs` (called by `scripts/update-figures`)
//! rewrites it.

use can_protocol::bus_load::{
    budget, control_path_with_events, worst_cycle, worst_cycle_with_events,
};
use can_protocol::{Schedule, Sender, SignalKind, DEFS};
use core::fmt::{self, Write};

/// Writes one generated section.
pub type SectionWriter = fn(&mut dyn Write) -> fmt::Result;

/// The generated sections of `docs/protocol.md`: marker name and writer.
pub const SECTIONS: [(&str, SectionWriter); 2] = [
    ("signal-tables", write_signal_tables),
    ("bus-load", write_bus_load),
];

fn sender(s: Sender) -> &'static str {
    match s {
        Sender::Hil => "Hil",
        Sender::Controller => "Controller",
    }
}

/// One `####` heading and signal table per frame, in [`DEFS`] order.
pub fn write_signal_tables(w: &mut dyn Write) -> fmt::Result {
    for d in &DEFS {
        write!(
            w,
            "#### {} — id 0x{:03X}, {} bytes, sent by {}, ",
            d.name,
            d.id,
            d.len,
            sender(d.sender)
        )?;
        match d.schedule {
            Schedule::EveryCycle => write!(w, "every cycle (1 ms)")?,
            Schedule::Slotted { period, offset } => {
                write!(w, "cycles k with k mod {period} = {offset} ({period} ms)")?
            }
            Schedule::Event => write!(w, "event")?,
        }
        writeln!(w, ", data ID 0x{:04X}\n", d.data_id)?;
        writeln!(
            w,
            "| signal | start bit | bits | signed | factor | offset | min | max | unit |"
        )?;
        writeln!(w, "|---|---|---|---|---|---|---|---|---|")?;
        for s in d.signals {
            write!(
                w,
                "| `{}` | {} | {} | {} | {} | {} | ",
                s.name,
                s.start_bit,
                s.bits,
                if s.signed { "yes" } else { "no" },
                s.factor,
                s.offset
            )?;
            match s.kind {
                SignalKind::Crc => write!(w, "CRC-8 |  |")?,
                SignalKind::AliveCounter => write!(w, "0 | 255 |")?,
                _ => write!(w, "{} | {} |", s.min, s.max)?,
            }
            writeln!(w, " {} |", s.unit)?;
        }
        writeln!(w)?;
    }
    Ok(())
}

/// The per-frame worst-case table and the three cycle totals.
pub fn write_bus_load(w: &mut dyn Write) -> fmt::Result {
    writeln!(
        w,
        "| frame | id | bytes | schedule | nominal bits | data bits | worst-case µs |"
    )?;
    writeln!(w, "|---|---|---|---|---|---|---|")?;
    for f in budget() {
        write!(w, "| {} | 0x{:03X} | {} | ", f.name, f.id, f.len)?;
        match f.schedule {
            Schedule::EveryCycle => write!(w, "every cycle")?,
            Schedule::Slotted { period, offset } => write!(w, "k mod {period} = {offset}")?,
            Schedule::Event => write!(w, "event")?,
        }
        writeln!(
            w,
            " | {} | {} | {:.1} |",
            f.bits.nominal, f.bits.data, f.time_us
        )?;
    }
    let c = worst_cycle();
    writeln!(
        w,
        "\nworst cycle (k mod 100 = {}): {:.1} µs = {:.1} %",
        c.cycle,
        c.busy_us,
        c.load() * 100.0
    )?;
    let c = control_path_with_events();
    writeln!(
        w,
        "control-loop frames + one Command + one Fault: {:.1} µs = {:.1} %",
        c.busy_us,
        c.load() * 100.0
    )?;
    let c = worst_cycle_with_events();
    writeln!(
        w,
        "worst cycle + one Command, one Fault and one CommandAck: {:.1} µs = {:.1} %",
        c.busy_us,
        c.load() * 100.0
    )
}

/// Why [`regenerate`] failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RegenerateError {
    /// The document lacks the begin or end marker of this section (or has them out of order;
    /// sections must appear in [`SECTIONS`] order).
    MissingMarkers(&'static str),
    /// The writer returned an error.
    Write,
}

impl From<fmt::Error> for RegenerateError {
    fn from(_: fmt::Error) -> Self {
        RegenerateError::Write
    }
}

/// Writes `doc` to `w` with the text between the markers of every section of [`SECTIONS`]
/// replaced by what its writer produces now (no allocation: the firmware's targets build this
/// crate too).
pub fn regenerate(doc: &str, w: &mut dyn Write) -> Result<(), RegenerateError> {
    splice_sections(doc, &SECTIONS.map(|(name, f)| (name, f)), w)
}

/// Writes `doc` to `w` with the text between `<!-- generated: NAME -->` and
/// `<!-- end generated: NAME -->` replaced, for each of `sections` (in the document's order), by
/// what the section's writer produces. Other documents with generated parts use this too.
pub fn splice_sections(
    doc: &str,
    sections: &[(&'static str, impl Fn(&mut dyn Write) -> fmt::Result)],
    w: &mut dyn Write,
) -> Result<(), RegenerateError> {
    let mut rest = doc;
    for (name, write) in sections {
        let missing = RegenerateError::MissingMarkers(name);
        let (head, after_begin) =
            split_after_line(rest, "<!-- generated: ", name).ok_or(missing)?;
        let end = find_marker(after_begin, "<!-- end generated: ", name).ok_or(missing)?;
        w.write_str(head)?;
        write(w)?;
        rest = &after_begin[end..];
    }
    Ok(w.write_str(rest)?)
}

/// Position of the marker line `{prefix}{name} -->` in `text`.
fn find_marker(text: &str, prefix: &str, name: &str) -> Option<usize> {
    let mut from = 0;
    while let Some(i) = text[from..].find(prefix) {
        let at = from + i;
        let tail = &text[at + prefix.len()..];
        if tail.starts_with(name) && tail[name.len()..].starts_with(" -->") {
            return Some(at);
        }
        from = at + prefix.len();
    }
    None
}

/// `text` split just after the line of the marker `{prefix}{name} -->` (its newline included).
fn split_after_line<'a>(text: &'a str, prefix: &str, name: &str) -> Option<(&'a str, &'a str)> {
    let at = find_marker(text, prefix, name)?;
    let nl = at + text[at..].find('\n')? + 1;
    Some(text.split_at(nl))
}
