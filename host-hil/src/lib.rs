//! `host-hil`: the plant simulator and the HIL session.
//!
//! - [`sim`]: the plant and its sensors;
//! - [`bus`]: the buses (in-process, SocketCAN, the QEMU firmware's UART);
//! - [`link`]: the plant's side of the link to its controller, transports, fault injection,
//!   the host node, real time;
//! - [`run`]: one session, its files, acceptance and figures;
//! - [`campaign`]: studies over many runs or one long one (campaign, soak);
//! - [`tools`]: decode, replay, monitor, check, the frame table.
pub mod bus;
pub mod campaign;
pub mod link;
pub mod run;
pub mod sim;
pub mod tools;
