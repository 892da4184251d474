//! `tender agent`: drives one role's agents of a cluster (or the whole team) with a planner (the loop
//! itself is `tender_runtime::agent`).

use std::time::Duration;

use anyhow::Result;
use tender_runtime::agent::{self, AgentConfig};
use tender_world::Role;

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum RoleArg {
    Worker,
    Station,
    /// Both roles: one process answers for the whole team.
    Team,
}

#[derive(clap::Args)]
pub struct AgentArgs {
    /// Which agents this process drives.
    #[arg(long, value_enum)]
    role: RoleArg,
    /// The planner; `learned` without `--checkpoint` loads the shipped policy of the scenario the
    /// world-server publishes.
    #[command(flatten)]
    planner: crate::planners::PlannerArgs,
    /// Cluster name.
    #[arg(long)]
    cluster: String,
    /// Exit after this many seconds without a state from the world-server (default: wait forever).
    #[arg(long)]
    idle_exit: Option<f64>,
    /// The protocol version to speak (default: this build's). Only for testing how a world-server and an
    /// agent of different builds refuse each other.
    #[arg(long, hide = true)]
    protocol_version: Option<u32>,
    /// How the agent sleeps while it waits for the next state: `event`, `waitset` or `spin:US` (poll for
    /// up to US microseconds, then sleep on the event). `tender bench ipc` measures them (docs/runtime.md).
    #[arg(long, default_value_t = tender_runtime::WakeUp::default())]
    wake_up: tender_runtime::WakeUp,
}

pub fn run(args: AgentArgs) -> Result<()> {
    // The same rule as `tender run` and `tender eval`: `learned` takes --checkpoint, or else the shipped
    // policy of the scenario the server publishes (known only once attached, so checked there).
    args.planner.check_name()?;
    let config = AgentConfig {
        cluster: args.cluster,
        roles: match args.role {
            RoleArg::Worker => vec![Role::Worker],
            RoleArg::Station => vec![Role::Station],
            RoleArg::Team => Role::ALL.to_vec(),
        },
        idle_exit: args.idle_exit.map(Duration::from_secs_f64),
        protocol_version: args
            .protocol_version
            .unwrap_or(tender_runtime::PROTOCOL_VERSION),
        wake_up: args.wake_up,
    };
    let stats = agent::run(&config, |scenario| {
        args.planner.make(scenario).map_err(|e| format!("{e:#}"))
    })?;
    let active = stats.active.as_secs_f64();
    println!(
        "agent: answered {} steps, rejected {} state samples | busy answering {:.0}% of {active:.2} s (the rest \
         waiting for the server)",
        stats.answered,
        stats.rejected,
        100.0 * stats.busy.as_secs_f64() / active.max(1e-9)
    );
    Ok(())
}
