//! The QEMU firmware in the loop: a [`Bus`] whose other end is `firmware`'s `qemu` image running
//! in `qemu-system-arm -machine mps2-an386` (Cortex-M4F), the same node and control code as the
//! STM32G474 image.
//!
//! Frames cross the emulated board's UART0 (QEMU's stdin/stdout) in the binary framing of
//! `can_protocol::uart` (docs/firmware.md):
//! `0xA5, id u16 LE, len u8, data[len], CRC-16/CCITT-FALSE u16 LE over id..data`.
//! The firmware's semihosting log arrives on QEMU's stderr; its `step n=.. mean=.. max=.. insn`
//! lines (instructions per control step: sensor frame in → `TorqueCmd` queued, counted under
//! `-icount`, shift [`QemuOptions::icount_shift`]) and `cycle n=.. mean=.. max=.. insn` lines (all node work of one cycle)
//! are parsed into [`StepReport`]s.
//!
//! A QEMU that cannot be started, exits, or stops answering is an error with the reason and the
//! last log lines, never a hang; the child is killed when the bus is dropped.
//!
//! The QEMU command line is defined here once ([`QemuOptions::args`]): `hil` spawns it, and
//! `hil qemu-cmd` ([`QemuCmdArgs`]) runs or prints it for `scripts/firmware-build --bench` and
//! `firmware/runner` (`cargo run` in `firmware/`).

use crate::bus::{Bus, BusError};
use can_protocol::{FrameKind, RawFrame};
use std::collections::VecDeque;
use std::ffi::OsString;
use std::io::{self, BufRead, BufReader, Read, Write};
use std::path::PathBuf;
use std::process::{Child, ChildStderr, ChildStdin, ChildStdout, Command, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};

use can_protocol::uart::{encode, Decoder, MAX_WIRE_LEN};

/// Control steps per firmware report line (firmware/src/app.rs `REPORT_EVERY`).
const REPORT_EVERY: u32 = 1000;
pub use can_protocol::uart::{DecodeStats, SYNC};
/// Log lines kept for error messages.
const LOG_KEEP: usize = 40;
/// Banner the firmware prints over semihosting once its UART is up.
const BANNER: &str = "firmware qemu: up";

/// The emulated board: ARM's MPS2 FPGA board with the AN386 image (Cortex-M4F), no display,
/// and no monitor (`-nographic` would otherwise put it on stdio too).
const MACHINE_ARGS: [&str; 7] = [
    "-machine",
    "mps2-an386",
    "-cpu",
    "cortex-m4",
    "-nographic",
    "-monitor",
    "none",
];
/// UART0 on QEMU's stdin/stdout (the binary framing), a Ctrl-C on a terminal passed to the
/// guest as a byte rather than stopping QEMU.
const UART_ARGS: [&str; 4] = [
    "-chardev",
    "stdio,id=uart0,signal=off",
    "-serial",
    "chardev:uart0",
];
/// Semihosting served by QEMU itself: the firmware's log on QEMU's stderr, its command line
/// from `-append`, its exit code as QEMU's.
const SEMIHOSTING_ARGS: [&str; 2] = ["-semihosting-config", "enable=on,target=native"];
/// The firmware's command-line word that tells it the `-icount` shift (firmware/src/bin/qemu.rs).
const ICOUNT_SHIFT_WORD: &str = "icount_shift=";

/// How to start QEMU.
#[derive(Clone, Debug)]
pub struct QemuOptions {
    /// The emulator binary.
    pub qemu: PathBuf,
    /// The firmware image (`target/firmware/qemu.elf`, built by `scripts/firmware-build`).
    pub image: PathBuf,
    /// `-icount shift=N` (N ≤ 3): one instruction is 2^N ns of virtual time, so the firmware's
    /// step reports are instruction counts, resolved to 40/2^N instructions (its 25 MHz timer;
    /// the firmware is told N on its semihosting command line, `icount_shift=N`). The default
    /// `Some(3)` resolves 5 instructions and runs as fast as 0 here; `None` runs faster, with
    /// wall-clock timing.
    pub icount_shift: Option<u8>,
    /// Time allowed from spawn to the firmware's banner.
    pub startup_timeout: Duration,
    /// No frame from the firmware for this long while the host is sending is an error.
    /// The node sends heartbeat/status at 10 Hz even when idle, so 3 s means it is gone.
    pub silence_timeout: Duration,
    /// Copy the firmware's log lines to this process's stderr, prefixed `qemu: `.
    pub echo_log: bool,
    /// Extra arguments appended to the QEMU command line.
    pub extra_args: Vec<String>,
    /// Words of the firmware's semihosting command line after `icount_shift=N`, e.g. `bench`
    /// (runs the benchmarks and exits). MUST NOT contain an `icount_shift=` word: the shift is
    /// [`Self::icount_shift`], so that QEMU and the firmware agree on it.
    pub firmware_args: Vec<String>,
}

impl Default for QemuOptions {
    fn default() -> Self {
        Self {
            qemu: PathBuf::from("qemu-system-arm"),
            image: default_image(),
            icount_shift: Some(3),
            startup_timeout: Duration::from_secs(10),
            silence_timeout: Duration::from_secs(3),
            echo_log: false,
            extra_args: Vec::new(),
            firmware_args: Vec::new(),
        }
    }
}

impl QemuOptions {
    /// The firmware's semihosting command line (`-append`): `icount_shift=N` when `-icount` is
    /// on, then [`Self::firmware_args`]; `None` when that is empty.
    pub fn firmware_cmdline(&self) -> Option<String> {
        let words: Vec<String> = self
            .icount_shift
            .map(|s| format!("{ICOUNT_SHIFT_WORD}{s}"))
            .into_iter()
            .chain(self.firmware_args.iter().cloned())
            .collect();
        (!words.is_empty()).then(|| words.join(" "))
    }

    /// QEMU's arguments (after the program name): the board, UART0 on stdio, semihosting,
    /// `-icount shift=N,sleep=off` (virtual time does not wait for the host clock while the
    /// CPU sleeps), the firmware's command line, `-kernel` [`Self::image`], then
    /// [`Self::extra_args`].
    pub fn args(&self) -> Vec<OsString> {
        let mut a: Vec<OsString> = MACHINE_ARGS
            .iter()
            .chain(&UART_ARGS)
            .chain(&SEMIHOSTING_ARGS)
            .map(OsString::from)
            .collect();
        if let Some(s) = self.icount_shift {
            a.extend(["-icount".into(), format!("shift={s},sleep=off").into()]);
        }
        if let Some(line) = self.firmware_cmdline() {
            a.extend(["-append".into(), line.into()]);
        }
        a.extend(["-kernel".into(), self.image.clone().into_os_string()]);
        a.extend(self.extra_args.iter().map(OsString::from));
        a
    }

    /// [`Self::qemu`] with [`Self::args`]; stdio is the caller's to set.
    pub fn command(&self) -> Command {
        let mut cmd = Command::new(&self.qemu);
        cmd.args(self.args());
        cmd
    }

    /// What to do when [`Self::image`] is not a file; `None` when it is.
    pub fn missing_image(&self) -> Option<String> {
        (!self.image.is_file()).then(|| {
            format!(
                "QEMU firmware image {} not found: build it with scripts/firmware-build",
                self.image.display()
            )
        })
    }
}

/// `target/firmware/qemu.elf` under the workspace root (this crate's parent directory).
pub fn default_image() -> PathBuf {
    let krate = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    krate
        .parent()
        .unwrap_or(krate)
        .join("target")
        .join("firmware")
        .join("qemu.elf")
}

/// The firmware's last profiling report of the control step (`step` line) or of the node's
/// work per cycle (`cycle` line).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StepReport {
    /// Steps (cycles with a control step) in the report window (1000).
    pub steps: u32,
    /// Mean cost per step.
    pub mean: u64,
    /// Largest in the window.
    pub max: u64,
    /// True when the unit is instructions (`-icount` on); false: 40 ns ticks of wall time.
    pub instructions: bool,
    /// The node's control-step count at the report, i.e. the last step of the window
    /// (`steps=` of the step line; 0 where the line does not carry it).
    pub through_step: u32,
    /// Steps of the window over the 3 400-unit budget (`over=`; 0 where not given).
    pub over_budget: u32,
}

#[derive(Default)]
struct LogState {
    lines: VecDeque<String>,
    step: Option<StepReport>,
    cycle: Option<StepReport>,
    /// Every step report of the run, for the whole-run figures.
    step_all: RunReport,
}

/// The firmware's step reports of a whole run combined: every window of 1000 steps, not only
/// the last (`firmware_step_run` in metrics.json).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RunReport {
    /// Report windows seen.
    pub windows: u32,
    /// Steps in them.
    pub steps: u64,
    /// Sum of the steps' costs (mean × steps per window).
    pub total: u64,
    /// Largest step of the run.
    pub max: u64,
    /// Last step of the window with the largest step.
    pub max_window_last_step: u32,
    /// Steps of the run over the 3 400-unit budget.
    pub over_budget: u64,
}

impl RunReport {
    fn add(&mut self, r: &StepReport) {
        self.windows += 1;
        self.steps += u64::from(r.steps);
        self.total += r.mean * u64::from(r.steps);
        if r.max > self.max || self.windows == 1 {
            self.max = r.max;
            self.max_window_last_step = r.through_step;
        }
        self.over_budget += u64::from(r.over_budget);
    }

    /// Mean cost per step over the run (0 before the first report).
    pub fn mean(&self) -> f64 {
        if self.steps == 0 {
            0.0
        } else {
            self.total as f64 / self.steps as f64
        }
    }
}

/// A [`Bus`] to the QEMU firmware.
pub struct QemuBus {
    child: Child,
    stdin: Option<ChildStdin>,
    rx: Receiver<RawFrame>,
    log: Arc<Mutex<LogState>>,
    stats: Arc<Mutex<DecodeStats>>,
    opts: QemuOptions,
    last_rx: Instant,
    sent_since_rx: bool,
    /// TorqueCmd frames received: the firmware's control steps as the host saw them.
    torque_rx: u32,
}

impl QemuBus {
    /// Starts QEMU with `opts.image` and waits for the firmware's banner.
    pub fn spawn(opts: QemuOptions) -> Result<Self, BusError> {
        if let Some(m) = opts.missing_image() {
            return Err(BusError::Start(m));
        }
        let (child, stdin, stdout, stderr) = start_qemu(&opts)?;
        let log = Arc::new(Mutex::new(LogState::default()));
        let up_rx = spawn_log_reader(stderr, Arc::clone(&log), opts.echo_log)?;
        let stats = Arc::new(Mutex::new(DecodeStats::default()));
        let rx = spawn_uart_reader(stdout, Arc::clone(&stats))?;
        let mut bus = Self {
            child,
            stdin: Some(stdin),
            rx,
            log,
            stats,
            opts,
            last_rx: Instant::now(),
            sent_since_rx: false,
            torque_rx: 0,
        };
        bus.wait_for_banner(&up_rx)?;
        bus.last_rx = Instant::now();
        Ok(bus)
    }

    /// Waits until the log reader has seen the firmware's banner: an error when QEMU exits
    /// first or [`QemuOptions::startup_timeout`] passes.
    fn wait_for_banner(&mut self, up_rx: &Receiver<()>) -> Result<(), BusError> {
        let deadline = Instant::now() + self.opts.startup_timeout;
        loop {
            match up_rx.recv_timeout(Duration::from_millis(50)) {
                Ok(()) => return Ok(()),
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => {
                    // stderr closed before the banner: QEMU is exiting; wait for its status.
                    let deadline = Instant::now() + Duration::from_secs(2);
                    while Instant::now() < deadline {
                        if let Ok(Some(_)) = self.child.try_wait() {
                            break;
                        }
                        thread::sleep(Duration::from_millis(10));
                    }
                }
            }
            if let Ok(Some(st)) = self.child.try_wait() {
                return Err(BusError::Start(format!(
                    "QEMU exited ({st}) before the firmware came up{}",
                    self.log_tail()
                )));
            }
            if Instant::now() > deadline {
                return Err(BusError::Start(format!(
                    "the firmware in QEMU did not come up within {:?}{}",
                    self.opts.startup_timeout,
                    self.log_tail()
                )));
            }
        }
    }

    /// Starts QEMU with [`QemuOptions::default`] (the image at [`default_image`], `-icount
    /// shift=3`).
    pub fn spawn_default() -> Result<Self, BusError> {
        Self::spawn(QemuOptions::default())
    }

    /// The firmware's last step report (every 1000 control steps): the control step proper,
    /// sensor frame in → `TorqueCmd` queued.
    pub fn step_report(&self) -> Option<StepReport> {
        self.log.lock().unwrap_or_else(|p| p.into_inner()).step
    }

    /// Every step report of the run so far, combined.
    pub fn step_run_report(&self) -> RunReport {
        self.log.lock().unwrap_or_else(|p| p.into_inner()).step_all
    }

    /// The firmware's last cycle report (with every step report): all node calls of one
    /// cycle (the four sensor frames, the step, the deferred Telemetry/Heartbeat/Status, ticks).
    pub fn cycle_report(&self) -> Option<StepReport> {
        self.log.lock().unwrap_or_else(|p| p.into_inner()).cycle
    }

    /// The last firmware log lines (semihosting), oldest first.
    pub fn log_lines(&self) -> Vec<String> {
        let st = self.log.lock().unwrap_or_else(|p| p.into_inner());
        st.lines.iter().cloned().collect()
    }

    /// Counters of the host-side UART decoder.
    pub fn decode_stats(&self) -> DecodeStats {
        *self.stats.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The options QEMU was started with.
    pub fn options(&self) -> &QemuOptions {
        &self.opts
    }

    fn log_tail(&self) -> String {
        // Give the log thread a moment to collect QEMU's last words.
        thread::sleep(Duration::from_millis(50));
        let lines = self.log_lines();
        if lines.is_empty() {
            String::new()
        } else {
            let from = lines.len().saturating_sub(8);
            format!("; last QEMU output:\n  {}", lines[from..].join("\n  "))
        }
    }

    fn gone(&mut self, what: &str) -> BusError {
        let status = match self.child.try_wait() {
            Ok(Some(st)) => format!("exited ({st})"),
            _ => "still running".to_string(),
        };
        BusError::Io(io::Error::other(format!(
            "QEMU firmware {what}; QEMU {status}{}",
            self.log_tail()
        )))
    }
}

impl Bus for QemuBus {
    fn send(&mut self, frame: &RawFrame) -> Result<(), BusError> {
        let mut wire = [0u8; MAX_WIRE_LEN];
        let n = encode(frame, &mut wire);
        let res = match self.stdin.as_mut() {
            Some(w) => w.write_all(&wire[..n]).and_then(|_| w.flush()),
            None => Err(io::Error::from(io::ErrorKind::BrokenPipe)),
        };
        if let Err(e) = res {
            return Err(self.gone(&format!("input closed ({e})")));
        }
        if !self.sent_since_rx {
            self.sent_since_rx = true;
            self.last_rx = Instant::now();
        }
        Ok(())
    }

    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<RawFrame>, BusError> {
        match self.rx.recv_timeout(timeout) {
            Ok(f) => {
                self.last_rx = Instant::now();
                self.sent_since_rx = false;
                if f.id() == FrameKind::TorqueCmd.id() {
                    self.torque_rx = self.torque_rx.saturating_add(1);
                }
                Ok(Some(f))
            }
            Err(RecvTimeoutError::Disconnected) => Err(self.gone("output closed")),
            Err(RecvTimeoutError::Timeout) => {
                if let Ok(Some(_)) = self.child.try_wait() {
                    return Err(self.gone("stopped"));
                }
                if self.sent_since_rx && self.last_rx.elapsed() > self.opts.silence_timeout {
                    let msg = format!(
                        "silent for {:?} while frames were sent to it",
                        self.opts.silence_timeout
                    );
                    return Err(self.gone(&msg));
                }
                Ok(None)
            }
        }
    }

    fn report(&self) -> serde_json::Map<String, serde_json::Value> {
        // The firmware logs its figures right after every 1000th step, but the log arrives on
        // another pipe than the frames: wait (briefly) for the report of the last complete
        // window, so that the figures always cover the same steps (for a 5 s run 4001–5000,
        // not sometimes 3001–4000).
        let due = self.torque_rx / REPORT_EVERY * REPORT_EVERY;
        let t0 = Instant::now();
        while due > 0
            && self.step_report().map_or(0, |r| r.through_step) < due
            && t0.elapsed() < Duration::from_secs(2)
        {
            thread::sleep(Duration::from_millis(10));
        }
        let mut m = serde_json::Map::new();
        for (key, r) in [
            ("firmware_step", self.step_report()),
            ("firmware_cycle", self.cycle_report()),
        ] {
            if let Some(r) = r {
                m.insert(key.into(), report_json(&r));
            }
        }
        let run = self.step_run_report();
        if run.windows > 0 {
            m.insert(
                "firmware_step_run".into(),
                serde_json::json!({"windows": run.windows, "steps": run.steps, "mean": run.mean(), "max": run.max,
                    "max_window_last_step": run.max_window_last_step, "over_budget_3400": run.over_budget}),
            );
        }
        let d = self.decode_stats();
        m.insert(
            "uart_decoder".into(),
            serde_json::json!({"frames": d.frames, "crc_errors": d.crc_errors, "header_errors": d.header_errors, "skipped_bytes": d.skipped_bytes}),
        );
        m
    }
}

impl Drop for QemuBus {
    fn drop(&mut self) {
        self.stdin.take();
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Why QEMU did not start, and how to get it.
fn cannot_start(opts: &QemuOptions, e: &io::Error) -> String {
    format!(
        "cannot start {}: {e} (Debian: apt-get install qemu-system-arm; \
         scripts/firmware-build installs it)",
        opts.qemu.display()
    )
}

/// Starts QEMU ([`QemuOptions::command`]) with piped stdio.
fn start_qemu(
    opts: &QemuOptions,
) -> Result<(Child, ChildStdin, ChildStdout, ChildStderr), BusError> {
    let mut child = opts
        .command()
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| BusError::Start(cannot_start(opts, &e)))?;
    let (Some(stdin), Some(stdout), Some(stderr)) =
        (child.stdin.take(), child.stdout.take(), child.stderr.take())
    else {
        let _ = child.kill();
        let _ = child.wait();
        return Err(BusError::Start("QEMU started without stdio pipes".into()));
    };
    Ok((child, stdin, stdout, stderr))
}

/// The `qemu-log` thread: reads the firmware's log (QEMU's stderr) into `log`, parsing step
/// and cycle reports, echoing the lines when `echo`. The returned channel gets one message
/// when the banner arrives, and is closed when stderr ends.
fn spawn_log_reader(
    stderr: ChildStderr,
    log: Arc<Mutex<LogState>>,
    echo: bool,
) -> Result<Receiver<()>, BusError> {
    let (up_tx, up_rx) = mpsc::channel::<()>();
    thread::Builder::new()
        .name("qemu-log".into())
        .spawn(move || {
            let mut up = Some(up_tx);
            for line in BufReader::new(stderr).lines() {
                let Ok(line) = line else { break };
                if echo {
                    eprintln!("qemu: {line}");
                }
                if line.contains(BANNER) {
                    if let Some(tx) = up.take() {
                        let _ = tx.send(());
                    }
                }
                let mut st = log.lock().unwrap_or_else(|p| p.into_inner());
                if let Some(r) = parse_step_line(&line) {
                    st.step = Some(r);
                    st.step_all.add(&r);
                }
                if let Some(r) = parse_cycle_line(&line) {
                    st.cycle = Some(r);
                }
                if st.lines.len() == LOG_KEEP {
                    st.lines.pop_front();
                }
                st.lines.push_back(line);
            }
        })
        .map_err(|e| BusError::Start(format!("cannot start the QEMU log thread: {e}")))?;
    Ok(up_rx)
}

/// The `qemu-uart` thread: decodes the frames on UART0 (QEMU's stdout) into the returned
/// channel and keeps the decoder's counters in `stats`; it ends with stdout or when the
/// receiver is dropped.
fn spawn_uart_reader(
    stdout: ChildStdout,
    stats: Arc<Mutex<DecodeStats>>,
) -> Result<Receiver<RawFrame>, BusError> {
    let (frame_tx, rx) = mpsc::channel::<RawFrame>();
    thread::Builder::new()
        .name("qemu-uart".into())
        .spawn(move || {
            let mut dec = Decoder::default();
            let mut out = stdout;
            let mut buf = [0u8; 4096];
            loop {
                let n = match out.read(&mut buf) {
                    Ok(0) | Err(_) => break,
                    Ok(n) => n,
                };
                let mut receiver_gone = false;
                dec.feed(&buf[..n], |f| receiver_gone |= frame_tx.send(f).is_err());
                if receiver_gone {
                    return;
                }
                *stats.lock().unwrap_or_else(|p| p.into_inner()) = dec.stats();
            }
        })
        .map_err(|e| BusError::Start(format!("cannot start the QEMU UART thread: {e}")))?;
    Ok(rx)
}

/// `hil qemu-cmd`: runs the firmware image in QEMU with the command line `hil` uses, stdio
/// inherited (UART0 on stdout, the firmware's log on stderr, QEMU's exit code as its own), or
/// prints that command line. `scripts/firmware-build --bench` and `firmware/runner` run the
/// image this way, so the command line exists only in [`QemuOptions::args`].
#[derive(clap::Args, Debug)]
pub struct QemuCmdArgs {
    /// The firmware image.
    #[arg(long, default_value_os_t = default_image())]
    pub kernel: PathBuf,
    /// `-icount shift=N`: one instruction is 2^N ns of virtual time; the firmware is told N
    /// (`icount_shift=N` on its command line). Default: what `hil run --controller qemu` uses.
    /// An `icount_shift=N` word among the firmware's words sets it too.
    #[arg(long)]
    pub icount_shift: Option<u8>,
    /// Extra argument for qemu-system-arm (repeatable), appended, as `hil run --qemu-arg`.
    #[arg(long = "qemu-arg", allow_hyphen_values = true)]
    pub qemu_args: Vec<String>,
    /// Print the command line (one line, shell-quoted) instead of running it.
    #[arg(long)]
    pub print: bool,
    /// The firmware's command-line words (semihosting, `-append`), e.g. `bench`.
    #[arg(last = true)]
    pub firmware_args: Vec<String>,
}

impl QemuCmdArgs {
    /// The options these arguments ask for. An `icount_shift=N` firmware word is taken as
    /// `--icount-shift N`; one that is not a number, or that disagrees with `--icount-shift` or
    /// with another such word, is an error naming both.
    pub fn options(&self) -> anyhow::Result<QemuOptions> {
        let mut shift = self
            .icount_shift
            .map(|n| (n, format!("--icount-shift {n}")));
        let mut words = Vec::new();
        for w in &self.firmware_args {
            let Some(v) = w.strip_prefix(ICOUNT_SHIFT_WORD) else {
                words.push(w.clone());
                continue;
            };
            let n: u8 = v
                .parse()
                .map_err(|_| anyhow::anyhow!("firmware word {w:?}: the shift must be 0..=255"))?;
            match &shift {
                Some((m, from)) if *m != n => {
                    anyhow::bail!("firmware word {w:?} contradicts {from}")
                }
                Some(_) => {}
                None => shift = Some((n, format!("firmware word {w:?}"))),
            }
        }
        let default = QemuOptions::default();
        Ok(QemuOptions {
            image: self.kernel.clone(),
            icount_shift: shift.map(|(n, _)| n).or(default.icount_shift),
            extra_args: self.qemu_args.clone(),
            firmware_args: words,
            ..default
        })
    }
}

/// Runs `hil qemu-cmd`: on success with `--print`; otherwise only returns on an error (the
/// process becomes QEMU).
pub fn cmd(a: QemuCmdArgs) -> anyhow::Result<()> {
    use std::os::unix::process::CommandExt;
    let opts = a.options()?;
    if a.print {
        println!("{}", shell_line(&opts));
        return Ok(());
    }
    if let Some(m) = opts.missing_image() {
        anyhow::bail!("{m}");
    }
    let e = opts.command().exec();
    anyhow::bail!("{}", cannot_start(&opts, &e))
}

/// [`QemuOptions::qemu`] and [`QemuOptions::args`] as one line a POSIX shell reads back as
/// the same words.
pub fn shell_line(opts: &QemuOptions) -> String {
    std::iter::once(opts.qemu.clone().into_os_string())
        .chain(opts.args())
        .map(|w| shell_word(&w.to_string_lossy()))
        .collect::<Vec<_>>()
        .join(" ")
}

/// `w` as is when it has no character a shell treats specially, else in single quotes.
fn shell_word(w: &str) -> String {
    let plain = |c: char| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c);
    if !w.is_empty() && w.chars().all(plain) {
        w.to_string()
    } else {
        format!("'{}'", w.replace('\'', "'\\''"))
    }
}

/// `firmware_step` / `firmware_cycle` of metrics.json.
fn report_json(r: &StepReport) -> serde_json::Value {
    let unit = if r.instructions {
        "instructions"
    } else {
        "ticks_40ns"
    };
    serde_json::json!({"steps": r.steps, "last_step": r.through_step, "over_budget_3400": r.over_budget, "mean": r.mean, "max": r.max, "unit": unit,
        "mean_us_at_170mhz_cpi1": if r.instructions { r.mean as f64 / 170.0 } else { f64::NAN }})
}

/// Parses `step n=1000 mean=34554 max=39040 insn ...` from the firmware log.
pub fn parse_step_line(line: &str) -> Option<StepReport> {
    parse_report(line, "step ")
}

/// Parses `cycle n=1000 mean=9120 max=10880 insn ...` from the firmware log.
pub fn parse_cycle_line(line: &str) -> Option<StepReport> {
    parse_report(line, "cycle ")
}

fn parse_report(line: &str, prefix: &str) -> Option<StepReport> {
    let rest = line.strip_prefix(prefix)?;
    let mut r = StepReport::default();
    let mut words = rest.split_ascii_whitespace();
    for w in words.by_ref().take(3) {
        let (k, v) = w.split_once('=')?;
        match k {
            "n" => r.steps = v.parse().ok()?,
            "mean" => r.mean = v.parse().ok()?,
            "max" => r.max = v.parse().ok()?,
            _ => return None,
        }
    }
    r.instructions = words.next()? == "insn";
    for w in words {
        if let Some(v) = w.strip_prefix("steps=") {
            r.through_step = v.parse().ok()?;
        } else if let Some(v) = w.strip_prefix("over=") {
            r.over_budget = v.parse().ok()?;
        }
    }
    Some(r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use can_protocol::{
        encode_sensor_set, Arm, Command as CommandMsg, CommandKind, Forces, FrameKind, FrameView,
        JointState, Message,
    };

    #[test]
    fn parses_step_lines() {
        let r = parse_step_line("step n=1000 mean=34554 max=39040 insn over=7 steps=5 rejected=0")
            .unwrap();
        assert_eq!(
            r,
            StepReport {
                steps: 1000,
                mean: 34554,
                max: 39040,
                instructions: true,
                through_step: 5,
                over_budget: 7,
            }
        );
        assert!(parse_step_line("node state 2: driver on").is_none());
        let c = parse_cycle_line("cycle n=1000 mean=9120 max=10880 insn").unwrap();
        assert_eq!(
            c,
            StepReport {
                steps: 1000,
                mean: 9120,
                max: 10880,
                instructions: true,
                through_step: 0,
                over_budget: 0,
            }
        );
        assert!(parse_cycle_line("step n=1000 mean=1 max=2 insn").is_none());
        assert!(parse_step_line("cycle n=1000 mean=1 max=2 insn").is_none());
        assert!(
            !parse_cycle_line("cycle n=5 mean=1 max=2 cycles")
                .unwrap()
                .instructions
        );
        assert!(parse_cycle_line("cycle n=5 mean=x max=2 insn").is_none());
        let c = parse_cycle_line("cycle n=1000 mean=9120 max=10880 insn steps=4000").unwrap();
        assert_eq!(c.through_step, 4000);
        assert!(parse_step_line("step n=1000 mean=1 max=2 insn steps=x").is_none());
    }

    #[test]
    fn run_report_combines_every_window() {
        let mut run = RunReport::default();
        assert_eq!(run.mean(), 0.0);
        for line in [
            "step n=1000 mean=3000 max=3300 insn over=0 steps=1000",
            "step n=1000 mean=3100 max=3500 insn over=4 steps=2000",
            "step n=500 mean=2800 max=3400 insn over=0 steps=2500",
        ] {
            run.add(&parse_step_line(line).unwrap());
        }
        assert_eq!(run.windows, 3);
        assert_eq!(run.steps, 2500);
        assert_eq!(run.max, 3500);
        assert_eq!(run.max_window_last_step, 2000);
        assert_eq!(run.over_budget, 4);
        assert!((run.mean() - (3_000_000.0 + 3_100_000.0 + 1_400_000.0) / 2500.0).abs() < 1e-9);
    }

    fn args_of(o: &QemuOptions) -> Vec<String> {
        o.args()
            .into_iter()
            .map(|a| a.into_string().unwrap())
            .collect()
    }

    /// The value after `flag`, if the flag is there.
    fn value_of(args: &[String], flag: &str) -> Option<String> {
        let i = args.iter().position(|a| a == flag)?;
        args.get(i + 1).cloned()
    }

    #[test]
    fn command_line_tells_the_firmware_the_icount_shift_qemu_runs_at() {
        let default = QemuOptions {
            image: "/fw/qemu.elf".into(),
            ..QemuOptions::default()
        };
        let a = args_of(&default);
        assert_eq!(value_of(&a, "-machine").as_deref(), Some("mps2-an386"));
        assert_eq!(value_of(&a, "-serial").as_deref(), Some("chardev:uart0"));
        assert_eq!(
            value_of(&a, "-icount").as_deref(),
            Some("shift=3,sleep=off")
        );
        assert_eq!(value_of(&a, "-append").as_deref(), Some("icount_shift=3"));
        assert_eq!(value_of(&a, "-kernel").as_deref(), Some("/fw/qemu.elf"));

        let bench = QemuOptions {
            icount_shift: Some(0),
            firmware_args: vec!["bench".into()],
            extra_args: vec!["-S".into()],
            ..default.clone()
        };
        let a = args_of(&bench);
        assert_eq!(
            value_of(&a, "-icount").as_deref(),
            Some("shift=0,sleep=off")
        );
        assert_eq!(
            value_of(&a, "-append").as_deref(),
            Some("icount_shift=0 bench")
        );
        assert_eq!(
            a.last().map(String::as_str),
            Some("-S"),
            "extra arguments last"
        );

        // Wall-clock timing: no -icount, and the firmware is not told a shift.
        let wall = QemuOptions {
            icount_shift: None,
            ..default.clone()
        };
        let a = args_of(&wall);
        assert!(!a.iter().any(|w| w == "-icount" || w == "-append"), "{a:?}");
        let wall_bench = QemuOptions {
            firmware_args: vec!["bench".into()],
            ..wall
        };
        assert_eq!(
            value_of(&args_of(&wall_bench), "-append").as_deref(),
            Some("bench")
        );
    }

    #[test]
    fn the_printed_command_line_reads_back_as_the_same_words_in_a_shell() {
        let opts = QemuOptions {
            image: "/tmp/it's a \"b\" $HOME.elf".into(),
            firmware_args: vec!["bench".into(), "x;y".into()],
            extra_args: vec!["".into(), "-d".into()],
            ..QemuOptions::default()
        };
        let line = shell_line(&opts);
        let o = Command::new("sh")
            .arg("-c")
            .arg(format!("printf '%s\\n' {line}"))
            .output()
            .unwrap();
        let back: Vec<String> = String::from_utf8(o.stdout)
            .unwrap()
            .lines()
            .map(String::from)
            .collect();
        let mut want = vec!["qemu-system-arm".to_string()];
        want.extend(args_of(&opts));
        assert_eq!(back, want, "{line}");
    }

    #[test]
    fn missing_image_is_a_clear_error() {
        let opts = QemuOptions {
            image: "/nonexistent/qemu.elf".into(),
            ..QemuOptions::default()
        };
        match QemuBus::spawn(opts) {
            Err(BusError::Start(m)) => assert!(m.contains("firmware-build"), "{m}"),
            Err(e) => panic!("unexpected error {e}"),
            Ok(_) => panic!("spawned without an image"),
        }
    }

    fn qemu_available() -> bool {
        Command::new("qemu-system-arm")
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success())
    }

    #[test]
    fn qemu_that_cannot_start_or_never_comes_up_is_an_error_not_a_hang() {
        let image = default_image();
        if !image.is_file() || !qemu_available() {
            eprintln!("skipped: needs {} and qemu-system-arm", image.display());
            return;
        }
        let bad = QemuOptions {
            qemu: "/nonexistent/qemu-system-arm".into(),
            ..QemuOptions::default()
        };
        assert!(
            matches!(QemuBus::spawn(bad), Err(BusError::Start(m)) if m.contains("cannot start"))
        );
        // -S: QEMU starts with the CPU stopped, so the firmware never prints its banner.
        let frozen = QemuOptions {
            extra_args: vec!["-S".into()],
            startup_timeout: Duration::from_millis(800),
            ..QemuOptions::default()
        };
        let t0 = Instant::now();
        assert!(
            matches!(QemuBus::spawn(frozen), Err(BusError::Start(m)) if m.contains("did not come up"))
        );
        assert!(t0.elapsed() < Duration::from_secs(5));
        // Bad QEMU arguments: QEMU exits at once.
        let broken = QemuOptions {
            extra_args: vec!["-no-such-option".into()],
            ..QemuOptions::default()
        };
        assert!(matches!(QemuBus::spawn(broken), Err(BusError::Start(m)) if m.contains("exited")));
        // A shift the firmware cannot convert (40 ns ticks are not a whole number of 16 ns
        // instructions): the image says so and stops, instead of reporting wrong figures.
        let shift4 = QemuOptions {
            icount_shift: Some(4),
            ..QemuOptions::default()
        };
        assert!(
            matches!(QemuBus::spawn(shift4), Err(BusError::Start(m)) if m.contains("bad icount_shift"))
        );
    }

    /// Sends sensor sets and a Start command to the QEMU firmware and expects torque commands
    /// back. Skipped (passes with a note) when the image or qemu-system-arm is missing.
    #[test]
    fn qemu_firmware_answers_with_torque() {
        let opts = QemuOptions::default();
        if !opts.image.is_file() {
            eprintln!(
                "skipped: {} missing (scripts/firmware-build)",
                opts.image.display()
            );
            return;
        }
        let mut bus = match QemuBus::spawn(opts) {
            Ok(b) => b,
            Err(BusError::Start(m)) if m.contains("cannot start") => {
                eprintln!("skipped: {m}");
                return;
            }
            Err(e) => panic!("{e}"),
        };
        let joint = |arm| JointState {
            arm,
            q_rad: [0.3, 1.2],
            qd_rad_s: [0.0; 2],
            qm_rad: [0.3, 1.2],
            qmd_rad_s: [0.0; 2],
        };
        let forces = Forces {
            fe_n: [10.0, 5.0, -10.0, 5.0],
            lambda_n: 10.0,
        };
        let mut torque = 0;
        let mut other = 0;
        for cycle in 0..40u32 {
            if cycle == 5 {
                let c = Message::Command(CommandMsg {
                    command: CommandKind::Start,
                })
                .encode(0);
                bus.send(&c.frame).unwrap();
            }
            let set = encode_sensor_set(
                cycle,
                cycle * 1000,
                &[joint(Arm::Arm1), joint(Arm::Arm2)],
                &forces,
            );
            for e in &set {
                bus.send(&e.frame).unwrap();
            }
            let t0 = Instant::now();
            while t0.elapsed() < Duration::from_millis(if cycle > 5 { 2000 } else { 20 }) {
                let Some(f) = bus.recv_timeout(Duration::from_millis(5)).unwrap() else {
                    continue;
                };
                let v = FrameView::new(&f).expect("the firmware sent a valid frame");
                assert!(v.crc_ok(), "bad E2E CRC from the firmware: {f:?}");
                if v.kind() == FrameKind::TorqueCmd {
                    torque += 1;
                    break;
                }
                other += 1;
            }
        }
        eprintln!(
            "firmware answered {torque} torque commands and {other} other frames; log: {:?}",
            bus.log_lines()
        );
        assert!(
            torque >= 30,
            "expected a torque command per running cycle, got {torque}"
        );
        assert_eq!(bus.decode_stats().crc_errors, 0);
    }
}
