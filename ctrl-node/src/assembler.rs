//! Sensor-set assembly: the control step of cycle k runs only on a complete, consistent set.
//!
//! A set is `CycleStart(k)` + `JointStateArm1` + `JointStateArm2` + `Forces`, all of cycle k.
//! The HIL sends every sensor frame of cycle k with alive counter `k mod 256`, so a part
//! belongs to the cycle whose `CycleStart` has the same counter (the tag). Parts may arrive in
//! any order, also before their `CycleStart`; the set is complete when the last of the four
//! arrives. A part whose tag is neither the current cycle's nor the next one's is stale
//! (`CycleMismatch`). A `CycleStart` whose counter is not `k mod 256` breaks the HIL rule and is
//! rejected the same way.

use can_protocol::{Arm, CycleStart, Forces, JointState};
use ctrl_core::Measurement;

/// A complete, valid sensor set of one cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorSet {
    /// Cycle counter and time.
    pub start: CycleStart,
    /// Joint states of arm 1 and arm 2.
    pub joints: [JointState; 2],
    /// Wrist and contact forces.
    pub forces: Forces,
}

impl SensorSet {
    /// The controller's input.
    pub fn measurement(&self) -> Measurement {
        let [a, b] = &self.joints;
        let cat = |x: [f32; 2], y: [f32; 2]| [x[0], x[1], y[0], y[1]];
        Measurement {
            t_us: u64::from(self.start.sim_time_us),
            q_rad: cat(a.q_rad, b.q_rad),
            qd_rad_s: cat(a.qd_rad_s, b.qd_rad_s),
            qm_rad: cat(a.qm_rad, b.qm_rad),
            qmd_rad_s: cat(a.qmd_rad_s, b.qmd_rad_s),
            fe_n: self.forces.fe_n,
            lambda_n: self.forces.lambda_n,
        }
    }
}

/// One accepted sensor frame with its alive counter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Part {
    /// `CycleStart` (tag = its alive counter).
    Start(CycleStart, u8),
    /// A joint state (index 0 = arm 1).
    Joint(usize, JointState, u8),
    /// Forces.
    Forces(Forces, u8),
}

/// Result of offering a part.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Offer {
    /// Stored; the set is not complete yet.
    Pending,
    /// The set of the current cycle is complete: [`Assembler::set`].
    Complete,
    /// The part does not belong to the current or next cycle, or a `CycleStart`'s counter is
    /// not its cycle mod 256: rejected.
    Mismatch,
}

const NO_JOINT: JointState = JointState {
    arm: Arm::Arm1,
    q_rad: [0.0; 2],
    qd_rad_s: [0.0; 2],
    qm_rad: [0.0; 2],
    qmd_rad_s: [0.0; 2],
};

/// Collects the parts of one cycle. The parts are kept where the complete set is read from
/// ([`Assembler::set`]), so a complete set is never copied.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Assembler {
    start: Option<CycleStart>,
    done: bool,
    /// The parts, in place; a joint or the forces are present when their tag is.
    set: SensorSet,
    joint_tags: [Option<u8>; 2],
    forces_tag: Option<u8>,
    incomplete: u32,
}

impl Default for Assembler {
    fn default() -> Self {
        Self::new()
    }
}

impl Assembler {
    /// Empty.
    pub const fn new() -> Self {
        Self {
            start: None,
            done: false,
            set: SensorSet {
                start: CycleStart {
                    cycle: 0,
                    sim_time_us: 0,
                },
                joints: [NO_JOINT; 2],
                forces: Forces {
                    fe_n: [0.0; 4],
                    lambda_n: 0.0,
                },
            },
            joint_tags: [None, None],
            forces_tag: None,
            incomplete: 0,
        }
    }
    /// Forget everything but the incomplete-set count.
    pub fn clear(&mut self) {
        *self = Self {
            incomplete: self.incomplete,
            ..Self::new()
        };
    }
    /// Cycles whose set was started by a `CycleStart` but never completed.
    pub fn incomplete_sets(&self) -> u32 {
        self.incomplete
    }
    /// The current cycle's `CycleStart`, if any.
    pub fn current(&self) -> Option<CycleStart> {
        self.start
    }
    /// The set of the last offer that returned [`Offer::Complete`]; valid until the next offer
    /// (a part of the next cycle that arrives early is stored in its place).
    pub fn set(&self) -> &SensorSet {
        &self.set
    }

    fn tag(&self) -> Option<u8> {
        self.start.map(|s| s.cycle as u8)
    }

    /// A part may be stored when there is no cycle yet, or its tag is the current or the next.
    fn fits(&self, tag: u8) -> bool {
        match self.tag() {
            None => true,
            Some(t) => tag == t || tag == t.wrapping_add(1),
        }
    }

    /// Offer an accepted (E2E- and decode-checked) part.
    pub fn offer(&mut self, part: Part) -> Offer {
        match part {
            Part::Start(cs, counter) => {
                if counter != cs.cycle as u8 {
                    return Offer::Mismatch;
                }
                if self.start.is_some() && !self.done {
                    self.incomplete = self.incomplete.saturating_add(1);
                }
                self.start = Some(cs);
                self.done = false;
                let tag = Some(counter);
                // Keep parts that arrived early for this cycle, drop older ones.
                for t in &mut self.joint_tags {
                    if t.is_some() && *t != tag {
                        *t = None;
                    }
                }
                if self.forces_tag.is_some() && self.forces_tag != tag {
                    self.forces_tag = None;
                }
            }
            Part::Joint(i, js, tag) => {
                if i > 1 || !self.fits(tag) {
                    return Offer::Mismatch;
                }
                self.set.joints[i] = js;
                self.joint_tags[i] = Some(tag);
            }
            Part::Forces(f, tag) => {
                if !self.fits(tag) {
                    return Offer::Mismatch;
                }
                self.set.forces = f;
                self.forces_tag = Some(tag);
            }
        }
        self.complete()
    }

    fn complete(&mut self) -> Offer {
        let (Some(start), Some(tag)) = (self.start, self.tag()) else {
            return Offer::Pending;
        };
        if self.done {
            return Offer::Pending;
        }
        let tag = Some(tag);
        if self.joint_tags == [tag, tag] && self.forces_tag == tag {
            self.done = true;
            self.joint_tags = [None, None];
            self.forces_tag = None;
            self.set.start = start;
            Offer::Complete
        } else {
            Offer::Pending
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn js(arm: Arm, q: f32) -> JointState {
        JointState {
            arm,
            q_rad: [q, -q],
            qd_rad_s: [0.1, 0.2],
            qm_rad: [q + 0.01, -q],
            qmd_rad_s: [0.3, 0.4],
        }
    }
    fn cs(k: u32) -> Part {
        Part::Start(
            CycleStart {
                cycle: k,
                sim_time_us: k * 1000,
            },
            k as u8,
        )
    }

    #[test]
    fn completes_in_any_order_and_maps_measurement() {
        let mut a = Assembler::new();
        assert_eq!(a.offer(cs(300)), Offer::Pending);
        assert_eq!(
            a.offer(Part::Forces(
                Forces {
                    fe_n: [1.0, 2.0, 3.0, 4.0],
                    lambda_n: 10.0
                },
                44
            )),
            Offer::Pending
        );
        assert_eq!(
            a.offer(Part::Joint(1, js(Arm::Arm2, 0.5), 44)),
            Offer::Pending
        );
        assert_eq!(
            a.offer(Part::Joint(0, js(Arm::Arm1, 0.25), 44)),
            Offer::Complete
        );
        let m = a.set().measurement();
        assert_eq!(m.q_rad, [0.25, -0.25, 0.5, -0.5]);
        assert_eq!(m.qm_rad, [0.26, -0.25, 0.51, -0.5]);
        assert_eq!(m.qd_rad_s, [0.1, 0.2, 0.1, 0.2]);
        assert_eq!(m.qmd_rad_s, [0.3, 0.4, 0.3, 0.4]);
        assert_eq!(m.fe_n, [1.0, 2.0, 3.0, 4.0]);
        assert_eq!(m.lambda_n, 10.0);
        assert_eq!(m.t_us, 300_000);
        // Parts of the next cycle may come before its CycleStart.
        assert_eq!(
            a.offer(Part::Joint(0, js(Arm::Arm1, 0.0), 45)),
            Offer::Pending
        );
        assert_eq!(
            a.offer(Part::Joint(1, js(Arm::Arm2, 0.0), 45)),
            Offer::Pending
        );
        assert_eq!(a.offer(Part::Forces(Forces::default(), 45)), Offer::Pending);
        assert_eq!(a.offer(cs(301)), Offer::Complete);
        assert_eq!(a.set().start.cycle, 301);
        assert_eq!(a.set().joints[1], js(Arm::Arm2, 0.0));
        assert_eq!(a.incomplete_sets(), 0);
    }

    #[test]
    fn stale_and_mixed_parts_never_complete_a_set() {
        let mut a = Assembler::new();
        a.offer(cs(10));
        assert_eq!(
            a.offer(Part::Joint(0, js(Arm::Arm1, 0.1), 9)),
            Offer::Mismatch,
            "previous cycle"
        );
        assert_eq!(
            a.offer(Part::Joint(0, js(Arm::Arm1, 0.1), 12)),
            Offer::Mismatch,
            "too far ahead"
        );
        a.offer(Part::Joint(0, js(Arm::Arm1, 0.1), 10));
        a.offer(Part::Joint(1, js(Arm::Arm2, 0.1), 10));
        // Forces of cycle 11 arrive, but cycle 10's never do.
        assert_eq!(a.offer(Part::Forces(Forces::default(), 11)), Offer::Pending);
        // Cycle 11 starts: cycle 10 counted incomplete, its joints dropped, forces kept.
        assert_eq!(a.offer(cs(11)), Offer::Pending);
        assert_eq!(a.incomplete_sets(), 1);
        a.offer(Part::Joint(0, js(Arm::Arm1, 0.1), 11));
        assert_eq!(
            a.offer(Part::Joint(1, js(Arm::Arm2, 0.1), 11)),
            Offer::Complete
        );
        assert_eq!(a.set().start.cycle, 11);
        // A CycleStart whose counter is not k mod 256 is rejected.
        assert_eq!(
            a.offer(Part::Start(
                CycleStart {
                    cycle: 12,
                    sim_time_us: 0
                },
                13
            )),
            Offer::Mismatch
        );
        assert_eq!(a.current().unwrap().cycle, 11);
        // A duplicate part after completion does not complete the set twice.
        assert_eq!(a.offer(Part::Forces(Forces::default(), 11)), Offer::Pending);
        assert_eq!(
            a.offer(Part::Joint(9, js(Arm::Arm1, 0.1), 11)),
            Offer::Mismatch
        );
    }
}
