//! One world: robots, energy (paper Eq. 1), coverage, motion with collisions, interferers and rewards (Eq. 4-6).
//!
//! Bodies are stored as struct-of-arrays in one index space: workers `0..m`, stations `m..m+n`, then the
//! interferers. Agents are the first `m + n` bodies; actions come in that order.

use std::sync::Arc;

use glam::Vec2;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::map::{Map, RowBits, for_each_disc_span, span_mask};
use crate::scenario::{CoverReward, Scenario};

/// An agent's action: (linear, angular) velocity, each in [-1, 1], scaled by the robot's max speeds.
pub type Action = [f32; 2];

/// How a worker's battery limits it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EnergyMode {
    /// Planning: a worker with no charge cannot move or cover; charge never goes below zero.
    Hard,
    /// Training: charge may go below zero; the worker still moves, does not cover, and is penalized.
    Soft,
}

/// The role of an agent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Worker,
    Station,
}

impl Role {
    /// Both roles in slot order: a team's agents are its workers, then its stations.
    pub const ALL: [Role; 2] = [Role::Worker, Role::Station];

    /// Index into per-role arrays (actors, observation buffers): workers 0, stations 1.
    pub const fn index(self) -> usize {
        match self {
            Role::Worker => 0,
            Role::Station => 1,
        }
    }
}

/// What kind of body an index is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BodyKind {
    Worker,
    Station,
    Interferer,
}

/// The parts of one step's shared reward.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RewardParts {
    pub cover: f32,
    pub finish: f32,
    pub energy: f32,
    pub collision: f32,
    pub time: f32,
    /// `reward.dock` per docking of this step.
    pub dock: f32,
    /// The rendezvous shaping term `Φ(s') - Φ(s)` (see `Reward::rendezvous`).
    pub rendezvous: f32,
}

impl RewardParts {
    pub fn total(&self) -> f32 {
        // The paper's terms first, in their old order, so that with the new terms at 0 the sum is bit for
        // bit what it was.
        self.cover
            + self.finish
            + self.energy
            + self.collision
            + self.time
            + self.dock
            + self.rendezvous
    }
}

/// The outcome of one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepResult {
    /// The shared team reward r (every agent receives it).
    pub reward: f32,
    pub parts: RewardParts,
    /// Every coverable point is covered.
    pub terminated: bool,
    /// `max_steps` reached before finishing.
    pub truncated: bool,
    /// Points covered for the first time in this step.
    pub newly_covered: u32,
    /// Blocked moves in this step.
    pub collisions: u32,
}

const NOT_DOCKED: u8 = u8::MAX;

/// The hash of raster point `point` (its bit index in the coverage bits) in [`World::coverage_digest`]:
/// SplitMix64's output function (Steele, Lea and Flood, "Fast splittable pseudorandom number generators",
/// OOPSLA 2014), so that nearby points get unrelated hashes.
pub(crate) fn point_hash(point: usize) -> u64 {
    let mut z = (point as u64).wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// What a restore that derives coverage overwrote (`World::journal`).
#[derive(Clone, Debug, Default)]
pub(crate) struct CoverageJournal {
    pub(crate) active: bool,
    /// (word index, its value before).
    pub(crate) words: Vec<(usize, u64)>,
    /// (coarse cell, its uncovered count and fraction before).
    pub(crate) cells: Vec<(usize, u32, f32)>,
}

/// What stopped a move.
enum Blocked {
    Wall,
    Body(usize),
}

/// A running world. Cheap to clone; the static map is shared.
#[derive(Clone)]
pub struct World {
    scenario: Arc<Scenario>,
    map: Arc<Map>,
    mode: EnergyMode,
    workers: usize,
    stations: usize,
    // Bodies, struct-of-arrays.
    pub(crate) pos: Vec<Vec2>,
    pub(crate) heading: Vec<f32>,
    pub(crate) linear: Vec<f32>,
    pub(crate) angular: Vec<f32>,
    pub(crate) radius: Vec<f32>,
    max_linear: Vec<f32>,
    max_angular: Vec<f32>,
    // Workers.
    pub(crate) energy: Vec<f32>,
    pub(crate) docked: Vec<u8>,
    pub(crate) dock_offset: Vec<Vec2>,
    pub(crate) recharges: Vec<u32>,
    pub(crate) coverage_credit: Vec<u32>,
    // Interferers.
    pub(crate) turn_timer: Vec<f32>,
    // Coverage.
    pub(crate) covered: RowBits,
    pub(crate) covered_count: u64,
    pub(crate) comm_uncovered: Vec<u32>,
    pub(crate) comm_uncovered_fraction: Vec<f32>,
    /// A fingerprint of the covered set: the XOR of [`point_hash`] over the covered points. Snapshots carry
    /// it, so that a mirror one step behind can derive the next step's coverage from its own and tell that
    /// it got the same bits (`World::restore_snapshot`).
    pub(crate) coverage_digest: u64,
    /// Coverage words and coarse cells as they were before a restore that derives coverage changed them,
    /// to put back when the snapshot disagrees (recorded only while `journal.active`).
    pub(crate) journal: CoverageJournal,
    // Bookkeeping.
    pub(crate) collisions: Vec<u32>,
    pub(crate) total_collisions: u64,
    pub(crate) steps: u32,
    pub(crate) terminated: bool,
    pub(crate) truncated: bool,
    pub(crate) rng: ChaCha8Rng,
    pub(crate) seed: u64,
}

impl World {
    /// Builds the static map and a world reset with seed 0.
    pub fn new(scenario: Scenario, mode: EnergyMode) -> World {
        let map = Arc::new(Map::build(&scenario));
        World::with_map(Arc::new(scenario), map, mode)
    }

    /// A world on an already built map (worlds of a batch share one).
    pub fn with_map(scenario: Arc<Scenario>, map: Arc<Map>, mode: EnergyMode) -> World {
        let m = scenario.workers.count;
        let n = scenario.stations.count;
        let k = scenario.interferers.count;
        let total = m + n + k;
        let mut world = World {
            workers: m,
            stations: n,
            pos: vec![Vec2::ZERO; total],
            heading: vec![0.0; total],
            linear: vec![0.0; total],
            angular: vec![0.0; total],
            radius: Vec::with_capacity(total),
            max_linear: Vec::with_capacity(total),
            max_angular: Vec::with_capacity(total),
            energy: vec![0.0; m],
            docked: vec![NOT_DOCKED; m],
            dock_offset: vec![Vec2::ZERO; m],
            recharges: vec![0; m],
            coverage_credit: vec![0; m],
            turn_timer: vec![0.0; k],
            covered: RowBits::new(&map.raster),
            covered_count: 0,
            comm_uncovered: map.comm_coverable.clone(),
            comm_uncovered_fraction: vec![0.0; map.comm.len()],
            coverage_digest: 0,
            journal: CoverageJournal::default(),
            collisions: vec![0; m + n],
            total_collisions: 0,
            steps: 0,
            terminated: false,
            truncated: false,
            rng: ChaCha8Rng::seed_from_u64(0),
            seed: 0,
            mode,
            scenario,
            map,
        };
        let s = &world.scenario;
        for (count, radius, lin, ang) in [
            (
                m,
                s.workers.body_radius,
                s.workers.max_linear_speed,
                s.workers.max_angular_speed,
            ),
            (
                n,
                s.stations.body_radius,
                s.stations.max_linear_speed,
                s.stations.max_angular_speed,
            ),
            (k, s.interferers.body_radius, s.interferers.speed, 0.0),
        ] {
            world.radius.extend(std::iter::repeat_n(radius, count));
            world.max_linear.extend(std::iter::repeat_n(lin, count));
            world.max_angular.extend(std::iter::repeat_n(ang, count));
        }
        world.reset(0);
        world
    }

    /// Starts a new episode; every random choice of the episode flows from `seed`.
    pub fn reset(&mut self, seed: u64) {
        let s = Arc::clone(&self.scenario);
        self.seed = seed;
        self.rng = ChaCha8Rng::seed_from_u64(seed);
        let (m, n) = (self.workers, self.stations);
        for (i, p) in s.workers.start.iter().chain(&s.stations.start).enumerate() {
            self.pos[i] = Vec2::new(p[0], p[1]);
            self.heading[i] = p[2].to_radians();
        }
        for (j, p) in s.interferers.start.iter().enumerate() {
            self.pos[m + n + j] = Vec2::from(*p);
            self.heading[m + n + j] = self
                .rng
                .random_range(-std::f32::consts::PI..std::f32::consts::PI);
            self.turn_timer[j] = s.interferers.period;
        }
        self.linear.fill(0.0);
        self.angular.fill(0.0);
        self.energy.fill(s.workers.energy_capacity);
        self.docked.fill(NOT_DOCKED);
        self.dock_offset.fill(Vec2::ZERO);
        self.recharges.fill(0);
        self.coverage_credit.fill(0);
        self.covered.clear();
        self.covered_count = 0;
        self.coverage_digest = 0;
        self.comm_uncovered
            .copy_from_slice(&self.map.comm_coverable);
        for (f, &c) in self
            .comm_uncovered_fraction
            .iter_mut()
            .zip(&self.map.comm_coverable)
        {
            *f = if c > 0 { 1.0 } else { 0.0 };
        }
        self.collisions.fill(0);
        self.total_collisions = 0;
        self.steps = 0;
        self.terminated = false;
        self.truncated = false;
        // Workers cover their surroundings from the start.
        self.cover_all();
        if self.covered_count == self.map.coverable_count {
            self.terminated = true;
        }
    }

    /// Advances one step of `dt` seconds. `actions` holds one action per agent (workers, then stations).
    ///
    /// After the episode has ended this is a no-op that repeats the end flags with zero reward.
    pub fn step(&mut self, actions: &[Action]) -> StepResult {
        assert_eq!(actions.len(), self.agent_count(), "one action per agent");
        if self.terminated || self.truncated {
            return StepResult {
                reward: 0.0,
                parts: RewardParts::default(),
                terminated: self.terminated,
                truncated: self.truncated,
                newly_covered: 0,
                collisions: 0,
            };
        }
        let s = Arc::clone(&self.scenario);
        let dt = s.sim.dt;
        let (m, n) = (self.workers, self.stations);
        let mut collisions = 0u32;
        let shaping = s.reward.rendezvous;
        let distance_before = if shaping != 0.0 {
            self.exhausted_distance_sum()
        } else {
            0.0
        };
        let mut dockings = 0u32;

        // 1. Agents move, in index order.
        for (agent, &[a_v, a_w]) in actions.iter().enumerate() {
            let a_v = if a_v.is_finite() {
                a_v.clamp(-1.0, 1.0)
            } else {
                0.0
            };
            let a_w = if a_w.is_finite() {
                a_w.clamp(-1.0, 1.0)
            } else {
                0.0
            };
            if agent < m {
                let stalled = self.mode == EnergyMode::Hard && self.energy[agent] <= 0.0;
                if self.docked[agent] != NOT_DOCKED || stalled {
                    self.linear[agent] = 0.0;
                    self.angular[agent] = 0.0;
                    continue;
                }
            }
            let v = a_v * self.max_linear[agent];
            let w = a_w * self.max_angular[agent];
            let heading = self.heading[agent];
            let delta = Vec2::new(v * dt * heading.cos(), v * dt * heading.sin());
            self.heading[agent] = wrap_angle(heading + w * dt);
            self.angular[agent] = w;
            let (fraction, blocked) = self.try_move(agent, delta);
            self.linear[agent] = v * fraction;
            if blocked.is_some() {
                collisions += 1;
                self.collisions[agent] = self.collisions[agent].saturating_add(1);
            }
        }

        // 2. Interferers drive straight for `period`, then turn by a random angle; blocked, they turn at once.
        let k = s.interferers.count;
        for j in 0..k {
            let body = m + n + j;
            self.turn_timer[j] -= dt;
            if self.turn_timer[j] <= 0.0 {
                self.turn_timer[j] += s.interferers.period;
                self.heading[body] = self.random_turn(self.heading[body]);
            }
            let speed = self.max_linear[body];
            let h = self.heading[body];
            let delta = Vec2::new(speed * dt * h.cos(), speed * dt * h.sin());
            let (fraction, blocked) = self.try_move(body, delta);
            self.linear[body] = speed * fraction;
            if let Some(blocked) = blocked {
                self.heading[body] = self.random_turn(self.heading[body]);
                if let Blocked::Body(other) = blocked
                    && other < m + n
                {
                    collisions += 1;
                    self.collisions[other] = self.collisions[other].saturating_add(1);
                }
            }
        }

        // 3. Energy (Eq. 1 with docking): charge while docked, released only when full; discharge otherwise;
        //    an exhausted worker within eps of a station docks to the nearest one.
        let w = &s.workers;
        let capacity = w.energy_capacity;
        for i in 0..m {
            if self.docked[i] != NOT_DOCKED {
                self.energy[i] += w.charge_rate * dt;
                if self.energy[i] >= capacity {
                    self.energy[i] = capacity;
                    self.docked[i] = NOT_DOCKED;
                }
                continue;
            }
            self.energy[i] -= w.discharge_rate * dt;
            if self.mode == EnergyMode::Hard {
                self.energy[i] = self.energy[i].max(0.0);
            }
            if self.energy[i] / capacity < w.exhausted_threshold {
                let p = self.pos[i];
                let nearest = (m..m + n)
                    .map(|st| (st, p.distance_squared(self.pos[st])))
                    .filter(|&(_, d2)| d2 <= w.rendezvous_radius * w.rendezvous_radius)
                    .min_by(|a, b| a.1.total_cmp(&b.1));
                if let Some((station, _)) = nearest {
                    self.docked[i] = (station - m) as u8;
                    self.dock_offset[i] = p - self.pos[station];
                    self.recharges[i] = self.recharges[i].saturating_add(1);
                    dockings += 1;
                    self.linear[i] = 0.0;
                    self.angular[i] = 0.0;
                }
            }
        }

        // 4. Coverage by released workers with charge.
        let newly_covered = self.cover_all();

        // 5. Reward (Eq. 4-6).
        let r = &s.reward;
        let cover = match r.cover_form {
            // Kept in the exact form of Eq. 4 (bit for bit as before the `log` form existed).
            CoverReward::Area => r.cover_per_m2 * self.map.point_area * newly_covered as f32,
            CoverReward::Log => {
                let total = self.map.coverable_count.max(1) as f64;
                let after = 1.0 - self.covered_count as f64 / total;
                let before = after + newly_covered as f64 / total;
                let area = self.map.point_area * self.map.coverable_count as f32;
                r.cover_form
                    .reward(r.cover_per_m2, r.cover_floor, area, before, after)
            }
        };
        let mut parts = RewardParts {
            cover,
            collision: r.collision * collisions as f32,
            time: r.time,
            dock: r.dock * dockings as f32,
            ..RewardParts::default()
        };
        if shaping != 0.0 {
            // Φ = -shaping * distance sum, so Φ(s') - Φ(s) = shaping * (before - after).
            parts.rendezvous = shaping * (distance_before - self.exhausted_distance_sum());
        }
        for i in 0..m {
            let p = self.energy[i] / capacity;
            if p < w.exhausted_threshold {
                parts.energy -= r.energy * r.energy_form.magnitude(p, w.exhausted_threshold);
            }
        }
        // Saturating counters: a world restored from a damaged snapshot may start near their limits
        // (a world that stepped from reset stays far below them: `sim.max_steps` is at most 1e8).
        self.steps = self.steps.saturating_add(1);
        self.total_collisions = self.total_collisions.saturating_add(collisions as u64);
        if self.covered_count == self.map.coverable_count {
            self.terminated = true;
            parts.finish = r.finish;
        } else if self.steps >= s.sim.max_steps {
            self.truncated = true;
        }
        StepResult {
            reward: parts.total(),
            parts,
            terminated: self.terminated,
            truncated: self.truncated,
            newly_covered,
            collisions,
        }
    }

    /// Σ over undocked exhausted workers (charge fraction below p_e) of the distance to the nearest station:
    /// the potential of the rendezvous shaping term (`Reward::rendezvous`).
    fn exhausted_distance_sum(&self) -> f32 {
        let (m, n) = (self.workers, self.stations);
        let w = &self.scenario.workers;
        (0..m)
            .filter(|&i| {
                self.docked[i] == NOT_DOCKED
                    && self.energy[i] / w.energy_capacity < w.exhausted_threshold
            })
            .map(|i| {
                (m..m + n)
                    .map(|st| self.pos[i].distance(self.pos[st]))
                    .fold(f32::INFINITY, f32::min)
            })
            .filter(|d| d.is_finite())
            .sum()
    }

    fn random_turn(&mut self, heading: f32) -> f32 {
        wrap_angle(
            heading
                + self
                    .rng
                    .random_range(-std::f32::consts::PI..std::f32::consts::PI),
        )
    }

    /// Moves `body` (with any workers docked on it, if a station) by up to `delta`, as far as it stays clear:
    /// the whole move if free, else the largest free fraction found by bisection. Returns the fraction moved
    /// and what blocked the rest.
    fn try_move(&mut self, body: usize, delta: Vec2) -> (f32, Option<Blocked>) {
        if delta == Vec2::ZERO {
            return (0.0, None);
        }
        let (m, n) = (self.workers, self.stations);
        let mut members = [usize::MAX; 65];
        members[0] = body;
        let mut len = 1;
        if body >= m && body < m + n {
            let station = (body - m) as u8;
            for (i, &d) in self.docked.iter().enumerate() {
                if d == station {
                    members[len] = i;
                    len += 1;
                }
            }
        }
        let members = &members[..len];
        let start = self.pos[body];
        let blocked = match self.unit_blocked(members, start, delta, 1.0) {
            None => {
                self.place_unit(members, start, delta, 1.0);
                return (1.0, None);
            }
            Some(b) => b,
        };
        let (mut lo, mut hi) = (0.0f32, 1.0f32);
        for _ in 0..5 {
            let mid = 0.5 * (lo + hi);
            if self.unit_blocked(members, start, delta, mid).is_none() {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        if lo > 0.0 {
            self.place_unit(members, start, delta, lo);
        }
        (lo, Some(blocked))
    }

    fn place_unit(&mut self, members: &[usize], start: Vec2, delta: Vec2, t: f32) {
        let lead = start + delta * t;
        self.pos[members[0]] = lead;
        for &w in &members[1..] {
            self.pos[w] = lead + self.dock_offset[w];
        }
    }

    fn unit_blocked(&self, members: &[usize], start: Vec2, delta: Vec2, t: f32) -> Option<Blocked> {
        let lead = start + delta * t;
        for (k, &b) in members.iter().enumerate() {
            let p = if k == 0 {
                lead
            } else {
                lead + self.dock_offset[b]
            };
            let r = self.radius[b];
            if !self.map.disc_is_free(p, r) {
                return Some(Blocked::Wall);
            }
            for other in 0..self.pos.len() {
                if members.contains(&other) {
                    continue;
                }
                let reach = r + self.radius[other];
                if p.distance_squared(self.pos[other]) < reach * reach {
                    return Some(Blocked::Body(other));
                }
            }
        }
        None
    }

    /// Stamps every released worker with charge; returns the points covered for the first time.
    fn cover_all(&mut self) -> u32 {
        let mut total = 0;
        for i in 0..self.workers {
            self.coverage_credit[i] = 0;
            if self.docked[i] != NOT_DOCKED || self.energy[i] <= 0.0 {
                continue;
            }
            let n = self.cover_disc(self.pos[i], self.scenario.workers.cover_radius);
            self.coverage_credit[i] = n;
            total += n;
        }
        total
    }

    /// Covers the sample points within `radius` of `centre`; returns how many were newly covered and keeps
    /// the coarse uncovered counts current.
    pub(crate) fn cover_disc(&mut self, centre: Vec2, radius: f32) -> u32 {
        let map = &self.map;
        let grid = &map.raster;
        let wpr = self.covered.words_per_row;
        let mut newly = 0;
        for_each_disc_span(grid, centre, radius, |row, lo, hi| {
            let comm_row = map.comm_row_of[row] as usize * map.comm.cols;
            for word in lo / 64..=hi / 64 {
                let a = if word == lo / 64 { lo % 64 } else { 0 };
                let b = if word == hi / 64 { hi % 64 } else { 63 };
                let idx = row * wpr + word;
                let mut fresh =
                    span_mask(a, b) & map.coverable.words[idx] & !self.covered.words[idx];
                if fresh == 0 {
                    continue;
                }
                if self.journal.active {
                    self.journal.words.push((idx, self.covered.words[idx]));
                }
                self.covered.words[idx] |= fresh;
                newly += fresh.count_ones();
                while fresh != 0 {
                    let bit = fresh.trailing_zeros() as usize;
                    fresh &= fresh - 1;
                    self.coverage_digest ^= point_hash(idx * 64 + bit);
                    let cell = comm_row + map.comm_col_of[word * 64 + bit] as usize;
                    if self.journal.active {
                        self.journal.cells.push((
                            cell,
                            self.comm_uncovered[cell],
                            self.comm_uncovered_fraction[cell],
                        ));
                    }
                    // Saturating: a restored snapshot's per-cell counts are checked only in sum
                    // (`World::restore_snapshot`); in any world a step produced this never saturates.
                    self.comm_uncovered[cell] = self.comm_uncovered[cell].saturating_sub(1);
                    self.comm_uncovered_fraction[cell] =
                        self.comm_uncovered[cell] as f32 / map.comm_coverable[cell] as f32;
                }
            }
        });
        self.covered_count += newly as u64;
        newly
    }

    /// Whether agent `agent`'s body fits at `pos`: clear of walls and apart from every other body (for
    /// choosing start states with [`World::place_agent`]).
    pub fn spot_is_free(&self, agent: usize, pos: Vec2) -> bool {
        let radius = self.radius[agent];
        self.map.disc_is_free(pos, radius)
            && (0..self.body_count())
                .filter(|&b| b != agent)
                .all(|b| self.pos[b].distance(pos) > self.radius[b] + radius)
    }

    /// Moves agent `agent` (a worker or a station) to `pos` facing `heading` (radians), at rest. For
    /// training start states, right after [`World::reset`]; the caller chooses a free spot
    /// ([`World::spot_is_free`]). A worker covers its new surroundings at the next step.
    pub fn place_agent(&mut self, agent: usize, pos: Vec2, heading: f32) {
        assert!(agent < self.agent_count(), "agent {agent} out of range");
        self.pos[agent] = pos;
        self.heading[agent] = wrap_angle(heading);
        self.linear[agent] = 0.0;
        self.angular[agent] = 0.0;
    }

    /// Sets worker `worker`'s charge to `fraction` of its capacity (clamped to [0, 1]). For training start
    /// states, right after [`World::reset`].
    pub fn set_charge(&mut self, worker: usize, fraction: f32) {
        assert!(worker < self.workers, "worker {worker} out of range");
        self.energy[worker] = self.scenario.workers.energy_capacity * fraction.clamp(0.0, 1.0);
    }

    /// Starts the episode late: every coverable point is marked covered except those within one of `holes`
    /// (centre, radius), as if the team had done the rest. Call right after [`World::reset`]; the coarse
    /// counts stay exact, rewards count only what is covered from here on, and the episode ends at once
    /// when nothing is left. For training the end game (the trainer's `endgame_starts`); an evaluation
    /// never calls it.
    pub fn precover_except(&mut self, holes: &[(Vec2, f32)]) {
        let map = Arc::clone(&self.map);
        let grid = &map.raster;
        let wpr = self.covered.words_per_row;
        let mut keep = vec![0u64; self.covered.words.len()];
        for &(centre, radius) in holes {
            for_each_disc_span(grid, centre, radius, |row, lo, hi| {
                for word in lo / 64..=hi / 64 {
                    let a = if word == lo / 64 { lo % 64 } else { 0 };
                    let b = if word == hi / 64 { hi % 64 } else { 63 };
                    keep[row * wpr + word] |= span_mask(a, b);
                }
            });
        }
        for row in 0..grid.rows {
            let comm_row = map.comm_row_of[row] as usize * map.comm.cols;
            for word in 0..wpr {
                let idx = row * wpr + word;
                let mut fresh = map.coverable.words[idx] & !self.covered.words[idx] & !keep[idx];
                self.covered.words[idx] |= fresh;
                self.covered_count += fresh.count_ones() as u64;
                while fresh != 0 {
                    let bit = fresh.trailing_zeros() as usize;
                    fresh &= fresh - 1;
                    self.coverage_digest ^= point_hash(idx * 64 + bit);
                    let cell = comm_row + map.comm_col_of[word * 64 + bit] as usize;
                    self.comm_uncovered[cell] -= 1;
                    self.comm_uncovered_fraction[cell] =
                        self.comm_uncovered[cell] as f32 / map.comm_coverable[cell] as f32;
                }
            }
        }
        if self.covered_count == map.coverable_count {
            self.terminated = true;
        }
    }

    // ----- Read access -----

    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }
    pub fn scenario_arc(&self) -> &Arc<Scenario> {
        &self.scenario
    }
    pub fn map(&self) -> &Map {
        &self.map
    }
    pub fn map_arc(&self) -> &Arc<Map> {
        &self.map
    }
    pub fn energy_mode(&self) -> EnergyMode {
        self.mode
    }
    pub fn seed(&self) -> u64 {
        self.seed
    }
    pub fn worker_count(&self) -> usize {
        self.workers
    }
    pub fn station_count(&self) -> usize {
        self.stations
    }
    pub fn interferer_count(&self) -> usize {
        self.pos.len() - self.workers - self.stations
    }
    /// Workers plus stations.
    pub fn agent_count(&self) -> usize {
        self.workers + self.stations
    }
    pub fn body_count(&self) -> usize {
        self.pos.len()
    }
    pub fn role(&self, agent: usize) -> Role {
        if agent < self.workers {
            Role::Worker
        } else {
            Role::Station
        }
    }
    pub fn kind(&self, body: usize) -> BodyKind {
        if body < self.workers {
            BodyKind::Worker
        } else if body < self.workers + self.stations {
            BodyKind::Station
        } else {
            BodyKind::Interferer
        }
    }
    pub fn position(&self, body: usize) -> Vec2 {
        self.pos[body]
    }
    pub fn heading(&self, body: usize) -> f32 {
        self.heading[body]
    }
    /// Linear speed achieved in the last step (m/s).
    pub fn linear_velocity(&self, body: usize) -> f32 {
        self.linear[body]
    }
    pub fn angular_velocity(&self, body: usize) -> f32 {
        self.angular[body]
    }
    pub fn body_radius(&self, body: usize) -> f32 {
        self.radius[body]
    }
    pub fn max_linear_speed(&self, body: usize) -> f32 {
        self.max_linear[body]
    }
    pub fn max_angular_speed(&self, body: usize) -> f32 {
        self.max_angular[body]
    }
    /// A worker's stored energy.
    pub fn energy(&self, worker: usize) -> f32 {
        self.energy[worker]
    }
    /// A worker's charge fraction p = e / c (below zero only in soft mode).
    pub fn charge(&self, worker: usize) -> f32 {
        self.energy[worker] / self.scenario.workers.energy_capacity
    }
    /// p < p_e.
    pub fn is_exhausted(&self, worker: usize) -> bool {
        self.charge(worker) < self.scenario.workers.exhausted_threshold
    }
    /// The station (0-based among stations) a worker is docked on.
    pub fn docked_on(&self, worker: usize) -> Option<usize> {
        (self.docked[worker] != NOT_DOCKED).then_some(self.docked[worker] as usize)
    }
    /// How many times each worker has docked.
    pub fn recharges(&self, worker: usize) -> u32 {
        self.recharges[worker]
    }
    pub fn total_recharges(&self) -> u32 {
        self.recharges.iter().sum()
    }
    /// Workers whose batteries are flat away from a station (hard energy): they cannot move again unless
    /// a station comes to them, and one that never moves never will.
    pub fn stranded_workers(&self) -> usize {
        (0..self.worker_count())
            .filter(|&w| self.energy[w] <= 0.0 && self.docked[w] == NOT_DOCKED)
            .count()
    }
    /// Points each worker covered first in the last step (or at reset).
    pub fn coverage_credit(&self) -> &[u32] {
        &self.coverage_credit
    }
    /// Blocked moves of an agent so far.
    pub fn collisions(&self, agent: usize) -> u32 {
        self.collisions[agent]
    }
    pub fn total_collisions(&self) -> u64 {
        self.total_collisions
    }
    pub fn steps(&self) -> u32 {
        self.steps
    }
    /// Simulated seconds so far.
    pub fn time(&self) -> f32 {
        self.steps as f32 * self.scenario.sim.dt
    }
    pub fn terminated(&self) -> bool {
        self.terminated
    }
    pub fn truncated(&self) -> bool {
        self.truncated
    }
    /// T_finish in seconds, once every coverable point is covered.
    pub fn t_finish(&self) -> Option<f32> {
        self.terminated.then(|| self.time())
    }
    pub fn covered(&self) -> &RowBits {
        &self.covered
    }
    pub fn covered_count(&self) -> u64 {
        self.covered_count
    }
    /// Coverable points not yet covered, per coarse cell of [`Map::comm`]. Covering a point lowers its
    /// cell's count by one, so within an episode a cell whose count is unchanged has had no point covered:
    /// a planner keeping counts of its own looks again only where one changed.
    pub fn comm_uncovered(&self) -> &[u32] {
        &self.comm_uncovered
    }
    /// The covered set's fingerprint: the XOR over covered points of a hash of each point's index in
    /// [`World::covered`] (SplitMix64's output function). Equal sets have equal digests.
    pub fn coverage_digest(&self) -> u64 {
        self.coverage_digest
    }
    /// Covered fraction of the coverable points.
    pub fn coverage(&self) -> f64 {
        if self.map.coverable_count == 0 {
            1.0
        } else {
            self.covered_count as f64 / self.map.coverable_count as f64
        }
    }
    /// Uncovered fraction of each coarse (communication-resolution) cell, row-major over `map().comm`.
    pub fn uncovered_fraction_grid(&self) -> &[f32] {
        &self.comm_uncovered_fraction
    }
    /// Whether the sample point of raster cell `(col, row)` is coverable and not yet covered.
    pub fn is_uncovered(&self, col: usize, row: usize) -> bool {
        self.map.coverable.get(col, row) && !self.covered.get(col, row)
    }
}

/// Wraps an angle into [-pi, pi).
#[inline]
pub fn wrap_angle(a: f32) -> f32 {
    use std::f32::consts::{PI, TAU};
    let mut x = (a + PI) % TAU;
    if x < 0.0 {
        x += TAU;
    }
    x - PI
}
