//! SIGINT and SIGTERM during `hil run` and `hil campaign`: the first asks the work to stop at
//! the end of the cycle in progress (the session loop looks at [`requested`] once per cycle),
//! so every file is flushed and says what happened; a second one ends the process at once
//! (exit code 128 + signal), as a user pressing Ctrl-C twice expects.
//!
//! The handlers only store into atomics (`signal_hook::flag`); nothing else runs in them.
//! They are installed by the commands that look at the flag ([`install`]); every other
//! command keeps the default action (Ctrl-C ends it).

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, OnceLock};

pub use signal_hook::consts::{SIGINT, SIGTERM};

/// The signals that stop a run.
pub const SIGNALS: [i32; 2] = [SIGINT, SIGTERM];

struct Flags {
    /// Set by the first signal; a signal that finds it set exits at once.
    any: Arc<AtomicBool>,
    /// The number of the last signal received (0: none).
    which: Arc<AtomicUsize>,
}

static FLAGS: OnceLock<Flags> = OnceLock::new();
/// Set once the handlers are installed.
static DONE: OnceLock<()> = OnceLock::new();

fn flags() -> &'static Flags {
    FLAGS.get_or_init(|| Flags {
        any: Arc::new(AtomicBool::new(false)),
        which: Arc::new(AtomicUsize::new(0)),
    })
}

/// Install the handlers of [`SIGNALS`] (once per process; later calls do nothing).
pub fn install() -> std::io::Result<()> {
    if DONE.get().is_some() {
        return Ok(());
    }
    let f = flags();
    for sig in SIGNALS {
        // Registered first, so it sees the flag as the previous signal left it: a second
        // signal exits with its own code before the flag is set again.
        signal_hook::flag::register_conditional_shutdown(sig, exit_code(sig), Arc::clone(&f.any))?;
        signal_hook::flag::register_usize(sig, Arc::clone(&f.which), sig as usize)?;
        signal_hook::flag::register(sig, Arc::clone(&f.any))?;
    }
    let _ = DONE.set(());
    Ok(())
}

/// Whether [`install`] ran (this process stops its runs on a signal).
pub fn installed() -> bool {
    DONE.get().is_some()
}

/// The signal that asked the run to stop, if one did.
#[inline]
pub fn requested() -> Option<i32> {
    let f = FLAGS.get()?;
    if f.any.load(Ordering::Relaxed) {
        Some(f.which.load(Ordering::Relaxed) as i32)
    } else {
        None
    }
}

/// The exit code of a process stopped by `sig`, as a shell reports it: 128 + the signal's
/// number (130 for SIGINT, 143 for SIGTERM).
pub fn exit_code(sig: i32) -> i32 {
    128 + sig
}

/// The signal's name.
pub fn name(sig: i32) -> String {
    match sig {
        SIGINT => "SIGINT".into(),
        SIGTERM => "SIGTERM".into(),
        n => format!("signal {n}"),
    }
}

/// The error a command returns when a signal stopped it: `main` exits with
/// [`exit_code`] of its signal instead of 1.
#[derive(Debug)]
pub struct Interrupted {
    /// The signal.
    pub signal: i32,
    /// What was kept, where.
    pub what: String,
}

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "interrupted by {}: {}", name(self.signal), self.what)
    }
}

impl std::error::Error for Interrupted {}
