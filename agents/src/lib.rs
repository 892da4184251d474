//! Planners: everything that turns a world's state into one (linear, angular) action per agent, behind the
//! one [`Planner`] interface that heuristics, baselines and learned policies share.

pub mod control;
pub mod greedy;
pub mod grid;
pub mod mstc;
pub mod nav;
pub mod stc;

pub use greedy::GreedyPlanner;
use tender_world::{Action, World};

/// Drives every agent of a world (workers, then stations), one step at a time.
pub trait Planner: Send {
    /// Short name, as given to `--planner`.
    fn name(&self) -> &'static str;
    /// Called after every `World::reset`, before the first `act`.
    fn reset(&mut self, world: &World);
    /// Writes one action per agent into `actions` (length `world.agent_count()`).
    fn act(&mut self, world: &World, actions: &mut [Action]);
}

/// Planner names accepted by [`planner_by_name`].
pub const PLANNER_NAMES: [&str; 1] = ["greedy"];

/// Builds a planner by name, or says which names exist.
pub fn planner_by_name(name: &str) -> Result<Box<dyn Planner>, String> {
    match name {
        "greedy" => Ok(Box::new(GreedyPlanner::default())),
        other => Err(format!(
            "unknown planner `{other}`; available: {}",
            PLANNER_NAMES.join(", ")
        )),
    }
}
