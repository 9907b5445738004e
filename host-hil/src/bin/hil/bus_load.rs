//! `hil bus-load`: the worst-case CAN FD bus load of one cycle.

use anyhow::Result;

pub(crate) fn cmd() -> Result<()> {
    host_hil::run::report::print_bus_load();
    Ok(())
}
