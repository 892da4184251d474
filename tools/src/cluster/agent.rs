//! `tender agent`: drives one role's agents of a cluster with a planner (the loop itself is
//! `tender_runtime::agent`).

use std::time::Duration;

use anyhow::{Result, bail};
use tender_agents::planner_by_name;
use tender_runtime::agent::{self, AgentConfig};
use tender_world::Role;

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum RoleArg {
    Worker,
    Station,
}

#[derive(clap::Args)]
pub struct AgentArgs {
    /// Which agents this process drives.
    #[arg(long, value_enum)]
    role: RoleArg,
    /// Planner: greedy, mobile-bcd, static-mstc, mobile-mstc, learned.
    #[arg(long, default_value = "greedy")]
    planner: String,
    /// Policy file for `--planner learned` (default: the shipped `policies/<scenario>.tck` of the scenario the
    /// world-server publishes, as in `tender run` and `tender eval`).
    #[arg(long)]
    checkpoint: Option<std::path::PathBuf>,
    /// Cluster name.
    #[arg(long)]
    cluster: String,
    /// Exit after this many seconds without a state from the world-server (default: wait forever).
    #[arg(long)]
    idle_exit: Option<f64>,
}

pub fn run(args: AgentArgs) -> Result<()> {
    // The same rule as `tender run` and `tender eval`: `learned` takes --checkpoint, or else the shipped
    // policy of the scenario the server publishes (known only once attached, so checked there).
    if args.planner != "learned" {
        if args.checkpoint.is_some() {
            bail!(
                "--checkpoint is only for `--planner learned` (got `{}`)",
                args.planner
            );
        }
        planner_by_name(&args.planner).map_err(|e| anyhow::anyhow!("--planner: {e}, learned"))?;
    }
    let config = AgentConfig {
        cluster: args.cluster,
        role: match args.role {
            RoleArg::Worker => Role::Worker,
            RoleArg::Station => Role::Station,
        },
        idle_exit: args.idle_exit.map(Duration::from_secs_f64),
    };
    let stats = agent::run(&config, |scenario| {
        crate::planners::make(&args.planner, args.checkpoint.as_deref(), scenario)
            .map_err(|e| format!("{e:#}"))
    })?;
    println!(
        "agent: answered {} steps, rejected {} state samples",
        stats.answered, stats.rejected
    );
    Ok(())
}
