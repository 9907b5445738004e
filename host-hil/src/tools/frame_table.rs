//! `hil frames`: the frame table of `can-protocol` as text, so that scripts take identifiers
//! from the code instead of spelling them (`hil frames --id TorqueCmd` prints `110`).

use can_protocol::{FrameKind, Schedule, Sender};

/// The frame whose name (as in the DBC) is `name`, case-insensitively.
pub fn by_name(name: &str) -> Option<FrameKind> {
    FrameKind::ALL
        .into_iter()
        .find(|k| k.def().name.eq_ignore_ascii_case(name))
}

/// The identifier of `kind` as candump writes it: three upper-case hex digits.
pub fn id_hex(kind: FrameKind) -> String {
    format!("{:03X}", kind.id())
}

fn schedule(s: Schedule) -> String {
    match s {
        Schedule::EveryCycle => "every cycle".into(),
        Schedule::Slotted { period, offset } => format!("k mod {period} = {offset}"),
        Schedule::Event => "event".into(),
    }
}

/// The whole table, one frame per line: name, id (hex), length, sender, schedule, data ID.
pub fn table() -> String {
    let mut out = format!(
        "{:<16}{:>5}{:>5}  {:<11}{:<17}{}\n",
        "frame", "id", "len", "sender", "schedule", "data_id"
    );
    for k in FrameKind::ALL {
        let d = k.def();
        let sender = match d.sender {
            Sender::Hil => "Hil",
            Sender::Controller => "Controller",
        };
        out += &format!(
            "{:<16}{:>5}{:>5}  {:<11}{:<17}0x{:04X}\n",
            d.name,
            id_hex(k),
            d.len,
            sender,
            schedule(d.schedule),
            d.data_id
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_resolve_to_the_table_s_ids() {
        assert_eq!(by_name("TorqueCmd").map(id_hex).as_deref(), Some("110"));
        assert_eq!(by_name("torquecmd"), Some(FrameKind::TorqueCmd));
        assert_eq!(by_name("NoSuchFrame"), None);
        let t = table();
        assert_eq!(t.lines().count(), 1 + FrameKind::ALL.len());
        assert!(t
            .lines()
            .any(|l| l.starts_with("TorqueCmd") && l.contains(" 110 ")));
    }
}
