//! The learned planner: trained actors behind the common [`Planner`] interface, acting deterministically
//! (the Gaussian mean, mapped to the environment's range as in training) once every decision period and
//! holding the action in between, as in training (`crate::episodes`). A world step whose count is a multiple
//! of the period is a decision, so every process that mirrors a world (the runtime's agents, recorders)
//! decides on the same steps. Inference reuses its buffers: no allocation per step once the first step has
//! sized them.

use std::path::Path;

use tender_agents::Planner;
use tender_world::{Action, ObservationOptions, Role, World};

use crate::checkpoint::{Checkpoint, CheckpointError};
use crate::nets::{ActionMapping, Actor, ActorCache};
use crate::poca::{Hyperparameters, Networks, Team};

/// How trained actors act: the decision period, the action mapping and the observation they were trained
/// with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Acting {
    pub decision_period: u32,
    pub mapping: ActionMapping,
    pub observation: ObservationOptions,
}

impl Acting {
    pub fn of(hyper: &Hyperparameters) -> Acting {
        Acting {
            decision_period: hyper.decision_period.max(1),
            mapping: hyper.action_mapping,
            observation: hyper.observation_options(),
        }
    }
}

#[derive(Clone)]
pub struct LearnedPlanner {
    actors: [Actor; 2],
    acting: Acting,
    caches: [ActorCache; 2],
    obs: [Vec<f32>; 2],
    actions: [Vec<Action>; 2],
    /// The actions of the last decision, held until the next one.
    held: Vec<Action>,
    /// Plan only this role ([`Planner::plan_only`]): each role has its own actor, on its own observations.
    only: Option<Role>,
    /// Scenario the checkpoint was trained on (for reports).
    pub trained_on: String,
}

impl LearnedPlanner {
    pub fn new(actors: [Actor; 2], acting: Acting, trained_on: String) -> LearnedPlanner {
        LearnedPlanner {
            actors,
            acting,
            caches: Default::default(),
            obs: Default::default(),
            actions: Default::default(),
            held: Vec::new(),
            only: None,
            trained_on,
        }
    }

    /// Loads the actors of a policy or training checkpoint, with the decision period and action mapping
    /// its header records (a checkpoint from before they were recorded: a decision every step, `clamp3`).
    pub fn from_checkpoint(path: &Path) -> Result<LearnedPlanner, CheckpointError> {
        Self::from_loaded(&Checkpoint::read(path)?)
    }

    /// [`LearnedPlanner::from_checkpoint`] on a checkpoint already read.
    pub fn from_loaded(checkpoint: &Checkpoint) -> Result<LearnedPlanner, CheckpointError> {
        Ok(LearnedPlanner::new(
            load_actors(checkpoint)?,
            checkpoint.header.acting(),
            checkpoint.header.scenario.clone(),
        ))
    }

    pub fn acting(&self) -> Acting {
        self.acting
    }
}

impl Planner for LearnedPlanner {
    fn name(&self) -> &'static str {
        "learned"
    }
    fn plan_only(&mut self, role: Role) {
        self.only = Some(role);
    }

    fn reset(&mut self, _world: &World) {
        self.held.clear();
    }
    fn act(&mut self, world: &World, actions: &mut [Action]) {
        let decides = world.steps().is_multiple_of(self.acting.decision_period);
        if !decides && self.held.len() == actions.len() {
            actions.copy_from_slice(&self.held);
            return;
        }
        let team = Team {
            workers: world.worker_count(),
            stations: world.station_count(),
            observation: self.acting.observation,
        };
        for role in Role::ALL {
            let r = role.index();
            let count = team.count(role);
            let len = team.obs_len(role);
            self.obs[r].resize(count * len, 0.0);
            self.actions[r].resize(count, [0.0; 2]);
        }
        let planned = |role: Role| self.only.is_none_or(|only| only == role);
        for agent in 0..world.agent_count() {
            let (role, k) = team.slot_role(agent);
            if !planned(role) {
                continue;
            }
            let len = team.obs_len(role);
            world.observe_with(
                agent,
                self.acting.observation,
                &mut self.obs[role.index()][k * len..(k + 1) * len],
            );
        }
        for role in Role::ALL {
            let r = role.index();
            let count = team.count(role);
            if count > 0 && planned(role) {
                self.actors[r].act_deterministic(
                    &self.obs[r],
                    count,
                    self.acting.mapping,
                    &mut self.caches[r],
                    &mut self.actions[r],
                );
            }
        }
        for (agent, action) in actions.iter_mut().enumerate() {
            let (role, k) = team.slot_role(agent);
            if planned(role) {
                *action = self.actions[role.index()][k];
            }
        }
        self.held.clear();
        self.held.extend_from_slice(actions);
    }
}

/// How one evaluation episode ended.
#[derive(Clone, Copy, Debug)]
pub struct EvalOutcome {
    pub seed: u64,
    pub t_finish: Option<f32>,
    pub coverage: f64,
    pub steps: u32,
}

/// The worker and station actors of a policy or training checkpoint.
pub fn load_actors(checkpoint: &Checkpoint) -> Result<[Actor; 2], CheckpointError> {
    let mut nets = Networks::observing(0, checkpoint.header.acting().observation);
    checkpoint.load_module(&mut nets.actors[0], "actor.worker")?;
    checkpoint.load_module(&mut nets.actors[1], "actor.station")?;
    Ok(nets.actors)
}

/// Runs the actors deterministically in hard energy mode, one episode per seed, in parallel.
pub fn evaluate_actors(
    actors: &[Actor; 2],
    acting: Acting,
    scenario: &tender_world::Scenario,
    seeds: &[u64],
) -> Vec<EvalOutcome> {
    let name = scenario.name.clone();
    evaluate_planner(
        || Box::new(LearnedPlanner::new(actors.clone(), acting, name.clone())),
        scenario,
        seeds,
    )
}

/// Runs a planner made by `make` (a fresh one per episode) in hard energy mode, one episode per seed, in
/// parallel: [`evaluate_actors`] with the learned team as it is, `tender select --planner` with a rule
/// after it (`learned+mop-up`).
pub fn evaluate_planner(
    make: impl Fn() -> Box<dyn Planner> + Sync,
    scenario: &tender_world::Scenario,
    seeds: &[u64],
) -> Vec<EvalOutcome> {
    use rayon::prelude::*;
    let scenario = std::sync::Arc::new(scenario.clone());
    let map = std::sync::Arc::new(tender_world::Map::build(&scenario));
    seeds
        .par_iter()
        .map(|&seed| {
            let mut world = World::with_map(
                std::sync::Arc::clone(&scenario),
                std::sync::Arc::clone(&map),
                tender_world::EnergyMode::Hard,
            );
            world.reset(seed);
            let mut planner = make();
            planner.reset(&world);
            let mut actions = vec![[0.0f32; 2]; world.agent_count()];
            while !world.terminated() && !world.truncated() {
                planner.act(&world, &mut actions);
                world.step(&actions);
            }
            EvalOutcome {
                seed,
                t_finish: world.t_finish(),
                coverage: world.coverage(),
                steps: world.steps(),
            }
        })
        .collect()
}
