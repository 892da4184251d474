//! A vectorized batch of worlds on one shared map, stepped sequentially or in parallel (rayon).

use std::sync::Arc;

use rayon::prelude::*;

use crate::map::Map;
use crate::scenario::Scenario;
use crate::world::{Action, EnergyMode, StepResult, World};

/// Worlds per rayon task: a star step takes well under a microsecond, so finer splitting costs more than
/// it gains.
const MIN_WORLDS_PER_TASK: usize = 16;

/// `B` worlds of one scenario. Actions and observations are laid out world-major, then agent order.
pub struct WorldBatch {
    worlds: Vec<World>,
}

impl WorldBatch {
    /// `count` worlds sharing one map; world `i` is reset with `seed + i`.
    pub fn new(scenario: Scenario, mode: EnergyMode, count: usize, seed: u64) -> WorldBatch {
        let map = Arc::new(Map::build(&scenario));
        let scenario = Arc::new(scenario);
        let worlds = (0..count)
            .map(|i| {
                let mut w = World::with_map(Arc::clone(&scenario), Arc::clone(&map), mode);
                w.reset(seed.wrapping_add(i as u64));
                w
            })
            .collect();
        WorldBatch { worlds }
    }

    pub fn len(&self) -> usize {
        self.worlds.len()
    }
    pub fn is_empty(&self) -> bool {
        self.worlds.is_empty()
    }
    pub fn worlds(&self) -> &[World] {
        &self.worlds
    }
    pub fn worlds_mut(&mut self) -> &mut [World] {
        &mut self.worlds
    }
    pub fn agents_per_world(&self) -> usize {
        self.worlds.first().map_or(0, World::agent_count)
    }

    /// Steps every world with its slice of `actions`, writing one result per world.
    pub fn step(&mut self, actions: &[Action], results: &mut [StepResult]) {
        let agents = self.agents_per_world();
        for ((w, a), r) in self
            .worlds
            .iter_mut()
            .zip(actions.chunks(agents))
            .zip(results)
        {
            *r = w.step(a);
        }
    }

    /// Like [`WorldBatch::step`], with the worlds spread over rayon's thread pool.
    pub fn par_step(&mut self, actions: &[Action], results: &mut [StepResult]) {
        let agents = self.agents_per_world();
        self.worlds
            .par_iter_mut()
            .zip(actions.par_chunks(agents))
            .zip(results.par_iter_mut())
            .with_min_len(MIN_WORLDS_PER_TASK)
            .for_each(|((w, a), r)| *r = w.step(a));
    }

    /// Writes every world's observations (each as [`World::observe_all`]) back to back.
    pub fn observe_all(&self, out: &mut [f32]) {
        let per = self.worlds.first().map_or(0, World::observations_len);
        for (w, o) in self.worlds.iter().zip(out.chunks_mut(per)) {
            w.observe_all(o);
        }
    }

    /// Parallel [`WorldBatch::observe_all`].
    pub fn par_observe_all(&self, out: &mut [f32]) {
        let per = self.worlds.first().map_or(0, World::observations_len);
        self.worlds
            .par_iter()
            .zip(out.par_chunks_mut(per))
            .with_min_len(MIN_WORLDS_PER_TASK)
            .for_each(|(w, o)| w.observe_all(o));
    }
}
