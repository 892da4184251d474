//! Imitation experts ([`crate::poca::Hyperparameters::imitation_expert`]): what a rule planner would do on
//! the states the training worlds are in, written as labels for the actors' imitation term, and which of
//! those labels count. A label that does not count is [`NO_LABEL`]; the loss skips it.

use tender_agents::{GreedyPlanner, Planner};
use tender_world::observe::PERCEPTION_SIZE;
use tender_world::{Action, World};

use crate::nets::{ACTIONS, ActionMapping};

/// The label of an agent the expert says nothing about (the imitation term skips it).
pub const NO_LABEL: f32 = f32::NAN;

/// The expert that labels a worker only when greedy's target for it lies inside the worker's perception
/// image: greedy's workers pick the nearest uncovered ground of the whole map, which a worker does not see
/// (imitating them everywhere collapsed a campus run, `docs/learning.md`), but a target inside the
/// perception image is something the worker sees. Its stations are greedy's, always labelled.
pub const GREEDY_IN_VIEW: &str = "greedy-in-view";

/// Every accepted expert name: the planners, and [`GREEDY_IN_VIEW`].
pub fn expert_names() -> Vec<&'static str> {
    let mut names = tender_agents::PLANNER_NAMES.to_vec();
    names.push(GREEDY_IN_VIEW);
    names
}

enum Kind {
    /// Any planner, every agent labelled.
    Planner(Box<dyn Planner>),
    /// [`GREEDY_IN_VIEW`].
    GreedyInView(Box<GreedyPlanner>),
}

/// One world's expert.
pub struct Expert {
    kind: Kind,
    /// Labels only on states whose coverage is at least this
    /// ([`crate::poca::Hyperparameters::imitation_from_coverage`]).
    from_coverage: f32,
}

impl Expert {
    /// The expert named `name` (one of [`expert_names`]), labelling from coverage `from_coverage` on.
    pub fn new(name: &str, from_coverage: f32) -> Result<Self, String> {
        let kind = if name == GREEDY_IN_VIEW {
            Kind::GreedyInView(Box::default())
        } else {
            Kind::Planner(tender_agents::planner_by_name(name)?)
        };
        Ok(Self {
            kind,
            from_coverage,
        })
    }

    /// Called after every reset of its world, before the first [`Expert::label`].
    pub fn reset(&mut self, world: &World) {
        match &mut self.kind {
            Kind::Planner(planner) => planner.reset(world),
            Kind::GreedyInView(greedy) => greedy.reset(world),
        }
    }

    /// Writes the expert's action for every agent of `world` into `out` (`[agent][ACTIONS]`, raw units
    /// through `mapping`'s inverse), or [`NO_LABEL`] where the label does not count. Below
    /// `from_coverage` the expert is not asked at all.
    pub fn label(&mut self, world: &World, mapping: ActionMapping, out: &mut [f32]) {
        if world.coverage() < f64::from(self.from_coverage) {
            out.fill(NO_LABEL);
            return;
        }
        let mut actions: Vec<Action> = vec![[0.0; 2]; world.agent_count()];
        match &mut self.kind {
            Kind::Planner(planner) => planner.act(world, &mut actions),
            Kind::GreedyInView(greedy) => greedy.act(world, &mut actions),
        }
        for (pair, action) in out.chunks_exact_mut(ACTIONS).zip(&actions) {
            pair[0] = mapping.invert(action[0]);
            pair[1] = mapping.invert(action[1]);
        }
        if let Kind::GreedyInView(greedy) = &self.kind {
            for worker in 0..world.worker_count() {
                if !worker_target_in_view(world, greedy, worker) {
                    out[worker * ACTIONS..(worker + 1) * ACTIONS].fill(NO_LABEL);
                }
            }
        }
    }
}

/// Whether greedy's target for `worker` is uncovered ground inside the worker's perception image (not a
/// station: an exhausted or docked worker gets no label).
fn worker_target_in_view(world: &World, greedy: &GreedyPlanner, worker: usize) -> bool {
    if world.is_exhausted(worker) || world.docked_on(worker).is_some() {
        return false;
    }
    let Some(goal) = greedy.worker_goal(worker) else {
        return false;
    };
    // The image is centred on the worker and rotated with it (`tender_world::observe`): half its side ahead,
    // behind, left and right.
    let half = PERCEPTION_SIZE as f32 / 2.0 * world.scenario().observation.perception_resolution;
    let offset = goal - world.position(worker);
    let (sin, cos) = world.heading(worker).sin_cos();
    let forward = offset.x * cos + offset.y * sin;
    let left = -offset.x * sin + offset.y * cos;
    forward.abs() <= half && left.abs() <= half
}
