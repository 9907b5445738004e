//! Recorded-trace regression: the first 5 s of the default compensated scenario, through the
//! frames, against `tests/golden/trace_5s.csv` (every 10th period of a few columns). A change
//! that moves the closed loop shows here even when it stays inside the acceptance thresholds.
//!
//! Regenerate after an intended change with `UPDATE_GOLDEN=1 cargo test -p hil-tests --test
//! golden`, and say in the commit why the trace moved.

use host_hil::link::transport::{run_session, Transport};
use host_hil::run::session::{RunResult, Scenario};

const PATH: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/golden/trace_5s.csv");
const HEADER: &str =
    "t_s,x1_m,x1dot_m_s,lambda_n,fi1x_n,fi1y_n,u1_nm,u2_nm,u3_nm,u4_nm,w1_nm,w2_nm,w3_nm,w4_nm";
/// Tolerances per column (time, position 1 µm, velocity, forces 1 mN, torques 10 mN·m, link
/// torques 1 mN·m): far above the float noise of another compiler or CPU (the controller is
/// bit-identical across targets; the f64 plant may differ in the last bits), far below any change
/// of behaviour: moving k_I from 25 to 25.5 fails it.
const TOL: [f64; 14] = [
    1e-9, 1e-6, 1e-5, 1e-3, 1e-3, 1e-3, 1e-2, 1e-2, 1e-2, 1e-2, 1e-3, 1e-3, 1e-3, 1e-3,
];

fn rows(r: &RunResult) -> Vec<[f64; 14]> {
    r.trace
        .iter()
        .step_by(10)
        .map(|row| {
            let o = &row.o;
            let u = row.reply.u_nm;
            [
                o.t_s,
                o.x_m[0],
                o.x1d_m_s,
                o.lambda_n,
                row.fi_n[0],
                row.fi_n[1],
                u[0],
                u[1],
                u[2],
                u[3],
                o.w_nm[0],
                o.w_nm[1],
                o.w_nm[2],
                o.w_nm[3],
            ]
        })
        .collect()
}

#[test]
fn first_five_seconds_match_the_recorded_trace() {
    let scn = Scenario {
        duration_s: 5.0,
        ..Scenario::default()
    };
    let res = run_session(&scn, &Transport::default(), None, |_, _| {}).expect("session");
    assert!(res.error.is_none(), "{:?}", res.error);
    let got = rows(&res);
    if std::env::var_os("UPDATE_GOLDEN").is_some() {
        // In CI a regenerated trace would pass whatever the loop does.
        assert!(
            std::env::var_os("CI").is_none(),
            "UPDATE_GOLDEN is set in CI: the golden trace would not be checked"
        );
        let mut s = String::from(HEADER);
        s.push('\n');
        for r in &got {
            let line: Vec<String> = r.iter().map(|v| format!("{v:.9}")).collect();
            s.push_str(&line.join(","));
            s.push('\n');
        }
        std::fs::write(PATH, s).expect("write golden");
        return;
    }
    let text = std::fs::read_to_string(PATH)
        .expect("tests/golden/trace_5s.csv (UPDATE_GOLDEN=1 makes it)");
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some(HEADER));
    let want: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().expect("number")).collect())
        .collect();
    assert_eq!(want.len(), got.len(), "row count");
    let names: Vec<&str> = HEADER.split(',').collect();
    for (i, (w, g)) in want.iter().zip(&got).enumerate() {
        for c in 0..14 {
            assert!(
                (w[c] - g[c]).abs() <= TOL[c],
                "row {i} (t = {:.2} s), {}: recorded {} now {} (tolerance {})",
                g[0],
                names[c],
                w[c],
                g[c],
                TOL[c]
            );
        }
    }
}
