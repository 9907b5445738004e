//! `hil soak`: one long run through the frames (metrics only, as a campaign runs), measured in
//! windows, to show whether the loop holds its performance the longer it runs: the metrics of
//! the reference window t = settle_s … settle_s + 15 s against those of every later window,
//! and the adaptive gains at the end of each.
//!
//! Extremes grow with the length of the window they are taken over, so a 10-minute window is
//! also cut into 15-second pieces, as long as the reference: [`Window::matched`] holds the
//! median of each metric over those pieces, the length-matched comparison.

use crate::link::transport::{run_session_metrics_with, Transport};
use crate::run::session::{EffortAcc, Scenario, SessionError, TraceRow};
use anyhow::Result;
use serde::Serialize;

/// Length of the reference window after `settle_s`, s (the default run's settled window).
pub const REFERENCE_S: f64 = 15.0;

/// The metrics of one stretch of time.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Stats {
    /// max |x1 − x1d|, m.
    pub pos_err_max_m: f64,
    /// RMS of x1 − x1d, m.
    pub pos_err_rms_m: f64,
    /// RMS of λ − λ_d, N.
    pub contact_force_err_rms_n: f64,
    /// max |λ − λ_d|, N.
    pub contact_force_err_max_n: f64,
    /// Total variation of u per second, worst joint, N·m/s.
    pub u_tv_nm_per_s: f64,
    /// Largest one-cycle change of u, N·m.
    pub du_max_nm: f64,
    /// RMS of u, N·m.
    pub u_rms_nm: f64,
}

impl Stats {
    /// The metrics compared across windows, by name and value.
    pub fn named(&self) -> [(&'static str, f64); 7] {
        [
            ("pos_err_max_m", self.pos_err_max_m),
            ("pos_err_rms_m", self.pos_err_rms_m),
            ("contact_force_err_rms_n", self.contact_force_err_rms_n),
            ("contact_force_err_max_n", self.contact_force_err_max_n),
            ("u_tv_nm_per_s", self.u_tv_nm_per_s),
            ("du_max_nm", self.du_max_nm),
            ("u_rms_nm", self.u_rms_nm),
        ]
    }

    fn from_named(v: &[f64; 7]) -> Self {
        Self {
            pos_err_max_m: v[0],
            pos_err_rms_m: v[1],
            contact_force_err_rms_n: v[2],
            contact_force_err_max_n: v[3],
            u_tv_nm_per_s: v[4],
            du_max_nm: v[5],
            u_rms_nm: v[6],
        }
    }
}

/// Running accumulation of [`Stats`] over a stretch of rows.
#[derive(Clone, Debug)]
struct Acc {
    n: u64,
    pos_max: f64,
    pos_sq: f64,
    lam_sq: f64,
    lam_max: f64,
    effort: EffortAcc,
}

impl Acc {
    fn new(u_max_nm: f64) -> Self {
        Self {
            n: 0,
            pos_max: 0.0,
            pos_sq: 0.0,
            lam_sq: 0.0,
            lam_max: 0.0,
            effort: EffortAcc::new(u_max_nm),
        }
    }

    fn add(&mut self, row: &TraceRow, lambda_d_n: f64) {
        let e = row.o.x_m[0] - row.x1d_m;
        let el = row.o.lambda_n - lambda_d_n;
        self.n += 1;
        self.pos_max = self.pos_max.max(e.abs());
        self.pos_sq += e * e;
        self.lam_sq += el * el;
        self.lam_max = self.lam_max.max(el.abs());
        self.effort.add(row.o.t_s, &row.reply.u_nm);
    }

    fn finish(&self) -> Stats {
        let n = self.n.max(1) as f64;
        let e = self.effort.finish();
        Stats {
            pos_err_max_m: self.pos_max,
            pos_err_rms_m: (self.pos_sq / n).sqrt(),
            contact_force_err_rms_n: (self.lam_sq / n).sqrt(),
            contact_force_err_max_n: self.lam_max,
            u_tv_nm_per_s: e.u_tv_nm_per_s,
            du_max_nm: e.du_max_nm,
            u_rms_nm: e.u_rms_nm,
        }
    }
}

/// One window of the run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Window {
    /// Start and end, s.
    pub t0_s: f64,
    /// End, s.
    pub t1_s: f64,
    /// The metrics over the whole window.
    pub whole: Stats,
    /// Per metric, the median over the window's pieces of [`REFERENCE_S`].
    pub matched: Stats,
    /// The adaptive gains â0, â1, â2 at the window's end.
    pub gains_end: [f64; 3],
    /// Per metric, the smallest and largest value over the window's pieces.
    pub spread: [(f64, f64); 7],
}

/// A soak run's result.
#[derive(Clone, Debug, Serialize)]
pub struct Soak {
    /// The reference window t = settle_s … settle_s + [`REFERENCE_S`].
    pub reference: Window,
    /// Consecutive windows of `window_s` from t = 0 (the last one may be shorter).
    pub windows: Vec<Window>,
    /// The run ran its whole duration.
    pub completed: bool,
    /// Why it stopped, if it did.
    pub stop_cause: Option<String>,
}

impl Soak {
    /// Per metric of [`Stats::named`]: the last window's length-matched value over the
    /// reference's, minus one (0.05: 5 % higher).
    pub fn drift(&self) -> Vec<(&'static str, f64)> {
        self.drift_from(&self.reference)
    }

    /// The same against the first window's length-matched values: the first and the last
    /// stretch of `window_s` compared alike, which a single 15 s reference (whose pieces
    /// scatter by tens of percent as the incommensurate disturbances beat) cannot be.
    pub fn drift_from_first(&self) -> Vec<(&'static str, f64)> {
        match self.windows.first() {
            Some(first) if self.windows.len() > 1 => {
                let f = Window {
                    whole: first.matched,
                    ..first.clone()
                };
                self.drift_from(&f)
            }
            _ => Vec::new(),
        }
    }

    fn drift_from(&self, from: &Window) -> Vec<(&'static str, f64)> {
        let Some(last) = self.windows.last() else {
            return Vec::new();
        };
        from.whole
            .named()
            .iter()
            .zip(last.matched.named())
            .map(|(&(name, r), (_, l))| (name, l / r - 1.0))
            .collect()
    }

    /// Per metric, the smallest and largest value of the 15 s pieces of the last window (how
    /// far one 15 s stretch scatters).
    pub fn last_spread(&self) -> Vec<(f64, f64)> {
        self.windows
            .last()
            .map_or_else(Vec::new, |w| w.spread.to_vec())
    }
}

/// Splits rows into windows and pieces as they come.
struct Windows {
    window_s: f64,
    settle_s: f64,
    lambda_d_n: f64,
    u_max_nm: f64,
    reference: Acc,
    reference_gains: [f64; 3],
    current: Acc,
    piece: Acc,
    pieces: Vec<Stats>,
    index: u64,
    gains: [f64; 3],
    done: Vec<Window>,
}

impl Windows {
    fn window_of(&self, t_s: f64) -> u64 {
        (t_s / self.window_s + 1e-9).floor() as u64
    }

    fn add(&mut self, row: &TraceRow) {
        let t = row.o.t_s;
        if self.window_of(t) != self.index {
            self.close();
            self.index = self.window_of(t);
        }
        let piece = ((t - self.index as f64 * self.window_s) / REFERENCE_S + 1e-9).floor();
        let piece_before = self.pieces.len() as f64;
        if piece > piece_before && self.piece.n > 0 {
            self.pieces.push(self.piece.finish());
            self.piece = Acc::new(self.u_max_nm);
        }
        self.current.add(row, self.lambda_d_n);
        self.piece.add(row, self.lambda_d_n);
        self.gains = row.reply.output.gains.map(f64::from);
        if t + 1e-9 >= self.settle_s && t < self.settle_s + REFERENCE_S - 1e-9 {
            self.reference.add(row, self.lambda_d_n);
            self.reference_gains = self.gains;
        }
    }

    fn close(&mut self) {
        if self.current.n == 0 {
            return;
        }
        // A last piece shorter than half the others would be judged on fewer samples.
        if self.piece.n as f64 * 2.0 >= REFERENCE_S / 1e-3 || self.pieces.is_empty() {
            self.pieces.push(self.piece.finish());
        }
        let mut cols = [0.0f64; 7];
        let mut spread = [(0.0, 0.0); 7];
        for (m, col) in cols.iter_mut().enumerate() {
            let mut v: Vec<f64> = self.pieces.iter().map(|p| p.named()[m].1).collect();
            v.sort_by(f64::total_cmp);
            *col = v[v.len() / 2];
            spread[m] = (v[0], v[v.len() - 1]);
        }
        let t0 = self.index as f64 * self.window_s;
        self.done.push(Window {
            t0_s: t0,
            t1_s: t0 + self.current.n as f64 * 1e-3,
            whole: self.current.finish(),
            matched: Stats::from_named(&cols),
            gains_end: self.gains,
            spread,
        });
        self.current = Acc::new(self.u_max_nm);
        self.piece = Acc::new(self.u_max_nm);
        self.pieces.clear();
    }
}

/// Run `scn` through the frames over `tr` (metrics only) in windows of `window_s`;
/// `progress(k, n)` as a session's.
pub fn run_soak(
    scn: &Scenario,
    tr: &Transport,
    window_s: f64,
    progress: impl FnMut(u64, u64),
) -> Result<Soak> {
    let u_max_nm = f64::from(scn.controller.u_max_nm);
    let mut w = Windows {
        window_s,
        settle_s: scn.settle_s,
        lambda_d_n: f64::from(scn.controller.lambda_d_n),
        u_max_nm,
        reference: Acc::new(u_max_nm),
        reference_gains: [0.0; 3],
        current: Acc::new(u_max_nm),
        piece: Acc::new(u_max_nm),
        pieces: Vec::new(),
        index: 0,
        gains: [0.0; 3],
        done: Vec::new(),
    };
    let res = run_session_metrics_with(
        scn,
        tr,
        &mut |row: &TraceRow| -> Result<(), SessionError> {
            w.add(row);
            Ok(())
        },
        progress,
    )?;
    w.close();
    let r = w.reference.finish();
    let reference = Window {
        t0_s: scn.settle_s,
        t1_s: scn.settle_s + w.reference.n as f64 * 1e-3,
        whole: r,
        matched: r,
        gains_end: w.reference_gains,
        spread: r.named().map(|(_, v)| (v, v)),
    };
    Ok(Soak {
        reference,
        windows: w.done,
        completed: res.metrics.completed,
        stop_cause: res.metrics.stop_cause.clone(),
    })
}

/// `soak.csv`: one row per window (the reference first), whole-window and matched metrics,
/// the gains at its end.
pub fn csv(s: &Soak) -> String {
    let mut out = String::from("t0_s,t1_s");
    for (name, _) in Stats::default().named() {
        out.push_str(&format!(",{name}"));
    }
    for (name, _) in Stats::default().named() {
        out.push_str(&format!(",matched_{name}"));
    }
    out.push_str(",a0_hat,a1_hat,a2_hat\n");
    for w in std::iter::once(&s.reference).chain(&s.windows) {
        out.push_str(&format!("{:.3},{:.3}", w.t0_s, w.t1_s));
        for (_, v) in w.whole.named().iter().chain(w.matched.named().iter()) {
            out.push_str(&format!(",{v:.6e}"));
        }
        for g in w.gains_end {
            out.push_str(&format!(",{g:.6}"));
        }
        out.push('\n');
    }
    out
}

/// `soak.svg`: per window (against its end time), the length-matched position and
/// contact-force errors and the torque's total variation, each with the reference window's value
/// (dashed) and the drift bound around it (dotted), and the adaptive gains at the window's end;
/// every axis from 0, so a flat line is a flat metric.
pub fn write_figure(path: &std::path::Path, s: &Soak) -> Result<(), Box<dyn std::error::Error>> {
    use crate::run::acceptance::SOAK_DRIFT_MAX;
    use crate::run::plots::{BLUE_C, GREEN_C, RED_C};
    use plotters::prelude::*;
    let root = SVGBackend::new(path, (900, 1000)).into_drawing_area();
    root.fill(&WHITE)?;
    let areas = root.split_evenly((4, 1));
    let t_max = s.windows.last().map_or(1.0, |w| w.t1_s / 60.0);
    type Get = fn(&Stats) -> f64;
    let metric_panels: [(&str, &str, f64, Get); 3] = [
        (
            "Max position error per window (median of its 15 s pieces)",
            "max |e| [mm]",
            1e3,
            |m| m.pos_err_max_m,
        ),
        (
            "RMS contact-force error per window (median of its 15 s pieces)",
            "RMS e_λ [N]",
            1.0,
            |m| m.contact_force_err_rms_n,
        ),
        (
            "Total variation of u per window, worst joint",
            "TV of u [N·m/s]",
            1.0,
            |m| m.u_tv_nm_per_s,
        ),
    ];
    for (area, (title, y_desc, scale, get)) in areas.iter().zip(metric_panels) {
        let r = get(&s.reference.whole) * scale;
        let pts: Vec<(f64, f64)> = s
            .windows
            .iter()
            .map(|w| (w.t1_s / 60.0, get(&w.matched) * scale))
            .collect();
        let y_max = pts
            .iter()
            .map(|p| p.1)
            .fold(r * (1.0 + SOAK_DRIFT_MAX), f64::max)
            * 1.25;
        let mut c = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(32)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..t_max, 0.0..y_max)?;
        c.configure_mesh()
            .x_desc("end of window, t [min]")
            .y_desc(y_desc)
            .light_line_style(WHITE.mix(0.0))
            .draw()?;
        c.draw_series(DashedLineSeries::new(
            [(0.0, r), (t_max, r)],
            6,
            4,
            BLACK.stroke_width(1),
        ))?
        .label(format!(
            "t = {:.0}–{:.0} s (reference)",
            s.reference.t0_s, s.reference.t1_s
        ))
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLACK));
        for k in [1.0 - SOAK_DRIFT_MAX, 1.0 + SOAK_DRIFT_MAX] {
            c.draw_series(DashedLineSeries::new(
                [(0.0, r * k), (t_max, r * k)],
                2,
                4,
                BLACK.mix(0.5).stroke_width(1),
            ))?;
        }
        c.draw_series(LineSeries::new(pts.iter().copied(), BLUE_C.stroke_width(2)))?
            .label("each window")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLUE_C.stroke_width(2)));
        c.draw_series(pts.iter().map(|&p| Circle::new(p, 3, BLUE_C.filled())))?;
        c.configure_series_labels()
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK)
            .position(SeriesLabelPosition::LowerRight)
            .draw()?;
    }
    let g_max = s
        .windows
        .iter()
        .flat_map(|w| w.gains_end)
        .fold(0.1, f64::max)
        * 1.7;
    let mut c = ChartBuilder::on(&areas[3])
        .caption("Adaptive gains at each window's end", ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(32)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..t_max, 0.0..g_max)?;
    c.configure_mesh()
        .x_desc("end of window, t [min]")
        .y_desc("â")
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    for (i, (label, color)) in [
        ("â0 [m/s²]", BLUE_C),
        ("â1 [1/s²]", RED_C),
        ("â2 [1/m]", GREEN_C),
    ]
    .into_iter()
    .enumerate()
    {
        let pts: Vec<(f64, f64)> =
            std::iter::once((s.reference.t1_s / 60.0, s.reference.gains_end[i]))
                .chain(s.windows.iter().map(|w| (w.t1_s / 60.0, w.gains_end[i])))
                .collect();
        c.draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(2)))?
            .label(label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 16, y)], color.stroke_width(2))
            });
        c.draw_series(pts.iter().map(|&p| Circle::new(p, 3, color.filled())))?;
    }
    c.configure_series_labels()
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()?;
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rows at 1 kHz from 0 to `t_end_s` whose position error is `e(t)` and whose torque is
    /// a constant except a step of `du` at each whole second.
    fn feed(w: &mut Windows, t_end_s: f64, e: impl Fn(f64) -> f64, du: f64) {
        let n = (t_end_s * 1e3).round() as u64;
        for k in 0..n {
            let t = k as f64 * 1e-3;
            let mut row = TraceRow::default();
            row.o.t_s = t;
            row.o.x_m[0] = e(t);
            row.o.lambda_n = 10.0;
            let u = if (k / 1000) % 2 == 0 { 10.0 } else { 10.0 + du };
            row.reply.u_nm = [u; 4];
            row.reply.output.gains = [0.5, 0.25, t as f32];
            w.add(&row);
        }
        w.close();
    }

    fn windows(window_s: f64) -> Windows {
        Windows {
            window_s,
            settle_s: 5.0,
            lambda_d_n: 10.0,
            u_max_nm: 200.0,
            reference: Acc::new(200.0),
            reference_gains: [0.0; 3],
            current: Acc::new(200.0),
            piece: Acc::new(200.0),
            pieces: Vec::new(),
            index: 0,
            gains: [0.0; 3],
            done: Vec::new(),
        }
    }

    #[test]
    fn windows_pieces_and_medians_match_hand_computed_values() {
        // e = 1 mm before 60 s and 2 mm after; u steps by 3 N·m every second.
        let mut w = windows(60.0);
        feed(&mut w, 120.0, |t| if t < 60.0 { 1e-3 } else { 2e-3 }, 3.0);
        assert_eq!(w.done.len(), 2);
        let (a, b) = (&w.done[0], &w.done[1]);
        assert_eq!((a.t0_s, b.t0_s), (0.0, 60.0));
        assert!((a.whole.pos_err_max_m - 1e-3).abs() < 1e-15);
        assert!((b.whole.pos_err_rms_m - 2e-3).abs() < 1e-15);
        // 60 s of steps of 3 N·m at each second: 59 changes over 59.999 s (TV of one joint).
        assert!((a.whole.u_tv_nm_per_s - 59.0 * 3.0 / 59.999).abs() < 1e-9);
        assert_eq!(a.whole.du_max_nm, 3.0);
        // Four pieces of 15 s each; their median of the RMS is the window's.
        assert!((b.matched.pos_err_rms_m - 2e-3).abs() < 1e-15);
        assert_eq!(
            b.spread[1],
            (b.matched.pos_err_rms_m, b.matched.pos_err_rms_m)
        );
        // The reference window is t = 5 … 20 s.
        assert!((w.reference.finish().pos_err_max_m - 1e-3).abs() < 1e-15);
        assert_eq!(w.reference.n, 15_000);
        // Gains at the window's end: the last row's.
        assert!((b.gains_end[2] - 119.999).abs() < 1e-3);
    }

    #[test]
    fn drift_is_the_last_windows_change_against_the_reference_and_the_first() {
        let mut w = windows(60.0);
        feed(
            &mut w,
            180.0,
            |t| if t < 120.0 { 1e-3 } else { 1.05e-3 },
            0.0,
        );
        let r = w.reference.finish();
        let s = Soak {
            reference: Window {
                t0_s: 5.0,
                t1_s: 20.0,
                whole: r,
                matched: r,
                gains_end: [0.0; 3],
                spread: r.named().map(|(_, v)| (v, v)),
            },
            windows: w.done,
            completed: true,
            stop_cause: None,
        };
        let d = s.drift();
        assert_eq!(d[0].0, "pos_err_max_m");
        assert!((d[0].1 - 0.05).abs() < 1e-9, "{:?}", d[0]);
        assert!((s.drift_from_first()[1].1 - 0.05).abs() < 1e-9);
    }
}
