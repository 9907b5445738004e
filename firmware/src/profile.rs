//! Cost of the control step, read from a board counter around it.

use crate::port::Timebase;

/// Reads the counter where the measured control step begins. Out of line (as is
/// [`mark_step_end`]) so that `tests/firmware/step_profile.py` finds the measured window in an
/// instruction trace by these two functions' names; the call costs a few instructions.
#[inline(never)]
pub fn mark_step_begin<T: Timebase>(t: &mut T) -> u32 {
    t.ticks()
}

/// Reads the counter where the measured control step ends (see [`mark_step_begin`]); returns
/// the ticks since `t0` (and so differs from `mark_step_begin`, which the linker would
/// otherwise fold into it).
#[inline(never)]
pub fn mark_step_end<T: Timebase>(t: &mut T, t0: u32) -> u32 {
    t.ticks().wrapping_sub(t0)
}

/// The control step's budget in the units of [`crate::port::Timebase::UNIT`] (after
/// `Timebase::units_per_tick`): 20 µs at 170 MHz is 3 400 cycles on the STM32G474, and 3 400
/// instructions under QEMU `-icount` correspond to it at one instruction per cycle.
pub const STEP_BUDGET_UNITS: u32 = 3_400;

/// Units of [`crate::port::Timebase::UNIT`] per µs: the STM32G474's 170 MHz core clock
/// (`board::stm32g474::SYSCLK_HZ`), and under QEMU instructions counted at one per cycle.
pub const UNITS_PER_US: u32 = 170;

/// Running statistics of a per-step cost, in the board's counter ticks.
#[derive(Clone, Copy, Debug, Default)]
pub struct StepStats {
    /// Steps measured since the last [`StepStats::take`].
    pub count: u32,
    /// Sum of the ticks.
    pub sum: u64,
    /// Largest single step.
    pub max: u32,
    /// Steps above [`STEP_BUDGET_UNITS`] (counted by [`StepStats::add`], which gets units).
    pub over_budget: u32,
}

impl StepStats {
    /// Adds one step of `ticks` (in budget units: the caller has applied `Timebase::units_per_tick`).
    pub fn add(&mut self, ticks: u32) {
        self.count = self.count.wrapping_add(1);
        self.sum = self.sum.wrapping_add(u64::from(ticks));
        self.max = self.max.max(ticks);
        if ticks > STEP_BUDGET_UNITS {
            self.over_budget = self.over_budget.wrapping_add(1);
        }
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
