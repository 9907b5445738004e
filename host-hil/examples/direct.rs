use ctrl_core::{Controller, ControllerConfig, Measurement};
use host_hil::plant::{Plant, PlantConfig};
fn main() {
    let comp = std::env::args().nth(1).map(|s| s == "on").unwrap_or(true);
    let pc = PlantConfig::default();
    let mut plant = Plant::new(pc).unwrap();
    let mut c = Controller::new(ControllerConfig::default());
    c.set_compensation(comp);
    let n = 20000;
    use std::io::Write;
    let mut csv = std::io::BufWriter::new(std::fs::File::create("/tmp/direct.csv").unwrap());
    writeln!(csv, "t,e,lam,fi,u0,u1,u2,u3,tau0,tau1,tau2,tau3,w0,w1,w2,w3,lim,wd0,wd1,wd2,wd3,td0,td1,td2,td3,wh0,wh1,wh2,wh3").unwrap();
    let (mut emax, mut lmax, mut fmax, mut erms, mut lrms, mut cnt) = (0.0f64, 0.0f64, 0.0f64, 0.0, 0.0, 0);
    let mut lam_min = f64::MAX;
    for k in 0..n {
        let o = plant.outputs().unwrap();
        let f = |a: [f64; 4]| a.map(|v| v as f32);
        let m = Measurement { t_s: o.t_s as f32, q_rad: f(o.q_rad), qd_rad_s: f(o.qd_rad_s), qm_rad: f(o.qm_rad), qmd_rad_s: f(o.qmd_rad_s), fe_n: f(o.fe_n), lambda_n: o.lambda_n as f32 };
        let out = c.step(&m);
        let t = o.t_s;
        let x1d = -0.1 * t.sin();
        let e = o.x_m[0] - x1d;
        let el = o.lambda_n - 10.0;
        let fi = ((o.fe_n[0] - o.fe_n[2]) / 2.0 - 10.0).abs().max(((o.fe_n[1] - o.fe_n[3]) / 2.0 - 10.0).abs());
        lam_min = lam_min.min(o.lambda_n);
        writeln!(csv, "{t},{e},{},{fi},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}", o.lambda_n, out.u_nm[0], out.u_nm[1], out.u_nm[2], out.u_nm[3], o.tau_nm[0], o.tau_nm[1], o.tau_nm[2], o.tau_nm[3], o.w_nm[0], o.w_nm[1], o.w_nm[2], o.w_nm[3], out.torque_limited as u8, out.w_d_nm[0], out.w_d_nm[1], out.w_d_nm[2], out.w_d_nm[3], out.tau_d_nm[0], out.tau_d_nm[1], out.tau_d_nm[2], out.tau_d_nm[3], out.w_hat_nm[0], out.w_hat_nm[1], out.w_hat_nm[2], out.w_hat_nm[3]).unwrap();
        if k % 2000 == 0 { println!("t={t:.2} x1={:.5} e={e:.6} lam={:.3} fi={fi:.3} u={:?} tau={:?} w={:?} a={:?}", o.x_m[0], o.lambda_n, out.u_nm.map(|v| (v*100.0).round()/100.0), o.tau_nm.map(|v| (v*100.0).round()/100.0), o.w_nm.map(|v| (v*100.0).round()/100.0), out.gains); }
        if t >= 5.0 { emax = emax.max(e.abs()); lmax = lmax.max(el.abs()); fmax = fmax.max(fi); erms += e*e; lrms += el*el; cnt += 1; }
        let u = out.u_nm.map(|v| v as f64);
        if let Err(er) = plant.step(&u) { println!("plant error {er} at {t}"); break; }
    }
    println!("comp={comp} pos_err_max={emax:.3e} pos_rms={:.3e} lam_max={lmax:.3} lam_rms={:.3} fi_max={fmax:.3} lam_min={lam_min:.3}", (erms/cnt as f64).sqrt(), (lrms/cnt as f64).sqrt());
}
