//! `hil run --monitor` in a real terminal: a tmux server of its own (80×24, a plain bash),
//! keys sent as a user types them, the screen read back. `q` closes the view at once and the
//! progress bar takes over; keys typed after that never reach the shell; Ctrl-C stops the run
//! (metrics marked interrupted, exit 130) and gives the terminal back; at the end the view
//! waits for `q`. Without tmux the tests say they skipped, except in CI (`CI` set), where
//! scripts/test has installed it and a missing tmux fails.
//!
//! Every wait is for something on the screen, with a generous limit; a paced run cannot end
//! early, which is what the "still running" checks rest on.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

mod support;

/// A private tmux server with one 80×24 window running bash; killed when dropped.
struct Tmux {
    socket: String,
}

impl Tmux {
    fn start(tag: &str) -> Option<Self> {
        let found = Command::new("tmux")
            .arg("-V")
            .output()
            .is_ok_and(|o| o.status.success());
        if !found {
            assert!(
                std::env::var_os("CI").is_none(),
                "CI is set but tmux is not on PATH (scripts/test installs it as root)"
            );
            eprintln!("skipped: no tmux on PATH (apt-get install tmux)");
            return None;
        }
        let t = Self {
            socket: format!("hil-test-{}-{tag}", std::process::id()),
        };
        let path = std::env::var("PATH").unwrap_or_default();
        let st = Command::new("tmux")
            .args([
                "-u",
                "-L",
                &t.socket,
                "new-session",
                "-d",
                "-x",
                "80",
                "-y",
                "24",
            ])
            .args(["-s", "t", "env", "-i"])
            .arg(format!("PATH={path}"))
            .args([
                "LANG=C.UTF-8",
                "LC_ALL=C.UTF-8",
                "TERM=tmux-256color",
                "PS1=$ ",
            ])
            .args(["bash", "--norc", "--noprofile"])
            .status()
            .expect("tmux runs");
        assert!(st.success(), "tmux new-session failed");
        Some(t)
    }

    fn tmux(&self, args: &[&str]) -> String {
        let o = Command::new("tmux")
            .args(["-u", "-L", &self.socket])
            .args(args)
            .output()
            .expect("tmux runs");
        assert!(
            o.status.success(),
            "tmux {args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        String::from_utf8_lossy(&o.stdout).into_owned()
    }

    /// Type `keys` (tmux key names: "q", "C-c", "Enter").
    fn keys(&self, keys: &[&str]) {
        let mut a = vec!["send-keys", "-t", "t"];
        a.extend(keys);
        self.tmux(&a);
    }

    /// Type a line of text and Enter.
    fn line(&self, text: &str) {
        self.tmux(&["send-keys", "-t", "t", "-l", text]);
        self.keys(&["Enter"]);
    }

    fn screen(&self) -> String {
        self.tmux(&["capture-pane", "-p", "-t", "t"])
    }

    /// The screen once `cond` holds of it; fails after `limit` naming `what`.
    fn wait_for(&self, what: &str, limit: Duration, cond: impl Fn(&str) -> bool) -> String {
        let t0 = Instant::now();
        loop {
            let s = self.screen();
            if cond(&s) {
                return s;
            }
            assert!(
                t0.elapsed() < limit,
                "no {what} within {limit:?}; the screen:\n{s}"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        // Our own server only (its own socket).
        let _ = Command::new("tmux")
            .args(["-L", &self.socket, "kill-server"])
            .status();
    }
}

fn tmp(tag: &str) -> PathBuf {
    support::tmp("term", tag)
}

fn metrics(dir: &Path) -> serde_json::Value {
    support::json(&dir.join("compensation_on/metrics.json"))
}

/// The shell line that runs `hil ARGS`, then prints its exit code ("exitcode=N") and what was
/// typed ahead ("typeahead=[...]"); the markers are split in the command so that its echo on
/// the screen does not match them.
fn command(args: &str) -> String {
    format!(
        "{} {args}; echo \"exit\"\"code=$?\"; read -t 1 -r l; echo \"type\"\"ahead=[$l]\"",
        env!("CARGO_BIN_EXE_hil")
    )
}

const LIMIT: Duration = Duration::from_secs(120);

#[test]
fn q_closes_the_view_at_once_the_bar_goes_on_and_no_key_reaches_the_shell() {
    let Some(t) = Tmux::start("q") else { return };
    let out = tmp("q");
    // An 8 s run at real-time pace: it cannot end before 8 s of wall time.
    t.line(&command(&format!(
        "run --compensation on --duration 8 --settle 2 --monitor --pace 1 --out {}",
        out.display()
    )));
    let s = t.wait_for("live view with its plots", LIMIT, |s| {
        s.contains("hil monitor") && s.contains("━u4") && s.contains("frames ")
    });
    let shown = Instant::now();
    // 80×24: the errors, the torques with their legend, the gains, a time axis, the keys.
    for want in [
        "compensation on",
        "position error e [mm]",
        "e_λ [N]",
        "u [N·m] ━u1 ━u2 ━u3 ━u4",
        "━â0 ━â1 ━â2",
        " s│",
        "q close view",
        "latency n/a (lockstep)",
    ] {
        assert!(s.contains(want), "{want:?} missing at 80×24:\n{s}");
    }
    t.keys(&["q"]);
    t.wait_for("the progress bar instead of the view", LIMIT, |s| {
        !s.contains("hil monitor") && s.contains("compensation on [")
    });
    // Typed while the run goes on, after the view was closed: a whole line, which the shell's
    // `read` would get.
    t.keys(&["z", "z", "Enter"]);
    let typed_after_s = shown.elapsed().as_secs_f64();
    let s = t.wait_for("the end of the run", LIMIT, |s| s.contains("typeahead=["));
    assert!(s.contains("exitcode=0"), "{s}");
    assert!(s.contains("max position error"), "no table:\n{s}");
    if typed_after_s < 6.0 {
        assert!(s.contains("typeahead=[]"), "keys reached the shell:\n{s}");
    } else {
        eprintln!(
            "inconclusive: the keys went in {typed_after_s:.1} s after the view showed, \
             perhaps after the 8 s run"
        );
    }
    assert_eq!(metrics(&out)["completed"], true);
    let _ = std::fs::remove_dir_all(out);
}

#[test]
fn ctrl_c_stops_the_run_marks_it_interrupted_and_gives_the_terminal_back() {
    let Some(t) = Tmux::start("c") else { return };
    let out = tmp("c");
    t.line(&command(&format!(
        "run --compensation on --duration 20 --settle 2 --monitor --out {}",
        out.display()
    )));
    t.wait_for("live view", LIMIT, |s| {
        s.contains("hil monitor") && s.contains("frames ")
    });
    t.keys(&["C-c"]);
    let s = t.wait_for("the shell again", LIMIT, |s| s.contains("typeahead=["));
    assert!(s.contains("exitcode=130"), "{s}");
    assert!(s.contains("interrupted by SIGINT"), "{s}");
    assert!(
        !s.contains("hil monitor"),
        "the view is still on screen:\n{s}"
    );
    let m = metrics(&out);
    assert_eq!(m["completed"], false, "{m}");
    assert_eq!(m["stop_cause"], "interrupted", "{m}");
    let _ = std::fs::remove_dir_all(out);
}

#[test]
fn at_the_end_the_view_stays_until_q() {
    let Some(t) = Tmux::start("end") else { return };
    let out = tmp("end");
    t.line(&command(&format!(
        "run --compensation on --duration 2.5 --settle 2 --monitor --out {}",
        out.display()
    )));
    t.wait_for("the view's last screen", LIMIT, |s| {
        s.contains("hil monitor (run over)") && s.contains("compensation on: completed")
    });
    std::thread::sleep(Duration::from_secs(1));
    let s = t.screen();
    assert!(
        s.contains("hil monitor (run over)") && !s.contains("exitcode="),
        "the view did not wait:\n{s}"
    );
    t.keys(&["q"]);
    let s = t.wait_for("the table", LIMIT, |s| s.contains("typeahead=["));
    assert!(
        s.contains("exitcode=0") && s.contains("max position error"),
        "{s}"
    );
    let _ = std::fs::remove_dir_all(out);
}
