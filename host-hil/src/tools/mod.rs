//! The subcommands that work on a run from outside: its recording as signals ([`decode`]),
//! played to a controller again ([`replay`]), a live view of a bus ([`monitor`], also the view
//! of `hil run --monitor`), the verdict on a run folder ([`check`]) and the frame table as text
//! ([`frame_table`]).

pub mod check;
pub mod decode;
pub mod frame_table;
pub mod monitor;
pub mod replay;
