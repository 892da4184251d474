//! The local cluster's processes, one module per subcommand: `tender world-server`, `tender agent`,
//! `tender record` (a live recording), `tender view` (a live view for Foxglove) and `tender cluster up|status|down` (the supervisor). The loops they run
//! live in `tender-runtime`; these modules parse flags and print results.

pub mod agent;
pub mod record;
pub mod supervise;
pub mod view;
pub mod world_server;

/// Which agent processes drive a cluster's worlds (`tender cluster up`, `tender soak`, `tender bench ipc`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum AgentLayout {
    /// A worker agent and a station agent (`--role worker`, `--role station`).
    Roles,
    /// One agent for the whole team (`--role team`): on two cores, with the world-server's `--pipeline`
    /// and `--wake-up spin:200`, the fastest cluster `tender bench ipc` measured (docs/runtime.md).
    Team,
}

impl AgentLayout {
    /// Each agent process: its `tender agent --role` value and its name in reports.
    pub fn processes(self) -> &'static [(&'static str, &'static str)] {
        match self {
            AgentLayout::Roles => &[("worker", "worker-agent"), ("station", "station-agent")],
            AgentLayout::Team => &[("team", "team-agent")],
        }
    }
}

impl std::fmt::Display for AgentLayout {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            AgentLayout::Roles => "roles",
            AgentLayout::Team => "team",
        })
    }
}
