//! Buses behind one small trait: the in-process bus (default), SocketCAN (vcan0, can0) and the
//! QEMU firmware's UART ([`qemu`]).

pub mod inproc;
pub mod qemu;
pub mod socketcan;

use can_protocol::RawFrame;
use std::time::Duration;

/// What can go wrong on a bus.
#[derive(Debug)]
pub enum BusError {
    /// The interface could not be opened; the string says what to do about it.
    Open(String),
    /// The controller behind the bus (the QEMU firmware) could not be started; the string
    /// says why and what to do about it.
    Start(String),
    /// A send or receive failed at the OS level.
    Io(std::io::Error),
    /// The other end of an in-process or pipe bus went away.
    Disconnected,
}

impl std::fmt::Display for BusError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BusError::Open(s) => write!(f, "cannot open CAN interface: {s}"),
            BusError::Start(s) => write!(f, "cannot start the controller: {s}"),
            BusError::Io(e) => write!(f, "CAN I/O error: {e}"),
            BusError::Disconnected => write!(f, "the other end of the bus went away"),
        }
    }
}

impl std::error::Error for BusError {}

/// One endpoint on a CAN FD bus.
pub trait Bus: Send {
    /// Transmit one frame.
    fn send(&mut self, frame: &RawFrame) -> Result<(), BusError>;
    /// Receive the next frame from the other nodes, waiting at most `timeout`;
    /// `Ok(None)` on timeout.
    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<RawFrame>, BusError>;
    /// Whether the peer answers inside the calls: every frame it sends in reply to one it got
    /// is queued before [`Bus::send`] returns, and [`Bus::recv_timeout`] never waits (the
    /// inline node). A lockstep link then has nothing to time out on and reads no clock per
    /// cycle. Default `false`: a real bus, a thread or a process on the other side.
    fn answers_inline(&self) -> bool {
        false
    }
    /// What the transport itself wants in `metrics.json` (e.g. the QEMU firmware's step cost).
    fn report(&self) -> serde_json::Map<String, serde_json::Value> {
        serde_json::Map::new()
    }
}
