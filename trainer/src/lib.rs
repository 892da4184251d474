//! Learning for Tender: a small layer library on faer ([`nn`]), the MA-POCA networks ([`nets`]), the
//! training algorithm read top to bottom ([`poca`]) with its data layout ([`team`]), training worlds
//! ([`rollout`]), episode rules ([`episodes`]) and two-core plumbing ([`parallel`]) beside it, the
//! centralized-PPO ablation ([`central`]), checkpoints ([`checkpoint`]), and the learned planner that runs
//! trained actors behind the common planner interface ([`planner`]). Per-role arrays are indexed by
//! `Role::index` (workers 0, stations 1).

pub mod central;
pub mod checkpoint;
pub mod episodes;
pub mod expert;
pub mod follow;
pub mod nets;
pub mod nn;
pub mod parallel;
pub mod planner;
pub mod poca;
pub mod rollout;
pub mod team;

pub use checkpoint::{Checkpoint, CheckpointError};
pub use planner::LearnedPlanner;
pub use poca::{Hyperparameters, Networks, Trainer};
