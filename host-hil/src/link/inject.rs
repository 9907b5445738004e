//! Fault injection on the plant's side of the bus: dropped, duplicated, corrupted, delayed and
//! replayed sensor frames, sensor noise, sensor frames that stop, and a controller that goes
//! silent.
//! Deterministic for a given seed, so a fault run is as reproducible as a clean one.

use crate::bus::{Bus, BusError};
use can_protocol::{CycleFollower, FrameKind, Message, RawFrame, StandardId};
use std::time::Duration;

/// What to inject. Probabilities are per frame; times are simulation seconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Injection {
    /// Seed of the injector's random numbers.
    pub seed: u64,
    /// Probability that a sensor frame is dropped.
    pub drop: f64,
    /// Probability that a sensor frame is sent twice.
    pub duplicate: f64,
    /// Probability that one payload bit of a sensor frame is flipped (CRC must catch it).
    pub corrupt: f64,
    /// Probability that a sensor frame is held back and sent after the next cycle's frames.
    pub delay: f64,
    /// Probability that a sensor part (JointState, Forces) is preceded by the same part of 256
    /// cycles before: a replay with the genuine part's tag and alive counter.
    pub replay: f64,
    /// Standard deviation of noise added to angles, rad (and ×10 to velocities, rad/s).
    pub noise_rad: f64,
    /// Standard deviation of noise added to forces, N.
    pub noise_n: f64,
    /// From this time on, no sensor frames are sent at all.
    pub sensors_stop_s: Option<f64>,
    /// From this time on, nothing the controller sends reaches the plant.
    pub controller_silent_s: Option<f64>,
}

impl Injection {
    /// Parse `key=value,key=value` (keys as the field names, `-` or `_`).
    pub fn parse(spec: &str) -> Result<Self, String> {
        let mut inj = Injection::default();
        for item in spec.split(',').filter(|s| !s.trim().is_empty()) {
            let (k, v) = item
                .split_once('=')
                .ok_or_else(|| format!("injection `{item}`: expected key=value"))?;
            let k = k.trim().replace('-', "_");
            let num = |v: &str| {
                v.trim()
                    .parse::<f64>()
                    .map_err(|_| format!("injection `{k}`: `{v}` is not a number"))
            };
            let prob = |v: &str| {
                let p = num(v)?;
                if (0.0..=1.0).contains(&p) {
                    Ok(p)
                } else {
                    Err(format!("injection `{k}`: probability {p} outside [0, 1]"))
                }
            };
            match k.as_str() {
                "seed" => inj.seed = num(v)? as u64,
                "drop" => inj.drop = prob(v)?,
                "duplicate" => inj.duplicate = prob(v)?,
                "corrupt" => inj.corrupt = prob(v)?,
                "delay" => inj.delay = prob(v)?,
                "replay" => inj.replay = prob(v)?,
                "noise_rad" => inj.noise_rad = num(v)?.abs(),
                "noise_n" => inj.noise_n = num(v)?.abs(),
                "sensors_stop_s" => inj.sensors_stop_s = Some(num(v)?),
                "controller_silent_s" => inj.controller_silent_s = Some(num(v)?),
                _ => {
                    return Err(format!(
                        "unknown injection `{k}` (seed, drop, duplicate, corrupt, delay, replay, noise_rad, noise_n, sensors_stop_s, controller_silent_s)"
                    ))
                }
            }
        }
        Ok(inj)
    }

    /// Whether anything is injected at all.
    pub fn is_active(&self) -> bool {
        *self
            != Injection {
                seed: self.seed,
                ..Default::default()
            }
    }
}

/// Counters of what was injected (reported in `metrics.json`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Injected {
    /// Frames dropped (including those after `sensors_stop_s`).
    pub dropped: u64,
    /// Frames sent twice.
    pub duplicated: u64,
    /// Frames with a flipped bit.
    pub corrupted: u64,
    /// Frames delayed.
    pub delayed: u64,
    /// Frames of 256 cycles before sent again.
    pub replayed: u64,
    /// Controller frames swallowed after `controller_silent_s`.
    pub silenced: u64,
}

/// A bus that injects faults into what the plant sends and receives.
pub struct FaultyBus {
    inner: Box<dyn Bus>,
    inj: Injection,
    rng: u64,
    t_s: f64,
    /// The cycle of the last CycleStart sent (sensor parts are sealed in their cycle).
    cycle: CycleFollower,
    held: Vec<RawFrame>,
    /// Per sensor part (JointStateArm1, JointStateArm2, Forces) and tag: the part last sent
    /// with that tag, i.e. 256 cycles before the coming one.
    sent_by_tag: Vec<[Option<RawFrame>; 256]>,
    /// What was injected so far.
    pub injected: Injected,
}

impl FaultyBus {
    /// Wrap `inner`.
    pub fn new(inner: Box<dyn Bus>, inj: Injection) -> Self {
        Self {
            inner,
            inj,
            rng: inj.seed ^ 0x9E37_79B9_7F4A_7C15,
            t_s: 0.0,
            cycle: CycleFollower::new(),
            held: Vec::new(),
            sent_by_tag: vec![[None; 256]; 3],
            injected: Injected::default(),
        }
    }

    /// xorshift64*: uniform in [0, 1).
    fn uniform(&mut self) -> f64 {
        let mut x = self.rng;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.rng = x;
        (x.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }

    fn chance(&mut self, p: f64) -> bool {
        p > 0.0 && self.uniform() < p
    }

    /// Standard normal (Box–Muller).
    fn gauss(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (core::f64::consts::TAU * u2).cos()
    }

    fn noisy(&mut self, f: &RawFrame) -> RawFrame {
        let Ok(v) = self.cycle.view(f) else { return *f };
        let Ok(d) = v.decode() else { return *f };
        // The part's own cycle (its tag next to the last CycleStart), to seal it in again.
        let cycle = self.cycle.cycle_of(d.counter);
        let msg = match d.message {
            Message::JointState(mut js) if self.inj.noise_rad > 0.0 => {
                let s = self.inj.noise_rad;
                for i in 0..2 {
                    js.q_rad[i] += (s * self.gauss()) as f32;
                    js.qm_rad[i] += (s * self.gauss()) as f32;
                    js.qd_rad_s[i] += (10.0 * s * self.gauss()) as f32;
                    js.qmd_rad_s[i] += (10.0 * s * self.gauss()) as f32;
                }
                Message::JointState(js)
            }
            Message::Forces(mut fo) if self.inj.noise_n > 0.0 => {
                let s = self.inj.noise_n;
                for x in fo.fe_n.iter_mut() {
                    *x += (s * self.gauss()) as f32;
                }
                fo.lambda_n += (s * self.gauss()) as f32;
                Message::Forces(fo)
            }
            _ => return *f,
        };
        msg.encode_in_cycle(cycle).frame
    }
}

fn is_sensor(id: StandardId) -> bool {
    matches!(
        FrameKind::from_id(id),
        Some(
            FrameKind::CycleStart
                | FrameKind::JointStateArm1
                | FrameKind::JointStateArm2
                | FrameKind::Forces
        )
    )
}

impl Bus for FaultyBus {
    fn send(&mut self, frame: &RawFrame) -> Result<(), BusError> {
        self.send_inner(frame)
    }

    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<RawFrame>, BusError> {
        let f = self.inner.recv_timeout(timeout)?;
        if f.is_some() && self.inj.controller_silent_s.is_some_and(|t| self.t_s >= t) {
            self.injected.silenced += 1;
            return Ok(None);
        }
        Ok(f)
    }

    fn report(&self) -> serde_json::Map<String, serde_json::Value> {
        let mut m = self.inner.report();
        let i = &self.injected;
        m.insert(
            "injected".into(),
            serde_json::json!({
                "config": self.inj,
                "dropped": i.dropped, "duplicated": i.duplicated, "corrupted": i.corrupted,
                "delayed": i.delayed, "replayed": i.replayed, "silenced": i.silenced,
            }),
        );
        m
    }
}

impl FaultyBus {
    fn send_inner(&mut self, frame: &RawFrame) -> Result<(), BusError> {
        if frame.id() == FrameKind::CycleStart.id() {
            if let Ok(Message::CycleStart(cs)) = self
                .cycle
                .view(frame)
                .and_then(|v| v.decode())
                .map(|d| d.message)
            {
                self.t_s = f64::from(cs.sim_time_us) * 1e-6;
                // Frames held back last cycle go out after this cycle's start: late and out of order.
                for h in std::mem::take(&mut self.held) {
                    self.inner.send(&h)?;
                }
            }
        }
        if !is_sensor(frame.id()) {
            return self.inner.send(frame);
        }
        if self.inj.sensors_stop_s.is_some_and(|t| self.t_s >= t) {
            self.injected.dropped += 1;
            return Ok(());
        }
        if self.chance(self.inj.drop) {
            self.injected.dropped += 1;
            return Ok(());
        }
        let part = match FrameKind::from_id(frame.id()) {
            Some(FrameKind::JointStateArm1) => Some(0),
            Some(FrameKind::JointStateArm2) => Some(1),
            Some(FrameKind::Forces) => Some(2),
            _ => None,
        };
        let slots = part.and_then(|i| self.sent_by_tag.get_mut(i));
        if let (Some(slots), Some(&tag)) = (slots, frame.data().get(1)) {
            let old = slots[usize::from(tag)].replace(*frame);
            if let Some(old) = old {
                if self.chance(self.inj.replay) {
                    self.injected.replayed += 1;
                    self.inner.send(&old)?;
                }
            }
        }
        let mut f = if self.inj.noise_rad > 0.0 || self.inj.noise_n > 0.0 {
            self.noisy(frame)
        } else {
            *frame
        };
        if self.chance(self.inj.corrupt) {
            let mut data = [0u8; can_protocol::MAX_DATA_LEN];
            let n = f.data().len();
            data[..n].copy_from_slice(f.data());
            let bit = (self.uniform() * ((n - 2) * 8) as f64) as usize;
            data[2 + bit / 8] ^= 1 << (bit % 8);
            f = RawFrame::new(f.id(), &data[..n]).expect("same id and length");
            self.injected.corrupted += 1;
        }
        if self.chance(self.inj.delay) {
            self.injected.delayed += 1;
            self.held.push(f);
            return Ok(());
        }
        self.inner.send(&f)?;
        if self.chance(self.inj.duplicate) {
            self.injected.duplicated += 1;
            self.inner.send(&f)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use can_protocol::{encode_sensor_set, Arm, Forces, FrameView, JointState};
    use std::sync::{Arc, Mutex};

    /// Records what reaches the wire.
    struct Wire(Arc<Mutex<Vec<RawFrame>>>);
    impl Bus for Wire {
        fn send(&mut self, f: &RawFrame) -> Result<(), BusError> {
            self.0.lock().unwrap().push(*f);
            Ok(())
        }
        fn recv_timeout(&mut self, _: Duration) -> Result<Option<RawFrame>, BusError> {
            Ok(None)
        }
    }

    /// Noisy sensor parts are sealed again in their own cycle (their CRC covers its high bits),
    /// so past cycle 255 they still pass a receiver in that cycle; sealed as frames of a cycle
    /// below 256 they failed it.
    #[test]
    fn noisy_sensor_parts_stay_bound_to_their_cycle() {
        let wire = Arc::new(Mutex::new(vec![]));
        let inj = Injection::parse("noise_rad=1e-3,noise_n=0.5,seed=3").unwrap();
        let mut bus = FaultyBus::new(Box::new(Wire(wire.clone())), inj);
        let js = |arm| JointState {
            arm,
            q_rad: [0.3, -0.3],
            qd_rad_s: [0.0; 2],
            qm_rad: [0.31, -0.31],
            qmd_rad_s: [0.0; 2],
        };
        let forces = Forces {
            fe_n: [10.0, 0.0, -10.0, 0.0],
            lambda_n: 10.0,
        };
        let cycles = [254u32, 255, 256, 257, 70_000];
        for &k in &cycles {
            for e in encode_sensor_set(k, k * 1000, &[js(Arm::Arm1), js(Arm::Arm2)], &forces) {
                bus.send(&e.frame).unwrap();
            }
        }
        let sent = wire.lock().unwrap();
        assert_eq!(sent.len(), 4 * cycles.len());
        for (set, &k) in sent.chunks(4).zip(&cycles) {
            for f in &set[1..] {
                let v = FrameView::in_cycle(f, k).unwrap();
                assert!(v.crc_ok(), "cycle {k}: {f:?}");
                let m = v.decode().unwrap().message;
                let clean = match m {
                    Message::JointState(j) => j.q_rad == [0.3, -0.3],
                    Message::Forces(fo) => fo.lambda_n == 10.0,
                    _ => unreachable!(),
                };
                assert!(!clean, "cycle {k}: no noise in {m:?}");
            }
        }
    }
}
