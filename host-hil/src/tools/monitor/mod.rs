//! `hil monitor`: a terminal view of a session, decoded from the frames on the bus. The model
//! ([`Model`]) takes every frame with its receive time and keeps node state and fault, reject
//! counters by reason, bus load, deadline misses, latency and the series to plot; [`draw`]
//! renders it with ratatui (tested on ratatui's `TestBackend`, and in a real terminal under
//! tmux): the position and contact-force errors, the motor torques and the adaptive gains over
//! a labelled time axis, legends in the panels' titles (they stay at 80×24).

use can_protocol::bus_load::{frame_bits, DATA_BPS, NOMINAL_BPS};
use can_protocol::{CycleFollower, E2eChecker, FaultCode, FrameKind, Message, NodeState, RawFrame};
use ratatui::layout::{Constraint, Direction, Layout};
use ratatui::style::{Color, Modifier, Style};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Axis, Block, Chart, Dataset, GraphType, Paragraph, Wrap};
use std::collections::{BTreeMap, VecDeque};

/// Screen updates per second of a monitor: the slowest rate a bench engineer still reads as
/// live.
pub const DEFAULT_REDRAW_HZ: f64 = 10.0;

/// Seconds of history the plots keep.
pub const WINDOW_S: f64 = 5.0;

/// One plotted series: (t_s, value) points of the last [`WINDOW_S`].
#[derive(Clone, Debug, Default)]
pub struct Series(pub VecDeque<(f64, f64)>);

impl Series {
    fn push(&mut self, t: f64, v: f64) {
        self.0.push_back((t, v));
        while self.0.front().is_some_and(|p| p.0 < t - WINDOW_S) {
            self.0.pop_front();
        }
    }
}

/// What the monitor knows about the session.
#[derive(Debug)]
pub struct Model {
    checkers: [E2eChecker; FrameKind::ALL.len()],
    /// Sensor parts are checked in the cycle of the last CycleStart (their CRC covers it).
    cycle: CycleFollower,
    x1d_of_t: ctrl_core::trajectory::Sinusoid<f32>,
    /// The controller's state (heartbeat or status), if heard.
    pub state: Option<NodeState>,
    /// The controller's latched fault.
    pub fault: FaultCode,
    /// Frames this monitor rejected, by reason.
    pub rejects: BTreeMap<String, u64>,
    /// Frames the monitor's own socket dropped because its receive buffer was full (the
    /// monitor did not get the CPU in time): they never reached the model, and the checks
    /// start afresh after them ([`Model::gap`]).
    pub socket_dropped: u64,
    /// Frames of an in-process session that the view skipped because it was behind (the
    /// session never waits for it, [`Model::skipped`]).
    pub view_skipped: u64,
    /// A gap of missed frames lies behind the last frame ([`Model::gap`]): until the next
    /// good CycleStart, a frame that fails the checks because of it is not a reject.
    after_gap: bool,
    /// Frames not judged because a gap came before them (their counter or cycle was lost in
    /// it), a subset of [`Model::frames`].
    pub unjudged_after_gap: u64,
    /// The controller's own counters from its last Status: rejected, lost.
    pub ctrl_rejects: (u16, u16),
    /// Cycles whose TorqueCmd had not come when the next CycleStart did.
    pub deadline_misses: u64,
    /// Last latency (Forces of cycle k received → TorqueCmd(k) received), µs.
    pub latency_us: Option<u64>,
    /// Frames seen.
    pub frames: u64,
    bits: VecDeque<(u64, u32)>,
    last_cycle: Option<(u32, bool)>,
    forces_at: Option<(u32, u64)>,
    lambda: f64,
    /// x1 (object position) and x1d, m.
    pub x1: (Series, Series),
    /// λ and λ_d, N.
    pub lambda_n: (Series, Series),
    /// The position error e = x1 − x1d (Telemetry), mm.
    pub e_mm: Series,
    /// The contact-force error e_λ = λ − λ_d (Telemetry), N.
    pub e_lambda_n: Series,
    /// What runs (`hil run --monitor`: "compensation on"), if known.
    pub case: Option<String>,
    /// The length of the run, s, if known.
    pub duration_s: Option<f64>,
    /// The frames are stamped with the simulated time (a lockstep `hil run`): a latency
    /// measured on those stamps means nothing and is shown as n/a.
    pub sim_clock: bool,
    /// The four motor torques, N·m.
    pub u_nm: [Series; 4],
    /// The adaptive gains â0..â2.
    pub gains: [Series; 3],
    t_s: f64,
    last_command_counter: Option<u8>,
}

impl Model {
    /// An empty model; x1d is computed with `trajectory` (the controller's reference).
    pub fn new(trajectory: ctrl_core::trajectory::Sinusoid<f32>) -> Self {
        Self {
            checkers: FrameKind::ALL.map(E2eChecker::new),
            cycle: CycleFollower::new(),
            x1d_of_t: trajectory,
            state: None,
            fault: FaultCode::None,
            rejects: BTreeMap::new(),
            socket_dropped: 0,
            view_skipped: 0,
            after_gap: false,
            unjudged_after_gap: 0,
            ctrl_rejects: (0, 0),
            deadline_misses: 0,
            latency_us: None,
            frames: 0,
            bits: VecDeque::new(),
            last_cycle: None,
            forces_at: None,
            lambda: f64::NAN,
            x1: Default::default(),
            lambda_n: Default::default(),
            e_mm: Default::default(),
            e_lambda_n: Default::default(),
            case: None,
            duration_s: None,
            sim_clock: false,
            u_nm: Default::default(),
            gains: Default::default(),
            t_s: 0.0,
            last_command_counter: None,
        }
    }

    /// The alive counter the monitor's next Command frame must carry: one past the last
    /// Command seen on the bus (the node checks one counter per frame type, whoever sends).
    pub fn next_command_counter(&mut self) -> u8 {
        let c = self.last_command_counter.map_or(0, |c| c.wrapping_add(1));
        self.last_command_counter = Some(c);
        c
    }

    fn reject(&mut self, why: String) {
        if self.after_gap {
            self.unjudged_after_gap += 1;
        } else {
            *self.rejects.entry(why).or_default() += 1;
        }
    }

    /// The monitor's own socket had dropped `dropped_total` frames by the time the next frame
    /// came (its receive buffer was full: the monitor did not get the CPU in time). When the
    /// count grew, frames are missing right before the next one: every alive counter starts
    /// afresh and the cycle that straddles the gap is not judged, so a gap of the monitor's own
    /// is not taken for a sequence error on the bus. What the bus delivers after the next good
    /// CycleStart is judged as before.
    pub fn gap(&mut self, dropped_total: u64) {
        if dropped_total <= self.socket_dropped {
            return;
        }
        self.socket_dropped = dropped_total;
        self.resync();
    }

    /// `n` frames of the session were skipped before the next one, the view being behind
    /// (`hil run --monitor`): the same as a gap of the socket's ([`Model::gap`]).
    pub fn skipped(&mut self, n: u64) {
        if n > 0 {
            self.view_skipped += n;
            self.resync();
        }
    }

    /// After a gap: every alive counter starts afresh, the cycle across it is not judged.
    fn resync(&mut self) {
        for c in &mut self.checkers {
            c.reset();
        }
        self.after_gap = true;
        self.last_cycle = None;
        self.forces_at = None;
    }

    /// Bus load over the last second of receive time, 0..1.
    pub fn bus_load(&self) -> f64 {
        let Some(&(last, _)) = self.bits.back() else {
            return 0.0;
        };
        let span_us = (last - self.bits.front().map_or(last, |b| b.0)).max(1);
        let busy_us: f64 = self
            .bits
            .iter()
            .map(|&(_, len)| frame_bits(len as usize).time_us(NOMINAL_BPS, DATA_BPS))
            .sum();
        busy_us / span_us.max(1_000) as f64
    }

    /// Take one frame received at `t_us`.
    pub fn on_frame(&mut self, t_us: u64, f: &RawFrame) {
        self.frames += 1;
        self.bits.push_back((t_us, f.data().len() as u32));
        while self.bits.front().is_some_and(|b| b.0 + 1_000_000 < t_us) {
            self.bits.pop_front();
        }
        let v = match self.cycle.view(f) {
            Ok(v) => v,
            Err(e) => return self.reject(format!("{e:?}")),
        };
        if v.kind() == FrameKind::Command && v.crc_ok() {
            self.last_command_counter = Some(v.counter());
        }
        let st = self.checkers[v.kind() as usize].check(&v);
        if !st.accepted() {
            return self.reject(crate::tools::decode::e2e_name(st));
        }
        let m = match v.decode() {
            Ok(d) => d.message,
            Err(e) => return self.reject(format!("{e:?}")),
        };
        match m {
            Message::CycleStart(c) => {
                self.after_gap = false;
                if let Some((k, false)) = self.last_cycle {
                    if k != c.cycle {
                        self.deadline_misses += 1;
                    }
                }
                self.last_cycle = Some((c.cycle, false));
                self.t_s = f64::from(c.sim_time_us) * 1e-6;
            }
            Message::Forces(fo) => {
                self.lambda = f64::from(fo.lambda_n);
                self.lambda_n.0.push(self.t_s, self.lambda);
                if let Some((k, _)) = self.last_cycle {
                    self.forces_at = Some((k, t_us));
                }
            }
            Message::TorqueCmd(tc) => {
                if let Some((k, answered)) = &mut self.last_cycle {
                    if *k == tc.cycle {
                        *answered = true;
                    }
                }
                if let Some((k, at)) = self.forces_at {
                    if k == tc.cycle {
                        self.latency_us = Some(t_us.saturating_sub(at));
                    }
                }
                for (s, u) in self.u_nm.iter_mut().zip(tc.u_nm) {
                    s.push(self.t_s, f64::from(u));
                }
            }
            Message::Telemetry(te) => {
                let x1d = f64::from(self.x1d_of_t.at(self.t_s as f32).x_m);
                self.x1.1.push(self.t_s, x1d);
                self.x1.0.push(self.t_s, x1d + f64::from(te.e_m));
                self.e_mm.push(self.t_s, 1e3 * f64::from(te.e_m));
                self.e_lambda_n.push(self.t_s, f64::from(te.e_lambda_n));
                self.lambda_n
                    .1
                    .push(self.t_s, self.lambda - f64::from(te.e_lambda_n));
            }
            Message::Status(s) => {
                self.state = Some(s.state);
                self.fault = s.fault;
                self.ctrl_rejects = (s.reject_count, s.lost_count);
                for (g, a) in self.gains.iter_mut().zip(s.gains) {
                    g.push(self.t_s, f64::from(a));
                }
            }
            Message::Heartbeat(h) if h.sender == can_protocol::Sender::Controller => {
                self.state = Some(h.state);
            }
            Message::Fault(fa) => self.fault = fa.code,
            _ => {}
        }
    }

    /// Sim time of the last CycleStart, s.
    pub fn t_s(&self) -> f64 {
        self.t_s
    }
}

/// What never reached the model, and why ("" when nothing).
fn missed_text(m: &Model) -> String {
    let mut s = String::new();
    if m.socket_dropped > 0 {
        s += &format!("  missed here (receive buffer full): {}", m.socket_dropped);
    }
    if m.view_skipped > 0 {
        s += &format!("  missed here (view behind): {}", m.view_skipped);
    }
    if m.unjudged_after_gap > 0 {
        s += &format!(", {} after the gaps not judged", m.unjudged_after_gap);
    }
    s
}

/// One plotted line: name, points, colour.
type Line2<'a> = (&'a str, &'a [(f64, f64)], Color);

/// Three labels of an axis over `lo..hi` (its ends and middle) with two significant digits
/// of their spacing; zero is "0", never "-0".
fn axis_labels(lo: f64, hi: f64, unit: &str) -> Vec<String> {
    let spacing = 0.5 * (hi - lo);
    let d = if spacing > 0.0 && spacing.is_finite() {
        (1 - spacing.log10().floor() as i32).max(0) as usize
    } else {
        0
    };
    let l = |v: f64| {
        let s = format!("{v:.d$}");
        if s.parse::<f64>() == Ok(0.0) {
            "0".to_string()
        } else {
            s
        }
    };
    vec![l(lo), l(0.5 * (lo + hi)), format!("{}{unit}", l(hi))]
}

/// A panel: `title` followed by each line's name in its colour (the legend, which ratatui
/// would hide in a small panel), the last [`WINDOW_S`] s up to `t` on a labelled time axis;
/// `with_zero` keeps 0 on the value axis (errors).
fn chart<'a>(title: &'a str, sets: Vec<Line2<'a>>, t: f64, with_zero: bool) -> Chart<'a> {
    let (mut lo, mut hi) = if with_zero {
        (0.0f64, 0.0f64)
    } else {
        (f64::INFINITY, f64::NEG_INFINITY)
    };
    for (_, d, _) in &sets {
        for p in d.iter() {
            lo = lo.min(p.1);
            hi = hi.max(p.1);
        }
    }
    if !(lo.is_finite() && hi.is_finite()) {
        (lo, hi) = (-1.0, 1.0);
    }
    // A flat line (the gains before the adaptation starts) gets a range a tenth of its size
    // (at least 0.1) around it.
    let pad = if hi - lo > 1e-9 {
        (hi - lo) * 0.05
    } else {
        (0.1 * hi.abs()).max(0.1)
    };
    let (lo, hi) = (lo - pad, hi + pad);
    let mut head = vec![Span::styled(
        title,
        Style::default().add_modifier(Modifier::BOLD),
    )];
    if sets.len() > 1 {
        for (n, _, c) in &sets {
            head.push(Span::raw(" "));
            head.push(Span::styled(format!("━{n}"), Style::default().fg(*c)));
        }
    }
    let ds = sets
        .into_iter()
        .map(|(_, d, c)| {
            Dataset::default()
                .marker(Marker::Braille)
                .graph_type(GraphType::Line)
                .style(Style::default().fg(c))
                .data(d)
        })
        .collect();
    let t0 = window_start(t);
    let t1 = t0 + WINDOW_S;
    Chart::new(ds)
        .block(Block::bordered().title(Line::from(head)))
        .hidden_legend_constraints((Constraint::Length(0), Constraint::Length(0)))
        .x_axis(
            Axis::default()
                .bounds([t0, t1])
                .labels(axis_labels(t0, t1, " s")),
        )
        .y_axis(
            Axis::default()
                .bounds([lo, hi])
                .labels(axis_labels(lo, hi, "")),
        )
}

/// The start of the plotted window that ends at `t` (the last [`WINDOW_S`], not before 0).
fn window_start(t: f64) -> f64 {
    (t - WINDOW_S).max(0.0)
}

/// The points of `s` to draw in the window of [`WINDOW_S`] up to `t` cut into `slices` equal
/// parts of time: in each part its lowest and its highest point, in time order. A line through
/// them covers the same range in every part as the line through all points, so on a canvas
/// coarser than the parts every extreme is drawn where it was (a dot can move within its cell
/// where two parts' lines join), for a fraction of the drawing: a 1 kHz series holds 5 000
/// points, a panel a few hundred columns of dots.
pub fn decimated(s: &Series, t: f64, slices: usize) -> Vec<(f64, f64)> {
    let t0 = window_start(t);
    let width = WINDOW_S / slices.max(1) as f64;
    let mut out = Vec::with_capacity(2 * slices.min(s.0.len()));
    type Point = (f64, f64);
    // The current part: its index, and its lowest and highest point.
    let mut part: Option<(i64, Point, Point)> = None;
    let flush = |out: &mut Vec<Point>, lo: Point, hi: Point| {
        let (a, b) = if lo.0 <= hi.0 { (lo, hi) } else { (hi, lo) };
        out.push(a);
        if b != a {
            out.push(b);
        }
    };
    for &p in &s.0 {
        let k = ((p.0 - t0) / width).floor() as i64;
        match &mut part {
            Some((pk, lo, hi)) if *pk == k => {
                if p.1 < lo.1 {
                    *lo = p;
                }
                if p.1 > hi.1 {
                    *hi = p;
                }
            }
            _ => {
                if let Some((_, lo, hi)) = part {
                    flush(&mut out, lo, hi);
                }
                part = Some((k, p, p));
            }
        }
    }
    if let Some((_, lo, hi)) = part {
        flush(&mut out, lo, hi);
    }
    out
}

/// What the view shows besides the model: paused, a notice (a command sent), how the run
/// ended, the pace of a lockstep run.
#[derive(Clone, Debug, Default)]
pub struct ViewStatus {
    /// Redrawing is paused (`p`).
    pub paused: bool,
    /// A one-line notice (what the last key did).
    pub notice: Option<String>,
    /// The session has ended: what each case came to; the view waits for `q`.
    pub ended: Option<Vec<String>>,
    /// Simulated seconds per wall second of a paced lockstep run.
    pub pace: Option<f64>,
}

/// The key help of a running view.
pub const KEY_HELP: &str =
    "p pause  s Start  x Stop (torque off)  r FaultReset  q close view  ^C stop run";

/// Draw the model; `paused` shows in the title.
pub fn draw(f: &mut ratatui::Frame, m: &Model, paused: bool) {
    draw_view(
        f,
        m,
        &ViewStatus {
            paused,
            ..Default::default()
        },
    );
}

/// Rows `lines` take in a paragraph `width` characters wide, wrapped.
fn wrapped_rows(lines: &[String], width: u16) -> u16 {
    let w = usize::from(width.max(1));
    lines
        .iter()
        .map(|l| l.chars().count().div_ceil(w).max(1) as u16)
        .sum()
}

/// Draw the model with the view's status.
pub fn draw_view(f: &mut ratatui::Frame, m: &Model, st: &ViewStatus) {
    let rejects = if m.rejects.is_empty() {
        "none".to_string()
    } else {
        m.rejects
            .iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let latency = if m.sim_clock {
        "n/a (lockstep)".to_string()
    } else {
        m.latency_us.map_or("-".to_string(), |l| format!("{l} µs"))
    };
    let time = match m.duration_s {
        Some(d) => format!("t = {:.2} / {d} s", m.t_s),
        None => format!("t = {:.3} s", m.t_s),
    };
    let mut text = vec![
        format!(
            "{}{time}  state {}  fault {:?}{}",
            m.case
                .as_deref()
                .map_or(String::new(), |c| format!("{c}  ")),
            m.state.map_or("?".to_string(), |s| format!("{s:?}")),
            m.fault,
            st.pace.map_or(String::new(), |p| format!("  pace {p}×"))
        ),
        format!(
            "frames {}  bus load {:.1} %  deadline misses {}  latency {latency}",
            m.frames,
            100.0 * m.bus_load(),
            m.deadline_misses,
        ),
        format!(
            "rejected here: {rejects}{}  controller: {} rejected, {} lost",
            missed_text(m),
            m.ctrl_rejects.0,
            m.ctrl_rejects.1
        ),
    ];
    match &st.ended {
        Some(outcomes) => {
            text.extend(outcomes.iter().cloned());
            text.push("the run is over: q (or Esc) closes the view".into());
        }
        None => {
            if let Some(n) = &st.notice {
                text.push(n.clone());
            }
            text.push(KEY_HELP.into());
        }
    }
    let area = f.area();
    let head_rows = (wrapped_rows(&text, area.width.saturating_sub(2)) + 2).min(area.height / 2);
    let rows = Layout::default()
        .direction(Direction::Vertical)
        .constraints([
            Constraint::Length(head_rows),
            Constraint::Fill(1),
            Constraint::Fill(1),
        ])
        .split(area);
    let title = match (&st.ended, st.paused) {
        (Some(_), _) => "hil monitor (run over)",
        (None, true) => "hil monitor (paused)",
        (None, false) => "hil monitor",
    };
    f.render_widget(
        Paragraph::new(text.into_iter().map(Line::from).collect::<Vec<_>>())
            .wrap(Wrap { trim: true })
            .block(Block::bordered().title(title)),
        rows[0],
    );
    let top = Layout::default()
        .direction(Direction::Horizontal)
        .constraints([Constraint::Fill(1), Constraint::Fill(1)])
        .split(rows[1]);
    let bottom = Layout::default()
        .direction(Direction::Horizontal)
        .constraints([Constraint::Fill(1), Constraint::Fill(1)])
        .split(rows[2]);
    let t = m.t_s;
    // Parts twice as fine as a panel's braille dots (two a character cell).
    let slices = |panel: ratatui::layout::Rect| 4 * usize::from(panel.width).max(1);
    let (e, el) = (
        decimated(&m.e_mm, t, slices(top[0])),
        decimated(&m.e_lambda_n, t, slices(top[1])),
    );
    let u: Vec<Vec<(f64, f64)>> = m
        .u_nm
        .iter()
        .map(|s| decimated(s, t, slices(bottom[0])))
        .collect();
    let g: Vec<Vec<(f64, f64)>> = m
        .gains
        .iter()
        .map(|s| decimated(s, t, slices(bottom[1])))
        .collect();
    f.render_widget(
        chart(
            "position error e [mm]",
            vec![("e", &e, Color::Yellow)],
            t,
            true,
        ),
        top[0],
    );
    f.render_widget(
        chart(
            "contact-force error e_λ [N]",
            vec![("e_λ", &el, Color::Cyan)],
            t,
            true,
        ),
        top[1],
    );
    let cu = [Color::Red, Color::Green, Color::Blue, Color::Magenta];
    f.render_widget(
        chart(
            "u [N·m]",
            vec![
                ("u1", &u[0], cu[0]),
                ("u2", &u[1], cu[1]),
                ("u3", &u[2], cu[2]),
                ("u4", &u[3], cu[3]),
            ],
            t,
            false,
        ),
        bottom[0],
    );
    f.render_widget(
        chart(
            "gains",
            vec![
                ("â0", &g[0], cu[0]),
                ("â1", &g[1], cu[1]),
                ("â2", &g[2], cu[2]),
            ],
            t,
            false,
        ),
        bottom[1],
    );
}

/// What a key does in the monitor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Key {
    /// `p`: stop or resume redrawing (frames are still taken).
    Pause,
    /// `s` Start, `x` Stop, `r` FaultReset: send the command.
    Command(can_protocol::CommandKind),
    /// `q` or Esc: close the view.
    Quit,
    /// Ctrl-C: stop the run (as SIGINT does) and close the view.
    Interrupt,
}

/// The monitor's key bindings (the help line of [`draw`]).
pub fn key_action(code: ratatui::crossterm::event::KeyCode) -> Option<Key> {
    use ratatui::crossterm::event::KeyCode;
    match code {
        KeyCode::Char('q') | KeyCode::Esc => Some(Key::Quit),
        KeyCode::Char('p') => Some(Key::Pause),
        KeyCode::Char('s') => Some(Key::Command(can_protocol::CommandKind::Start)),
        KeyCode::Char('x') => Some(Key::Command(can_protocol::CommandKind::Stop)),
        KeyCode::Char('r') => Some(Key::Command(can_protocol::CommandKind::FaultReset)),
        _ => None,
    }
}

/// What a command key tells the user it did.
fn notice(c: can_protocol::CommandKind) -> String {
    use can_protocol::CommandKind::{FaultReset, Start, Stop};
    match c {
        Stop => "Stop sent: the torque is off, so in a simulation the object falls (the run \
                 then stops, out of reach); s Start resumes from Ready"
            .into(),
        Start => "Start sent".into(),
        FaultReset => "FaultReset sent: a latched fault goes back to Ready".into(),
        other => format!("{other:?} sent"),
    }
}

/// What a run tells its live view besides the frames (in a [`crate::link::TapBatch`]).
#[derive(Clone, Debug, PartialEq)]
pub enum Event {
    /// A case starts: the view starts afresh with its name and length.
    Case {
        /// "compensation on".
        name: String,
        /// Its length, s.
        duration_s: f64,
        /// Simulated seconds per wall second (a paced lockstep run).
        pace: Option<f64>,
        /// The frames are stamped with the simulated time (lockstep).
        sim_clock: bool,
    },
    /// A case ended: what it came to, in one line.
    CaseEnd(String),
}

/// Why [`live`] returned.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LiveEnd {
    /// The session ended (every sender of frames is gone) and, held open, the user closed the
    /// view.
    SessionEnded,
    /// The user pressed `q` while the session ran; it runs on without a view.
    Quit,
    /// The user pressed Ctrl-C: the run is asked to stop.
    Interrupted,
}

/// The live view of an in-process session (`hil run --monitor`): takes the session's frames
/// and events from `frames` into `model`, redraws `term` every `1 / redraw_hz` s (unless
/// paused), polls `keys` first and then once per redraw and sends Start/Stop/FaultReset into
/// `commands`. Returns on `q` or Ctrl-C at once; when the session ends, after a last redraw,
/// or with `hold` only once the user closes the view (`q`), so the last screen can be read.
///
/// # Panics
/// `redraw_hz` MUST be positive and finite.
pub fn live<B: ratatui::backend::Backend>(
    term: &mut ratatui::Terminal<B>,
    model: &mut Model,
    frames: &std::sync::mpsc::Receiver<crate::link::TapBatch>,
    mut keys: impl FnMut() -> std::io::Result<Option<Key>>,
    commands: &std::sync::mpsc::Sender<can_protocol::CommandKind>,
    redraw_hz: f64,
    hold: bool,
) -> std::io::Result<LiveEnd> {
    use std::sync::mpsc::RecvTimeoutError;
    use std::time::{Duration, Instant};
    assert!(
        redraw_hz.is_finite() && redraw_hz > 0.0,
        "redraw_hz {redraw_hz}"
    );
    let period = Duration::from_secs_f64(1.0 / redraw_hz);
    let mut st = ViewStatus::default();
    let mut outcomes: Vec<String> = Vec::new();
    let mut next = Instant::now() + period;
    loop {
        while let Some(k) = keys()? {
            match k {
                Key::Quit if st.ended.is_some() => return Ok(LiveEnd::SessionEnded),
                Key::Quit => return Ok(LiveEnd::Quit),
                Key::Interrupt => return Ok(LiveEnd::Interrupted),
                Key::Pause => {
                    st.paused = !st.paused;
                    term.draw(|f| draw_view(f, model, &st))?;
                }
                // A session that has ended no longer reads commands.
                Key::Command(_) if st.ended.is_some() => {}
                Key::Command(c) => {
                    st.notice = Some(notice(c));
                    let _ = commands.send(c);
                }
            }
        }
        if st.ended.is_some() {
            // Held open: only the keys to wait for.
            std::thread::sleep(period);
            continue;
        }
        let gone = loop {
            match frames.recv_timeout(next.saturating_duration_since(Instant::now())) {
                Ok(b) => {
                    match b.event {
                        Some(Event::Case {
                            name,
                            duration_s,
                            pace,
                            sim_clock,
                        }) => {
                            // A new case: the plots start afresh.
                            *model = Model::new(model.x1d_of_t);
                            model.case = Some(name);
                            model.duration_s = Some(duration_s);
                            model.sim_clock = sim_clock;
                            st.pace = pace;
                            st.notice = None;
                        }
                        Some(Event::CaseEnd(line)) => outcomes.push(line),
                        None => {}
                    }
                    model.skipped(b.skipped);
                    for (t_s, f) in &b.frames {
                        model.on_frame((t_s * 1e6) as u64, f);
                    }
                }
                Err(RecvTimeoutError::Timeout) => break false,
                Err(RecvTimeoutError::Disconnected) => break true,
            }
        };
        next = Instant::now() + period;
        if gone {
            st.ended = Some(std::mem::take(&mut outcomes));
            term.draw(|f| draw_view(f, model, &st))?;
            if !hold {
                return Ok(LiveEnd::SessionEnded);
            }
            continue;
        }
        if !st.paused {
            term.draw(|f| draw_view(f, model, &st))?;
        }
    }
}

/// The keys pressed on the terminal since the last call, one per call (`None`: no more).
///
/// The view's raw mode turns Ctrl-C into a key: under `hil run --monitor` (whose run stops on
/// a signal, `crate::run::interrupt`) it stops the run as it would without the view (once: a second
/// one would exit without restoring the terminal) and closes the view; in `hil monitor` it
/// closes the view, as `q`.
pub fn terminal_key() -> std::io::Result<Option<Key>> {
    use ratatui::crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
    while event::poll(std::time::Duration::ZERO)? {
        if let Event::Key(k) = event::read()? {
            if k.kind != KeyEventKind::Press {
                continue;
            }
            if k.code == KeyCode::Char('c') && k.modifiers.contains(KeyModifiers::CONTROL) {
                if !crate::run::interrupt::installed() {
                    return Ok(Some(Key::Quit));
                }
                if crate::run::interrupt::requested().is_none() {
                    signal_hook::low_level::raise(crate::run::interrupt::SIGINT)?;
                }
                return Ok(Some(Key::Interrupt));
            }
            if let Some(a) = key_action(k.code) {
                return Ok(Some(a));
            }
        }
    }
    Ok(None)
}

/// `hil monitor --iface IFACE`.
#[derive(clap::Args, Debug)]
pub struct MonitorArgs {
    /// CAN interface to watch (vcan0, can0).
    #[arg(long)]
    pub iface: String,
    /// Screen updates per second.
    #[arg(long, default_value_t = DEFAULT_REDRAW_HZ)]
    pub redraw_hz: f64,
    /// No terminal: watch for this many seconds (wall time) with the view drawn into an
    /// in-memory screen, then print what was seen as JSON; exits non-zero when no frame came,
    /// no controller was heard or the monitor rejected a frame (the vcan VM test's check).
    #[arg(long)]
    pub headless_s: Option<f64>,
    /// With --headless-s: write the last screen here, as text.
    #[arg(long, requires = "headless_s")]
    pub screen: Option<std::path::PathBuf>,
    /// The receive buffer to ask for the monitor's socket, KiB (the kernel grants up to
    /// `net.core.rmem_max` without CAP_NET_ADMIN, and doubles it for its bookkeeping).
    #[arg(long, default_value_t = RECV_BUFFER_BYTES / 1024)]
    pub recv_buffer_kib: usize,
}

/// The receive buffer `hil monitor` asks for its socket, bytes: the kernel charges about 1 KiB
/// per queued CAN FD frame, so this holds about a second of the session's ~8 frames a cycle
/// while the monitor waits for the CPU beside real-time threads (the default, ~200 kB, held
/// ~25 ms, and a monitor starved that long beside the real-time loop in a loaded VM lost
/// frames). What a longer stall still drops is known where it is ([`Model::gap`]).
pub const RECV_BUFFER_BYTES: usize = 8 << 20;

/// Screen size of a headless view, characters.
pub const HEADLESS_SIZE: (u16, u16) = (120, 40);

/// The view of `m` drawn on a headless screen of [`HEADLESS_SIZE`], as text (one line per row).
pub fn screen_text(m: &Model, paused: bool) -> String {
    let mut term = ratatui::Terminal::new(ratatui::backend::TestBackend::new(
        HEADLESS_SIZE.0,
        HEADLESS_SIZE.1,
    ))
    .expect("a test backend cannot fail");
    term.draw(|f| draw(f, m, paused))
        .expect("a test backend cannot fail");
    buffer_text(term.backend().buffer())
}

/// A drawn screen as text, one line per row.
pub fn buffer_text(buf: &ratatui::buffer::Buffer) -> String {
    let mut s = String::new();
    for y in 0..buf.area.height {
        for x in 0..buf.area.width {
            s.push_str(buf[(x, y)].symbol());
        }
        s.push('\n');
    }
    s
}

/// The monitor's socket on `iface`: a large receive buffer, and every frame marked with the
/// socket's drop count so that gaps of its own are known where they are. Returns the bus and
/// the receive buffer the kernel granted, bytes.
fn open_socket(a: &MonitorArgs) -> anyhow::Result<(crate::bus::socketcan::SocketCanBus, usize)> {
    let mut bus =
        crate::bus::socketcan::SocketCanBus::open(&a.iface).map_err(|e| anyhow::anyhow!("{e}"))?;
    let rcvbuf_bytes = bus.set_recv_buffer(a.recv_buffer_kib.saturating_mul(1024));
    if !bus.mark_drops() {
        eprintln!(
            "hil monitor: this kernel does not mark frames with the socket's drop count \
             (SO_RXQ_OVFL); a gap of the monitor's own would show as rejected frames"
        );
    }
    Ok((bus, rcvbuf_bytes))
}

/// Feed `model` with what `bus` brings within `wait` (at most one frame), a gap of the
/// socket's own noted before the frame it precedes; `false` when none came.
fn take(
    bus: &mut crate::bus::socketcan::SocketCanBus,
    model: &mut Model,
    t0: std::time::Instant,
    wait: std::time::Duration,
) -> anyhow::Result<bool> {
    use crate::bus::Bus;
    let Some(f) = bus.recv_timeout(wait).map_err(|e| anyhow::anyhow!("{e}"))? else {
        return Ok(false);
    };
    model.gap(bus.drops_at_last());
    model.on_frame(t0.elapsed().as_micros() as u64, &f);
    Ok(true)
}

/// How long a headless monitor at its end keeps taking what its socket already holds.
const DRAIN_AT_END: std::time::Duration = std::time::Duration::from_secs(2);

/// `hil monitor --headless-s S`: the model fed from `iface` for `secs` of wall time (or until
/// SIGINT or SIGTERM, the way a script ends it with the session it watched), drawn at
/// `redraw_hz` into a headless screen; the summary as JSON on stdout. Fails when no frame
/// came, no controller was heard, or a frame the bus delivered was rejected; frames the
/// monitor's own socket dropped are counted and reported, not judged.
fn headless(a: &MonitorArgs, secs: f64) -> anyhow::Result<()> {
    use std::time::{Duration, Instant};
    if !(secs.is_finite() && secs > 0.0 && secs <= 86_400.0) {
        anyhow::bail!("--headless-s must be in (0, 86400] s, got {secs}");
    }
    crate::run::interrupt::install()?;
    let (mut bus, rcvbuf_bytes) = open_socket(a)?;
    // From here on every frame on the bus is queued for the monitor (a script waits for this).
    eprintln!(
        "hil monitor: watching {} (receive buffer {rcvbuf_bytes} B)",
        a.iface
    );
    let mut model = Model::new(
        crate::run::session::Scenario::default()
            .controller
            .trajectory,
    );
    let period = Duration::from_secs_f64(1.0 / a.redraw_hz);
    let t0 = Instant::now();
    let end = t0 + Duration::from_secs_f64(secs);
    let mut next = t0 + period;
    let mut redraws = 0u64;
    while Instant::now() < end && crate::run::interrupt::requested().is_none() {
        take(&mut bus, &mut model, t0, Duration::from_millis(2))?;
        if Instant::now() >= next {
            // Drawn as the terminal view would be (its cost included), and dropped.
            screen_text(&model, false);
            redraws += 1;
            next += period;
        }
    }
    let watched_s = t0.elapsed().as_secs_f64();
    // The frames the kernel had already queued for it were on the bus while it watched: taken
    // (for at most DRAIN_AT_END), then the drops after the last one counted, so that frames
    // received and dropped add up to what the bus carried.
    let drain_end = Instant::now() + DRAIN_AT_END;
    while Instant::now() < drain_end && take(&mut bus, &mut model, t0, Duration::ZERO)? {}
    if let Some(d) = bus.dropped() {
        model.gap(d);
    }
    let screen = screen_text(&model, false);
    if let Some(p) = &a.screen {
        std::fs::write(p, &screen).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
    }
    let summary = serde_json::json!({
        "iface": a.iface,
        "watched_s": watched_s,
        "ended_by": crate::run::interrupt::requested().map_or("time", |_| "signal"),
        "redraws": redraws,
        "frames": model.frames,
        "state": model.state.map(|s| format!("{s:?}")),
        "fault": format!("{:?}", model.fault),
        "rejects": model.rejects,
        "socket_dropped": model.socket_dropped,
        "unjudged_after_gap": model.unjudged_after_gap,
        "recv_buffer_bytes": rcvbuf_bytes,
        "deadline_misses": model.deadline_misses,
        "latency_us": model.latency_us,
        "plotted_points": {
            "x1": model.x1.0 .0.len(),
            "lambda": model.lambda_n.0 .0.len(),
            "u": model.u_nm[0].0.len(),
            "gains": model.gains[0].0.len(),
        },
    });
    println!("{summary}");
    if model.socket_dropped > 0 {
        eprintln!(
            "hil monitor: its socket dropped {} of {} frames: the receive buffer ({rcvbuf_bytes} B) \
             was full, the monitor did not get the CPU in time; {} frames right after those gaps \
             were not judged",
            model.socket_dropped,
            model.socket_dropped + model.frames,
            model.unjudged_after_gap
        );
    }
    if model.frames == 0 {
        anyhow::bail!("no frame on {} in {watched_s:.1} s", a.iface);
    }
    if model.state.is_none() {
        anyhow::bail!("no controller heartbeat or status heard on {}", a.iface);
    }
    if !model.rejects.is_empty() {
        anyhow::bail!("the monitor rejected frames: {:?}", model.rejects);
    }
    Ok(())
}

/// Run the terminal UI on `iface` until `q` (or headless, `--headless-s`).
pub fn cmd(a: MonitorArgs) -> anyhow::Result<()> {
    use crate::bus::Bus;
    use std::time::{Duration, Instant};
    if !(a.redraw_hz.is_finite() && a.redraw_hz > 0.0) {
        anyhow::bail!("--redraw-hz must be positive, got {}", a.redraw_hz);
    }
    if let Some(secs) = a.headless_s {
        return headless(&a, secs);
    }
    let (mut bus, _) = open_socket(&a)?;
    let mut model = Model::new(
        crate::run::session::Scenario::default()
            .controller
            .trajectory,
    );
    let period = Duration::from_secs_f64(1.0 / a.redraw_hz);
    let t0 = Instant::now();
    let mut term = ratatui::init();
    let mut paused = false;
    let result = (|| -> anyhow::Result<()> {
        let mut next = Instant::now();
        loop {
            while Instant::now() < next {
                take(&mut bus, &mut model, t0, Duration::from_millis(2))?;
            }
            next += period;
            if !paused {
                term.draw(|f| draw(f, &model, paused))?;
            }
            while let Some(k) = terminal_key()? {
                let command = match k {
                    Key::Quit | Key::Interrupt => return Ok(()),
                    Key::Pause => {
                        paused = !paused;
                        term.draw(|f| draw(f, &model, paused))?;
                        continue;
                    }
                    Key::Command(c) => c,
                };
                let f = Message::Command(can_protocol::Command { command })
                    .encode(model.next_command_counter())
                    .frame;
                bus.send(&f).map_err(|e| anyhow::anyhow!("{e}"))?;
            }
        }
    })();
    ratatui::restore();
    result
}

/// What the thread of [`start`] hands back: the terminal (its last screen), the model and
/// why the view ended.
pub type LiveResult<B> = (ratatui::Terminal<B>, Model, std::io::Result<LiveEnd>);

/// Start a live view on its own thread: [`live`] on `term` with `keys` (held open at the
/// session's end with `hold`), fed by the sessions run with the returned tap in their
/// [`crate::link::transport::Transport`]. The view ends when every clone of the tap is dropped (or
/// on `q`, Ctrl-C); `on_end` runs on the view's thread as soon as it ends (restore the
/// terminal there, so that it is back at once); join the handle for its result.
pub fn start<B>(
    mut term: ratatui::Terminal<B>,
    keys: impl FnMut() -> std::io::Result<Option<Key>> + Send + 'static,
    redraw_hz: f64,
    trajectory: ctrl_core::trajectory::Sinusoid<f32>,
    hold: bool,
    on_end: impl FnOnce() + Send + 'static,
) -> (
    crate::link::transport::MonitorTap,
    std::thread::JoinHandle<LiveResult<B>>,
)
where
    B: ratatui::backend::Backend + Send + 'static,
{
    let (frames_tx, frames_rx) = std::sync::mpsc::sync_channel(crate::link::TAP_QUEUE_BATCHES);
    let (cmd_tx, cmd_rx) = std::sync::mpsc::channel();
    let tap = crate::link::transport::MonitorTap {
        frames: frames_tx,
        commands: std::sync::Arc::new(std::sync::Mutex::new(cmd_rx)),
    };
    let h = std::thread::spawn(move || {
        let mut model = Model::new(trajectory);
        let r = live(
            &mut term, &mut model, &frames_rx, keys, &cmd_tx, redraw_hz, hold,
        );
        on_end();
        (term, model, r)
    });
    (tap, h)
}
