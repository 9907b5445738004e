//! Real time on a stock Linux host: the set-up of the loop threads (SCHED_FIFO, memory locked
//! and pre-faulted, CPU affinity), the plant's pacing to absolute deadlines
//! (`clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`, optionally spinning the last µs), the
//! wake-up lateness it measures, and `hil latency`, which measures this host's own timer
//! lateness under the same settings (as cyclictest does), so that a slow host can be told from
//! a slow HIL.
//!
//! The set-up is tried by default at [`DEFAULT_RT_PRIORITY`] whenever the process may (root,
//! `CAP_SYS_NICE`, or an `RLIMIT_RTPRIO` that allows it); when it may not, it says so once on
//! stderr, the run goes on under the normal scheduler, and what was in force is recorded
//! ([`ThreadSched`], `scheduling` in `metrics.json`).

use crate::link::histogram::LatencyHist;
use anyhow::{bail, Context, Result};
use nix::sys::time::TimeSpec;
use nix::time::{clock_gettime, clock_nanosleep, ClockId, ClockNanosleepFlags};
use serde::Serialize;
use serde_json::{json, Value};
use std::path::PathBuf;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// The SCHED_FIFO priority the loop threads get by default: above the kernel's threaded
/// interrupt handlers (50 on PREEMPT_RT kernels) and a build beside the run (SCHED_OTHER), below
/// the kernel's own per-CPU watchdog and migration threads (99); the priority cyclictest is
/// commonly run at (`-p 80`).
pub const DEFAULT_RT_PRIORITY: u8 = 80;

/// Stack touched by every loop thread at its set-up, so that its first deep call does not
/// fault a page in the loop (with `mlockall` the pages then stay).
const STACK_PREFAULT_BYTES: usize = 256 * 1024;

/// The plant's period, the protocol's cycle.
pub const CYCLE: Duration = Duration::from_micros(can_protocol::CYCLE_US as u64);

/// Upper edges of the wake-up lateness histogram of `metrics.json` and `hil latency`, µs (the
/// last bin holds everything above the last edge).
pub const HIST_EDGES_US: [f64; 10] = [
    10.0, 20.0, 50.0, 100.0, 200.0, 500.0, 1000.0, 2000.0, 5000.0, 10000.0,
];

/// Real-time options of the loop threads, shared by `hil run`, `hil controller` and
/// `hil latency`.
#[derive(clap::Args, Clone, Debug)]
pub struct RtArgs {
    /// SCHED_FIFO priority of the loop threads (1..=99), with memory locked; 0: no real-time
    /// set-up (normal scheduler, memory not locked). Tried whenever the process may (root,
    /// CAP_SYS_NICE or RLIMIT_RTPRIO); otherwise a note says so once and the run goes on.
    /// Real-time timing only.
    #[arg(long, default_value_t = DEFAULT_RT_PRIORITY,
          value_parser = clap::value_parser!(u8).range(0..=99))]
    pub rt_priority: u8,
    /// Pin the loop threads to this CPU (default: any CPU).
    #[arg(long)]
    pub cpu: Option<usize>,
    /// Wake this many µs before each cycle's deadline and spin to it (0: sleep to the deadline;
    /// at most half a cycle, 500).
    #[arg(long, default_value_t = 0)]
    pub rt_spin_us: u32,
}

impl Default for RtArgs {
    fn default() -> Self {
        Self {
            rt_priority: DEFAULT_RT_PRIORITY,
            cpu: None,
            rt_spin_us: 0,
        }
    }
}

impl RtArgs {
    /// The settings, checked: the CPU must be one this process may run on, the spin at most
    /// half a cycle.
    pub fn settings(&self) -> Result<RtSettings> {
        let half_us = CYCLE.as_micros() as u32 / 2;
        if self.rt_spin_us > half_us {
            bail!(
                "--rt-spin-us {}: at most half a cycle, {half_us} µs",
                self.rt_spin_us
            );
        }
        if let Some(cpu) = self.cpu {
            let allowed = allowed_cpus();
            if !allowed.contains(&cpu) {
                bail!(
                    "--cpu {cpu}: this process may run on CPUs {} only",
                    cpu_list(&allowed)
                );
            }
        }
        Ok(RtSettings {
            priority: self.rt_priority,
            cpu: self.cpu,
            spin_us: self.rt_spin_us,
        })
    }
}

/// What the loop threads ask for (see [`RtArgs`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct RtSettings {
    /// SCHED_FIFO priority; 0: no real-time set-up.
    pub priority: u8,
    /// The CPU to pin to.
    pub cpu: Option<usize>,
    /// Spin before each deadline, µs.
    pub spin_us: u32,
}

impl Default for RtSettings {
    fn default() -> Self {
        Self {
            priority: DEFAULT_RT_PRIORITY,
            cpu: None,
            spin_us: 0,
        }
    }
}

impl RtSettings {
    /// No real-time set-up at all (the normal scheduler, memory not locked).
    pub const OFF: RtSettings = RtSettings {
        priority: 0,
        cpu: None,
        spin_us: 0,
    };

    /// The command-line arguments that ask for these settings (for a `hil controller` child).
    pub fn to_args(&self) -> Vec<String> {
        let mut v = vec!["--rt-priority".to_string(), self.priority.to_string()];
        if let Some(c) = self.cpu {
            v.extend(["--cpu".to_string(), c.to_string()]);
        }
        v
    }
}

/// The scheduling actually in force on one loop thread after its set-up (read back from the
/// kernel, not what was asked for).
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct ThreadSched {
    /// Which thread: `plant`, `node`, `latency`.
    pub thread: &'static str,
    /// The policy in force: `SCHED_FIFO`, `SCHED_OTHER`, ...
    pub policy: String,
    /// Its priority (0 under SCHED_OTHER).
    pub priority: i32,
    /// The priority asked for (0: no real-time set-up asked for).
    pub requested_priority: u8,
    /// The process's memory is locked (`mlockall`, current and future pages).
    pub memory_locked: bool,
    /// The CPU the thread is pinned to (`None`: any).
    pub cpu: Option<usize>,
    /// What was asked for and not granted, and why (empty: all of it).
    pub not_granted: Vec<String>,
}

impl ThreadSched {
    /// `SCHED_FIFO 80, memory locked, CPU 1` as the summaries print it.
    pub fn describe(&self) -> String {
        let mut s = if self.priority > 0 {
            format!("{} {}", self.policy, self.priority)
        } else {
            self.policy.clone()
        };
        s += if self.memory_locked {
            ", memory locked"
        } else {
            ", memory not locked"
        };
        if let Some(c) = self.cpu {
            s += &format!(", CPU {c}");
        }
        s
    }

    /// Everything asked for was granted.
    pub fn granted(&self) -> bool {
        self.not_granted.is_empty()
    }
}

/// Probes for tests: which threads are loop threads and which plant cycle the real-time loop
/// is in (a counting allocator in a test attributes allocations to cycles with these). Both are
/// allocation-free to read.
pub mod probe {
    use std::cell::Cell;
    use std::sync::atomic::{AtomicU64, Ordering};

    static CYCLE: AtomicU64 = AtomicU64::new(u64::MAX);

    thread_local! {
        static LOOP_THREAD: Cell<bool> = const { Cell::new(false) };
    }

    /// Whether the calling thread was set up as a loop thread ([`super::setup_thread`]).
    pub fn on_loop_thread() -> bool {
        LOOP_THREAD.try_with(Cell::get).unwrap_or(false)
    }

    pub(super) fn mark_loop_thread() {
        LOOP_THREAD.with(|c| c.set(true));
    }

    /// The cycle the last real-time plant loop of this process started last (`None`: none yet).
    pub fn plant_cycle() -> Option<u64> {
        let k = CYCLE.load(Ordering::Relaxed);
        (k != u64::MAX).then_some(k)
    }

    pub(super) fn set_plant_cycle(k: u64) {
        CYCLE.store(k, Ordering::Relaxed);
    }
}

/// `/proc/self/status` capability bits in force (`CapEff`), if readable.
fn effective_caps() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("CapEff:"))?;
    u64::from_str_radix(line["CapEff:".len()..].trim(), 16).ok()
}

const CAP_IPC_LOCK: u32 = 14;
const CAP_SYS_NICE: u32 = 23;

fn has_cap(cap: u32) -> bool {
    effective_caps().is_some_and(|c| c & (1 << cap) != 0)
}

fn soft_limit(r: nix::sys::resource::Resource) -> Option<u64> {
    nix::sys::resource::getrlimit(r).ok().map(|(soft, _)| soft)
}

fn limit_text(v: Option<u64>, unit_div: u64, unit: &str) -> String {
    match v {
        Some(libc::RLIM_INFINITY) => "unlimited".into(),
        Some(v) => format!("{}{unit}", v / unit_div),
        None => "unknown".into(),
    }
}

/// Why SCHED_FIFO at `prio` was refused, in the terms an administrator acts on.
fn why_not_permitted(prio: u8) -> String {
    let root = nix::unistd::geteuid().is_root();
    let nice = has_cap(CAP_SYS_NICE);
    let rtprio = soft_limit(nix::sys::resource::Resource::RLIMIT_RTPRIO);
    if root && nice {
        // Permitted by capability and still refused: a cgroup without a real-time budget.
        return "the process has CAP_SYS_NICE, so its control group grants no real-time \
                runtime (cgroup v1 cpu.rt_runtime_us = 0, e.g. in a container)"
            .into();
    }
    format!(
        "{}, {}, RLIMIT_RTPRIO {} (needs {prio})",
        if root { "root" } else { "not root" },
        if nice {
            "CAP_SYS_NICE"
        } else {
            "no CAP_SYS_NICE"
        },
        limit_text(rtprio, 1, "")
    )
}

static MEMORY: OnceLock<Result<(), String>> = OnceLock::new();

/// Lock the process's memory, current and future pages (`mlockall(MCL_CURRENT | MCL_FUTURE)`:
/// every page is faulted in now, and every page mapped later as it is mapped), once per
/// process. Only where that cannot make a later allocation fail: with `CAP_IPC_LOCK` or an
/// unlimited `RLIMIT_MEMLOCK`.
fn lock_memory() -> Result<(), String> {
    MEMORY
        .get_or_init(|| {
            let limit = soft_limit(nix::sys::resource::Resource::RLIMIT_MEMLOCK);
            if !has_cap(CAP_IPC_LOCK) && limit != Some(libc::RLIM_INFINITY) {
                return Err(format!(
                    "memory not locked: RLIMIT_MEMLOCK is {} and no CAP_IPC_LOCK (locking \
                     future pages under that limit could make later allocations fail)",
                    limit_text(limit, 1024, " KiB")
                ));
            }
            use nix::sys::mman::{mlockall, MlockAllFlags};
            mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE)
                .map_err(|e| format!("memory not locked: mlockall refused ({e})"))
        })
        .clone()
}

fn memory_locked() -> bool {
    matches!(MEMORY.get(), Some(Ok(())))
}

/// SCHED_FIFO at `prio` for the calling thread.
fn set_fifo(prio: u8) -> Result<(), String> {
    let param = libc::sched_param {
        sched_priority: i32::from(prio),
    };
    // SAFETY: pthread_self() names the calling thread, which is alive; `param` outlives the
    // call, which only reads it.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if rc == 0 {
        return Ok(());
    }
    let e = nix::errno::Errno::from_raw(rc);
    Err(format!(
        "SCHED_FIFO priority {prio} refused ({e}): {}",
        if e == nix::errno::Errno::EPERM {
            why_not_permitted(prio)
        } else {
            "the kernel refused the parameters".into()
        }
    ))
}

/// The calling thread's policy and priority as the kernel has them.
fn current_policy() -> (String, i32) {
    let mut policy = 0;
    let mut param = libc::sched_param { sched_priority: 0 };
    // SAFETY: pthread_self() names the calling thread; both out-pointers are valid for writes.
    let rc = unsafe { libc::pthread_getschedparam(libc::pthread_self(), &mut policy, &mut param) };
    if rc != 0 {
        return ("unknown".into(), 0);
    }
    let name = match policy {
        libc::SCHED_FIFO => "SCHED_FIFO",
        libc::SCHED_RR => "SCHED_RR",
        libc::SCHED_OTHER => "SCHED_OTHER",
        libc::SCHED_BATCH => "SCHED_BATCH",
        libc::SCHED_IDLE => "SCHED_IDLE",
        _ => "other",
    };
    (name.into(), param.sched_priority)
}

/// The CPUs this process may run on.
pub fn allowed_cpus() -> Vec<usize> {
    use nix::sched::{sched_getaffinity, CpuSet};
    match sched_getaffinity(nix::unistd::Pid::from_raw(0)) {
        Ok(set) => (0..CpuSet::count())
            .filter(|&c| set.is_set(c).unwrap_or(false))
            .collect(),
        Err(_) => Vec::new(),
    }
}

/// `0-1` or `0,2,3`, as `taskset` writes a CPU list.
fn cpu_list(cpus: &[usize]) -> String {
    let contiguous = cpus.windows(2).all(|w| w[1] == w[0] + 1);
    match (cpus.first(), cpus.last()) {
        (Some(a), Some(b)) if contiguous && a != b => format!("{a}-{b}"),
        _ => cpus
            .iter()
            .map(usize::to_string)
            .collect::<Vec<_>>()
            .join(","),
    }
}

fn pin(cpu: usize) -> Result<(), String> {
    use nix::sched::{sched_setaffinity, CpuSet};
    let mut set = CpuSet::new();
    set.set(cpu).map_err(|e| format!("CPU {cpu}: {e}"))?;
    // Pid 0: the calling thread.
    sched_setaffinity(nix::unistd::Pid::from_raw(0), &set)
        .map_err(|e| format!("pinning to CPU {cpu} refused ({e})"))
}

/// Touch [`STACK_PREFAULT_BYTES`] of stack below the caller, so that the loop does not fault
/// them in later.
#[inline(never)]
fn prefault_stack() {
    let buf = std::hint::black_box([1u8; STACK_PREFAULT_BYTES]);
    std::hint::black_box(&buf);
}

static NOTE: std::sync::Once = std::sync::Once::new();

/// Set the calling thread up as a loop thread with `s`: memory locked (process-wide, once),
/// SCHED_FIFO at `s.priority`, zero timer slack, pinned to `s.cpu`, its stack pre-faulted.
/// What is refused is said once per process on stderr and returned in
/// [`ThreadSched::not_granted`]; the thread runs on either way.
pub fn setup_thread(thread: &'static str, s: &RtSettings) -> ThreadSched {
    probe::mark_loop_thread();
    let mut not_granted = Vec::new();
    if s.priority > 0 {
        if let Err(e) = lock_memory() {
            not_granted.push(e);
        }
        if let Err(e) = set_fifo(s.priority) {
            not_granted.push(e);
        }
        // A thread under the normal scheduler gets 50 µs of timer slack by default (ignored
        // under SCHED_FIFO): none, for the fallback.
        let _ = nix::sys::prctl::set_timerslack(1);
    }
    if let Some(cpu) = s.cpu {
        if let Err(e) = pin(cpu) {
            not_granted.push(e);
        }
    }
    prefault_stack();
    let (policy, priority) = current_policy();
    if !not_granted.is_empty() {
        NOTE.call_once(|| {
            eprintln!(
                "hil: note: real-time set-up not fully granted: {}. Running on anyway; a busy \
                 host can make the loop miss deadlines (recorded in metrics.json `scheduling`). \
                 To grant it: run as root, or `sudo setcap cap_sys_nice,cap_ipc_lock+ep` on the \
                 hil binary, or rtprio/memlock limits in /etc/security/limits.conf; \
                 --rt-priority 0 asks for none",
                not_granted.join("; ")
            );
        });
    }
    ThreadSched {
        thread,
        policy,
        priority,
        requested_priority: s.priority,
        memory_locked: s.priority > 0 && memory_locked(),
        cpu: s.cpu,
        not_granted,
    }
}

/// `CLOCK_MONOTONIC`, ns (the clock `Instant` reads on Linux).
fn mono_ns() -> u64 {
    let t = clock_gettime(ClockId::CLOCK_MONOTONIC).expect("CLOCK_MONOTONIC is always there");
    t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64
}

/// Sleep until `CLOCK_MONOTONIC` reads `t_ns` (an absolute deadline: a wake-up that comes
/// late does not push the next one back).
fn sleep_until_ns(t_ns: u64) {
    let ts = TimeSpec::new(
        (t_ns / 1_000_000_000) as libc::time_t,
        (t_ns % 1_000_000_000) as libc::c_long,
    );
    // EINTR (a signal) leaves the deadline as it was: sleep again to the same one.
    while clock_nanosleep(
        ClockId::CLOCK_MONOTONIC,
        ClockNanosleepFlags::TIMER_ABSTIME,
        &ts,
    ) == Err(nix::errno::Errno::EINTR)
    {}
}

/// Wake-up lateness of a paced loop, in constant memory.
#[derive(Clone, Debug, Default)]
pub struct WakeStats {
    hist: LatencyHist,
    bins: [u64; HIST_EDGES_US.len() + 1],
    late_over_half: u64,
}

impl WakeStats {
    /// One wake-up, `late` after its deadline.
    pub fn add(&mut self, late: Duration) {
        let us = late.as_secs_f64() * 1e6;
        self.hist.add(us);
        let bin = HIST_EDGES_US
            .iter()
            .position(|&e| us <= e)
            .unwrap_or(HIST_EDGES_US.len());
        self.bins[bin] += 1;
        if late > CYCLE / 2 {
            self.late_over_half += 1;
        }
    }

    /// Wake-ups recorded.
    pub fn cycles(&self) -> u64 {
        self.hist.len()
    }

    /// Wake-ups more than half a cycle late.
    pub fn late_over_half_cycle(&self) -> u64 {
        self.late_over_half
    }

    /// Nearest-rank percentile `p` ∈ [0, 1], µs (NaN when empty).
    pub fn percentile_us(&self, p: f64) -> f64 {
        self.hist.percentile(p)
    }

    /// The largest lateness, µs (NaN when empty).
    pub fn max_us(&self) -> f64 {
        self.hist.max_us()
    }

    /// `wake_lateness` of `metrics.json`.
    pub fn to_json(&self) -> Value {
        let hist: Vec<Value> = self
            .bins
            .iter()
            .enumerate()
            .map(|(i, &n)| json!({"le_us": HIST_EDGES_US.get(i), "count": n}))
            .collect();
        json!({
            "cycles": self.cycles(),
            "p50_us": self.percentile_us(0.5),
            "p99_us": self.percentile_us(0.99),
            "max_us": self.max_us(),
            "late_over_half_cycle": self.late_over_half,
            "histogram": hist,
        })
    }

    /// `p50 8.1 µs, p99 31 µs, max 212 µs over 20 000 cycles; 0 late by > 500 µs` and the
    /// histogram's non-empty bins.
    pub fn describe(&self) -> String {
        let mut s = format!(
            "p50 {} µs, p99 {} µs, max {} µs over {} cycles; {} late by more than half a cycle ({} µs)",
            fig(self.percentile_us(0.5)),
            fig(self.percentile_us(0.99)),
            fig(self.max_us()),
            self.cycles(),
            self.late_over_half,
            CYCLE.as_micros() / 2
        );
        let bins: Vec<String> = self
            .bins
            .iter()
            .enumerate()
            .filter(|(_, &n)| n > 0)
            .map(|(i, n)| match HIST_EDGES_US.get(i) {
                Some(e) => format!("≤{e} µs: {n}"),
                None => format!(">{} µs: {n}", HIST_EDGES_US[HIST_EDGES_US.len() - 1]),
            })
            .collect();
        if !bins.is_empty() {
            s += &format!("\n  histogram {}", bins.join(", "));
        }
        s
    }
}

/// A lateness figure as printed: three significant digits at most.
fn fig(us: f64) -> String {
    if !us.is_finite() {
        return "-".into();
    }
    if us < 10.0 {
        format!("{us:.1}")
    } else {
        format!("{us:.0}")
    }
}

/// The plant's pacing: cycle k starts at `t0 + k · period`, an absolute deadline slept to with
/// `clock_nanosleep(TIMER_ABSTIME)`; with a spin, the sleep ends `spin` early and the rest is
/// spun. Records how late every wake-up came.
#[derive(Clone, Debug)]
pub struct Pacer {
    t0: Instant,
    t0_ns: u64,
    period_ns: u64,
    spin_ns: u64,
    stats: WakeStats,
}

impl Pacer {
    /// Cycle 0 starts now.
    pub fn start(period: Duration, spin: Duration) -> Self {
        // Both clocks are CLOCK_MONOTONIC on Linux; read back to back, they agree to tens of ns.
        let t0 = Instant::now();
        let t0_ns = mono_ns();
        Self {
            t0,
            t0_ns,
            period_ns: period.as_nanos() as u64,
            spin_ns: spin.as_nanos() as u64,
            stats: WakeStats::default(),
        }
    }

    /// Cycle 0's start.
    pub fn t0(&self) -> Instant {
        self.t0
    }

    /// Cycle `k`'s start.
    pub fn due(&self, k: u64) -> Instant {
        self.t0 + Duration::from_nanos(k * self.period_ns)
    }

    /// Wait for cycle `k`'s start and record how late the wake-up came (a cycle that is
    /// already due is not waited for; its lateness is how late it is).
    pub fn wait(&mut self, k: u64) -> Duration {
        let deadline = self.t0_ns + k * self.period_ns;
        let wake_at = deadline.saturating_sub(self.spin_ns);
        if mono_ns() < wake_at {
            sleep_until_ns(wake_at);
        }
        let mut now = mono_ns();
        while now < deadline {
            std::hint::spin_loop();
            now = mono_ns();
        }
        let late = Duration::from_nanos(now - deadline);
        self.stats.add(late);
        probe::set_plant_cycle(k);
        late
    }

    /// The wake-ups so far.
    pub fn stats(&self) -> &WakeStats {
        &self.stats
    }
}

/// `hil latency`: this host's own timer lateness (a thread paced at 1 kHz that does nothing
/// else), under the settings `hil run --timing realtime` uses, as cyclictest measures it.
#[derive(clap::Args, Debug)]
pub struct LatencyArgs {
    /// Seconds to measure.
    #[arg(long, default_value_t = 10.0, allow_hyphen_values = true)]
    pub duration: f64,
    #[command(flatten)]
    pub rt: RtArgs,
    /// Also write the figures (scheduling in force, lateness, histogram) as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// The longest `hil latency` measures, s (a day).
const LATENCY_MAX_S: f64 = 86_400.0;

/// Run `hil latency`.
pub fn cmd_latency(a: LatencyArgs) -> Result<()> {
    if !(a.duration.is_finite() && a.duration > 0.0 && a.duration <= LATENCY_MAX_S) {
        bail!(
            "--duration must be in (0, {LATENCY_MAX_S}] seconds, got {}",
            a.duration
        );
    }
    let s = a.rt.settings()?;
    let cycles = (a.duration / CYCLE.as_secs_f64()).round().max(1.0) as u64;
    eprintln!(
        "hil latency: {cycles} cycles of {} µs ({} s), measuring how late a paced thread wakes up",
        CYCLE.as_micros(),
        a.duration
    );
    let h = std::thread::Builder::new()
        .name("hil-latency".into())
        .spawn(move || {
            let sched = setup_thread("latency", &s);
            let mut p = Pacer::start(CYCLE, Duration::from_micros(u64::from(s.spin_us)));
            for k in 1..=cycles {
                p.wait(k);
            }
            (sched, p.stats().clone())
        })
        .context("starting the measuring thread")?;
    let (sched, stats) = h
        .join()
        .map_err(|_| anyhow::anyhow!("the measuring thread panicked"))?;
    println!("scheduling: {}", sched.describe());
    if s.spin_us > 0 {
        println!("spin before each deadline: {} µs", s.spin_us);
    }
    println!("wake-up lateness: {}", stats.describe());
    if let Some(p) = &a.json {
        let v = json!({
            "duration_s": a.duration,
            "period_us": CYCLE.as_micros() as u64,
            "spin_us": s.spin_us,
            "scheduling": sched,
            "wake_lateness": stats.to_json(),
        });
        std::fs::write(p, serde_json::to_string_pretty(&v)? + "\n")
            .with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}

/// The timing lines `hil run --timing realtime` prints at the end, from its `metrics.json`
/// keys (`None` for a lockstep run).
pub fn summary(extra: &serde_json::Map<String, Value>) -> Option<String> {
    let wake = extra.get("wake_lateness")?;
    let sched = extra.get("scheduling");
    let mut s = String::new();
    if let Some(Value::Object(sc)) = sched {
        let parts: Vec<String> = ["plant", "node"]
            .iter()
            .filter_map(|k| {
                let t = sc.get(*k)?;
                let t: ThreadSchedView = serde_json::from_value(t.clone()).ok()?;
                Some(format!("{k} {}", t.describe()))
            })
            .collect();
        if !parts.is_empty() {
            s += &format!("scheduling: {}\n", parts.join("; "));
        }
    }
    let f = |k: &str| wake.get(k).and_then(Value::as_f64).unwrap_or(f64::NAN);
    s += &format!(
        "wake-up lateness of the plant's cycle: p50 {} µs, p99 {} µs, max {} µs over {} cycles; \
         {} late by more than half a cycle",
        fig(f("p50_us")),
        fig(f("p99_us")),
        fig(f("max_us")),
        wake.get("cycles").and_then(Value::as_u64).unwrap_or(0),
        wake.get("late_over_half_cycle")
            .and_then(Value::as_u64)
            .unwrap_or(0),
    );
    let n = |k: &str| extra.get(k).and_then(Value::as_u64).unwrap_or(0);
    s += &format!(
        "\ndeadline misses {}, round trip p50 {} µs, p99 {} µs, max {} µs",
        n("deadline_misses"),
        fig(extra
            .get("latency_p50_us")
            .and_then(Value::as_f64)
            .unwrap_or(f64::NAN)),
        fig(extra
            .get("latency_p99_us")
            .and_then(Value::as_f64)
            .unwrap_or(f64::NAN)),
        fig(extra
            .get("latency_max_us")
            .and_then(Value::as_f64)
            .unwrap_or(f64::NAN)),
    );
    Some(s)
}

/// A [`ThreadSched`] read back from `metrics.json`.
#[derive(serde::Deserialize)]
struct ThreadSchedView {
    policy: String,
    priority: i32,
    memory_locked: bool,
    cpu: Option<usize>,
}

impl ThreadSchedView {
    fn describe(&self) -> String {
        ThreadSched {
            thread: "",
            policy: self.policy.clone(),
            priority: self.priority,
            requested_priority: 0,
            memory_locked: self.memory_locked,
            cpu: self.cpu,
            not_granted: Vec::new(),
        }
        .describe()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_histogram_bins_and_the_half_cycle_count() {
        let mut w = WakeStats::default();
        for us in [5, 15, 15, 700, 20_000] {
            w.add(Duration::from_micros(us));
        }
        let j = w.to_json();
        let counts: Vec<u64> = j["histogram"]
            .as_array()
            .unwrap()
            .iter()
            .map(|b| b["count"].as_u64().unwrap())
            .collect();
        assert_eq!(counts, [1, 2, 0, 0, 0, 0, 1, 0, 0, 0, 1]);
        assert_eq!(j["histogram"][10]["le_us"], Value::Null);
        assert_eq!(w.late_over_half_cycle(), 2);
        assert_eq!(w.max_us(), 20_000.0);
        assert!(w.describe().contains(">10000 µs: 1"), "{}", w.describe());
    }

    #[test]
    fn the_pacer_keeps_absolute_deadlines_after_a_late_cycle() {
        let mut p = Pacer::start(Duration::from_millis(2), Duration::ZERO);
        p.wait(1);
        // A stall of 5 ms: cycles 2 and 3 are already due and are not waited for; cycle 5
        // starts at t0 + 10 ms, not 2 ms after the stall.
        std::thread::sleep(Duration::from_millis(5));
        p.wait(2);
        p.wait(3);
        p.wait(5);
        let now = Instant::now();
        assert!(now >= p.due(5), "woke before the deadline");
        assert_eq!(p.stats().cycles(), 4);
        assert!(p.stats().max_us() >= 2000.0, "{}", p.stats().describe());
    }

    #[test]
    fn settings_refuse_a_cpu_this_process_cannot_use_and_a_long_spin() {
        let bad = RtArgs {
            cpu: Some(100_000),
            ..RtArgs::default()
        };
        let e = bad.settings().unwrap_err().to_string();
        assert!(e.contains("--cpu 100000") && e.contains("CPUs"), "{e}");
        let spin = RtArgs {
            rt_spin_us: 600,
            ..RtArgs::default()
        };
        let e = spin.settings().unwrap_err().to_string();
        assert!(e.contains("half a cycle"), "{e}");
        assert_eq!(cpu_list(&[0, 1, 2]), "0-2");
        assert_eq!(cpu_list(&[0, 2]), "0,2");
    }

    #[test]
    fn a_thread_without_real_time_set_up_reports_the_normal_scheduler() {
        let s = std::thread::spawn(|| setup_thread("test", &RtSettings::OFF))
            .join()
            .unwrap();
        assert_eq!(s.policy, "SCHED_OTHER");
        assert_eq!((s.priority, s.memory_locked), (0, false));
        assert!(s.granted());
    }
}
