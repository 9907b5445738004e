//! The real-time loop allocates nothing in its steady state: a counting global allocator
//! counts the allocations of the loop threads (the plant's and the in-process node's) while
//! the plant is between two cycles of a real-time session that writes frames.log and the
//! trace and feeds a live view.
//!
//! Alone in its test binary: the allocator and the plant-cycle probe are process-wide.

use host_hil::link::rt::probe;
use host_hil::link::transport::{run_session_with, TimingKind, Transport};
use host_hil::run::session::Scenario;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

/// The window of plant cycles counted: well after the start (the queues and buffers have
/// their sizes), well before the end.
const FROM: u64 = 1000;
const TO: u64 = 2500;

struct Counting;

/// Allocations on loop threads: before the window, in it.
static BEFORE: AtomicU64 = AtomicU64::new(0);
static IN_WINDOW: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count();
        // SAFETY: the caller's contract, passed on.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: the caller's contract, passed on.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        count();
        // SAFETY: the caller's contract, passed on.
        unsafe { System.realloc(p, l, new) }
    }
}

fn count() {
    if !probe::on_loop_thread() {
        return;
    }
    match probe::plant_cycle() {
        Some(k) if (FROM..TO).contains(&k) => IN_WINDOW.fetch_add(1, Ordering::Relaxed),
        Some(k) if k >= TO => 0,
        _ => BEFORE.fetch_add(1, Ordering::Relaxed),
    };
}

#[global_allocator]
static A: Counting = Counting;

#[test]
fn the_steady_state_real_time_cycle_allocates_nothing() {
    let dir = std::env::temp_dir().join(format!("hil-rt-alloc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scn = Scenario {
        duration_s: 3.0,
        settle_s: 1.0,
        ..Scenario::default()
    };
    // A live view's end of the frames (drained here, as the monitor would).
    let (frames_tx, frames_rx) = std::sync::mpsc::sync_channel(host_hil::link::TAP_QUEUE_BATCHES);
    let (_cmd_tx, cmd_rx) = std::sync::mpsc::channel();
    let drain = std::thread::spawn(move || {
        frames_rx
            .iter()
            .map(|b: host_hil::link::TapBatch| b.frames.len())
            .sum::<usize>()
    });
    let tr = Transport {
        timing: TimingKind::Realtime,
        // A host that may not use SCHED_FIFO runs the same loop; only the allocations count.
        watchdog_cycles: 1000,
        monitor: Some(host_hil::link::transport::MonitorTap {
            frames: frames_tx,
            commands: std::sync::Arc::new(std::sync::Mutex::new(cmd_rx)),
        }),
        ..Transport::default()
    };
    let mut rows = 0u64;
    let mut trace = String::new();
    let res = run_session_with(
        &scn,
        &tr,
        Some(&dir),
        &mut |r| {
            // The writer's side may allocate (it is not a loop thread): as trace.csv does.
            trace.push_str(&r.csv());
            rows += 1;
            Ok(())
        },
        |_, _| {},
    )
    .unwrap();
    drop(tr);
    let tapped = drain.join().unwrap();
    assert!(res.error.is_none(), "{:?}", res.error);
    assert_eq!(rows, 3000);
    assert!(tapped > 0, "the live view got no frame");
    let before = BEFORE.load(Ordering::Relaxed);
    let in_window = IN_WINDOW.load(Ordering::Relaxed);
    // The counter sees the loop threads: their set-up and the session's start allocate.
    assert!(before > 0, "no allocation counted on a loop thread at all");
    assert_eq!(
        in_window,
        0,
        "{in_window} allocations on the loop threads in plant cycles {FROM}..{TO} \
         ({:.3} per cycle)",
        in_window as f64 / (TO - FROM) as f64
    );
    let _ = std::fs::remove_dir_all(dir);
}
