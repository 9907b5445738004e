//! SocketCAN transport: a [`Bus`] on a Linux CAN FD interface (`vcan0`, or a real `can0`).
//!
//! Every frame goes out as a CAN FD frame with bit rate switching (BRS) and an 11-bit identifier.
//! The socket keeps the kernel's local loopback on (other sockets on the same host, such as the other
//! HIL process or `candump`, see what this one sends; that is how two processes talk over `vcan0`)
//! and turns off the reception of its own frames, so a [`SocketCanBus`] never receives what it sent.
//! Remote frames and 29-bit identifiers, which the protocol does not use, are skipped. Error frames
//! (`CAN_ERR_FLAG`: controller problems, bus-off, restarts, bus errors; linux/can/error.h) are
//! counted and their error state followed with ctrl-node's bus state machine, and reported in
//! `metrics.json` (`can_errors`). When the interface goes down (`ENETDOWN`) or away (`ENODEV`)
//! the bus does not fail: it drops what it is asked to send, receives nothing, and reopens the
//! interface every [`REOPEN_EVERY`] until it is back (`iface_down` / `reopened` in `can_errors`).

use super::{Bus, BusError};
use can_protocol::RawFrame;
use ctrl_node::can_bus::{BusMonitor, BusReading};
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
/// How often a bus whose interface went down tries to reopen it (ten tries a second: an
/// `ip link set up` is noticed within 100 ms, and a down interface costs one failed open each).
pub const REOPEN_EVERY: Duration = Duration::from_millis(100);

/// linux/can/error.h: error classes in the identifier of an error frame, and the bytes of
/// their details.
mod err {
    pub const TX_TIMEOUT: u32 = 0x001;
    pub const LOSTARB: u32 = 0x002;
    pub const CRTL: u32 = 0x004;
    pub const PROT: u32 = 0x008;
    pub const TRX: u32 = 0x010;
    pub const ACK: u32 = 0x020;
    pub const BUSOFF: u32 = 0x040;
    pub const BUSERROR: u32 = 0x080;
    pub const RESTARTED: u32 = 0x100;
    pub const CNT: u32 = 0x200;
    /// data[1] of a `CRTL` error frame (a bit set, several may be on at once).
    pub const CRTL_RX_OVERFLOW: u8 = 0x01;
    pub const CRTL_TX_OVERFLOW: u8 = 0x02;
    pub const CRTL_RX_WARNING: u8 = 0x04;
    pub const CRTL_TX_WARNING: u8 = 0x08;
    pub const CRTL_RX_PASSIVE: u8 = 0x10;
    pub const CRTL_TX_PASSIVE: u8 = 0x20;
    pub const CRTL_ACTIVE: u8 = 0x40;
    /// Every class above (`CAN_ERR_MASK` covers these and reserved bits).
    pub const ALL: u32 = 0x3FF;
}

/// What the error frames of one interface reported, for `metrics.json`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CanErrorStats {
    /// Error frames received.
    pub error_frames: u64,
    /// `CAN_ERR_BUSOFF`: the controller went bus-off.
    pub bus_off: u64,
    /// `CAN_ERR_RESTARTED`: the controller was restarted after bus-off.
    pub restarted: u64,
    /// Controller problem: a counter reached the warning level (RX or TX).
    pub error_warning: u64,
    /// Controller problem: error-passive (RX or TX).
    pub error_passive: u64,
    /// Controller problem: back to error-active.
    pub back_to_active: u64,
    /// Controller problem: receive buffer overflow.
    pub rx_overflow: u64,
    /// Controller problem: transmit buffer overflow.
    pub tx_overflow: u64,
    /// `CAN_ERR_PROT`: protocol violations (bit, stuff, form errors ...).
    pub protocol_violations: u64,
    /// `CAN_ERR_BUSERROR`: bus errors.
    pub bus_errors: u64,
    /// `CAN_ERR_ACK`: no acknowledge for a sent frame (nobody else on the bus).
    pub no_ack: u64,
    /// `CAN_ERR_LOSTARB`: arbitration lost.
    pub lost_arbitration: u64,
    /// `CAN_ERR_TX_TIMEOUT`.
    pub tx_timeout: u64,
    /// `CAN_ERR_TRX`: transceiver problems.
    pub transceiver: u64,
    /// The interface went down or away (`ENETDOWN`, `ENODEV`, `ENXIO` on a read or write).
    pub iface_down: u64,
    /// Times it was reopened after that.
    pub reopened: u64,
    /// Frames dropped because the interface was down.
    pub dropped_while_down: u64,
}

/// Error frames → counts and the controller's error state.
#[derive(Clone, Copy, Debug, Default)]
pub struct CanErrorTracker {
    /// The counts.
    pub stats: CanErrorStats,
    /// The controller's state as the error frames describe it.
    reading: BusReading,
    monitor: BusMonitor,
}

impl CanErrorTracker {
    /// One error frame: `bits` are the error classes of its identifier (without
    /// `CAN_ERR_FLAG`), `data` its eight bytes.
    pub fn on_error_frame(&mut self, bits: u32, data: &[u8]) {
        let byte = |i: usize| data.get(i).copied().unwrap_or(0);
        let s = &mut self.stats;
        let r = &mut self.reading;
        s.error_frames += 1;
        let count = |n: &mut u64, on: bool| *n += u64::from(on);
        count(&mut s.tx_timeout, bits & err::TX_TIMEOUT != 0);
        count(&mut s.lost_arbitration, bits & err::LOSTARB != 0);
        count(&mut s.protocol_violations, bits & err::PROT != 0);
        count(&mut s.transceiver, bits & err::TRX != 0);
        count(&mut s.no_ack, bits & err::ACK != 0);
        count(&mut s.bus_errors, bits & err::BUSERROR != 0);
        if bits & err::CRTL != 0 {
            let c = byte(1);
            count(&mut s.rx_overflow, c & err::CRTL_RX_OVERFLOW != 0);
            count(&mut s.tx_overflow, c & err::CRTL_TX_OVERFLOW != 0);
            let warning = c & (err::CRTL_RX_WARNING | err::CRTL_TX_WARNING) != 0;
            let passive = c & (err::CRTL_RX_PASSIVE | err::CRTL_TX_PASSIVE) != 0;
            count(&mut s.error_warning, warning);
            count(&mut s.error_passive, passive);
            if c & err::CRTL_ACTIVE != 0 {
                s.back_to_active += 1;
                *r = BusReading::default();
            }
            r.warning |= warning;
            r.passive |= passive;
        }
        if bits & err::BUSOFF != 0 {
            s.bus_off += 1;
            r.bus_off = true;
        }
        if bits & err::RESTARTED != 0 {
            s.restarted += 1;
            *r = BusReading::default();
        }
        if bits & err::CNT != 0 {
            r.tec = u16::from(byte(6));
            r.rec = u16::from(byte(7));
        }
        self.monitor.update(&self.reading);
    }

    /// `can_errors` of `metrics.json`.
    pub fn to_json(&self) -> serde_json::Value {
        let s = &self.stats;
        let c = self.monitor.counts();
        serde_json::json!({
            "error_frames": s.error_frames, "bus_off": s.bus_off, "restarted": s.restarted,
            "error_warning": s.error_warning, "error_passive": s.error_passive,
            "back_to_active": s.back_to_active, "rx_overflow": s.rx_overflow,
            "tx_overflow": s.tx_overflow, "protocol_violations": s.protocol_violations,
            "bus_errors": s.bus_errors, "no_ack": s.no_ack, "lost_arbitration": s.lost_arbitration,
            "tx_timeout": s.tx_timeout, "transceiver": s.transceiver,
            "state": format!("{:?}", self.monitor.state()),
            "tec": self.reading.tec, "rec": self.reading.rec,
            "bus_off_entries": c.bus_offs, "recoveries": c.recoveries,
            "iface_down": s.iface_down, "reopened": s.reopened,
            "dropped_while_down": s.dropped_while_down,
        })
    }
}

/// Whether an I/O error means the interface is down or gone (as opposed to a bad frame or a
/// full queue): `ENETDOWN` (`ip link set IFACE down`), `ENODEV` / `ENXIO` (deleted).
pub fn is_link_down(e: &io::Error) -> bool {
    matches!(e.raw_os_error(), Some(100 | 19 | 6))
}

/// When a bus whose interface went down tries to reopen it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Reopen {
    /// `Some(next try)` while the interface is down.
    next_try: Option<Instant>,
}

impl Reopen {
    /// Whether the interface is down.
    pub fn is_down(&self) -> bool {
        self.next_try.is_some()
    }
    /// The interface went down at `now`: the first try is one [`REOPEN_EVERY`] later.
    pub fn went_down(&mut self, now: Instant) {
        self.next_try = Some(now + REOPEN_EVERY);
    }
    /// Whether to try to reopen at `now`; if so, the next try is one [`REOPEN_EVERY`] later.
    pub fn try_now(&mut self, now: Instant) -> bool {
        match self.next_try {
            Some(t) if now >= t => {
                self.next_try = Some(now + REOPEN_EVERY);
                true
            }
            _ => false,
        }
    }
    /// The interface is back.
    pub fn reopened(&mut self) {
        self.next_try = None;
    }
}

/// A CAN FD raw socket bound to one interface.
pub struct SocketCanBus {
    sock: CanFdSocket,
    iface: String,
    errors: CanErrorTracker,
    reopen: Reopen,
    /// The receive buffer asked for ([`SocketCanBus::set_recv_buffer`]), kept for a reopen.
    rcvbuf_bytes: Option<usize>,
    /// Frames the sockets before a reopen dropped (their counts are gone with them).
    dropped_before: u64,
    /// Receives read the socket's drop count with each frame ([`SocketCanBus::mark_drops`]).
    marks: bool,
    /// The drop count the last frame received came with (reopens included).
    drops_at_last: u64,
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
        // Explicit, though the first two are the kernel's defaults: frames reach the other
        // sockets on this host, never this one; every class of error frame.
        opt("CAN_RAW_LOOPBACK", sock.set_loopback(true))?;
        opt("CAN_RAW_RECV_OWN_MSGS", sock.set_recv_own_msgs(false))?;
        opt("CAN_RAW_ERR_FILTER", sock.set_error_filter(err::ALL))?;
        Ok(Self {
            sock,
            iface: iface.to_owned(),
            errors: CanErrorTracker::default(),
            reopen: Reopen::default(),
            rcvbuf_bytes: None,
            dropped_before: 0,
            marks: false,
            drops_at_last: 0,
        })
    }

    /// Ask the kernel for a receive buffer of `bytes` for this socket (and the ones a reopen
    /// makes), so that a reader that does not get the CPU for a while (a watcher beside
    /// real-time threads) finds its frames queued instead of dropped: `SO_RCVBUFFORCE` where
    /// permitted (root, CAP_NET_ADMIN), else `SO_RCVBUF` up to `net.core.rmem_max`. Returns
    /// what the kernel set, bytes (it doubles the request for its bookkeeping).
    pub fn set_recv_buffer(&mut self, bytes: usize) -> usize {
        self.rcvbuf_bytes = Some(bytes);
        raw_opts::set_rcvbuf(&self.sock, bytes)
    }

    /// Frames the kernel dropped on their way to this socket because its receive buffer was
    /// full (the socket's `sk_drops`, read with `SO_MEMINFO`), reopens included; `None` where
    /// the kernel does not say.
    pub fn dropped(&self) -> Option<u64> {
        raw_opts::drops(&self.sock).map(|d| d + self.dropped_before)
    }

    /// Have every received frame carry the socket's drop count (`SO_RXQ_OVFL`, as candump
    /// reads it), so that a reader knows *where* its gaps are: [`SocketCanBus::drops_at_last`]
    /// after each receive. `false` where the kernel refuses the option.
    pub fn mark_drops(&mut self) -> bool {
        self.marks = raw_opts::set_rxq_ovfl(&self.sock);
        self.marks
    }

    /// With [`SocketCanBus::mark_drops`]: the frames this socket (and those before a reopen)
    /// had dropped when the last received frame was queued. A count that grew since the frame
    /// before says that frames are missing between the two.
    pub fn drops_at_last(&self) -> u64 {
        self.drops_at_last
    }

    /// One frame, within `timeout`: poll(2), then a read (a `recvmsg` with the drop count when
    /// marking).
    fn read_timeout(&mut self, timeout: Duration) -> io::Result<CanAnyFrame> {
        if !self.marks {
            return self.sock.read_frame_timeout(timeout);
        }
        if !raw_opts::readable(&self.sock, timeout)? {
            return Err(ErrorKind::TimedOut.into());
        }
        let (frame, drops) = raw_opts::recv_marked(&self.sock)?;
        // The kernel leaves the message out while the count is 0.
        self.drops_at_last = self.dropped_before + u64::from(drops.unwrap_or(0));
        Ok(frame)
    }

    /// What the error frames reported so far.
    pub fn errors(&self) -> &CanErrorTracker {
        &self.errors
    }

    /// The interface went down: note it, so that sends are dropped and receives wait.
    fn link_down(&mut self, e: &io::Error) {
        if !self.reopen.is_down() {
            eprintln!(
                "{}: interface down ({e}); retrying every {} ms",
                self.iface,
                REOPEN_EVERY.as_millis()
            );
            self.errors.stats.iface_down += 1;
            self.reopen.went_down(Instant::now());
        }
    }

    /// While down: reopens the interface when a try is due; `true` when it is up again.
    fn try_reopen(&mut self) -> bool {
        if !self.reopen.try_now(Instant::now()) {
            return false;
        }
        match Self::open(&self.iface) {
            Ok(fresh) => {
                self.dropped_before += raw_opts::drops(&self.sock).unwrap_or(0);
                self.sock = fresh.sock;
                if let Some(b) = self.rcvbuf_bytes {
                    raw_opts::set_rcvbuf(&self.sock, b);
                }
                if self.marks {
                    self.marks = raw_opts::set_rxq_ovfl(&self.sock);
                }
                self.reopen.reopened();
                self.errors.stats.reopened += 1;
                eprintln!("{}: interface up again", self.iface);
                true
            }
            Err(_) => false,
        }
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
            // The identifier enters the protocol's type here (the socketcan one is 11-bit too).
            Id::Standard(sid) => {
                RawFrame::new(can_protocol::StandardId::new(sid.as_raw())?, data).ok()
            }
            Id::Extended(_) => None,
        }
    }
}

/// The socketcan (embedded-can) form of a protocol identifier.
///
/// # Panics
/// Never: both types hold exactly `0..=0x7FF`.
pub(crate) fn socketcan_id(id: can_protocol::StandardId) -> StandardId {
    StandardId::new(id.as_raw()).expect("both identifier types are 11-bit")
}

/// `d` rounded up to whole milliseconds (poll(2) takes milliseconds; rounding down would turn a
/// sub-millisecond wait into none).
fn ceil_ms(d: Duration) -> Duration {
    let ms = d.as_nanos().div_ceil(1_000_000);
    Duration::from_millis(u64::try_from(ms).unwrap_or(u64::MAX))
}

impl Bus for SocketCanBus {
    fn send(&mut self, frame: &RawFrame) -> Result<(), BusError> {
        let fd = CanFdFrame::with_flags(socketcan_id(frame.id()), frame.data(), FdFlags::BRS)
            .ok_or_else(|| {
                BusError::Io(io::Error::new(
                    ErrorKind::InvalidInput,
                    "payload longer than 64 bytes",
                ))
            })?;
        if self.reopen.is_down() && !self.try_reopen() {
            self.errors.stats.dropped_while_down += 1;
            return Ok(());
        }
        let start = Instant::now();
        loop {
            match self.sock.write_frame(&fd) {
                Ok(()) => return Ok(()),
                Err(e) if is_link_down(&e) => {
                    self.link_down(&e);
                    self.errors.stats.dropped_while_down += 1;
                    return Ok(());
                }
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
            if self.reopen.is_down() && !self.try_reopen() {
                // Down: wait (at most until the next reopen try), receive nothing.
                std::thread::sleep(left.min(REOPEN_EVERY));
                if deadline.is_some_and(|d| Instant::now() >= d) {
                    return Ok(None);
                }
                continue;
            }
            // poll(2) for readability, then read: the thread sleeps in the kernel, no spinning.
            match self.read_timeout(ceil_ms(left)) {
                Ok(CanAnyFrame::Error(e)) => {
                    self.errors.on_error_frame(e.error_bits(), e.data());
                }
                Ok(frame) => {
                    if let Some(raw) = Self::to_raw(&frame) {
                        return Ok(Some(raw));
                    }
                    // A frame the protocol does not use: keep waiting for the rest of the time.
                }
                Err(e) if is_link_down(&e) => self.link_down(&e),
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

    fn report(&self) -> serde_json::Map<String, serde_json::Value> {
        let mut m = serde_json::Map::new();
        m.insert("can_errors".into(), self.errors.to_json());
        m
    }
}

/// The socket options and the marked read the safe wrappers lack.
#[allow(unsafe_code)]
mod raw_opts {
    use socketcan::{CanAnyFrame, CanFdFrame, CanFrame};
    use std::io;
    use std::os::fd::{AsRawFd, BorrowedFd};
    use std::time::Duration;

    fn set_int(fd: BorrowedFd<'_>, name: libc::c_int, v: libc::c_int) -> bool {
        // SAFETY: `fd` is an open socket for the borrow's lifetime; the option value is a
        // c_int that lives across the call, and its size is passed with it.
        unsafe {
            libc::setsockopt(
                fd.as_raw_fd(),
                libc::SOL_SOCKET,
                name,
                std::ptr::addr_of!(v).cast(),
                std::mem::size_of::<libc::c_int>() as libc::socklen_t,
            ) == 0
        }
    }

    fn get_ints<const N: usize>(fd: BorrowedFd<'_>, name: libc::c_int) -> Option<[u32; N]> {
        let mut v = [0u32; N];
        let mut len = std::mem::size_of_val(&v) as libc::socklen_t;
        // SAFETY: `fd` is an open socket; the kernel writes at most `len` bytes into `v`,
        // which is that large, and sets `len` to what it wrote.
        let rc = unsafe {
            libc::getsockopt(
                fd.as_raw_fd(),
                libc::SOL_SOCKET,
                name,
                v.as_mut_ptr().cast(),
                &mut len,
            )
        };
        (rc == 0).then_some(v)
    }

    /// `SO_RCVBUFFORCE`, else `SO_RCVBUF`; what the kernel then has, bytes.
    pub(super) fn set_rcvbuf(sock: &impl std::os::fd::AsFd, bytes: usize) -> usize {
        let fd = sock.as_fd();
        let v = libc::c_int::try_from(bytes).unwrap_or(libc::c_int::MAX);
        if !set_int(fd, libc::SO_RCVBUFFORCE, v) {
            set_int(fd, libc::SO_RCVBUF, v);
        }
        get_ints::<1>(fd, libc::SO_RCVBUF).map_or(0, |[b]| b as usize)
    }

    /// `SO_RXQ_OVFL` on: every frame read with [`recv_marked`] carries the drop count.
    pub(super) fn set_rxq_ovfl(sock: &impl std::os::fd::AsFd) -> bool {
        set_int(sock.as_fd(), libc::SO_RXQ_OVFL, 1)
    }

    /// Whether `sock` has a frame to read within `timeout` (poll(2); a signal counts as none).
    pub(super) fn readable(sock: &impl std::os::fd::AsFd, timeout: Duration) -> io::Result<bool> {
        let mut p = libc::pollfd {
            fd: sock.as_fd().as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        let ms = libc::c_int::try_from(timeout.as_millis()).unwrap_or(libc::c_int::MAX);
        // SAFETY: one valid pollfd, and its count, 1.
        match unsafe { libc::poll(&mut p, 1, ms) } {
            n if n > 0 => Ok(true),
            0 => Ok(false),
            _ => {
                let e = io::Error::last_os_error();
                if e.kind() == io::ErrorKind::Interrupted {
                    Ok(false)
                } else {
                    Err(e)
                }
            }
        }
    }

    /// Read one frame with `recvmsg(2)`, and the socket's drop count at the time the frame was
    /// queued (the `SO_RXQ_OVFL` control message; `None` if the kernel sent none, which it does
    /// while the count is 0).
    pub(super) fn recv_marked(
        sock: &impl std::os::fd::AsFd,
    ) -> io::Result<(CanAnyFrame, Option<u32>)> {
        // SAFETY: canfd_frame is plain old data; all zeros is a valid value.
        let mut frame: libc::canfd_frame = unsafe { std::mem::zeroed() };
        let mut iov = libc::iovec {
            iov_base: std::ptr::addr_of_mut!(frame).cast(),
            iov_len: std::mem::size_of::<libc::canfd_frame>(),
        };
        // Room for one u32 control message and then some, aligned as cmsghdr wants.
        let mut ctrl = [0u64; 8];
        // SAFETY: msghdr is plain old data; all zeros is a valid (empty) value.
        let mut msg: libc::msghdr = unsafe { std::mem::zeroed() };
        msg.msg_iov = &mut iov;
        msg.msg_iovlen = 1;
        msg.msg_control = ctrl.as_mut_ptr().cast();
        msg.msg_controllen = std::mem::size_of_val(&ctrl) as _;
        // SAFETY: msg points at the iovec and control buffer above, which outlive the call and
        // whose lengths are given; the kernel writes at most that much into them.
        let n = unsafe { libc::recvmsg(sock.as_fd().as_raw_fd(), &mut msg, 0) };
        if n < 0 {
            return Err(io::Error::last_os_error());
        }
        let mut drops = None;
        // SAFETY: the CMSG_* walk stays inside msg_control/msg_controllen as the kernel set
        // them; SO_RXQ_OVFL's payload is one u32 (read unaligned).
        unsafe {
            let mut c = libc::CMSG_FIRSTHDR(&msg);
            while !c.is_null() {
                if (*c).cmsg_level == libc::SOL_SOCKET && (*c).cmsg_type == libc::SO_RXQ_OVFL {
                    drops = Some(std::ptr::read_unaligned(libc::CMSG_DATA(c).cast::<u32>()));
                }
                c = libc::CMSG_NXTHDR(&msg, c);
            }
        }
        let frame = match n as usize {
            CANFD_MTU => CanFdFrame::from(frame).into(),
            CAN_MTU => {
                // SAFETY: can_frame is plain old data and its 16 bytes are canfd_frame's first
                // 16 (identifier, length, flags, reserved, data[0..8]).
                let classic: libc::can_frame =
                    unsafe { std::ptr::read_unaligned(std::ptr::addr_of!(frame).cast()) };
                CanFrame::from(classic).into()
            }
            _ => return Err(io::ErrorKind::InvalidData.into()),
        };
        Ok((frame, drops))
    }

    /// `CAN_MTU` and `CANFD_MTU`: the bytes a read of a classic and of a CAN FD frame gives.
    const CAN_MTU: usize = std::mem::size_of::<libc::can_frame>();
    const CANFD_MTU: usize = std::mem::size_of::<libc::canfd_frame>();

    /// The socket's drop counter (`SO_MEMINFO`, `SK_MEMINFO_DROPS`).
    pub(super) fn drops(sock: &impl std::os::fd::AsFd) -> Option<u64> {
        // SK_MEMINFO_DROPS is the last of the nine counters (include/uapi/linux/sock_diag.h).
        get_ints::<9>(sock.as_fd(), libc::SO_MEMINFO)
            .map(|m| u64::from(m[libc::SK_MEMINFO_DROPS as usize]))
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
    fn error_frames_are_counted_and_followed_to_bus_off_and_back() {
        let mut t = CanErrorTracker::default();
        // A controller problem with two flags at once (linux/can/error.h: data[1] is a bit set)
        // and the counters (data[6], data[7]).
        let warn = [
            0,
            err::CRTL_RX_WARNING | err::CRTL_TX_WARNING,
            0,
            0,
            0,
            0,
            97,
            12,
        ];
        t.on_error_frame(err::CRTL | err::CNT, &warn);
        assert_eq!(t.stats.error_warning, 1);
        let j = t.to_json();
        assert_eq!(j["state"], "Warning");
        assert_eq!((j["tec"].as_u64(), j["rec"].as_u64()), (Some(97), Some(12)));
        t.on_error_frame(err::CRTL, &[0, err::CRTL_TX_PASSIVE, 0, 0, 0, 0, 0, 0]);
        t.on_error_frame(err::BUSOFF, &[0; 8]);
        assert_eq!(t.to_json()["state"], "BusOff");
        t.on_error_frame(err::RESTARTED, &[0; 8]);
        t.on_error_frame(err::PROT | err::BUSERROR | err::ACK, &[0; 8]);
        t.on_error_frame(
            err::CRTL,
            &[
                0,
                err::CRTL_RX_OVERFLOW | err::CRTL_ACTIVE,
                0,
                0,
                0,
                0,
                0,
                0,
            ],
        );
        let s = t.stats;
        assert_eq!(
            (
                s.error_frames,
                s.error_passive,
                s.bus_off,
                s.restarted,
                s.back_to_active
            ),
            (6, 1, 1, 1, 1)
        );
        assert_eq!(
            (s.protocol_violations, s.bus_errors, s.no_ack, s.rx_overflow),
            (1, 1, 1, 1)
        );
        let j = t.to_json();
        assert_eq!(j["state"], "ErrorActive");
        assert_eq!(
            (j["bus_off_entries"].as_u64(), j["recoveries"].as_u64()),
            (Some(1), Some(1))
        );
    }

    #[test]
    fn link_down_errors_and_the_reopen_schedule() {
        let os = io::Error::from_raw_os_error;
        assert!(is_link_down(&os(100)), "ENETDOWN");
        assert!(is_link_down(&os(19)), "ENODEV");
        assert!(
            !is_link_down(&os(ENOBUFS)),
            "a full queue is not a down link"
        );
        assert!(!is_link_down(&io::Error::new(ErrorKind::InvalidInput, "x")));
        let t0 = Instant::now();
        let mut r = Reopen::default();
        assert!(!r.is_down() && !r.try_now(t0));
        r.went_down(t0);
        assert!(r.is_down());
        assert!(
            !r.try_now(t0 + REOPEN_EVERY / 2),
            "not before the first period"
        );
        assert!(r.try_now(t0 + REOPEN_EVERY));
        assert!(
            !r.try_now(t0 + REOPEN_EVERY + REOPEN_EVERY / 2),
            "one try per period"
        );
        assert!(r.try_now(t0 + REOPEN_EVERY * 2));
        r.reopened();
        assert!(!r.is_down() && !r.try_now(t0 + REOPEN_EVERY * 10));
    }

    /// Over a real vcan0 where this process may change it (root; inside tests/vcan/vm.sh): the
    /// bus survives `ip link set vcan0 down` and `up` — sends are dropped and counted, receives
    /// time out, and after `up` frames cross again.
    #[test]
    fn vcan0_down_and_up_when_available() {
        let (Some(mut a), Some(mut b)) = (vcan0_ready(), vcan0_ready()) else {
            eprintln!("skipped: no usable vcan0 with CAN FD here");
            return;
        };
        let ip = |state: &str| {
            std::process::Command::new("ip")
                .args(["link", "set", "vcan0", state])
                .status()
                .is_ok_and(|s| s.success())
        };
        if !ip("down") {
            eprintln!("skipped: cannot change vcan0 (not root?)");
            return;
        }
        let f = RawFrame::new(can_protocol::StandardId::new(0x123).unwrap(), &[1, 2, 3]).unwrap();
        let sent = a.send(&f);
        let got = b.recv_timeout(Duration::from_millis(300));
        assert!(ip("up"), "ip link set vcan0 up");
        assert!(sent.is_ok(), "send on a down interface: {sent:?}");
        assert!(
            matches!(got, Ok(None)),
            "receive on a down interface: {got:?}"
        );
        assert!(a.errors().stats.iface_down >= 1 || a.errors().stats.dropped_while_down >= 1);
        // Back up: within a few reopen periods frames cross again.
        let t = Instant::now();
        let mut crossed = false;
        while t.elapsed() < Duration::from_secs(3) && !crossed {
            a.send(&f).unwrap();
            crossed = b.recv_timeout(Duration::from_millis(50)).unwrap() == Some(f);
        }
        assert!(crossed, "no frame after the interface came back");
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
            let f = RawFrame::new(
                can_protocol::StandardId::new(0x100 + len as u16).unwrap(),
                &data,
            )
            .unwrap();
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
