//! The CAN controller's error state (ISO 11898-1, fault confinement) and what the
//! node does about it: hardware-independent, so that the decisions are tested on the host.
//!
//! A board reads its controller's error counters and state flags into a [`BusReading`] (FDCAN:
//! `ECR` and `PSR`, plus `CCCR.INIT`), hands it to [`BusMonitor::update`] on every pass of its
//! main loop, and carries out the returned [`BusUpdate`]:
//!
//! - a warning (a counter ≥ 96) or error-passive state (a counter ≥ 128) is counted and
//!   reported, not a fault: the controller still receives and sends, and the node's E2E checks
//!   and watchdog see any frames that go missing;
//! - bus-off (transmit error counter > 255) is counted and raised once as
//!   [`can_protocol::FaultCode::BusOff`] (safe torque, latched like every fault);
//! - recovery is the standard's: the controller goes back on the bus only after it has seen 128
//!   occurrences of 11 consecutive recessive bits (ISO 11898-1 fault confinement; the FDCAN
//!   counts them itself once software clears `CCCR.INIT`, which it sets when it goes bus-off:
//!   RM0440, FDCAN chapter). [`BusUpdate::start_recovery`] asks for that. After it the node is still in
//!   `Fault(BusOff)`, which its Status frames report; the HIL's `FaultReset` takes it to `Init`,
//!   where it waits for fresh sensor sets before it is `Ready` again (it re-syncs from Init).
//! - frames the transmit queue could not take are counted ([`BusMonitor::on_tx_overflow`]).

/// A counter at or above this value is an error warning (ISO 11898-1 does not fix it; 96 is the
/// limit of the Bosch M_CAN/FDCAN `PSR.EW` flag and of SocketCAN's `CAN_ERROR_WARNING_THRESHOLD`).
pub const WARNING_LIMIT: u16 = 96;
/// A counter at or above this value makes the node error-passive (ISO 11898-1: "greater
/// than 127").
pub const PASSIVE_LIMIT: u16 = 128;
/// A transmit error counter at or above this value is bus-off (ISO 11898-1: "greater than 255").
pub const BUS_OFF_LIMIT: u16 = 256;

/// Error state of a CAN controller, from best to worst.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum BusState {
    /// Both error counters below [`WARNING_LIMIT`].
    ErrorActive,
    /// A counter at or above [`WARNING_LIMIT`], both below [`PASSIVE_LIMIT`].
    Warning,
    /// A counter at or above [`PASSIVE_LIMIT`]: the controller sends passive error flags only.
    ErrorPassive,
    /// Off the bus: the controller neither sends nor acknowledges until it has recovered.
    BusOff,
}

/// What the board read from its CAN controller. A flag or a counter over its limit is enough
/// for a state: controllers report some states only by flag (FDCAN's TEC is 8 bits and does
/// not show bus-off), a SocketCAN error frame only by flag or only by counter.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BusReading {
    /// Transmit error counter.
    pub tec: u16,
    /// Receive error counter.
    pub rec: u16,
    /// The controller's error-warning flag (FDCAN `PSR.EW`).
    pub warning: bool,
    /// The controller's error-passive flag (FDCAN `PSR.EP`; `ECR.RP` for the receive side).
    pub passive: bool,
    /// The controller's bus-off flag (FDCAN `PSR.BO`).
    pub bus_off: bool,
    /// The controller is in its initialisation mode, off the bus (FDCAN `CCCR.INIT`, which it
    /// sets itself on bus-off).
    pub in_init: bool,
}

impl BusReading {
    /// The error state this reading means.
    pub fn state(&self) -> BusState {
        let worst = self.tec.max(self.rec);
        if self.bus_off || self.tec >= BUS_OFF_LIMIT {
            BusState::BusOff
        } else if self.passive || worst >= PASSIVE_LIMIT {
            BusState::ErrorPassive
        } else if self.warning || worst >= WARNING_LIMIT {
            BusState::Warning
        } else {
            BusState::ErrorActive
        }
    }
}

/// How often each state was entered, and the other bus events (all wrap at `u32::MAX`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct BusCounts {
    /// Entries into [`BusState::Warning`] or worse from a better state.
    pub warnings: u32,
    /// Entries into [`BusState::ErrorPassive`] or worse from a better state.
    pub passives: u32,
    /// Entries into [`BusState::BusOff`].
    pub bus_offs: u32,
    /// Returns from bus-off to the bus (the recovery sequence completed).
    pub recoveries: u32,
    /// Frames the transmit queue could not take.
    pub tx_overflows: u32,
}

/// What the board must do after [`BusMonitor::update`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BusUpdate {
    /// The state changed (from, to): worth a log line.
    pub changed: Option<(BusState, BusState)>,
    /// The controller just went bus-off: latch `FaultCode::BusOff` in the node
    /// (`Node::raise_fault`), once per bus-off.
    pub raise_bus_off: bool,
    /// The controller is bus-off and parked in its init mode: take it out (FDCAN: clear
    /// `CCCR.INIT`) so that it starts the recovery sequence of 128 × 11 recessive bits.
    /// Repeated on every update until the controller has left init mode.
    pub start_recovery: bool,
    /// The controller came back from bus-off.
    pub recovered: bool,
}

/// The bus state machine of one CAN controller.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BusMonitor {
    state: BusState,
    counts: BusCounts,
}

impl Default for BusMonitor {
    fn default() -> Self {
        Self::new()
    }
}

impl BusMonitor {
    /// Error-active, nothing counted.
    pub const fn new() -> Self {
        Self {
            state: BusState::ErrorActive,
            counts: BusCounts {
                warnings: 0,
                passives: 0,
                bus_offs: 0,
                recoveries: 0,
                tx_overflows: 0,
            },
        }
    }

    /// The state of the last update.
    pub fn state(&self) -> BusState {
        self.state
    }

    /// The counts so far.
    pub fn counts(&self) -> BusCounts {
        self.counts
    }

    /// One frame the transmit queue could not take.
    pub fn on_tx_overflow(&mut self) {
        self.counts.tx_overflows = self.counts.tx_overflows.wrapping_add(1);
    }

    /// Takes a new reading of the controller; returns what to do. A state entered from a
    /// better one counts in its own counter and in those of the better states it passed
    /// (active → bus-off counts a warning, a passive and a bus-off).
    pub fn update(&mut self, r: &BusReading) -> BusUpdate {
        let new = r.state();
        let old = self.state;
        let mut u = BusUpdate::default();
        if new != old {
            u.changed = Some((old, new));
            let c = &mut self.counts;
            if old < BusState::Warning && new >= BusState::Warning {
                c.warnings = c.warnings.wrapping_add(1);
            }
            if old < BusState::ErrorPassive && new >= BusState::ErrorPassive {
                c.passives = c.passives.wrapping_add(1);
            }
            if new == BusState::BusOff {
                c.bus_offs = c.bus_offs.wrapping_add(1);
                u.raise_bus_off = true;
            }
            if old == BusState::BusOff {
                c.recoveries = c.recoveries.wrapping_add(1);
                u.recovered = true;
            }
            self.state = new;
        }
        u.start_recovery = new == BusState::BusOff && r.in_init;
        u
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn counters(tec: u16, rec: u16) -> BusReading {
        BusReading {
            tec,
            rec,
            ..Default::default()
        }
    }

    #[test]
    fn states_from_counters_at_the_standard_limits() {
        assert_eq!(counters(0, 0).state(), BusState::ErrorActive);
        assert_eq!(counters(95, 95).state(), BusState::ErrorActive);
        assert_eq!(counters(96, 0).state(), BusState::Warning);
        assert_eq!(counters(0, 96).state(), BusState::Warning);
        assert_eq!(counters(127, 0).state(), BusState::Warning);
        assert_eq!(counters(128, 0).state(), BusState::ErrorPassive);
        assert_eq!(counters(0, 128).state(), BusState::ErrorPassive);
        assert_eq!(counters(255, 0).state(), BusState::ErrorPassive);
        assert_eq!(counters(256, 0).state(), BusState::BusOff);
        // The receive counter alone never takes a node off the bus.
        assert_eq!(counters(0, 300).state(), BusState::ErrorPassive);
    }

    #[test]
    fn flags_alone_give_the_state() {
        let f = |warning, passive, bus_off| BusReading {
            warning,
            passive,
            bus_off,
            ..Default::default()
        };
        assert_eq!(f(true, false, false).state(), BusState::Warning);
        assert_eq!(f(true, true, false).state(), BusState::ErrorPassive);
        // FDCAN: after bus-off TEC reads back below 256 (8 bits); the flag decides.
        let mut r = f(true, true, true);
        r.tec = 0;
        assert_eq!(r.state(), BusState::BusOff);
    }

    #[test]
    fn bus_off_is_raised_once_recovered_by_the_standard_sequence_and_counted() {
        let mut m = BusMonitor::new();
        assert_eq!(m.update(&counters(10, 0)), BusUpdate::default());
        let u = m.update(&counters(100, 0));
        assert_eq!(u.changed, Some((BusState::ErrorActive, BusState::Warning)));
        assert!(!u.raise_bus_off && !u.start_recovery);
        m.update(&counters(130, 0));
        assert_eq!(m.state(), BusState::ErrorPassive);
        // Bus-off: the controller sets INIT by itself.
        let off = BusReading {
            tec: 0,
            bus_off: true,
            in_init: true,
            ..Default::default()
        };
        let u = m.update(&off);
        assert!(u.raise_bus_off, "bus-off raises the BusOff fault");
        assert!(u.start_recovery, "and starts the recovery at once");
        // Still parked in INIT (the clear did not take yet): ask again, do not raise again.
        let u = m.update(&off);
        assert!(!u.raise_bus_off && u.start_recovery && u.changed.is_none());
        // INIT cleared: the controller counts its 128 × 11 recessive bits, still bus-off.
        let waiting = BusReading {
            in_init: false,
            ..off
        };
        assert_eq!(m.update(&waiting), BusUpdate::default());
        // Back on the bus, counters reset by the controller.
        let u = m.update(&counters(0, 0));
        assert!(u.recovered && !u.raise_bus_off && !u.start_recovery);
        assert_eq!(u.changed, Some((BusState::BusOff, BusState::ErrorActive)));
        assert_eq!(
            m.counts(),
            BusCounts {
                warnings: 1,
                passives: 1,
                bus_offs: 1,
                recoveries: 1,
                tx_overflows: 0
            }
        );
    }

    #[test]
    fn a_jump_counts_every_state_it_passes_and_overflows_are_counted() {
        let mut m = BusMonitor::new();
        let u = m.update(&counters(256, 0));
        assert!(u.raise_bus_off);
        assert!(!u.start_recovery, "not in init: nothing to clear");
        let c = m.counts();
        assert_eq!((c.warnings, c.passives, c.bus_offs), (1, 1, 1));
        // Back to passive (recovered), then warning: no new entries counted on the way down.
        assert!(m.update(&counters(130, 0)).recovered);
        m.update(&counters(100, 0));
        let c = m.counts();
        assert_eq!((c.warnings, c.passives, c.recoveries), (1, 1, 1));
        // Up again from warning to passive: one more passive, not one more warning.
        m.update(&counters(140, 0));
        let c = m.counts();
        assert_eq!((c.warnings, c.passives), (1, 2));
        m.on_tx_overflow();
        m.on_tx_overflow();
        assert_eq!(m.counts().tx_overflows, 2);
    }
}
