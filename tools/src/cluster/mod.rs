//! The local cluster's processes, one module per subcommand: `tender world-server`, `tender agent`,
//! `tender record` (a live recording) and `tender cluster up|status|down` (the supervisor). The loops they run
//! live in `tender-runtime`; these modules parse flags and print results.

pub mod agent;
pub mod record;
pub mod supervise;
pub mod world_server;
