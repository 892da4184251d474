//! Learning for Tender: a small layer library on faer ([`nn`]), the MA-POCA networks ([`nets`]), the
//! training algorithm read top to bottom ([`poca`]), checkpoints ([`checkpoint`]), and the learned planner
//! that runs trained actors behind the common planner interface ([`planner`]).

// Per-role arrays (`[worker, station]`) are walked in lockstep by role index throughout.

pub mod central;
pub mod checkpoint;
pub mod episodes;
pub mod nets;
pub mod nn;
pub mod planner;
pub mod poca;

pub use checkpoint::{Checkpoint, CheckpointError};
pub use planner::LearnedPlanner;
pub use poca::{Hyperparameters, Networks, Trainer};
