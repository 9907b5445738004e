//! The control law the node drives, behind a small trait so that tests can observe every call.

use ctrl_core::{ArmSample, ControlOutput, Controller, Measurement};

/// What the node needs from a controller. Implemented by [`ctrl_core::Controller`].
pub trait ControlLaw {
    /// One control period.
    fn step(&mut self, m: &Measurement) -> ControlOutput;
    /// One control period, the output written into `out` (what the node calls: a law can
    /// build its output in place instead of returning it by value).
    fn step_into(&mut self, m: &Measurement, out: &mut ControlOutput) {
        *out = self.step(m);
    }
    /// Arm `arm`'s joint sample of the coming step at `t_us` (the law's time of the cycle the
    /// node is in) has arrived (its `JointState`, before the frame that completes the set): a law MAY do the work that depends on it alone now, so
    /// that the step has less left. MUST NOT change any step's output (the step checks that
    /// its measurement is the sample the work was done for). Default: nothing.
    fn prepare_arm(&mut self, _arm: usize, _sample: &ArmSample, _t_us: u64) {}
    /// Work of a step that its torque does not wait for, called by the node after the step's
    /// `TorqueCmd` is out ([`crate::Node::send_deferred`]) and before the next step.
    fn after_step(&mut self) {}
    /// Forget all dynamic state (called on `Start`).
    fn reset(&mut self);
    /// Hysteresis compensation on or off.
    fn set_compensation(&mut self, on: bool);
    /// Whether compensation is on.
    fn compensation(&self) -> bool;
    /// Adaptive gains â0, â1, â2.
    fn adaptive_gains(&self) -> [f32; 3];
}

impl ControlLaw for Controller {
    fn step(&mut self, m: &Measurement) -> ControlOutput {
        Controller::step(self, m)
    }
    fn step_into(&mut self, m: &Measurement, out: &mut ControlOutput) {
        Controller::step_into(self, m, out)
    }
    fn prepare_arm(&mut self, arm: usize, sample: &ArmSample, t_us: u64) {
        Controller::prepare_arm(self, arm, sample, t_us)
    }
    fn after_step(&mut self) {
        Controller::after_step(self)
    }
    fn reset(&mut self) {
        Controller::reset(self)
    }
    fn set_compensation(&mut self, on: bool) {
        Controller::set_compensation(self, on)
    }
    fn compensation(&self) -> bool {
        Controller::compensation(self)
    }
    fn adaptive_gains(&self) -> [f32; 3] {
        Controller::adaptive_gains(self)
    }
}
