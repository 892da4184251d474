//! The local cluster's processes, one module per subcommand: `tender world-server`, `tender agent`,
//! `tender record` (a live recording), `tender view` (a live view for Foxglove) and `tender cluster up|status|down` (the supervisor). The loops they run
//! live in `tender-runtime`; these modules parse flags and print results.

pub mod agent;
pub mod record;
pub mod supervise;
pub mod view;
pub mod world_server;
