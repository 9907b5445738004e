//! `host-hil`: the plant simulator and the HIL session.
pub mod acceptance;
pub mod bus;
pub mod campaign;
pub mod candump;
pub mod decode;
pub mod inject;
pub mod link;
pub mod monitor;
pub mod output;
pub mod plant;
pub mod plots;
pub mod qemu;
pub mod replay;
pub mod report;
pub mod session;
pub mod sil;
pub mod transport;
