//! `host-hil`: the plant simulator and the HIL session.
pub mod bus;
pub mod plant;
pub mod session;
pub mod plots;
pub mod output;
pub mod link;
pub mod sil;
pub mod report;
pub mod transport;
