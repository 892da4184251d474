//! Planners: everything that turns a world's state into one (linear, angular) action per agent, behind the
//! one [`Planner`] interface that heuristics, baselines and learned policies share.

use glam::Vec2;

pub mod bcd;
pub mod control;
mod follow;
pub mod greedy;
pub mod grid;
pub mod mixed;
pub mod mobile_bcd;
pub mod mobile_mstc;
pub mod mop_up;
pub mod mstc;
pub mod nav;
pub mod reach;
pub mod route;
pub mod static_mstc;
pub mod stc;
pub mod world_grid;

pub use greedy::GreedyPlanner;
pub use mobile_bcd::MobileBcd;
pub use mobile_mstc::MobileMstc;
pub use static_mstc::StaticMstc;
use tender_world::{Action, Role, World};

/// Drives every agent of a world (workers, then stations), one step at a time.
pub trait Planner: Send {
    /// Short name, as given to `--planner`.
    fn name(&self) -> &'static str;
    /// Called after every `World::reset`, before the first `act`.
    fn reset(&mut self, world: &World);
    /// Writes one action per agent into `actions` (length `world.agent_count()`).
    fn act(&mut self, world: &World, actions: &mut [Action]);
    /// From now on, plan only `role`'s agents: `act` writes their actions (exactly the ones it writes for
    /// them when planning the whole team) and may leave the other role's entries as they were. An agent
    /// process of one role calls it, so the team's planning is not done twice. Planners whose roles cannot
    /// be planned apart keep planning the whole team (the default).
    fn plan_only(&mut self, _role: Role) {}
    /// Wait events so far (wait-and-move planners), for reports.
    fn waits(&self) -> u32 {
        0
    }
    /// `Some(reason)` once the planner has done all it can and the rest of the area is beyond it (e.g. out of
    /// reach of a station that never moves): the run ends there, as infeasible for this planner.
    fn give_up(&self, _world: &World) -> Option<String> {
        None
    }
    /// The paths the planner intends each worker to follow from now on, as `(worker, points)`; empty for
    /// planners without explicit paths.
    fn planned_paths(&self) -> Vec<(usize, Vec<Vec2>)> {
        Vec::new()
    }
}

/// Steps between the runners' questions whether a planner gives up ([`Planner::give_up`]).
pub const GIVE_UP_CHECK_STEPS: u32 = 10;

/// Planner names accepted by [`planner_by_name`].
pub const PLANNER_NAMES: [&str; 4] = ["greedy", "mobile-bcd", "static-mstc", "mobile-mstc"];

/// Builds a planner by name, or says which names exist.
pub fn planner_by_name(name: &str) -> Result<Box<dyn Planner>, String> {
    match name {
        "greedy" => Ok(Box::new(GreedyPlanner::default())),
        "mobile-bcd" => Ok(Box::new(MobileBcd::default())),
        "mobile-mstc" => Ok(Box::new(MobileMstc::default())),
        "static-mstc" => Ok(Box::new(StaticMstc::default())),
        other => Err(format!(
            "unknown planner `{other}`; available: {}",
            PLANNER_NAMES.join(", ")
        )),
    }
}
