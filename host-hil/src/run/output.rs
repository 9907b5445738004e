//! Writing a run's files: `config.json`, `metrics.json`, `trace.csv` and the figures.
//!
//! A run first clears every file an earlier run left in its folder ([`clear_case_dir`],
//! [`clear_pair`]), so a run that fails leaves only its own (partial) results, never an
//! earlier run's. The trace is
//! streamed to disk as it is made ([`TraceFile`]): memory stays flat in the run's length.
//! Streamed files are written a whole line at a time, so they end on a whole line whenever
//! the process stops. The result files are written atomically ([`write_atomic`]): after any
//! failure a `metrics.json`, `config.json` or `summary.json` is whole or absent, never empty
//! or cut. One run owns a folder at a time ([`lock_dir`]), and a run that would not fit on
//! its disk does not start ([`crate::run::diskspace::check`]).

use crate::run::session::{RunResult, Scenario, SessionError, TraceRow, TRACE_HEADER};
use anyhow::{Context, Result};
use serde::Deserialize;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

/// Create `dir` (and parents) and check it is writable, with an error that names it.
pub fn prepare_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("cannot create output directory {}", dir.display()))?;
    let probe = dir.join(".write-test");
    std::fs::write(&probe, b"")
        .with_context(|| format!("output directory {} is not writable", dir.display()))?;
    let _ = std::fs::remove_file(probe);
    Ok(())
}

/// Every file `hil run` writes into a case folder.
pub const RUN_FILES: [&str; 11] = [
    "config.json",
    "metrics.json",
    "trace.csv",
    "frames.log",
    "controller-config.json",
    crate::run::plots::RUN_FIGURES[0],
    crate::run::plots::RUN_FIGURES[1],
    crate::run::plots::RUN_FIGURES[2],
    crate::run::plots::RUN_FIGURES[3],
    crate::run::plots::RUN_FIGURES[4],
    crate::run::plots::RUN_FIGURES[5],
];

/// The case folders of a run's output folder, compensation on and off: every case of `hil
/// run` writes into its own, whether one case runs or both.
pub const PAIR_DIRS: [&str; 2] = ["compensation_on", "compensation_off"];
/// The comparison figure of a both-cases run.
pub const COMPARISON_FILE: &str = "comparison.svg";

/// The folder of the case with compensation `on` in the output folder `out`.
pub fn case_dir(out: &Path, on: bool) -> PathBuf {
    out.join(PAIR_DIRS[usize::from(!on)])
}

/// The paths [`clear_case_dir`] removes (whether they exist or not).
fn case_files(dir: &Path) -> Vec<PathBuf> {
    RUN_FILES.iter().map(|f| dir.join(f)).collect()
}

/// The paths [`clear_pair`] removes: the comparison figure, the [`RUN_FILES`] of both case
/// folders, and those an older build's single-case run wrote into `out` itself.
fn pair_files(out: &Path) -> Vec<PathBuf> {
    let mut files = case_files(out);
    files.push(out.join(COMPARISON_FILE));
    for on in [true, false] {
        files.extend(case_files(&case_dir(out, on)));
    }
    files
}

fn bytes_of(files: &[PathBuf]) -> u64 {
    files
        .iter()
        .filter_map(|f| std::fs::metadata(f).ok())
        .map(|m| m.len())
        .sum()
}

/// Bytes of the files an earlier run left in the case folder `dir` that [`clear_case_dir`]
/// would remove (the space a new run of that case gets back before it writes).
pub fn earlier_case_bytes(dir: &Path) -> u64 {
    bytes_of(&case_files(dir))
}

/// Bytes of the files an earlier run left in `out` that [`clear_pair`] would remove.
pub fn earlier_pair_bytes(out: &Path) -> u64 {
    bytes_of(&pair_files(out))
}

fn remove_all(files: &[PathBuf]) -> Result<()> {
    for f in files {
        match std::fs::remove_file(f) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => {
                return Err(e).with_context(|| {
                    format!("cannot remove {} left by an earlier run", f.display())
                })
            }
        }
    }
    Ok(())
}

/// Remove what an earlier run of one case wrote into its folder `dir` (its [`RUN_FILES`]).
/// Other files, and every other folder, are left.
pub fn clear_case_dir(dir: &Path) -> Result<()> {
    remove_all(&case_files(dir))
}

/// Remove what an earlier run of both cases wrote into `out`: the comparison figure and the
/// [`RUN_FILES`] of both case folders (and of `out` itself, where an older build wrote a
/// single case). Other files are left.
pub fn clear_pair(out: &Path) -> Result<()> {
    remove_all(&pair_files(out))
}

/// The largest config file read, bytes (a config.json is about 5 kB; this bounds what
/// `--config /dev/zero` or a wrong file can make the run read).
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;

/// Read a scenario file; unknown or missing keys are errors that name the key, and so is every
/// value outside its range (`crate::run::validate`).
pub fn read_scenario(path: &Path) -> Result<Scenario> {
    let f = std::fs::File::open(path)
        .with_context(|| format!("cannot read config {}", path.display()))?;
    let mut text = String::new();
    f.take(MAX_CONFIG_BYTES + 1)
        .read_to_string(&mut text)
        .with_context(|| format!("cannot read config {}", path.display()))?;
    if text.len() as u64 > MAX_CONFIG_BYTES {
        anyhow::bail!(
            "config {} is larger than {} bytes: not a scenario file",
            path.display(),
            MAX_CONFIG_BYTES
        );
    }
    // Through a JSON value: a number too large for its f32 field (κ = 1e39) then arrives as
    // ±inf and is named by the range check, instead of a parse error naming only a column.
    let value: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("invalid config {}", path.display()))?;
    let scn: Scenario = match Scenario::deserialize(&value) {
        Ok(s) => s,
        // serde names an unknown key but not where it is: the section is found in the file.
        Err(e) => match unknown_key_path(&value, &e.to_string()) {
            Some(at) => anyhow::bail!("invalid config {}: {at}: {e}", path.display()),
            None => return Err(e).with_context(|| format!("invalid config {}", path.display())),
        },
    };
    crate::run::validate::check_scenario(&scn)
        .map_err(|why| anyhow::anyhow!("invalid config {}: {why}", path.display()))?;
    Ok(scn)
}

/// Where in `v` the key of serde's "unknown field `KEY`" message `msg` is, as a dotted path
/// (`controller.u_max_nmm`); `None` for another message or a key found in no object.
fn unknown_key_path(v: &serde_json::Value, msg: &str) -> Option<String> {
    let key = msg.strip_prefix("unknown field `")?.split('`').next()?;
    fn find(v: &serde_json::Value, key: &str, at: &str) -> Option<String> {
        match v {
            serde_json::Value::Object(m) => {
                if m.contains_key(key) {
                    return Some(if at.is_empty() {
                        key.to_string()
                    } else {
                        format!("{at}.{key}")
                    });
                }
                m.iter().find_map(|(k, x)| {
                    find(
                        x,
                        key,
                        &if at.is_empty() {
                            k.clone()
                        } else {
                            format!("{at}.{k}")
                        },
                    )
                })
            }
            serde_json::Value::Array(a) => a
                .iter()
                .enumerate()
                .find_map(|(i, x)| find(x, key, &format!("{at}[{i}]"))),
            _ => None,
        }
    }
    find(v, key, "")
}

/// The metrics object of a run, with the endpoint's counters merged in.
pub fn metrics_json(res: &RunResult) -> serde_json::Value {
    let mut v = serde_json::to_value(&res.metrics).expect("metrics serialise");
    if let serde_json::Value::Object(map) = &mut v {
        for (k, x) in &res.extra {
            map.insert(k.clone(), x.clone());
        }
        if let Some(e) = &res.error {
            map.insert("error".into(), serde_json::Value::String(e.to_string()));
        }
    }
    v
}

/// A file written a whole line at a time through a buffer, which stops at its first error:
/// the buffer is then dropped unwritten and the file closed, so nothing reaches the file
/// after a write that failed half-way (a full disk) and [`cut_to_whole_lines`] afterwards is
/// final. A plain `BufWriter` would write its rest when dropped, after the cut.
pub struct LineFile {
    out: Option<std::io::BufWriter<std::fs::File>>,
}

impl LineFile {
    /// Create (or truncate) `path`.
    pub fn create(path: &Path) -> std::io::Result<Self> {
        Ok(Self {
            out: Some(std::io::BufWriter::new(std::fs::File::create(path)?)),
        })
    }

    /// Buffer or write `line` (with its newline) in one piece. After an error every call
    /// fails.
    pub fn write_line(&mut self, line: &[u8]) -> std::io::Result<()> {
        let r = match &mut self.out {
            Some(out) => out.write_all(line),
            None => return Err(Self::closed()),
        };
        r.inspect_err(|_| self.abandon())
    }

    /// Write what the buffer holds. After an error every call fails.
    pub fn flush(&mut self) -> std::io::Result<()> {
        let r = match &mut self.out {
            Some(out) => out.flush(),
            None => return Err(Self::closed()),
        };
        r.inspect_err(|_| self.abandon())
    }

    fn abandon(&mut self) {
        if let Some(out) = self.out.take() {
            // Unwritten bytes are dropped with the buffer; the file is closed.
            drop(out.into_parts());
        }
    }

    fn closed() -> std::io::Error {
        std::io::Error::other("an earlier write to this file failed")
    }
}

/// Points per figure curve: a trace of N rows keeps every ⌊N / FIG_POINTS⌋-th row for the
/// figures (20 000 rows → 2 000 points), the same rows `plots` picks from a whole trace.
pub const FIG_POINTS: u64 = 2000;

/// `trace.csv` written row by row as the run makes them (each row one whole-line write, so
/// the file ends on a whole line wherever the process stops); keeps only the rows the figures
/// draw. Without a file ([`TraceFile::create`] with `None`, `hil run --no-trace`) it only
/// keeps those rows. A write error names the file.
pub struct TraceFile {
    path: PathBuf,
    out: Option<LineFile>,
    stride: u64,
    k: u64,
    kept: Vec<TraceRow>,
    tail: std::collections::VecDeque<TraceRow>,
}

/// Rows at the end of a run [`TraceFile`] keeps at every cycle (1 s at 1 kHz): the torque
/// figure's zoom.
pub const TAIL_ROWS: usize = 1000;

impl TraceFile {
    /// Create `path` with the header (`None`: no file), for a run of `steps` rows.
    pub fn create(path: Option<&Path>, steps: u64) -> Result<Self> {
        let out = match path {
            Some(p) => {
                let mut out = LineFile::create(p)
                    .with_context(|| format!("cannot create {}", p.display()))?;
                out.write_line(format!("{TRACE_HEADER}\n").as_bytes())
                    .with_context(|| format!("writing {}", p.display()))?;
                Some(out)
            }
            None => None,
        };
        Ok(Self {
            path: path.map(Path::to_path_buf).unwrap_or_default(),
            out,
            stride: (steps / FIG_POINTS).max(1),
            k: 0,
            kept: Vec::new(),
            tail: std::collections::VecDeque::with_capacity(TAIL_ROWS),
        })
    }

    fn io_error(&self, e: std::io::Error) -> SessionError {
        SessionError::Output {
            path: self.path.display().to_string(),
            error: e.to_string(),
        }
    }

    /// Write one row.
    pub fn push(&mut self, row: &TraceRow) -> Result<(), SessionError> {
        if let Some(out) = &mut self.out {
            let mut line = row.csv();
            line.push('\n');
            if let Err(e) = out.write_line(line.as_bytes()) {
                return Err(self.io_error(e));
            }
        }
        if self.k.is_multiple_of(self.stride) {
            self.kept.push(*row);
        }
        if self.tail.len() == TAIL_ROWS {
            self.tail.pop_front();
        }
        self.tail.push_back(*row);
        self.k += 1;
        Ok(())
    }

    /// Flush the file: the rows the figures draw (also when the file failed: the figures
    /// then still show what ran), the last [`TAIL_ROWS`] rows and the first write error.
    pub fn finish(mut self) -> (Vec<TraceRow>, Vec<TraceRow>, Result<(), SessionError>) {
        let flushed = match &mut self.out {
            Some(out) => out.flush(),
            None => Ok(()),
        };
        let r = flushed.map_err(|e| self.io_error(e));
        let tail = std::mem::take(&mut self.tail).into();
        (std::mem::take(&mut self.kept), tail, r)
    }
}

/// Write `config.json` into `dir`.
pub fn write_config(dir: &Path, scn: &Scenario) -> Result<()> {
    let cfg = serde_json::to_string_pretty(scn)?;
    write_atomic(&dir.join("config.json"), (cfg + "\n").as_bytes())
}

/// Write `metrics.json` and the figures of a run whose trace went to a [`TraceFile`]
/// (`res.trace`: the rows it kept; no figures when it kept none).
pub fn write_results(dir: &Path, scn: &Scenario, res: &RunResult) -> Result<()> {
    let m = serde_json::to_string_pretty(&metrics_json(res))?;
    write_atomic(&dir.join("metrics.json"), (m + "\n").as_bytes())?;
    if res.trace.is_empty() {
        // A run that never reached its first cycle: nothing to draw.
        return Ok(());
    }
    let fd = scn.controller.f_internal_d_n.map(f64::from);
    let tag = if scn.compensation {
        "with compensation"
    } else {
        "no compensation"
    };
    let spec = crate::run::plots::RunFigures {
        lambda_d_n: f64::from(scn.controller.lambda_d_n),
        fid_n: [fd[0], fd[1], -fd[0], -fd[1]],
        tag,
        settle_s: scn.settle_s,
        duration_s: scn.duration_s,
        u_max_nm: f64::from(scn.controller.u_max_nm),
        metrics: &res.metrics,
    };
    crate::run::plots::write_run_figures(dir, &res.trace, &res.tail, &spec)
        .map_err(|e| anyhow::anyhow!("writing figures into {}: {e}", dir.display()))?;
    Ok(())
}

/// Write `dest` through a temporary name in its folder: `write` makes the file at the path it
/// is given, which is renamed over `dest` once written; when `write` fails, the temporary is
/// removed and `dest` is as it was (for writers that take a path, such as the figures').
pub fn write_staged<E: From<std::io::Error>>(
    dest: &Path,
    write: impl FnOnce(&Path) -> std::result::Result<(), E>,
) -> std::result::Result<(), E> {
    let tmp = temp_name(dest);
    let r = write(&tmp).and_then(|()| std::fs::rename(&tmp, dest).map_err(E::from));
    if r.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    r
}

/// A temporary name for `dest` in its folder: `.NAME.tmp-PID-N`.
fn temp_name(dest: &Path) -> PathBuf {
    use std::sync::atomic::{AtomicU64, Ordering};
    static SEQ: AtomicU64 = AtomicU64::new(0);
    let name = dest.file_name().map_or_else(
        || std::borrow::Cow::Borrowed("file"),
        |n| n.to_string_lossy(),
    );
    dest.with_file_name(format!(
        ".{name}.tmp-{}-{}",
        std::process::id(),
        SEQ.fetch_add(1, Ordering::Relaxed)
    ))
}

/// Disk space held back for a run's `metrics.json`: a file of [`RESERVE_BYTES`] allocated in
/// the run folder before the run and removed just before the results are written, so that a
/// run that filled the disk still writes the metrics.json that says so.
#[derive(Debug)]
pub struct Reserve(PathBuf);

/// What [`Reserve`] holds back: a metrics.json is about 2 kB; 64 KiB is room for it (and its
/// temporary copy) on any block size.
pub const RESERVE_BYTES: u64 = 64 * 1024;

impl Reserve {
    /// Allocate the reserve in `dir`.
    pub fn create(dir: &Path) -> std::io::Result<Self> {
        let path = dir.join(".hil.reserve");
        let f = std::fs::File::create(&path)?;
        if let Err(e) = fs4::FileExt::allocate(&f, RESERVE_BYTES) {
            let _ = std::fs::remove_file(&path);
            return Err(e);
        }
        Ok(Self(path))
    }
}

impl Drop for Reserve {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// Cut `path` back to its last whole line (a write that failed half-way, on a full disk,
/// leaves part of a line): the recording stays readable by `hil decode` and `hil replay`. A
/// file that already ends on a whole line, or does not exist, is left as it is.
pub fn cut_to_whole_lines(path: &Path) -> std::io::Result<()> {
    use std::io::{Seek, SeekFrom};
    let mut f = match std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(path)
    {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(e),
    };
    let len = f.metadata()?.len();
    // Lines are a few hundred bytes: the last newline is within the last 64 KiB.
    let window = len.min(1 << 16);
    f.seek(SeekFrom::Start(len - window))?;
    let mut tail = Vec::with_capacity(window as usize);
    f.read_to_end(&mut tail)?;
    if tail.last() == Some(&b'\n') || tail.is_empty() {
        return Ok(());
    }
    let keep = match tail.iter().rposition(|&b| b == b'\n') {
        Some(i) => len - window + i as u64 + 1,
        None if window == len => 0,
        None => return Ok(()),
    };
    f.set_len(keep)
}

/// Write `bytes` to `path` atomically (see [`write_atomic_with`]).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path, |f| f.write_all(bytes))
}

/// Write `path` atomically: `fill` writes a temporary file in the same folder, which is
/// synced to disk and then renamed over `path`. After any failure (a full disk, a file size
/// limit, an error of `fill`) `path` is as it was before, absent or whole, and the temporary
/// file is removed. The error names `path`.
pub fn write_atomic_with(
    path: &Path,
    fill: impl FnOnce(&mut std::fs::File) -> std::io::Result<()>,
) -> Result<()> {
    if path.file_name().is_none() {
        anyhow::bail!("writing {}: not a file name", path.display());
    }
    let tmp = temp_name(path);
    let written = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        fill(&mut f)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(e).with_context(|| format!("writing {}", path.display()));
    }
    Ok(())
}

/// The lock file of an output folder ([`lock_dir`]).
pub const LOCK_FILE: &str = ".hil.lock";

/// An output folder owned by this process: an exclusive `flock` on its [`LOCK_FILE`], which
/// names the owner (pid, command line, start time). Released, and the file removed, when
/// dropped; the kernel releases the lock of a process that dies (the stale file is then
/// taken over by the next run).
#[derive(Debug)]
pub struct DirLock {
    file: std::fs::File,
    path: PathBuf,
    dir: PathBuf,
}

impl DirLock {
    /// The folder this lock owns.
    pub fn dir(&self) -> &Path {
        &self.dir
    }
}

impl Drop for DirLock {
    fn drop(&mut self) {
        // Removed while still locked: a run that opened the old file checks, once it holds
        // the lock, that the path still names that file ([`lock_dir`]).
        let _ = std::fs::remove_file(&self.path);
        let _ = fs4::FileExt::unlock(&self.file);
    }
}

/// How long [`lock_dir`] retries a held lock before refusing (covers a `hil check` looking
/// at the owner, and a run that is just releasing it).
const LOCK_RETRY: std::time::Duration = std::time::Duration::from_millis(100);

/// Who holds the lock file `path`, as its owner wrote it: "pid N (`command`), started S s
/// ago".
fn describe_owner(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let field = |key: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(key).map(|v| v.trim().to_string()))
    };
    let pid = field("pid ").unwrap_or_else(|| "unknown (still starting)".into());
    let mut s = format!("pid {pid}");
    if let Some(c) = field("command ") {
        s += &format!(" (`{c}`)");
    }
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    if let Some(t) = field("started_unix_s ").and_then(|t| t.parse::<u64>().ok()) {
        s += &format!(", started {} s ago", now.saturating_sub(t));
    }
    s
}

/// Take the output folder `dir` (which must exist) for this process. A folder another process
/// holds is refused with an error naming that process: two runs into one folder would mix
/// their files.
pub fn lock_dir(dir: &Path) -> Result<DirLock> {
    use std::os::unix::fs::MetadataExt;
    let path = dir.join(LOCK_FILE);
    let give_up = std::time::Instant::now() + LOCK_RETRY;
    loop {
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .with_context(|| format!("cannot create the lock file {}", path.display()))?;
        match fs4::FileExt::try_lock(&file) {
            Ok(()) => {}
            Err(fs4::TryLockError::WouldBlock) => {
                if std::time::Instant::now() < give_up {
                    std::thread::sleep(std::time::Duration::from_millis(10));
                    continue;
                }
                anyhow::bail!(
                    "output folder {} is in use by another hil process, {}: two runs into one \
                     folder would mix their files; wait for it to end or choose another --out",
                    dir.display(),
                    describe_owner(&path)
                );
            }
            Err(fs4::TryLockError::Error(e)) => {
                return Err(e).with_context(|| format!("cannot lock {}", path.display()))
            }
        }
        // The owner before us may have removed the file between our open and our lock: then
        // we hold a lock on a file nobody else will open, and must start again.
        let ours = file.metadata()?;
        match std::fs::metadata(&path) {
            Ok(m) if m.dev() == ours.dev() && m.ino() == ours.ino() => {}
            _ => continue,
        }
        let started = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        let command: Vec<String> = std::env::args()
            .enumerate()
            .map(|(i, a)| {
                if i == 0 {
                    Path::new(&a)
                        .file_name()
                        .map_or(a.clone(), |n| n.to_string_lossy().into_owned())
                } else {
                    a
                }
            })
            .collect();
        let text = format!(
            "pid {}\ncommand {}\nstarted_unix_s {started}\n",
            std::process::id(),
            command.join(" ")
        );
        let mut f = &file;
        f.set_len(0)
            .and_then(|()| f.write_all(text.as_bytes()))
            .with_context(|| format!("writing the lock file {}", path.display()))?;
        return Ok(DirLock {
            file,
            path,
            dir: dir.to_path_buf(),
        });
    }
}

/// The process that holds `dir`'s lock, described as in [`lock_dir`]'s refusal; `None` when
/// no process does.
pub fn lock_owner(dir: &Path) -> Option<String> {
    let path = dir.join(LOCK_FILE);
    let file = std::fs::File::open(&path).ok()?;
    match fs4::FileExt::try_lock_shared(&file) {
        Ok(()) => {
            let _ = fs4::FileExt::unlock(&file);
            None
        }
        Err(fs4::TryLockError::WouldBlock) => Some(describe_owner(&path)),
        Err(fs4::TryLockError::Error(_)) => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_file_stops_at_its_first_error_and_writes_nothing_after_it() {
        // /dev/full fails every write with ENOSPC, as a full disk does.
        let Ok(mut f) = LineFile::create(Path::new("/dev/full")) else {
            return;
        };
        // Small lines are buffered; the first flush meets the full disk.
        f.write_line(b"a,b\n").unwrap();
        let e = f.flush().unwrap_err();
        assert_eq!(e.raw_os_error(), Some(28), "{e}"); // ENOSPC
                                                       // From then on the file is closed: its buffer was dropped, not written later.
        let e = f.write_line(b"c,d\n").unwrap_err();
        assert!(e.to_string().contains("earlier write"), "{e}");
        assert!(f.flush().is_err());
    }

    #[test]
    fn an_atomic_write_that_fails_leaves_the_file_as_it_was_and_no_temporary() {
        let dir = std::env::temp_dir().join(format!("hil-atomic-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("metrics.json");
        write_atomic(&p, b"{\"a\": 1}\n").unwrap();
        // Half the new content written, then the write fails (a full disk).
        let e = write_atomic_with(&p, |f| {
            f.write_all(b"{\"a\": ")?;
            Err(std::io::Error::other("no space left on device"))
        })
        .unwrap_err();
        assert!(format!("{e:#}").contains(&format!("writing {}", p.display())));
        assert_eq!(std::fs::read(&p).unwrap(), b"{\"a\": 1}\n");
        let names: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, ["metrics.json"]);
        // A file that did not exist stays absent.
        let q = dir.join("summary.json");
        assert!(write_atomic_with(&q, |_| Err(std::io::Error::other("boom"))).is_err());
        assert!(!q.exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_cut_line_is_removed_and_whole_files_are_left_alone() {
        let dir = std::env::temp_dir().join(format!("hil-cut-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("frames.log");
        for (text, want) in [
            ("a\nbb\ncc", "a\nbb\n"),
            ("a\nbb\n", "a\nbb\n"),
            ("partial", ""),
            ("", ""),
        ] {
            std::fs::write(&p, text).unwrap();
            cut_to_whole_lines(&p).unwrap();
            assert_eq!(std::fs::read_to_string(&p).unwrap(), want, "{text:?}");
        }
        cut_to_whole_lines(&dir.join("absent.log")).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_held_folder_is_refused_and_free_again_once_released() {
        let dir = std::env::temp_dir().join(format!("hil-lock-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let held = lock_dir(&dir).unwrap();
        assert!(lock_owner(&dir)
            .unwrap()
            .contains(&format!("pid {}", std::process::id())));
        // A second open file description is refused like another process.
        let e = lock_dir(&dir).unwrap_err().to_string();
        assert!(e.contains("in use") && e.contains(&format!("pid {}", std::process::id())));
        drop(held);
        assert!(lock_owner(&dir).is_none());
        assert!(!dir.join(LOCK_FILE).exists());
        drop(lock_dir(&dir).unwrap());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
