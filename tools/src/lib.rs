//! The `tender` command's subcommands as a library: one module per subcommand (the binary, `main.rs`, only
//! parses the command line and dispatches), plus what several share. Being a library also lets the fuzz
//! targets (`fuzz/`, [`fuzz`]) call the readers the commands use.

pub mod bench;
pub mod cluster;
pub mod curves;
pub mod distributed;
pub mod eval;
pub mod fuzz;
pub mod generate;
pub mod plan;
pub mod planners;
pub mod recording;
pub mod render;
pub mod replay;
pub mod run;
pub mod scene;
pub mod select;
pub mod soak;
pub mod train;
pub mod train_config;

use anyhow::Result;
use clap::ValueEnum;
use tender_world::EnergyMode;

#[derive(Clone, Copy, ValueEnum)]
pub enum EnergyArg {
    Hard,
    Soft,
}

impl EnergyArg {
    pub fn mode(self) -> EnergyMode {
        match self {
            EnergyArg::Hard => EnergyMode::Hard,
            EnergyArg::Soft => EnergyMode::Soft,
        }
    }
}

/// [`tender_world::files::write_atomically`], with the path in the error.
pub fn write_atomically(path: &std::path::Path, bytes: &[u8]) -> Result<()> {
    tender_world::files::write_atomically(path, bytes)
        .map_err(|e| anyhow::anyhow!("{}: cannot write: {e}", path.display()))
}
