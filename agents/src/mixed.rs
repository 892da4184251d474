//! A team planned by two planners: one drives the workers, the other the stations, each through
//! [`Planner::plan_only`]. In one process it is what a cluster with a worker agent of one planner and a
//! station agent of another does (`docs/runtime.md`), so a mixed team can be measured without processes:
//! e.g. learned workers with the greedy rule's stations, to tell the learned team's coverage from its
//! rendezvous (`docs/learning.md`).

use glam::Vec2;
use tender_world::{Action, Role, World};

use crate::Planner;

/// See the module documentation.
pub struct MixedTeam {
    workers: Box<dyn Planner>,
    stations: Box<dyn Planner>,
    /// The stations' actions, written by `stations` on its own buffer: a planner that cannot plan one role
    /// apart writes the whole team, and only its stations' entries are taken.
    station_actions: Vec<Action>,
}

impl MixedTeam {
    pub fn new(mut workers: Box<dyn Planner>, mut stations: Box<dyn Planner>) -> MixedTeam {
        workers.plan_only(Role::Worker);
        stations.plan_only(Role::Station);
        MixedTeam {
            workers,
            stations,
            station_actions: Vec::new(),
        }
    }

    /// The two planners' names, workers first: `learned/greedy`.
    pub fn label(&self) -> String {
        format!("{}/{}", self.workers.name(), self.stations.name())
    }
}

impl Planner for MixedTeam {
    fn name(&self) -> &'static str {
        "mixed"
    }

    fn reset(&mut self, world: &World) {
        self.workers.reset(world);
        self.stations.reset(world);
    }

    fn act(&mut self, world: &World, actions: &mut [Action]) {
        let m = world.worker_count();
        self.station_actions.clear();
        self.station_actions.resize(actions.len(), [0.0, 0.0]);
        self.stations.act(world, &mut self.station_actions);
        self.workers.act(world, actions);
        actions[m..].copy_from_slice(&self.station_actions[m..]);
    }

    fn plan_only(&mut self, _role: Role) {
        // Each half already plans one role; the team as a whole has nothing to drop.
    }

    fn waits(&self) -> u32 {
        self.workers.waits() + self.stations.waits()
    }

    fn give_up(&self, world: &World) -> Option<String> {
        // Only the workers' planner decides what its workers can reach.
        self.workers.give_up(world)
    }

    fn planned_paths(&self) -> Vec<(usize, Vec<Vec2>)> {
        self.workers.planned_paths()
    }
}
