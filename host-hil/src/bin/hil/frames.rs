//! `hil frames`: the CAN frame table, or one frame's identifier.

use anyhow::{bail, Result};

#[derive(clap::Args)]
pub(crate) struct FramesArgs {
    /// Print only this frame's identifier (three hex digits), e.g. --id TorqueCmd.
    #[arg(long)]
    id: Option<String>,
}

pub(crate) fn cmd(a: FramesArgs) -> Result<()> {
    use host_hil::tools::frame_table;
    match a.id {
        Some(name) => match frame_table::by_name(&name) {
            Some(k) => println!("{}", frame_table::id_hex(k)),
            None => bail!("no frame named {name:?} (hil frames lists them)"),
        },
        None => print!("{}", frame_table::table()),
    }
    Ok(())
}
