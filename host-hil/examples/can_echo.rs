//! Two processes over SocketCAN through [`SocketCanBus`]: run `can_echo serve IFACE N` in one and
//! `can_echo ping IFACE N` in another. The pinger sends N CAN FD frames of every legal length, the
//! server answers each with its identifier + 1 and the payload reversed, and the pinger checks every
//! answer, that it never receives its own frames, that a receive timeout returns in time, and prints
//! the round-trip times. Exit code 0 on success. Used by tests/vcan to prove the transport.

use can_protocol::{RawFrame, StandardId};
use host_hil::bus::socketcan::SocketCanBus;
use host_hil::bus::Bus;
use std::process::ExitCode;
use std::time::{Duration, Instant};

const LENS: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];
const PING_ID: StandardId = StandardId::new(0x321).unwrap();
/// The server's answer to a ping: the ping's identifier + 1.
const PONG_ID: StandardId = StandardId::new(0x322).unwrap();
/// Before the exchange the pinger says hello until the server answers ready (either may start first).
const HELLO_ID: StandardId = StandardId::new(0x310).unwrap();
const READY_ID: StandardId = StandardId::new(0x311).unwrap();

fn payload(i: usize) -> Vec<u8> {
    let len = LENS[i % LENS.len()];
    (0..len).map(|k| (i * 31 + k * 7) as u8).collect()
}

fn serve(bus: &mut SocketCanBus, n: usize) -> Result<(), String> {
    let mut answered = 0;
    while answered < n {
        let f = bus
            .recv_timeout(Duration::from_secs(10))
            .map_err(|e| e.to_string())?
            .ok_or_else(|| format!("serve: no frame for 10 s after {answered} answers"))?;
        if f.id() == HELLO_ID {
            bus.send(&RawFrame::new(READY_ID, &[]).unwrap())
                .map_err(|e| e.to_string())?;
            continue;
        }
        if f.id() != PING_ID {
            return Err(format!("serve: unexpected frame {f:?}"));
        }
        let mut data = f.data().to_vec();
        data.reverse();
        let reply = RawFrame::new(PONG_ID, &data).map_err(|e| format!("{e:?}"))?;
        bus.send(&reply).map_err(|e| e.to_string())?;
        answered += 1;
    }
    println!("serve: answered {answered} frames");
    Ok(())
}

/// The next frame that is not a READY (the server answers every HELLO, so extra READYs may come).
fn recv_skipping_ready(bus: &mut SocketCanBus, wait: Duration) -> Result<Option<RawFrame>, String> {
    let until = Instant::now() + wait;
    loop {
        let left = until.saturating_duration_since(Instant::now());
        match bus.recv_timeout(left).map_err(|e| e.to_string())? {
            Some(f) if f.id() == READY_ID => continue,
            other => return Ok(other),
        }
    }
}

fn ping(bus: &mut SocketCanBus, n: usize) -> Result<(), String> {
    let start = Instant::now();
    let hello = RawFrame::new(HELLO_ID, &[]).unwrap();
    loop {
        bus.send(&hello).map_err(|e| e.to_string())?;
        match bus
            .recv_timeout(Duration::from_millis(200))
            .map_err(|e| e.to_string())?
        {
            Some(f) if f.id() == READY_ID => break,
            Some(f) => return Err(format!("ping: unexpected frame before the exchange: {f:?}")),
            None if start.elapsed() < Duration::from_secs(30) => continue,
            None => return Err("ping: no server answered for 30 s".into()),
        }
    }
    let mut rtts = Vec::with_capacity(n);
    for i in 0..n {
        let data = payload(i);
        let f = RawFrame::new(PING_ID, &data).map_err(|e| format!("{e:?}"))?;
        let t = Instant::now();
        bus.send(&f).map_err(|e| e.to_string())?;
        let reply = recv_skipping_ready(bus, Duration::from_secs(5))?
            .ok_or_else(|| format!("ping: no answer to frame {i}"))?;
        rtts.push(t.elapsed());
        if reply.id() == PING_ID {
            return Err(format!("ping: received its own frame back: {reply:?}"));
        }
        let mut want = data.clone();
        want.reverse();
        if reply.id() != PONG_ID || reply.data() != want.as_slice() {
            return Err(format!(
                "ping: frame {i}: got {reply:?}, want id {:03X} data {want:02X?}",
                PONG_ID
            ));
        }
    }
    // Let the READYs still on their way arrive, then time an empty wait.
    if let Some(f) = recv_skipping_ready(bus, Duration::from_millis(100))? {
        return Err(format!("ping: unexpected frame after the exchange: {f:?}"));
    }
    let t = Instant::now();
    if let Some(f) = bus
        .recv_timeout(Duration::from_millis(50))
        .map_err(|e| e.to_string())?
    {
        return Err(format!("ping: unexpected frame after the exchange: {f:?}"));
    }
    let waited = t.elapsed();
    if waited < Duration::from_millis(50) || waited > Duration::from_millis(1000) {
        return Err(format!("ping: a 50 ms receive timeout took {waited:?}"));
    }
    rtts.sort();
    let pct = |p: usize| rtts[(rtts.len() - 1) * p / 100].as_secs_f64() * 1e6;
    println!(
        "ping: {n} CAN FD frames (lengths 0..=64, BRS) echoed intact; no own frame received; \
         50 ms timeout took {:.1} ms; round trip p50 {:.0} us, p99 {:.0} us, max {:.0} us",
        waited.as_secs_f64() * 1e3,
        pct(50),
        pct(99),
        pct(100)
    );
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    let (Some(role), Some(iface)) = (args.get(1), args.get(2)) else {
        eprintln!("usage: can_echo serve|ping IFACE [N]");
        return ExitCode::from(2);
    };
    let n = match args.get(3).map(|s| s.parse::<usize>()) {
        None => 100,
        Some(Ok(n)) if n > 0 => n,
        Some(_) => {
            eprintln!("can_echo: N must be a positive number");
            return ExitCode::from(2);
        }
    };
    let mut bus = match SocketCanBus::open(iface) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("can_echo: {e}");
            return ExitCode::FAILURE;
        }
    };
    let r = match role.as_str() {
        "serve" => serve(&mut bus, n),
        "ping" => ping(&mut bus, n),
        _ => Err(format!("unknown role {role} (serve or ping)")),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("can_echo: {e}");
            ExitCode::FAILURE
        }
    }
}
