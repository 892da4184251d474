//! `tender bench ...`: throughput figures, one module per benchmark. Each prints a markdown table; compare
//! figures as ratios from one run (the machine is shared and noisy).

pub mod ipc;
pub mod nn;
pub mod plan;
pub mod world;
