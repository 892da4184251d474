//! Training data from worlds that someone else steps (a world-server's, `tender rollout --attach`): a
//! [`Follower`] keeps a copy of each world, re-steps the copy with the actions the owner applied (so each
//! step's reward is the world's own, as in `poca::collect_chunk`), and turns the decisions it took into the
//! rows of a [`Chunk`], the unit the learner takes.
//!
//! What differs from a rollout that owns its worlds (`docs/runtime.md`, "Training on a live cluster"):
//! - the owner's episodes are the training episodes: no coverage goals, decision caps or no-progress cuts,
//!   no end-game starts, no frontier shaping (a run with it is refused);
//! - decisions fall on the owner's step counter (`server_step % decision_period == 0`), the same for every
//!   world, so that a chunk row holds one decision of every world; an episode that ends between two
//!   decisions ends its row there, and its next episode is first recorded at the next decision;
//! - a decision whose action was not the one applied (another process drove the agent, or the answer
//!   missed the step), or a state that cannot be re-stepped (a step was skipped, or the copy differs from
//!   the owner's state), ends its row as a truncation there, bootstrapped from the state it reached;
//!   both are counted ([`FollowStats`]).

use tender_world::{Action, EnergyMode, Role, Scenario};

use crate::nets::{ACTIONS, Actor, ActorCache};
use crate::poca::{Chunk, EpisodeEnd, Hyperparameters, Rollout, Team, sample_team_actions};
use crate::rollout::observe_team;

/// Why a follower cannot be built for a run.
#[derive(Debug, thiserror::Error)]
pub enum FollowError {
    #[error(
        "the served team ({served}) is not the run's ({run}): a policy trained for one team cannot drive another"
    )]
    Team { served: String, run: String },
    #[error(
        "frontier_shaping = {0}: its reward is the trainer's, not the world's; a run that trains on a live cluster's episodes must leave it at 0"
    )]
    Shaping(f32),
    #[error(
        "imitation_expert = {0:?}: the expert's labels are computed in-process only; leave it empty to train on a live cluster"
    )]
    Imitation(String),
    #[error(
        "mop_up_seconds = {0}: the training worlds' mop-up runs in-process only; set it to 0 to train on a live cluster"
    )]
    MopUp(f32),
}

/// What a follower met, over its life.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FollowStats {
    /// Decisions recorded (one per world per chunk row).
    pub decisions: u64,
    /// Rows cut because the applied action was not the one this follower answered.
    pub foreign: u64,
    /// Rows cut because the state could not be re-stepped (a skipped step, or a copy that differs).
    pub resynced: u64,
    /// Episodes that ended inside a recorded row.
    pub episodes: u64,
    /// Snapshots that could not be restored.
    pub rejected: u64,
}

/// See the module documentation.
pub struct Follower {
    /// The copies of the owner's worlds, their observations and the sampling generator.
    pub rollout: Rollout,
    decision_period: u64,
    horizon: usize,
    mapping: crate::nets::ActionMapping,
    chunk: Chunk,
    /// The chunk row being filled; `None` while nothing is recorded.
    row: Option<usize>,
    /// A whole chunk is waiting to be taken ([`Follower::take_chunk`]); nothing is recorded meanwhile.
    full: bool,
    /// The weights version the chunk in progress started with.
    chunk_version: u64,
    /// Per world: whether the copy holds the owner's last state, and whether its transition in the row is
    /// still open.
    synced: Vec<bool>,
    open: Vec<bool>,
    /// The actions answered for each world's agents, `[env][slot]`, held between decisions.
    answered: Vec<Action>,
    /// The owner's step counter of the last state seen.
    last_step: Option<u64>,
    caches: [ActorCache; 2],
    /// Raw actions and log-probs of decisions that are acted but not recorded.
    scratch: (Vec<f32>, Vec<f32>),
    snapshot: Vec<u8>,
    pub stats: FollowStats,
}

impl Follower {
    /// A follower of `envs` worlds of `scenario` (the owner's, in the owner's `energy` mode) for a run of
    /// `hyper`, whose actors were trained on `run_team`; `seed` seeds the action sampling.
    pub fn new(
        scenario: &Scenario,
        energy: EnergyMode,
        hyper: &Hyperparameters,
        run_team: Team,
        envs: usize,
        seed: u64,
    ) -> Result<Follower, FollowError> {
        let served = Team::of(scenario).observing(hyper.observation_options());
        if served != run_team {
            let show = |t: Team| {
                let middle = if t.observation.middle_scale {
                    ", workers observing the middle scale"
                } else {
                    ""
                };
                format!("{} workers, {} stations{middle}", t.workers, t.stations)
            };
            return Err(FollowError::Team {
                served: show(served),
                run: show(run_team),
            });
        }
        if hyper.frontier_shaping != 0.0 {
            return Err(FollowError::Shaping(hyper.frontier_shaping));
        }
        if !hyper.imitation_expert.is_empty() {
            return Err(FollowError::Imitation(hyper.imitation_expert.clone()));
        }
        if hyper.mop_up_seconds > 0.0 {
            return Err(FollowError::MopUp(hyper.mop_up_seconds));
        }
        let mut hyper = hyper.clone();
        hyper.envs = envs;
        hyper.hard_energy = energy == EnergyMode::Hard;
        hyper.endgame_starts = 0.0;
        hyper.region_starts = 0.0;
        let rollout = Rollout::new(scenario, &hyper, seed);
        let slots = served.slots();
        Ok(Follower {
            rollout,
            decision_period: hyper.decision_period.max(1) as u64,
            horizon: hyper.time_horizon,
            mapping: hyper.action_mapping,
            chunk: Chunk::default(),
            row: None,
            full: false,
            chunk_version: 0,
            synced: vec![false; envs],
            open: vec![false; envs],
            answered: vec![[0.0, 0.0]; envs * slots],
            last_step: None,
            caches: Default::default(),
            scratch: (
                vec![0.0; envs * slots * ACTIONS],
                vec![0.0; envs * slots * ACTIONS],
            ),
            snapshot: Vec::new(),
            stats: FollowStats::default(),
        })
    }

    /// One state of the owner's worlds: `worlds[e]` is world `e`'s snapshot and the actions applied in the
    /// step that led to it, `server_step` the owner's step counter. Re-steps each copy, closes what ended,
    /// and at a decision samples new actions from `actors`, recorded when `record` holds the actors'
    /// weights version and no whole chunk is waiting. Writes every agent's action of each world into
    /// `out[e]`.
    pub fn step(
        &mut self,
        server_step: u64,
        worlds: &[(&[u8], Vec<Action>)],
        actors: &[Actor; 2],
        record: Option<u64>,
        out: &mut [Vec<Action>],
    ) {
        let team = self.rollout.team;
        let slots = team.slots();
        let follows = self.last_step.is_some_and(|last| server_step == last + 1);
        self.last_step = Some(server_step);
        for (e, (snapshot, applied)) in worlds.iter().enumerate() {
            if self.synced[e] && follows {
                self.restep(e, snapshot, applied);
            } else if self.open[e] {
                // The copy cannot be stepped to this state: the row ends where the owner is now.
                self.stats.resynced += 1;
                self.synced[e] = self.restore(e, snapshot);
                self.close(e, false, true);
            }
            if !self.synced[e] {
                self.synced[e] = self.restore(e, snapshot);
            }
        }
        if server_step.is_multiple_of(self.decision_period) {
            self.decide(actors, record);
        }
        for (e, actions) in out.iter_mut().enumerate().take(worlds.len()) {
            actions[..slots].copy_from_slice(&self.answered[e * slots..(e + 1) * slots]);
        }
    }

    /// Steps copy `e` with the owner's applied actions and checks it reached the owner's state.
    fn restep(&mut self, e: usize, snapshot: &[u8], applied: &[Action]) {
        let slots = self.rollout.team.slots();
        if self.open[e] && applied != &self.answered[e * slots..(e + 1) * slots] {
            // Someone else's action: the decision's transition ends before this step.
            self.stats.foreign += 1;
            self.observe_one(e);
            self.close(e, false, true);
        }
        let envs = self.rollout.worlds.len();
        let world = &mut self.rollout.worlds[e];
        let result = world.step(applied);
        if self.open[e] {
            let row = self.row.expect("an open transition is in a row");
            self.chunk.rewards[row * envs + e] += result.reward;
            self.rollout.episode_returns[e] += result.reward;
        }
        if result.terminated || result.truncated {
            if self.open[e] {
                self.observe_one(e);
                self.close(e, result.terminated, !result.terminated);
            }
            self.rollout.episode_returns[e] = 0.0;
            // The owner has reset the world; the copy follows from its snapshot.
            self.synced[e] = false;
            return;
        }
        self.snapshot.resize(world.snapshot_len(), 0);
        world.write_snapshot(&mut self.snapshot);
        if self.snapshot != snapshot {
            self.stats.resynced += 1;
            self.synced[e] = self.restore(e, snapshot);
            if self.open[e] {
                self.close(e, false, true);
            }
        }
    }

    /// Restores copy `e` from the owner's snapshot and observes it (a row cut there ends on it); false
    /// (counted) if it cannot be read.
    fn restore(&mut self, e: usize, snapshot: &[u8]) -> bool {
        if self.rollout.worlds[e].restore_snapshot(snapshot).is_err() {
            self.stats.rejected += 1;
            return false;
        }
        self.observe_one(e);
        true
    }

    /// Rewrites world `e`'s rows of the rollout's observations.
    fn observe_one(&mut self, e: usize) {
        let team = self.rollout.team;
        let (w_len, s_len) = (
            team.obs_len(Role::Worker) * team.workers,
            team.obs_len(Role::Station) * team.stations,
        );
        let [worker_obs, station_obs] = &mut self.rollout.obs;
        observe_team(
            &self.rollout.worlds[e],
            team,
            (w_len > 0).then(|| &mut worker_obs[e * w_len..(e + 1) * w_len]),
            (s_len > 0).then(|| &mut station_obs[e * s_len..(e + 1) * s_len]),
        );
    }

    /// Ends world `e`'s open transition with these flags; an ended one keeps the current observation of
    /// world `e` (just written) as its final observation, and an episode's end is recorded.
    fn close(&mut self, e: usize, terminated: bool, truncated: bool) {
        if !self.open[e] {
            return;
        }
        self.open[e] = false;
        let row = self.row.expect("an open transition is in a row");
        let i = row * self.rollout.worlds.len() + e;
        self.chunk.terminated[i] = terminated as u8 as f32;
        self.chunk.truncated[i] = truncated as u8 as f32;
        let team = self.rollout.team;
        self.chunk.final_index[i] = (self.chunk.episodes.len() / EpisodeEnd::FLOATS) as f32;
        for role in Role::ALL {
            let r = role.index();
            let width = team.count(role) * team.obs_len(role);
            self.chunk.final_obs[r]
                .extend_from_slice(&self.rollout.obs[r][e * width..(e + 1) * width]);
        }
        let world = &self.rollout.worlds[e];
        let end = EpisodeEnd {
            extrinsic_return: self.rollout.episode_returns[e],
            coverage: world.coverage(),
            t_finish: world.t_finish(),
            steps: world.steps(),
            success: terminated,
        };
        self.chunk.episodes.extend_from_slice(&end.to_floats());
        if terminated || world.truncated() {
            self.stats.episodes += 1;
        }
        // A cut is recorded like an episode's end (the chunk keeps one end record per ended row), with the
        // return since the last record.
        self.rollout.episode_returns[e] = 0.0;
    }

    /// A decision of every world: the row in progress ends, the chunk is complete after `horizon` rows,
    /// and new actions are sampled (into a new row when recording).
    fn decide(&mut self, actors: &[Actor; 2], record: Option<u64>) {
        let envs = self.rollout.worlds.len();
        let slots = self.rollout.team.slots();
        self.rollout.observe();
        if let Some(row) = self.row {
            for e in 0..envs {
                // Still open: an ordinary transition, no end.
                self.open[e] = false;
            }
            self.stats.decisions += envs as u64;
            if row + 1 == self.horizon {
                for role in Role::ALL {
                    let r = role.index();
                    self.chunk.obs[r].extend_from_slice(&self.rollout.obs[r]);
                }
                self.row = None;
                self.full = true;
            } else {
                self.row = Some(row + 1);
            }
        }
        // Every world must be a copy of the owner's state to start a row.
        let recording = record.is_some() && !self.full && self.synced.iter().all(|&s| s);
        if !recording && self.row.is_some() {
            // A chunk whose rows cannot go on is dropped: the learner takes whole chunks only.
            self.row = None;
        }
        if let Some(version) = record.filter(|_| recording && self.row.is_none()) {
            self.chunk.restart(envs, self.horizon, slots);
            self.chunk_version = version;
            self.row = Some(0);
        }
        let width = envs * slots * ACTIONS;
        match self.row {
            Some(row) => {
                for role in Role::ALL {
                    let r = role.index();
                    self.chunk.obs[r].extend_from_slice(&self.rollout.obs[r]);
                }
                for e in 0..envs {
                    let i = row * envs + e;
                    self.chunk.final_index[i] = -1.0;
                    self.open[e] = true;
                }
                sample_team_actions(
                    &mut self.rollout,
                    actors,
                    self.mapping,
                    &mut self.caches,
                    &mut self.chunk.actions[row * width..(row + 1) * width],
                    &mut self.chunk.log_probs[row * width..(row + 1) * width],
                    &mut self.answered,
                );
            }
            None => {
                let (raw, log_probs) = &mut self.scratch;
                sample_team_actions(
                    &mut self.rollout,
                    actors,
                    self.mapping,
                    &mut self.caches,
                    raw,
                    log_probs,
                    &mut self.answered,
                );
            }
        }
    }

    /// A whole chunk and the weights version it started with, if one is waiting; recording resumes at the
    /// next decision after [`Follower::chunk_taken`].
    pub fn take_chunk(&self) -> Option<(&Chunk, u64)> {
        self.full.then_some((&self.chunk, self.chunk_version))
    }

    /// The waiting chunk has been sent (or given up): the next decision starts a new one.
    pub fn chunk_taken(&mut self) {
        self.full = false;
    }
}
