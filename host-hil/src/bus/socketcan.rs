//! SocketCAN transport: a [`Bus`] on a Linux CAN FD interface (`vcan0`, or a real `can0`).
//!
//! Every frame goes out as a CAN FD frame with bit rate switching (BRS) and an 11-bit identifier.
//! The socket keeps the kernel's local loopback on (other sockets on the same host, such as the other
//! HIL process or `candump`, see what this one sends; that is how two processes talk over `vcan0`)
//! and turns off the reception of its own frames, so a [`SocketCanBus`] never receives what it sent.
//! Error frames are not delivered; remote frames and 29-bit identifiers, which the protocol does not
//! use, are skipped.

use super::{Bus, BusError};
use can_protocol::RawFrame;
use socketcan::id::FdFlags;
use socketcan::{
    CanAddr, CanAnyFrame, CanFdFrame, CanFdSocket, EmbeddedFrame, Id, Socket, SocketOptions,
    StandardId,
};
use std::io::{self, ErrorKind};
use std::time::{Duration, Instant};

/// `ARPHRD_CAN`, the link type of CAN interfaces in `/sys/class/net/IFACE/type`.
const ARPHRD_CAN: u32 = 280;
/// `CANFD_MTU`: the MTU of an interface that carries CAN FD frames (classic CAN has 16).
const CANFD_MTU: u32 = 72;
/// How long `send` retries while the interface's transmit queue is full (ENOBUFS).
const SEND_RETRY_FOR: Duration = Duration::from_millis(200);
/// `ENOBUFS` on Linux: the transmit queue of the interface is full.
const ENOBUFS: i32 = 105;

/// A CAN FD raw socket bound to one interface.
pub struct SocketCanBus {
    sock: CanFdSocket,
    iface: String,
}

impl std::fmt::Debug for SocketCanBus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SocketCanBus")
            .field("iface", &self.iface)
            .finish()
    }
}

/// What to type to create or fix `iface`, for error messages.
fn setup_hint(iface: &str) -> String {
    if iface.starts_with("vcan") {
        format!(
            "sudo modprobe vcan && sudo ip link add dev {iface} type vcan && sudo ip link set {iface} mtu 72 up"
        )
    } else {
        format!(
            "sudo ip link set {iface} down && sudo ip link set {iface} type can bitrate 1000000 dbitrate 5000000 fd on && sudo ip link set {iface} up"
        )
    }
}

fn no_can_kernel(e: &io::Error) -> BusError {
    BusError::Open(format!(
        "this kernel has no CAN support: an AF_CAN socket cannot be created ({e}). Load the modules \
         (sudo modprobe can_raw vcan), or on a machine whose kernel has none run tests/vcan/run.sh, \
         which boots a VM with a real vcan0"
    ))
}

/// Reads a number from `/sys/class/net/IFACE/NAME` (decimal, or hex with `0x`); `None` if unreadable.
fn sysfs_num(iface: &str, name: &str) -> Option<u32> {
    let s = std::fs::read_to_string(format!("/sys/class/net/{iface}/{name}")).ok()?;
    let s = s.trim();
    match s.strip_prefix("0x") {
        Some(hex) => u32::from_str_radix(hex, 16).ok(),
        None => s.parse().ok(),
    }
}

/// Checks that the kernel can make CAN sockets at all: binds a socket to every interface (index 0).
fn probe_af_can() -> Result<(), BusError> {
    CanFdSocket::open_iface(0)
        .map(drop)
        .map_err(|e| no_can_kernel(&e))
}

impl SocketCanBus {
    /// Opens `iface` (e.g. `vcan0`, `can0`) for CAN FD.
    ///
    /// Fails with [`BusError::Open`], whose text says what to do, when the kernel has no CAN support,
    /// when the interface does not exist, is not a CAN interface, is down, or is not in CAN FD mode.
    pub fn open(iface: &str) -> Result<Self, BusError> {
        if iface.is_empty()
            || iface.len() > 15
            || iface.contains(['/', '\0'])
            || iface.chars().any(char::is_whitespace)
        {
            return Err(BusError::Open(format!(
                "'{iface}' is not a network interface name (1 to 15 characters, no '/', no spaces)"
            )));
        }
        probe_af_can()?;
        let addr = CanAddr::from_iface(iface).map_err(|e| {
            BusError::Open(format!(
                "interface {iface} does not exist ({e}); create it: {}",
                setup_hint(iface)
            ))
        })?;
        // sysfs may be missing (some containers): then the kernel's own errors below must do.
        if let Some(t) = sysfs_num(iface, "type") {
            if t != ARPHRD_CAN {
                return Err(BusError::Open(format!(
                    "interface {iface} is not a CAN interface (link type {t}, CAN is {ARPHRD_CAN}); \
                     pick one from `ip -details link show type can` or `ip link show type vcan`"
                )));
            }
        }
        if let Some(flags) = sysfs_num(iface, "flags") {
            if flags & 1 == 0 {
                let fix = if iface.starts_with("vcan") {
                    format!("sudo ip link set {iface} mtu 72 up")
                } else {
                    setup_hint(iface)
                };
                return Err(BusError::Open(format!(
                    "interface {iface} is down; bring it up: {fix}"
                )));
            }
        }
        if let Some(mtu) = sysfs_num(iface, "mtu") {
            if mtu != CANFD_MTU {
                let fix = if iface.starts_with("vcan") {
                    format!("sudo ip link set {iface} down && sudo ip link set {iface} mtu 72 up")
                } else {
                    setup_hint(iface)
                };
                return Err(BusError::Open(format!(
                    "interface {iface} is not in CAN FD mode (MTU {mtu}, CAN FD needs {CANFD_MTU}); {fix}"
                )));
            }
        }
        let sock = CanFdSocket::open_addr(&addr).map_err(|e| match e.raw_os_error() {
            Some(19) => BusError::Open(format!(
                "interface {iface} vanished or is not a CAN device ({e}); {}",
                setup_hint(iface)
            )),
            _ => BusError::Open(format!("cannot bind a CAN FD socket to {iface}: {e}")),
        })?;
        let opt = |what: &str, r: io::Result<()>| {
            r.map_err(|e| BusError::Open(format!("{iface}: cannot set {what}: {e}")))
        };
        // Explicit, though these are the kernel's defaults: frames reach the other sockets on this
        // host, never this one; no error frames.
        opt("CAN_RAW_LOOPBACK", sock.set_loopback(true))?;
        opt("CAN_RAW_RECV_OWN_MSGS", sock.set_recv_own_msgs(false))?;
        opt("CAN_RAW_ERR_FILTER", sock.set_error_filter_drop_all())?;
        Ok(Self {
            sock,
            iface: iface.to_owned(),
        })
    }

    /// The interface this bus is bound to.
    pub fn iface(&self) -> &str {
        &self.iface
    }

    /// The protocol frame inside a received frame, or `None` for frames the protocol does not use
    /// (remote and error frames, 29-bit identifiers).
    pub(crate) fn to_raw(frame: &CanAnyFrame) -> Option<RawFrame> {
        let (id, data) = match frame {
            CanAnyFrame::Fd(f) => (f.id(), f.data()),
            CanAnyFrame::Normal(f) => (f.id(), f.data()),
            CanAnyFrame::Remote(_) | CanAnyFrame::Error(_) => return None,
        };
        match id {
            Id::Standard(sid) => RawFrame::new(sid.as_raw(), data).ok(),
            Id::Extended(_) => None,
        }
    }
}

/// `d` rounded up to whole milliseconds (poll(2) takes milliseconds; rounding down would turn a
/// sub-millisecond wait into none).
fn ceil_ms(d: Duration) -> Duration {
    let ms = d.as_nanos().div_ceil(1_000_000);
    Duration::from_millis(u64::try_from(ms).unwrap_or(u64::MAX))
}

impl Bus for SocketCanBus {
    fn send(&mut self, frame: &RawFrame) -> Result<(), BusError> {
        let id = StandardId::new(frame.id()).ok_or_else(|| {
            BusError::Io(io::Error::new(
                ErrorKind::InvalidInput,
                "identifier does not fit in 11 bits",
            ))
        })?;
        let fd = CanFdFrame::with_flags(id, frame.data(), FdFlags::BRS).ok_or_else(|| {
            BusError::Io(io::Error::new(
                ErrorKind::InvalidInput,
                "payload longer than 64 bytes",
            ))
        })?;
        let start = Instant::now();
        loop {
            match self.sock.write_frame(&fd) {
                Ok(()) => return Ok(()),
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                // The interface's queue is full: wait for it to drain, briefly.
                Err(e) if e.raw_os_error() == Some(ENOBUFS) && start.elapsed() < SEND_RETRY_FOR => {
                    std::thread::sleep(Duration::from_micros(100));
                }
                Err(e) => return Err(BusError::Io(e)),
            }
        }
    }

    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<RawFrame>, BusError> {
        let deadline = Instant::now().checked_add(timeout);
        loop {
            let left = match deadline {
                Some(d) => d.saturating_duration_since(Instant::now()),
                None => Duration::from_secs(3600),
            };
            // poll(2) for readability, then read: the thread sleeps in the kernel, no spinning.
            match self.sock.read_frame_timeout(ceil_ms(left)) {
                Ok(frame) => {
                    if let Some(raw) = Self::to_raw(&frame) {
                        return Ok(Some(raw));
                    }
                    // A frame the protocol does not use: keep waiting for the rest of the time.
                }
                Err(e) if e.kind() == ErrorKind::TimedOut || e.kind() == ErrorKind::WouldBlock => {
                    if deadline.is_some_and(|d| Instant::now() >= d) {
                        return Ok(None);
                    }
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => return Err(BusError::Io(e)),
            }
            if left.is_zero() {
                return Ok(None);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn open_err(iface: &str) -> String {
        match SocketCanBus::open(iface) {
            Err(BusError::Open(s)) => s,
            Err(e) => panic!("expected BusError::Open for {iface}, got {e}"),
            Ok(_) => panic!("{iface} unexpectedly opened"),
        }
    }

    fn kernel_has_can() -> bool {
        probe_af_can().is_ok()
    }

    fn vcan0_ready() -> Option<SocketCanBus> {
        SocketCanBus::open("vcan0").ok()
    }

    #[test]
    fn bad_names_are_rejected_without_a_syscall() {
        for name in ["", "a/b", "with space", "sixteen_chars_xx", "nul\0"] {
            assert!(
                open_err(name).contains("not a network interface name"),
                "{name:?}"
            );
        }
    }

    #[test]
    fn missing_interface_or_missing_can_support_says_what_to_do() {
        let msg = open_err("vcannope7");
        if kernel_has_can() {
            assert!(msg.contains("does not exist"), "{msg}");
            assert!(msg.contains("ip link add dev vcannope7 type vcan"), "{msg}");
        } else {
            assert!(msg.contains("no CAN support"), "{msg}");
            assert!(msg.contains("tests/vcan/run.sh"), "{msg}");
        }
        let shown = BusError::Open(msg).to_string();
        assert!(shown.starts_with("cannot open CAN interface: "), "{shown}");
    }

    #[test]
    fn a_kernel_without_af_can_gives_the_open_error_for_vcan0() {
        if kernel_has_can() {
            eprintln!("skipped: this kernel has AF_CAN");
            return;
        }
        let msg = open_err("vcan0");
        assert!(msg.contains("AF_CAN") && msg.contains("modprobe"), "{msg}");
    }

    #[test]
    fn a_non_can_interface_is_refused() {
        let msg = open_err("lo");
        if kernel_has_can() {
            assert!(msg.contains("not a CAN interface"), "{msg}");
        } else {
            assert!(msg.contains("no CAN support"), "{msg}");
        }
    }

    #[test]
    fn ceil_ms_rounds_up() {
        assert_eq!(ceil_ms(Duration::ZERO), Duration::ZERO);
        assert_eq!(ceil_ms(Duration::from_micros(1)), Duration::from_millis(1));
        assert_eq!(ceil_ms(Duration::from_millis(3)), Duration::from_millis(3));
        assert_eq!(
            ceil_ms(Duration::from_micros(3001)),
            Duration::from_millis(4)
        );
    }

    /// Over a real vcan0 (inside tests/vcan/vm.sh, or a host with vcan): frames cross between two
    /// sockets intact, a socket never receives its own frames, and a timeout returns `None` in time.
    #[test]
    fn vcan0_round_trip_when_available() {
        let (Some(mut a), Some(mut b)) = (vcan0_ready(), vcan0_ready()) else {
            eprintln!("skipped: no usable vcan0 with CAN FD here");
            return;
        };
        for len in [0usize, 1, 8, 12, 16, 20, 24, 32, 48, 64] {
            let data: Vec<u8> = (0..len).map(|i| (i * 7 + len) as u8).collect();
            let f = RawFrame::new(0x100 + len as u16, &data).unwrap();
            a.send(&f).unwrap();
            let got = b.recv_timeout(Duration::from_secs(2)).unwrap();
            assert_eq!(got, Some(f));
        }
        // a sent ten frames; none comes back to a.
        assert_eq!(a.recv_timeout(Duration::from_millis(20)).unwrap(), None);
        let t = Instant::now();
        assert_eq!(b.recv_timeout(Duration::from_millis(30)).unwrap(), None);
        let waited = t.elapsed();
        assert!(waited >= Duration::from_millis(30), "{waited:?}");
        assert!(waited < Duration::from_secs(1), "{waited:?}");
        assert_eq!(b.recv_timeout(Duration::ZERO).unwrap(), None);
    }
}
