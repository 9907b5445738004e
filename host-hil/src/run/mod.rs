//! One run and what it leaves behind: the session loop and its scenario ([`session`]), a case
//! written to its folder ([`case`], [`output`], [`diskspace`]), the checks before it starts
//! ([`validate`]), the acceptance thresholds it is judged by ([`acceptance`]), its figures and
//! tables ([`plots`], [`report`], [`display`]) and a stop on a signal ([`interrupt`]).

pub mod acceptance;
pub mod case;
pub mod diskspace;
pub mod display;
pub mod interrupt;
pub mod output;
pub mod plots;
pub mod report;
pub mod session;
pub mod validate;
