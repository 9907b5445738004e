//! The monitor's view of a recorded session, drawn headless on ratatui's TestBackend: node
//! state, rejects by reason, deadline misses, latency and the plot titles, from the frames.

use host_hil::candump;
use host_hil::monitor::{draw, Model};
use ratatui::backend::TestBackend;
use ratatui::Terminal;

fn screen(m: &Model) -> String {
    let mut term = Terminal::new(TestBackend::new(120, 40)).unwrap();
    term.draw(|f| draw(f, m, false)).unwrap();
    let buf = term.backend().buffer().clone();
    let mut s = String::new();
    for y in 0..buf.area.height {
        for x in 0..buf.area.width {
            s.push_str(buf[(x, y)].symbol());
        }
        s.push('\n');
    }
    s
}

#[test]
fn a_recorded_session_shows_state_counters_and_plots() {
    let d = std::env::temp_dir().join(format!("hil-monitor-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_hil"))
        .args([
            "run",
            "--compensation",
            "on",
            "--duration",
            "0.5",
            "--settle",
            "0",
            "--quiet",
            "--out",
        ])
        .arg(&d)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (rec, _) = candump::read(&d.join("frames.log")).unwrap();
    std::fs::remove_dir_all(&d).ok();
    let scn = host_hil::session::Scenario::default();
    let mut m = Model::new(scn.controller.trajectory);
    // Stop before the final Stop command: the node is Running.
    // Cut right after a TorqueCmd, so no cycle is pending at the cut.
    let n = 1 + rec[..rec.len() - 20]
        .iter()
        .rposition(|l| l.frame.id() == 0x110)
        .unwrap();
    for l in &rec[..n] {
        m.on_frame(l.t_us, &l.frame);
    }
    let s = screen(&m);
    assert!(s.contains("state Running"), "{s}");
    assert!(s.contains("fault None"), "{s}");
    assert!(s.contains("deadline misses 0"), "{s}");
    assert!(s.contains("rejected here: none"), "{s}");
    for t in ["x1 vs x1d [m]", "λ vs λ_d [N]", "u [N·m]", "adaptive gains"] {
        assert!(s.contains(t), "{t} missing:\n{s}");
    }
    assert!(m.bus_load() > 0.1 && m.bus_load() < 0.5, "{}", m.bus_load());
    assert!(m.x1.0 .0.len() > 100 && m.u_nm[0].0.len() > 400);
    // λ_d = λ − e_λ is the set point, 10 N.
    let ld = m.lambda_n.1 .0.back().unwrap().1;
    assert!((ld - 10.0).abs() < 2e-3, "{ld}");

    // A command from the monitor follows the HIL's Command frames (CompensationOn, Start).
    assert_eq!(m.next_command_counter(), 2);
    assert_eq!(m.next_command_counter(), 3);

    // A repeated frame and a damaged one are counted by reason.
    let last = rec[n - 1];
    m.on_frame(last.t_us, &last.frame);
    let mut data = rec[n - 2].frame.data().to_vec();
    data[3] ^= 1;
    m.on_frame(
        last.t_us,
        &can_protocol::RawFrame::new(rec[n - 2].frame.id(), &data).unwrap(),
    );
    // The rest of the session without its TorqueCmd frames: every cycle is a deadline miss.
    let cycles = rec[n..].iter().filter(|l| l.frame.id() == 0x100).count() as u64;
    for l in rec[n..].iter().filter(|l| l.frame.id() != 0x110) {
        m.on_frame(l.t_us, &l.frame);
    }
    assert!(cycles >= 2);
    assert_eq!(m.deadline_misses, cycles - 1);
    let s = screen(&m);
    assert!(s.contains("repeated 1"), "{s}");
    assert!(s.contains("corrupted 1"), "{s}");
}
