//! The paper's three-step controller. (Placeholder API; the implementation lands next.)

use crate::api::{ControlOutput, Measurement};

/// Controller configuration (nominal model, gains, limits).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct ControllerConfig {
    /// Motor torque saturation |u| ≤ this.
    pub u_max_nm: f32,
}

/// The controller: all its state lives here, owned by the caller.
#[derive(Clone, Debug)]
pub struct Controller {
    cfg: ControllerConfig,
    compensation: bool,
}

impl Controller {
    /// A controller in its initial state.
    pub fn new(cfg: ControllerConfig) -> Self {
        Self { cfg, compensation: true }
    }
    /// Forget all dynamic state (adaptive gains, filters, hysteresis estimates, start blend).
    pub fn reset(&mut self) {}
    /// Hysteresis compensation on (paper eq. 40) or off (τ_d = w_d).
    pub fn set_compensation(&mut self, on: bool) {
        self.compensation = on;
    }
    /// Whether hysteresis compensation is on.
    pub fn compensation(&self) -> bool {
        self.compensation
    }
    /// One control period. No allocation.
    pub fn step(&mut self, m: &Measurement) -> ControlOutput {
        let _ = (m, self.cfg);
        ControlOutput::default()
    }
}
