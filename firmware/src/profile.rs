//! Cost of the control step, read from a board counter around it.

/// Running statistics of a per-step cost, in the board's counter ticks.
#[derive(Clone, Copy, Debug, Default)]
pub struct StepStats {
    /// Steps measured since the last [`StepStats::take`].
    pub count: u32,
    /// Sum of the ticks.
    pub sum: u64,
    /// Largest single step.
    pub max: u32,
}

impl StepStats {
    /// Adds one step of `ticks`.
    pub fn add(&mut self, ticks: u32) {
        self.count = self.count.wrapping_add(1);
        self.sum = self.sum.wrapping_add(u64::from(ticks));
        self.max = self.max.max(ticks);
    }
    /// Mean ticks per step (0 when empty).
    pub fn mean(&self) -> u32 {
        if self.count == 0 {
            0
        } else {
            (self.sum / u64::from(self.count)) as u32
        }
    }
    /// Returns the statistics and starts over.
    pub fn take(&mut self) -> Self {
        core::mem::take(self)
    }
}
