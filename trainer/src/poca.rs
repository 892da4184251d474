//! MA-POCA with curiosity, top to bottom: hyperparameters, the networks it trains, rollout, λ-returns and
//! advantages, losses and the update. Everything follows ML-Agents' PyTorch POCA trainer
//! (`ml-agents/mlagents/trainers/poca/optimizer_torch.py`, `poca/trainer.py`; Cohen et al., "On the Use and
//! Misuse of Absorbing States in Multi-agent Reinforcement Learning", 2021) and its curiosity module (Pathak
//! et al., "Curiosity-driven Exploration by Self-supervised Prediction", ICML 2017); where this file departs
//! from them, the comment says so and why.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use tender_world::{Action, EnergyMode, Role, Scenario};

use crate::episodes::{EpisodeRules, GoalCurriculum, step_decision_with};
use crate::nets::*;
use crate::nn::*;
use tender_agents::mop_up::MopUpTakeover;
// The data layout, the training worlds and the two-core plumbing live beside this file; re-exported so
// that `poca::*` is the whole algorithm's interface.
use crate::parallel::over_caches;
pub use crate::parallel::{
    StepScratch, critic_in_batches, critic_in_batches_with, update_minibatch,
};
pub use crate::rollout::{EpisodeEnd, Rollout, observe_team};
pub use crate::team::{Team, UpdateBuffer, gather, gather_into, role_actions};

// ---------------------------------------------------------------------------------------------------------
// Hyperparameters

/// Training settings. Defaults are ML-Agents' POCA defaults (`settings.py`; `docs/algorithms.md` §2) unless the field says otherwise.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Hyperparameters {
    /// Adam learning rate, decayed linearly to [`LEARNING_RATE_FLOOR`] over `max_steps` (`docs/algorithms.md` §2.6).
    pub learning_rate: f32,
    /// Entropy bonus β, decayed linearly to [`BETA_FLOOR`].
    pub beta: f32,
    /// PPO clip ε (also the value/baseline clip, in reward units), decayed linearly to [`EPSILON_FLOOR`].
    pub epsilon: f32,
    /// GAE-style λ of the λ-return.
    pub lambd: f32,
    /// Discount of the extrinsic stream.
    pub gamma: f32,
    /// Passes over each update buffer.
    pub num_epoch: usize,
    /// Agent samples per minibatch (rounded to whole team steps here: one team step holds every agent's sample).
    pub batch_size: usize,
    /// An update runs once the buffer holds more than this many agent steps.
    pub buffer_size: usize,
    /// Steps per trajectory chunk before it is processed (bootstrapped with V at the cut).
    pub time_horizon: usize,
    /// Total agent steps; the schedules reach their floors here.
    pub max_steps: u64,
    /// Curiosity reward strength. ML-Agents' default is 1.0; its example configs use 0.02 next to small
    /// extrinsic rewards, and our per-step extrinsic rewards are of order 0.01, so 0.02 is the default here.
    pub curiosity_strength: f32,
    /// Discount of the curiosity stream (`docs/algorithms.md` §3).
    pub curiosity_gamma: f32,
    /// ICM learning rate (own Adam, no schedule; `docs/algorithms.md` §3).
    pub curiosity_learning_rate: f32,
    /// Turns the curiosity module off (ablation): a single extrinsic stream.
    pub use_curiosity: bool,
    /// Parallel environments per rollout (ours: enough team steps per chunk to keep both cores busy).
    pub envs: usize,
    /// World steps per decision: the action is held and the rewards summed over them; `gamma`, `lambd` and
    /// `time_horizon` count decisions (ML-Agents' `DecisionRequester.DecisionPeriod`, default 5). Checkpoints
    /// without this field were trained with a decision every step.
    #[serde(default = "legacy_decision_period")]
    pub decision_period: u32,
    /// How a raw Gaussian sample becomes an environment action (checkpoints without it used `clamp3`).
    #[serde(default = "legacy_action_mapping")]
    pub action_mapping: ActionMapping,
    /// Decisions after which a training episode is cut (a truncation); 0: only the scenario's `max_steps`.
    #[serde(default)]
    pub episode_decisions: u32,
    /// Decisions without new coverage after which a training episode is cut (a truncation); 0: never.
    #[serde(default)]
    pub stall_decisions: u32,
    /// Coverage goals below 1.0, rising, that end a training episode as a success (with the finish bonus)
    /// before full coverage is required; empty: full coverage only.
    #[serde(default)]
    pub coverage_goals: Vec<f64>,
    /// Success rate over the last [`crate::episodes::GOAL_WINDOW`] episodes that raises the coverage goal.
    #[serde(default = "default_goal_promotion")]
    pub goal_promotion: f32,
    /// Coverage at which a training episode ends as a success, the last coverage goal (ours; 1.0, full
    /// coverage, by default). Below 1.0 the team learns a sweep that hands the rest to a mop-up
    /// (`--planner learned+mop-up`, `agents/src/mop_up.rs`), which is how it is then evaluated.
    #[serde(default = "default_success_coverage")]
    pub success_coverage: f64,
    /// Train in hard energy (a worker with no charge stops, as at evaluation) instead of soft.
    #[serde(default)]
    pub hard_energy: bool,
    /// Workers see uncovered area that the paper's communication image cannot show
    /// ([`tender_world::ObservationOptions::mark_uncovered`]); ours, off by default (the paper's observation).
    #[serde(default)]
    pub mark_uncovered: bool,
    /// Workers see the uncovered area at a middle scale too, a fourth channel of their communication image
    /// ([`tender_world::ObservationOptions::middle_scale`]); ours, off by default. It widens the worker's
    /// observation: a policy trained without it starts this with the new channel's first-layer weights at
    /// zero (`Networks::widen_from`), so it acts as before until trained.
    #[serde(default)]
    pub middle_scale: bool,
    /// Stations see how near each worker in their communication image is to exhaustion
    /// ([`tender_world::ObservationOptions::station_sees_need`]); ours, off by default. The same channels
    /// with other values, so a policy trained without it can be continued with it.
    #[serde(default)]
    pub station_sees_need: bool,
    /// Frontier shaping per metre ([`crate::episodes`]): potential-based, from each worker's geodesic
    /// distance to the nearest uncovered point; ours, 0 (off) by default.
    #[serde(default)]
    pub frontier_shaping: f32,
    /// Fraction of training episodes that start in the end game ([`crate::rollout::begin_episode`]): all
    /// of the area covered but a few holes, so that finishing (and its bonus) is seen; ours, 0 (off) by
    /// default. A reverse curriculum in the sense of Florensa et al., "Reverse curriculum generation for
    /// reinforcement learning", CoRL 2017: start where the goal is near.
    #[serde(default)]
    pub endgame_starts: f32,
    /// Most holes left uncovered in an end-game start (each start draws 1 to this many).
    #[serde(default = "default_endgame_holes")]
    pub endgame_holes: u32,
    /// Decisions after which an episode that started late (an end-game or a part start) is cut (a
    /// truncation), instead of `episode_decisions`; 0: the same cap as every episode.
    #[serde(default)]
    pub endgame_decisions: u32,
    /// Fraction of training episodes that are a part of the area ([`crate::rollout::begin_episode`]): all
    /// of it covered but one disc of `region_radius` metres, the team inside it with full batteries, so
    /// that a region's sweep is seen to its end (a decomposed task); ours, 0 (off) by default. Drawn
    /// after the end-game share: `endgame_starts + region_starts` is at most 1.
    #[serde(default)]
    pub region_starts: f32,
    /// Radius of a part start's region, in metres.
    #[serde(default = "default_region_radius")]
    pub region_radius: f32,
    /// A planner (`greedy`, `mobile-bcd`, `static-mstc`, `mobile-mstc`), or `greedy-in-view` (greedy,
    /// its workers labelled only when their target lies inside their perception image:
    /// [`crate::expert::GREEDY_IN_VIEW`]), asked, at every decision of the training worlds, what it would do there; its actions are the targets of an imitation term in the
    /// actors' loss (`""`: off, the default). ML-Agents' behavioral cloning
    /// (`mlagents/trainers/torch_entities/components/bc/module.py`) imitates recorded demonstrations with
    /// its own optimizer; here the expert labels the states the policy itself visits (DAgger: Ross, Gordon
    /// and Bagnell, "A Reduction of Imitation Learning and Structured Prediction to No-Regret Online
    /// Learning", AISTATS 2011), and the term is part of the actors' objective. In-process training only
    /// (rollout workers do not send labels).
    #[serde(default)]
    pub imitation_expert: String,
    /// Weight of the imitation term: `strength · mean((μ − a_expert)²)` over action components, `μ` the
    /// actor's mean and `a_expert` the expert's action in raw units (ML-Agents' BC `strength`, default
    /// 1.0; it uses the sampled action where this uses the mean, which is what evaluation acts on).
    #[serde(default = "default_imitation_strength")]
    pub imitation_strength: f32,
    /// Agent decisions over which the imitation weight decays linearly to 0 (ML-Agents' BC `steps`);
    /// 0: constant.
    #[serde(default)]
    pub imitation_steps: u64,
    /// Which actors imitate: `both` (the default), `workers` or `stations`. An expert that acts on
    /// what an agent cannot see (greedy's workers pick targets from the whole map) teaches only noise;
    /// its stations' rule (drive to the exhausted worker) is in the station's observation.
    #[serde(default = "default_imitation_roles")]
    pub imitation_roles: String,
    /// The expert labels only states whose coverage is at least this (0: every state): an expert for the
    /// end game only, where the team's own sweep is better than the expert's.
    #[serde(default)]
    pub imitation_from_coverage: f32,
    /// The mop-up in the training worlds (ours; 0, off, by default): a worker that covers less than
    /// `mop_up_area` square metres in this many simulated seconds of being free to work is driven by
    /// greedy's nearest-uncovered rule for the rest of its training episode
    /// ([`tender_agents::mop_up::MopUpTakeover`], the rule `--planner learned+mop-up` evaluates with), and
    /// its decisions from then on are left out of its actor's loss (the critic still sees the team's
    /// state). Training episodes then end the way evaluated ones do, with the finish bonus. In-process
    /// training only.
    #[serde(default)]
    pub mop_up_seconds: f32,
    /// The mop-up's area, in square metres (see `mop_up_seconds`).
    #[serde(default = "default_mop_up_area")]
    pub mop_up_area: f32,
}

fn legacy_decision_period() -> u32 {
    1
}
fn legacy_action_mapping() -> ActionMapping {
    ActionMapping::Clamp3
}
fn default_goal_promotion() -> f32 {
    0.8
}
fn default_success_coverage() -> f64 {
    1.0
}
fn default_region_radius() -> f32 {
    25.0
}

fn default_endgame_holes() -> u32 {
    8
}
fn default_imitation_strength() -> f32 {
    1.0
}
fn default_mop_up_area() -> f32 {
    tender_agents::mop_up::MOP_UP_AREA
}
fn default_imitation_roles() -> String {
    "both".to_string()
}

impl Default for Hyperparameters {
    fn default() -> Self {
        Hyperparameters {
            learning_rate: 3e-4,
            beta: 5e-3,
            epsilon: 0.2,
            lambd: 0.95,
            gamma: 0.99,
            num_epoch: 3,
            batch_size: 1024,
            buffer_size: 10240,
            time_horizon: 64,
            max_steps: 2_000_000,
            curiosity_strength: 0.02,
            curiosity_gamma: 0.99,
            curiosity_learning_rate: 3e-4,
            use_curiosity: true,
            envs: 16,
            decision_period: 5,
            action_mapping: ActionMapping::Clip,
            episode_decisions: 0,
            stall_decisions: 0,
            coverage_goals: Vec::new(),
            goal_promotion: default_goal_promotion(),
            success_coverage: default_success_coverage(),
            hard_energy: false,
            mark_uncovered: false,
            middle_scale: false,
            station_sees_need: false,
            frontier_shaping: 0.0,
            endgame_starts: 0.0,
            endgame_holes: default_endgame_holes(),
            endgame_decisions: 0,
            region_starts: 0.0,
            region_radius: default_region_radius(),
            imitation_expert: String::new(),
            imitation_strength: default_imitation_strength(),
            imitation_steps: 0,
            imitation_roles: default_imitation_roles(),
            imitation_from_coverage: 0.0,
            mop_up_seconds: 0.0,
            mop_up_area: default_mop_up_area(),
        }
    }
}

impl Hyperparameters {
    /// Checks every value; on failure returns `(field, value, reason)`.
    pub fn validate(&self) -> Result<(), (&'static str, String, &'static str)> {
        fn check(
            ok: bool,
            key: &'static str,
            value: impl std::fmt::Display,
            reason: &'static str,
        ) -> Result<(), (&'static str, String, &'static str)> {
            if ok {
                Ok(())
            } else {
                Err((key, value.to_string(), reason))
            }
        }
        let unit = |x: f32| x.is_finite() && x > 0.0 && x <= 1.0;
        check(
            self.learning_rate.is_finite() && self.learning_rate > 0.0 && self.learning_rate < 1.0,
            "learning_rate",
            self.learning_rate,
            "must be in (0, 1)",
        )?;
        check(
            self.beta.is_finite() && self.beta >= 0.0 && self.beta < 1.0,
            "beta",
            self.beta,
            "must be in [0, 1)",
        )?;
        check(
            self.epsilon.is_finite() && self.epsilon > 0.0 && self.epsilon < 1.0,
            "epsilon",
            self.epsilon,
            "must be in (0, 1)",
        )?;
        check(
            self.lambd.is_finite() && (0.0..=1.0).contains(&self.lambd),
            "lambd",
            self.lambd,
            "must be in [0, 1]",
        )?;
        check(unit(self.gamma), "gamma", self.gamma, "must be in (0, 1]")?;
        check(
            unit(self.curiosity_gamma),
            "curiosity_gamma",
            self.curiosity_gamma,
            "must be in (0, 1]",
        )?;
        check(
            (1..=100).contains(&self.num_epoch),
            "num_epoch",
            self.num_epoch,
            "must be 1 to 100",
        )?;
        check(
            (1..=1 << 20).contains(&self.batch_size),
            "batch_size",
            self.batch_size,
            "must be 1 to 1048576",
        )?;
        check(
            self.buffer_size >= self.batch_size && self.buffer_size <= 1 << 22,
            "buffer_size",
            self.buffer_size,
            "must be at least batch_size and at most 4194304",
        )?;
        check(
            (1..=100_000).contains(&self.time_horizon),
            "time_horizon",
            self.time_horizon,
            "must be 1 to 100000",
        )?;
        check(
            self.max_steps > 0,
            "max_steps",
            self.max_steps,
            "must be at least 1",
        )?;
        check(
            self.curiosity_strength.is_finite() && self.curiosity_strength >= 0.0,
            "curiosity_strength",
            self.curiosity_strength,
            "must be finite and at least 0",
        )?;
        check(
            self.curiosity_learning_rate.is_finite()
                && self.curiosity_learning_rate > 0.0
                && self.curiosity_learning_rate < 1.0,
            "curiosity_learning_rate",
            self.curiosity_learning_rate,
            "must be in (0, 1)",
        )?;
        check(
            (1..=1024).contains(&self.envs),
            "envs",
            self.envs,
            "must be 1 to 1024",
        )?;
        check(
            (1..=1000).contains(&self.decision_period),
            "decision_period",
            self.decision_period,
            "must be 1 to 1000 world steps",
        )?;
        let goals = &self.coverage_goals;
        check(
            goals.iter().all(|g| g.is_finite() && *g > 0.0 && *g < 1.0)
                && goals.windows(2).all(|w| w[0] < w[1]),
            "coverage_goals",
            format!("{goals:?}"),
            "must be rising values in (0, 1) (success_coverage, 1.0 by default, is always the last goal)",
        )?;
        check(
            self.success_coverage > 0.0 && self.success_coverage <= 1.0,
            "success_coverage",
            self.success_coverage,
            "must be in (0, 1]",
        )?;
        check(
            goals.iter().all(|g| *g < self.success_coverage),
            "coverage_goals",
            format!("{goals:?}"),
            "must be below success_coverage",
        )?;
        check(
            unit(self.goal_promotion),
            "goal_promotion",
            self.goal_promotion,
            "must be in (0, 1]",
        )?;
        check(
            self.frontier_shaping.is_finite() && (0.0..=10.0).contains(&self.frontier_shaping),
            "frontier_shaping",
            self.frontier_shaping,
            "must be 0 (off) to 10 per metre",
        )?;
        check(
            self.endgame_starts.is_finite() && (0.0..=1.0).contains(&self.endgame_starts),
            "endgame_starts",
            self.endgame_starts,
            "must be a fraction of the episodes, 0 (off) to 1",
        )?;
        check(
            self.region_starts.is_finite()
                && (0.0..=1.0).contains(&self.region_starts)
                && self.endgame_starts + self.region_starts <= 1.0,
            "region_starts",
            self.region_starts,
            "must be a fraction of the episodes, 0 (off) to 1 - endgame_starts",
        )?;
        check(
            self.region_radius.is_finite() && (0.5..=10_000.0).contains(&self.region_radius),
            "region_radius",
            self.region_radius,
            "must be 0.5 to 10000 metres",
        )?;
        check(
            (1..=1000).contains(&self.endgame_holes),
            "endgame_holes",
            self.endgame_holes,
            "must be 1 to 1000",
        )?;
        check(
            self.imitation_expert.is_empty()
                || crate::expert::expert_names().contains(&self.imitation_expert.as_str()),
            "imitation_expert",
            format!("{:?}", self.imitation_expert),
            "must be \"\" (off), a planner (greedy, mobile-bcd, static-mstc, mobile-mstc) or greedy-in-view",
        )?;
        check(
            (0.0..=1.0).contains(&self.imitation_from_coverage),
            "imitation_from_coverage",
            self.imitation_from_coverage,
            "must be 0 to 1",
        )?;
        check(
            matches!(
                self.imitation_roles.as_str(),
                "both" | "workers" | "stations"
            ),
            "imitation_roles",
            format!("{:?}", self.imitation_roles),
            "must be \"both\", \"workers\" or \"stations\"",
        )?;
        check(
            self.imitation_strength.is_finite() && self.imitation_strength >= 0.0,
            "imitation_strength",
            self.imitation_strength,
            "must be finite and at least 0",
        )?;
        check(
            self.mop_up_seconds.is_finite() && (0.0..=1e6).contains(&self.mop_up_seconds),
            "mop_up_seconds",
            self.mop_up_seconds,
            "must be 0 (off) to 1000000 simulated seconds",
        )?;
        check(
            self.mop_up_area.is_finite() && self.mop_up_area > 0.0,
            "mop_up_area",
            self.mop_up_area,
            "must be a positive number of square metres",
        )?;
        Ok(())
    }

    /// The training worlds' mop-up rule, or `None` with `mop_up_seconds` 0 (off).
    pub fn mop_up_rule(&self) -> Option<tender_agents::mop_up::MopUpRule> {
        (self.mop_up_seconds > 0.0).then_some(tender_agents::mop_up::MopUpRule {
            idle_seconds: self.mop_up_seconds,
            area: self.mop_up_area,
        })
    }

    /// Whether each role's actor (`Role::index`) imitates the expert ([`Hyperparameters::imitation_roles`]).
    pub fn imitating_roles(&self) -> [bool; 2] {
        match self.imitation_roles.as_str() {
            "workers" => [true, false],
            "stations" => [false, true],
            _ => [true, true],
        }
    }

    /// The imitation term's weight after `step` agent decisions (0 with no expert).
    pub fn imitation_weight(&self, step: u64) -> f32 {
        if self.imitation_expert.is_empty() {
            return 0.0;
        }
        if self.imitation_steps == 0 {
            return self.imitation_strength;
        }
        self.imitation_strength * (1.0 - step as f32 / self.imitation_steps as f32).max(0.0)
    }

    /// The coverage-goal curriculum of these hyperparameters, at `level` (0: a new one; else resumed).
    pub fn goal_curriculum(&self, level: usize) -> GoalCurriculum {
        GoalCurriculum::new(
            &self.coverage_goals,
            self.success_coverage,
            self.goal_promotion,
            level,
        )
    }

    /// The training-episode settings of these hyperparameters.
    pub fn episode_rules(&self) -> EpisodeRules {
        EpisodeRules {
            decision_period: self.decision_period.max(1),
            episode_decisions: self.episode_decisions,
            stall_decisions: self.stall_decisions,
            endgame_decisions: self.endgame_decisions,
            frontier_shaping: self.frontier_shaping,
            gamma: self.gamma,
        }
    }
    /// The energy mode of the training worlds.
    pub fn energy_mode(&self) -> EnergyMode {
        if self.hard_energy {
            EnergyMode::Hard
        } else {
            EnergyMode::Soft
        }
    }
    /// What the agents see beyond the paper's observation.
    pub fn observation_options(&self) -> tender_world::ObservationOptions {
        tender_world::ObservationOptions {
            mark_uncovered: self.mark_uncovered,
            middle_scale: self.middle_scale,
            station_sees_need: self.station_sees_need,
        }
    }
}

/// Schedule floors as in ML-Agents' code (`docs/algorithms.md` §2.6; its docs say "to 0").
pub const LEARNING_RATE_FLOOR: f32 = 1e-10;
pub const EPSILON_FLOOR: f32 = 0.1;
pub const BETA_FLOOR: f32 = 1e-5;
/// Learning rate, ε and β at agent step `step` (`docs/algorithms.md` §2.6).
pub fn scheduled(h: &Hyperparameters, step: u64) -> (f32, f32, f32) {
    (
        linear_schedule(h.learning_rate, LEARNING_RATE_FLOOR, step, h.max_steps),
        linear_schedule(h.epsilon, EPSILON_FLOOR, step, h.max_steps),
        linear_schedule(h.beta, BETA_FLOOR, step, h.max_steps),
    )
}

/// Fisher-Yates shuffle from the trainer's seeded generator.
pub fn shuffle(order: &mut [usize], rng: &mut ChaCha8Rng) {
    for i in (1..order.len()).rev() {
        let j = rng.random_range(0..=i);
        order.swap(i, j);
    }
}

/// The scenario as trained in a curriculum stage: stage 1 keeps the first worker and the first station.
pub fn stage_scenario(mut scenario: Scenario, stage: u32) -> Scenario {
    if stage == 1 {
        scenario.workers.count = 1;
        scenario.workers.start.truncate(1);
        scenario.stations.count = 1;
        scenario.stations.start.truncate(1);
    }
    scenario
}

/// Weights of the value and baseline losses in the combined objective (`docs/algorithms.md` §2.5).
pub const VALUE_LOSS_WEIGHT: f32 = 0.5;
pub const BASELINE_LOSS_WEIGHT: f32 = 0.5;
/// Advantage standardization epsilon (`docs/algorithms.md` §2.4).
pub const ADVANTAGE_EPS: f32 = 1e-10;

/// `linear` decay: `(x0 − floor) · (1 − min(s, max) / max) + floor` (`docs/algorithms.md` §2.6).
pub fn linear_schedule(initial: f32, floor: f32, step: u64, max_steps: u64) -> f32 {
    let progress = (step.min(max_steps) as f64 / max_steps.max(1) as f64) as f32;
    (initial - floor) * (1.0 - progress) + floor
}

// ---------------------------------------------------------------------------------------------------------
// The networks one training run owns

/// Actors per role, the shared critic, curiosity per role, and their optimizers.
#[derive(Clone, Debug)]
pub struct Networks {
    pub actors: [Actor; 2],
    pub critic: Critic,
    pub curiosity: [Curiosity; 2],
    pub optimizer: Adam,
    pub curiosity_optimizers: [Adam; 2],
    /// Curiosity rewards are zero until the ICM has had an update (`docs/algorithms.md` §3).
    pub curiosity_updates: u64,
}

impl Networks {
    /// Networks for the paper's observation.
    pub fn new(seed: u64) -> Networks {
        Networks::observing(seed, tender_world::ObservationOptions::default())
    }
    /// Networks for the observation with `options` (the same draws as [`Networks::new`] where the
    /// options leave every shape as the paper's).
    pub fn observing(seed: u64, options: tender_world::ObservationOptions) -> Networks {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        Networks {
            actors: [
                Actor::observing(Role::Worker, options, &mut rng),
                Actor::observing(Role::Station, options, &mut rng),
            ],
            critic: Critic::observing(options, &mut rng),
            curiosity: [
                Curiosity::observing(Role::Worker, options, &mut rng),
                Curiosity::observing(Role::Station, options, &mut rng),
            ],
            optimizer: Adam::default(),
            curiosity_optimizers: [Adam::default(), Adam::default()],
            curiosity_updates: 0,
        }
    }

    /// The modules the policy optimizer steps, in a fixed order: actors, then the critic.
    pub(crate) fn policy_modules(&mut self) -> [&mut dyn Module; 3] {
        let [worker, station] = &mut self.actors;
        [worker, station, &mut self.critic]
    }
}

impl Module for Networks {
    fn visit(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param)) {
        let _ = prefix;
        self.actors[0].visit("actor.worker", f);
        self.actors[1].visit("actor.station", f);
        self.critic.visit("critic", f);
        self.curiosity[0].visit("curiosity.worker", f);
        self.curiosity[1].visit("curiosity.station", f);
    }
}

// ---------------------------------------------------------------------------------------------------------
// λ-returns and bootstrapping (`docs/algorithms.md` §2.4)

/// The value an agent's trajectory bootstraps on at its cut. Zero only when the agent is done, every
/// groupmate in its last step is done too, and the episode was not interrupted (max steps); a cut at the
/// time horizon, a max-step interrupt and an individual death all bootstrap on the group value.
/// Streams that ignore `done` (curiosity) always bootstrap.
pub fn bootstrap_value(
    agent_done: bool,
    all_groupmates_done: bool,
    interrupted: bool,
    ignore_done: bool,
    next_value: f32,
) -> f32 {
    if agent_done && all_groupmates_done && !interrupted && !ignore_done {
        0.0
    } else {
        next_value
    }
}

/// TD(λ) returns of one trajectory, backwards: `G_{T−1} = r + γ v_T`,
/// `G_t = r_t + γ[(1 − λ) v_{t+1} + λ G_{t+1}]`.
pub fn lambda_returns(
    rewards: &[f32],
    values: &[f32],
    bootstrap: f32,
    gamma: f32,
    lambd: f32,
    out: &mut [f32],
) {
    let n = rewards.len();
    assert_eq!(values.len(), n);
    if n == 0 {
        return;
    }
    out[n - 1] = rewards[n - 1] + gamma * bootstrap;
    for t in (0..n - 1).rev() {
        out[t] = rewards[t] + gamma * ((1.0 - lambd) * values[t + 1] + lambd * out[t + 1]);
    }
}

/// Advantage = λ-return − counterfactual baseline (not V), averaged over the first `streams` streams
/// (`docs/algorithms.md` §2.4, §3). `returns` and `baselines` are `(samples, STREAMS)`.
pub fn compute_advantages(returns: &[f32], baselines: &[f32], streams: usize, out: &mut [f32]) {
    for (i, a) in out.iter_mut().enumerate() {
        let mut sum = 0.0;
        for k in 0..streams {
            sum += returns[i * STREAMS + k] - baselines[i * STREAMS + k];
        }
        *a = sum / streams as f32;
    }
}

/// Standardizes advantages over the whole update buffer (`docs/algorithms.md` §2.4).
pub fn standardize(values: &mut [f32]) {
    let n = values.len().max(1) as f64;
    let mean = values.iter().map(|&v| v as f64).sum::<f64>() / n;
    let var = values
        .iter()
        .map(|&v| (v as f64 - mean).powi(2))
        .sum::<f64>()
        / n;
    let std = var.sqrt() as f32;
    for v in values.iter_mut() {
        *v = (*v - mean as f32) / (std + ADVANTAGE_EPS);
    }
}

// ---------------------------------------------------------------------------------------------------------
// Losses and gradients of one minibatch (`docs/algorithms.md` §2.5)

/// Loss terms of one minibatch (or their averages over an update).
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct LossReport {
    pub policy: f32,
    pub value: f32,
    pub baseline: f32,
    pub entropy: f32,
    pub curiosity_forward: f32,
    pub curiosity_inverse: f32,
    /// The imitation term (weighted), 0 with no expert.
    pub imitation: f32,
}

impl LossReport {
    pub(crate) fn add(&mut self, other: &LossReport, weight: f32) {
        self.policy += weight * other.policy;
        self.value += weight * other.value;
        self.baseline += weight * other.baseline;
        self.entropy += weight * other.entropy;
        self.curiosity_forward += weight * other.curiosity_forward;
        self.curiosity_inverse += weight * other.curiosity_inverse;
        self.imitation += weight * other.imitation;
    }
}

/// Scalars of one update step.
#[derive(Clone, Copy, Debug)]
pub struct StepSettings {
    pub epsilon: f32,
    pub beta: f32,
    pub streams: usize,
    /// Agent samples of the whole minibatch (halves normalize by it so their gradients add up).
    pub total_samples: usize,
    pub use_curiosity: bool,
    /// Weight of the imitation term ([`Hyperparameters::imitation_weight`]); it applies to a batch that
    /// carries expert actions, for the roles in `imitating` (`Role::index`).
    pub imitation: f32,
    pub imitating: [bool; 2],
}

/// Forward caches reused from one minibatch to the next (their buffers keep their memory).
#[derive(Clone, Debug, Default)]
pub struct Workspace {
    pub actors: [ActorCache; 2],
    pub critic: CriticCache,
    pub curiosity: [CuriosityCache; 2],
}

/// Gradient of the clipped regression `max((G − x)², (G − x̃)²)`, `x̃ = x_old + clip(x − x_old, ±ε)`,
/// with respect to x, and its value.
#[inline]
fn clipped_regression(target: f32, x: f32, old: f32, epsilon: f32) -> (f32, f32) {
    let clipped = old + (x - old).clamp(-epsilon, epsilon);
    let plain = (target - x) * (target - x);
    let limited = (target - clipped) * (target - clipped);
    if plain >= limited {
        (plain, -2.0 * (target - x))
    } else if (x - old).abs() < epsilon {
        (limited, -2.0 * (target - clipped))
    } else {
        (limited, 0.0)
    }
}

/// Forward and backward of the POCA objective `L_π + 0.5 (L_V + 0.5 L_B) − β H` on `batch`, accumulating
/// gradients into `nets` (actors and critic), and of the ICM loss into `nets.curiosity`. Returns the loss
/// terms weighted by this batch's share of `settings.total_samples`.
pub fn minibatch_gradients(
    nets: &mut Networks,
    team: Team,
    batch: &UpdateBuffer,
    settings: StepSettings,
    workspace: &mut Workspace,
) -> LossReport {
    let slots = team.slots();
    let team_steps = batch.team_steps;
    let n_total = settings.total_samples as f32;
    let components = ACTIONS as f32;
    let mut report = LossReport::default();
    let imitate = settings.imitation > 0.0 && batch.expert.len() == team_steps * slots * ACTIONS;
    // Policy: PPO clip per action component (`docs/algorithms.md` §2.5) and the entropy bonus.
    for role in Role::ALL {
        let r = role.index();
        let count = team.count(role);
        if count == 0 || team_steps == 0 {
            continue;
        }
        let rows = team_steps * count;
        let actor = &mut nets.actors[r];
        let cache = &mut workspace.actors[r];
        actor.forward(&batch.obs[r], rows, cache);
        let mut dmean = vec![0.0; rows * ACTIONS];
        let log_std = actor.head.log_std.value.clone();
        let mut dlog_std = vec![0.0; ACTIONS];
        for row in 0..rows {
            let (g, k) = (row / count, row % count);
            let slot = team.slot(role, k);
            let sample = g * slots + slot;
            if !batch.acting.is_empty() && batch.acting[sample] == 0.0 {
                continue; // The mop-up drove this agent (`Hyperparameters::mop_up_seconds`).
            }
            let advantage = batch.advantages[sample];
            for a in 0..ACTIONS {
                let raw = batch.actions[sample * ACTIONS + a];
                let mu = cache.mean.out[row * ACTIONS + a];
                let new = gaussian_log_prob(raw, mu, log_std[a]);
                let ratio = (new - batch.log_probs[sample * ACTIONS + a]).exp();
                let unclipped = ratio * advantage;
                let clipped =
                    ratio.clamp(1.0 - settings.epsilon, 1.0 + settings.epsilon) * advantage;
                report.policy -= unclipped.min(clipped) / (n_total * components);
                // d(−min)/d logπ: only the unclipped branch carries gradient.
                let active = unclipped <= clipped;
                if active {
                    let dlogp = -unclipped / (n_total * components);
                    let (dmu, dls) = gaussian_log_prob_grad(raw, mu, log_std[a]);
                    dmean[row * ACTIONS + a] = dlogp * dmu;
                    dlog_std[a] += dlogp * dls;
                }
            }
            // Imitation: the mean pulled towards the expert's action (`Hyperparameters::imitation_expert`).
            if imitate && settings.imitating[r] {
                for a in 0..ACTIONS {
                    let at = row * ACTIONS + a;
                    let label = batch.expert[sample * ACTIONS + a];
                    if label.is_nan() {
                        continue; // `expert::NO_LABEL`: the expert says nothing here.
                    }
                    let diff = cache.mean.out[at] - label;
                    report.imitation += settings.imitation * diff * diff / (n_total * components);
                    dmean[at] += 2.0 * settings.imitation * diff / (n_total * components);
                }
            }
            // Entropy: mean over dimensions, state-independent here.
            let mut entropy = 0.0;
            for a in 0..ACTIONS {
                let (h, dh) = gaussian_entropy(log_std[a]);
                entropy += h / components;
                dlog_std[a] -= settings.beta * dh / components / n_total;
            }
            report.entropy += entropy / n_total;
        }
        actor.backward(cache, &mut dmean);
        for (g, d) in actor.head.log_std.grad.iter_mut().zip(&dlog_std) {
            *g += d;
        }
    }
    // Critic: clipped value and baseline losses against the same λ-return (`docs/algorithms.md` §2.5).
    let absent = vec![0.0; team_steps * slots];
    let team_batch = TeamBatch {
        team_steps,
        workers: team.workers,
        stations: team.stations,
        obs: [&batch.obs[0], &batch.obs[1]],
        actions: &batch.actions,
        absent: &absent,
    };
    let cache = &mut workspace.critic;
    nets.critic.forward(&team_batch, cache);
    let values = nets.critic.values(cache).to_vec();
    let baselines = nets.critic.baselines(cache).to_vec();
    let mut dvalues = vec![0.0; team_steps * STREAMS];
    let mut dbaselines = vec![0.0; team_steps * slots * STREAMS];
    let streams = settings.streams as f32;
    for g in 0..team_steps {
        for s in 0..slots {
            let sample = g * slots + s;
            for k in 0..settings.streams {
                let target = batch.returns[sample * STREAMS + k];
                let (lv, dv) = clipped_regression(
                    target,
                    values[g * STREAMS + k],
                    batch.old_values[g * STREAMS + k],
                    settings.epsilon,
                );
                let (lb, db) = clipped_regression(
                    target,
                    baselines[sample * STREAMS + k],
                    batch.old_baselines[sample * STREAMS + k],
                    settings.epsilon,
                );
                report.value += lv / (streams * n_total);
                report.baseline += lb / (streams * n_total);
                dvalues[g * STREAMS + k] += VALUE_LOSS_WEIGHT * dv / (streams * n_total);
                dbaselines[sample * STREAMS + k] +=
                    VALUE_LOSS_WEIGHT * BASELINE_LOSS_WEIGHT * db / (streams * n_total);
            }
        }
    }
    nets.critic
        .backward(cache, &dvalues, &dbaselines, team.workers);
    // Curiosity: the ICM loss on the same samples, its own optimizer (`docs/algorithms.md` §2.7).
    if settings.use_curiosity {
        for role in Role::ALL {
            let r = role.index();
            let count = team.count(role);
            if count == 0 || team_steps == 0 {
                continue;
            }
            let rows = team_steps * count;
            let actions = role_actions(team, role, team_steps, &batch.actions);
            let cache = &mut workspace.curiosity[r];
            nets.curiosity[r].forward(&batch.obs[r], &batch.next_obs[r], &actions, rows, cache);
            let loss = nets.curiosity[r].backward(cache, &actions);
            // The ICM loss is a mean over its own batch; rescale so that halves add up.
            let share = rows as f32 / (n_total * count as f32 / slots as f32);
            scale_gradients(&mut nets.curiosity[r], share);
            report.curiosity_forward += loss.forward * share;
            report.curiosity_inverse += loss.inverse * share;
        }
    }
    report
}

fn scale_gradients(module: &mut dyn Module, factor: f32) {
    if factor != 1.0 {
        module.visit("", &mut |_, p| p.grad.iter_mut().for_each(|g| *g *= factor));
    }
}

// ---------------------------------------------------------------------------------------------------------
// Rollout

/// Draws a raw Gaussian action and its per-component log-probs (`docs/algorithms.md` §2.8).
pub fn sample_action(
    mean: &[f32],
    log_std: &[f32],
    rng: &mut ChaCha8Rng,
    raw: &mut [f32],
    log_probs: &mut [f32],
) {
    for a in 0..mean.len() {
        let value = mean[a] + log_std[a].exp() * standard_normal(rng);
        raw[a] = value;
        log_probs[a] = gaussian_log_prob(value, mean[a], log_std[a]);
    }
}

/// A trajectory chunk: `horizon` decisions of `envs` worlds, the unit the rollout hands to the learner (in one
/// process, or as one shared-memory sample from a rollout worker). Every field is `f32`, laid out as the
/// runtime's trajectory message (`tender_runtime::TrajectoryHeader`): flags are 0 or 1, `final_index` is
/// -1 or the index of a final observation.
#[derive(Clone, Debug, Default)]
pub struct Chunk {
    pub envs: usize,
    pub horizon: usize,
    /// Per role `[t][env]` team rows; row `horizon` is the state after the chunk.
    pub obs: [Vec<f32>; 2],
    /// `[t][env][slot][ACTIONS]` raw (unmapped) actions and their per-component log-probs.
    pub actions: Vec<f32>,
    pub log_probs: Vec<f32>,
    /// `[t][env]` team rewards and end flags.
    pub rewards: Vec<f32>,
    pub terminated: Vec<f32>,
    pub truncated: Vec<f32>,
    /// `[t][env]`: the final observation of the episode that ended at this step, or -1.
    pub final_index: Vec<f32>,
    /// Per role the final observations of episodes that ended inside the chunk, in order.
    pub final_obs: [Vec<f32>; 2],
    /// How those episodes ended, [`EpisodeEnd::FLOATS`] each, in the same order.
    pub episodes: Vec<f32>,
    /// `[t][env][slot][ACTIONS]` the imitation expert's actions in raw units
    /// ([`Hyperparameters::imitation_expert`]); empty without one. Not part of the trajectory message.
    pub expert: Vec<f32>,
    /// `[t][env][slot]` 1 where the agent's policy chose the action, 0 where the training worlds' mop-up
    /// drove it ([`Hyperparameters::mop_up_seconds`]; its `actions` entry is then the rule's action in raw
    /// units); empty without a mop-up. Not part of the trajectory message.
    pub acting: Vec<f32>,
}

/// A chunk borrowed from wherever it lies (a [`Chunk`], or a shared-memory sample read in place).
#[derive(Clone, Copy, Debug)]
pub struct ChunkView<'a> {
    pub envs: usize,
    pub horizon: usize,
    pub obs: [&'a [f32]; 2],
    pub actions: &'a [f32],
    pub log_probs: &'a [f32],
    pub rewards: &'a [f32],
    pub terminated: &'a [f32],
    pub truncated: &'a [f32],
    pub final_index: &'a [f32],
    pub final_obs: [&'a [f32]; 2],
    pub episodes: &'a [f32],
    /// Empty, or the expert's actions ([`Chunk::expert`]).
    pub expert: &'a [f32],
    /// Empty, or who acted ([`Chunk::acting`]).
    pub acting: &'a [f32],
}

impl Chunk {
    pub fn view(&self) -> ChunkView<'_> {
        ChunkView {
            envs: self.envs,
            horizon: self.horizon,
            obs: [&self.obs[0], &self.obs[1]],
            actions: &self.actions,
            log_probs: &self.log_probs,
            rewards: &self.rewards,
            terminated: &self.terminated,
            truncated: &self.truncated,
            final_index: &self.final_index,
            final_obs: [&self.final_obs[0], &self.final_obs[1]],
            episodes: &self.episodes,
            expert: &self.expert,
            acting: &self.acting,
        }
    }

    /// Empties the chunk for `envs` worlds and `horizon` decisions, keeping its allocations.
    pub(crate) fn restart(&mut self, envs: usize, horizon: usize, slots: usize) {
        self.envs = envs;
        self.horizon = horizon;
        let [worker_obs, station_obs] = &mut self.obs;
        let [final_worker_obs, final_station_obs] = &mut self.final_obs;
        for v in [
            worker_obs,
            station_obs,
            final_worker_obs,
            final_station_obs,
            &mut self.episodes,
            &mut self.expert,
            &mut self.acting,
        ] {
            v.clear();
        }
        for (v, len) in [
            (&mut self.actions, horizon * envs * slots * ACTIONS),
            (&mut self.log_probs, horizon * envs * slots * ACTIONS),
            (&mut self.rewards, horizon * envs),
            (&mut self.terminated, horizon * envs),
            (&mut self.truncated, horizon * envs),
            (&mut self.final_index, horizon * envs),
        ] {
            v.clear();
            v.resize(len, 0.0);
        }
    }
}

impl ChunkView<'_> {
    /// Ended episodes in the chunk.
    pub fn finals(&self) -> usize {
        self.episodes.len() / EpisodeEnd::FLOATS
    }

    /// The final observation of the episode that ended at team row `i`, if one did.
    fn final_of(&self, i: usize) -> Option<usize> {
        let f = self.final_index[i];
        (f >= 0.0).then_some(f as usize)
    }

    /// Whether this chunk fits `team`: every section as long as its shape says, flags 0 or 1, each final
    /// observation used by exactly one ended row (and every ended row has one), and every number finite.
    /// A learner checks a chunk from another process with this before training on it; the error says what is
    /// wrong.
    pub fn check(&self, team: Team) -> Result<(), String> {
        let (rows, slots) = (self.horizon * self.envs, team.slots());
        let finals = self.finals();
        if self.horizon == 0 || self.envs == 0 {
            return Err(format!(
                "empty chunk ({} decisions of {} worlds)",
                self.horizon, self.envs
            ));
        }
        if !self.episodes.len().is_multiple_of(EpisodeEnd::FLOATS) {
            return Err(format!(
                "episodes: {} floats is not a whole number of episodes",
                self.episodes.len()
            ));
        }
        let width = |role: Role| team.count(role) * team.obs_len(role);
        let expected = [
            (
                "worker observations",
                self.obs[0].len(),
                (rows + self.envs) * width(Role::Worker),
            ),
            (
                "station observations",
                self.obs[1].len(),
                (rows + self.envs) * width(Role::Station),
            ),
            ("actions", self.actions.len(), rows * slots * ACTIONS),
            ("log-probs", self.log_probs.len(), rows * slots * ACTIONS),
            ("rewards", self.rewards.len(), rows),
            ("terminated", self.terminated.len(), rows),
            ("truncated", self.truncated.len(), rows),
            ("final index", self.final_index.len(), rows),
            (
                "final worker observations",
                self.final_obs[0].len(),
                finals * width(Role::Worker),
            ),
            (
                "final station observations",
                self.final_obs[1].len(),
                finals * width(Role::Station),
            ),
        ];
        for (name, len, want) in expected {
            if len != want {
                return Err(format!("{name}: {len} floats, the shape says {want}"));
            }
        }
        if !self.expert.is_empty() && self.expert.len() != rows * slots * ACTIONS {
            return Err(format!(
                "expert actions: {} floats, the shape says {} (or none)",
                self.expert.len(),
                rows * slots * ACTIONS
            ));
        }
        if !self.acting.is_empty() && self.acting.len() != rows * slots {
            return Err(format!(
                "acting flags: {} floats, the shape says {} (or none)",
                self.acting.len(),
                rows * slots
            ));
        }
        if let Some(bad) = self.acting.iter().find(|v| !matches!(v, 0.0 | 1.0)) {
            return Err(format!("an acting flag of {bad} (0 or 1)"));
        }
        let sections = [
            self.obs[0],
            self.obs[1],
            self.actions,
            self.log_probs,
            self.rewards,
            self.final_obs[0],
            self.final_obs[1],
            self.episodes,
            self.expert,
        ];
        if let Some(bad) = sections
            .iter()
            .flat_map(|s| s.iter())
            .find(|v| !v.is_finite())
        {
            return Err(format!("a non-finite number ({bad})"));
        }
        let mut next_final = 0usize;
        for i in 0..rows {
            let (t, u) = (self.terminated[i], self.truncated[i]);
            if !matches!(t, 0.0 | 1.0) || !matches!(u, 0.0 | 1.0) {
                return Err(format!("row {i}: end flags {t}, {u} (0 or 1 each)"));
            }
            let ended = t == 1.0 || u == 1.0;
            let f = self.final_index[i];
            match (ended, f) {
                (false, -1.0) => {}
                (true, f) if f == next_final as f32 => next_final += 1,
                _ => {
                    return Err(format!(
                        "row {i}: final index {f} (ended {ended}; the next final observation is {next_final})"
                    ));
                }
            }
        }
        if next_final != finals {
            return Err(format!("{finals} episode ends for {next_final} ended rows"));
        }
        Ok(())
    }
}

/// Samples every agent's action of every env of `rollout` from `actors` on the rollout's current
/// observations: raw actions and their per-component log-probs into `raw` and `log_probs` (one chunk row,
/// `[env][slot][ACTIONS]`), the mapped actions the worlds take into `env_actions` (`[env][slot]`).
pub fn sample_team_actions(
    rollout: &mut Rollout,
    actors: &[Actor; 2],
    mapping: ActionMapping,
    caches: &mut [ActorCache; 2],
    raw: &mut [f32],
    log_probs: &mut [f32],
    env_actions: &mut [Action],
) {
    let team = rollout.team;
    let (envs, slots) = (rollout.worlds.len(), team.slots());
    for role in Role::ALL {
        let r = role.index();
        let count = team.count(role);
        if count == 0 {
            continue;
        }
        let actor = &actors[r];
        actor.forward(&rollout.obs[r], envs * count, &mut caches[r]);
        let log_std = actor.head.log_std.value.clone();
        for row in 0..envs * count {
            let (e, k) = (row / count, row % count);
            let slot = team.slot(role, k);
            let at = (e * slots + slot) * ACTIONS;
            sample_action(
                &caches[r].mean.out[row * ACTIONS..(row + 1) * ACTIONS],
                &log_std,
                &mut rollout.rng,
                &mut raw[at..at + ACTIONS],
                &mut log_probs[at..at + ACTIONS],
            );
            env_actions[e * slots + slot] = [mapping.apply(raw[at]), mapping.apply(raw[at + 1])];
        }
    }
}

/// Steps every env of `rollout` `hyper.time_horizon` decisions with actions sampled from `actors`, into
/// `chunk` (its allocations reused). Ended episodes keep their final observation and reset, and drive the
/// rollout's coverage-goal curriculum.
pub fn collect_chunk(
    rollout: &mut Rollout,
    actors: &[Actor; 2],
    hyper: &Hyperparameters,
    chunk: &mut Chunk,
) {
    let team = rollout.team;
    let envs = rollout.worlds.len();
    let slots = team.slots();
    let horizon = hyper.time_horizon;
    chunk.restart(envs, horizon, slots);
    let mut caches = [ActorCache::default(), ActorCache::default()];
    let mut env_actions: Vec<Action> = vec![[0.0; 2]; envs * slots];
    let mapping = hyper.action_mapping;
    for t in 0..horizon {
        for role in Role::ALL {
            let r = role.index();
            chunk.obs[r].extend_from_slice(&rollout.obs[r]);
        }
        // Act.
        let row = (t * envs * slots * ACTIONS)..((t + 1) * envs * slots * ACTIONS);
        sample_team_actions(
            rollout,
            actors,
            mapping,
            &mut caches,
            &mut chunk.actions[row.clone()],
            &mut chunk.log_probs[row],
            &mut env_actions,
        );
        // The expert's actions on the same states, in raw units, when the actors imitate one.
        if !rollout.experts.is_empty() {
            let width = envs * slots * ACTIONS;
            chunk.expert.resize((t + 1) * width, 0.0);
            let labels = &mut chunk.expert[t * width..];
            rollout
                .worlds
                .par_iter()
                .zip(rollout.experts.par_iter_mut())
                .zip(labels.par_chunks_mut(slots * ACTIONS))
                .for_each(|((world, expert), out)| expert.label(world, mapping, out));
        }
        // Who acts: a worker the mop-up switched before this decision is the rule's, not the policy's.
        if !rollout.takeovers.is_empty() {
            chunk.acting.resize((t + 1) * envs * slots, 1.0);
            for (e, takeover) in rollout.takeovers.iter().enumerate() {
                for (w, _) in takeover.switched().iter().enumerate().filter(|(_, s)| **s) {
                    chunk.acting[(t * envs + e) * slots + w] = 0.0;
                }
            }
        }
        // One decision of every world in parallel (the action held for `decision_period` steps, a switched
        // worker driven by the mop-up); ended episodes keep their final observation and reset.
        let (rules, goal) = (rollout.rules, rollout.goals.goal());
        let mut takeovers: Vec<Option<&mut MopUpTakeover>> = if rollout.takeovers.is_empty() {
            (0..envs).map(|_| None).collect()
        } else {
            rollout.takeovers.iter_mut().map(Some).collect()
        };
        let results: Vec<_> = rollout
            .worlds
            .par_iter_mut()
            .zip(rollout.clocks.par_iter_mut())
            .zip(rollout.shaping.par_iter_mut())
            .zip(env_actions.par_chunks_mut(slots))
            .zip(takeovers.par_iter_mut())
            .map(|((((world, clock), shaping), actions), takeover)| {
                step_decision_with(
                    world,
                    actions,
                    rules,
                    goal,
                    clock,
                    shaping.as_mut(),
                    takeover.as_deref_mut(),
                )
            })
            .collect();
        // What the mop-up did, in raw units, is what the critic sees of a switched worker.
        if !chunk.acting.is_empty() {
            for i in t * envs * slots..(t + 1) * envs * slots {
                if chunk.acting[i] == 0.0 {
                    let action = env_actions[i - t * envs * slots];
                    chunk.actions[i * ACTIONS] = mapping.invert(action[0]);
                    chunk.actions[i * ACTIONS + 1] = mapping.invert(action[1]);
                }
            }
        }
        let mut ended = Vec::new();
        for (e, result) in results.iter().enumerate() {
            let i = t * envs + e;
            chunk.rewards[i] = result.reward;
            chunk.terminated[i] = result.terminated as u8 as f32;
            chunk.truncated[i] = result.truncated as u8 as f32;
            chunk.final_index[i] = -1.0;
            rollout.episode_returns[e] += result.reward;
            if result.ended() {
                ended.push((e, result.terminated));
            }
        }
        rollout.observe();
        for &(e, success) in &ended {
            let i = t * envs + e;
            chunk.final_index[i] = (chunk.episodes.len() / EpisodeEnd::FLOATS) as f32;
            for role in Role::ALL {
                let r = role.index();
                let width = team.count(role) * team.obs_len(role);
                chunk.final_obs[r].extend_from_slice(&rollout.obs[r][e * width..(e + 1) * width]);
            }
            let world = &rollout.worlds[e];
            let end = EpisodeEnd {
                extrinsic_return: rollout.episode_returns[e],
                coverage: world.coverage(),
                t_finish: world.t_finish(),
                steps: world.steps(),
                success,
            };
            chunk.episodes.extend_from_slice(&end.to_floats());
            rollout.goals.record(success);
            rollout.episode_returns[e] = 0.0;
            rollout.begin(e, rollout.next_seed);
            rollout.next_seed += 1;
            // Only the reset world needs new observations.
            let (w_len, s_len) = (
                team.obs_len(Role::Worker) * team.workers,
                team.obs_len(Role::Station) * team.stations,
            );
            let [worker_obs, station_obs] = &mut rollout.obs;
            observe_team(
                &rollout.worlds[e],
                team,
                (w_len > 0).then(|| &mut worker_obs[e * w_len..(e + 1) * w_len]),
                (s_len > 0).then(|| &mut station_obs[e * s_len..(e + 1) * s_len]),
            );
        }
    }
    for role in Role::ALL {
        let r = role.index();
        chunk.obs[r].extend_from_slice(&rollout.obs[r]);
    }
}

// ---------------------------------------------------------------------------------------------------------
// The learner: chunks → returns and advantages → update buffer → update

/// What one update reports.
#[derive(Clone, Debug, Default, Serialize)]
pub struct UpdateReport {
    pub update: u64,
    pub agent_steps: u64,
    pub losses: LossReport,
    pub learning_rate: f32,
    pub epsilon: f32,
    pub beta: f32,
    pub mean_curiosity_reward: f32,
    /// Episodes that ended since the previous report.
    pub episodes: usize,
    pub mean_return: Option<f32>,
    pub mean_coverage: Option<f64>,
    /// Share of those episodes that ended as a success (full coverage or the coverage goal).
    pub success_rate: Option<f32>,
    /// The coverage goal in force after this update (1.0: full coverage).
    pub coverage_goal: f64,
}

/// Everything of a training run but its worlds: networks, update buffer, counters and the coverage-goal
/// curriculum. It takes chunks ([`Learner::accept`]) from wherever they were collected, and updates when its
/// buffer is full. [`Trainer`] pairs it with a [`Rollout`] in one process; `tender learner` feeds it chunks
/// from rollout worker processes.
pub struct Learner {
    pub hyper: Hyperparameters,
    pub nets: Networks,
    pub team: Team,
    pub buffer: UpdateBuffer,
    pub agent_steps: u64,
    pub updates: u64,
    /// The curriculum as the accepted chunks' episodes drive it (a rollout keeps its own copy, fed by the
    /// same episodes in the same order in one process, and set from the learner's level across processes).
    pub goals: GoalCurriculum,
    /// Episodes that ended in the chunks accepted since the last update.
    pub finished: Vec<EpisodeEnd>,
    rng: ChaCha8Rng,
    scratch: StepScratch,
    value_caches: Vec<CriticCache>,
    curiosity_caches: Vec<CuriosityCache>,
    curiosity_sum: f32,
    curiosity_count: usize,
}

impl Learner {
    pub fn new(
        scenario: &Scenario,
        hyper: Hyperparameters,
        nets: Networks,
        agent_steps: u64,
        seed: u64,
    ) -> Learner {
        Learner {
            team: Team::of(scenario).observing(hyper.observation_options()),
            goals: hyper.goal_curriculum(0),
            hyper,
            nets,
            buffer: UpdateBuffer::default(),
            agent_steps,
            updates: 0,
            finished: Vec::new(),
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0xba7c4),
            scratch: StepScratch::default(),
            value_caches: vec![CriticCache::default(); rayon::current_num_threads().max(1)],
            curiosity_caches: vec![CuriosityCache::default(); rayon::current_num_threads().max(1)],
            curiosity_sum: 0.0,
            curiosity_count: 0,
        }
    }

    fn streams(&self) -> usize {
        if self.hyper.use_curiosity { STREAMS } else { 1 }
    }

    /// Whether the buffer holds enough decisions for an update.
    pub fn buffer_full(&self) -> bool {
        self.buffer.team_steps * self.team.slots() > self.hyper.buffer_size
    }

    /// Values, baselines, curiosity rewards, λ-returns and advantages of a chunk, appended to the buffer;
    /// its episode ends recorded. The chunk must fit the team ([`ChunkView::check`]; chunks from this
    /// process always do).
    pub fn accept(&mut self, chunk: &ChunkView<'_>) {
        let team = self.team;
        let slots = team.slots();
        let envs = chunk.envs;
        let horizon = chunk.horizon;
        let streams = self.streams();
        let rows = horizon * envs;
        let finals = chunk.finals();
        for end in chunk.episodes.chunks_exact(EpisodeEnd::FLOATS) {
            let end = EpisodeEnd::from_floats(end);
            self.goals.record(end.success);
            self.finished.push(end);
        }
        // The saved team size grows before any value is computed (`docs/algorithms.md` §2.3).
        self.nets
            .critic
            .observe_team_sizes(&vec![0.0; slots], slots);
        // Old values and baselines of every team step, and values of the states after the chunk and of the
        // final states of ended episodes.
        let (values, baselines) = critic_in_batches_with(
            &self.nets.critic,
            team,
            chunk.obs,
            chunk.actions,
            rows,
            &mut self.value_caches,
        );
        let zero_actions = vec![0.0; (envs + finals) * slots * ACTIONS];
        let mut tail_obs = [Vec::new(), Vec::new()];
        for role in Role::ALL {
            let r = role.index();
            let width = team.count(role) * team.obs_len(role);
            tail_obs[r].extend_from_slice(&chunk.obs[r][rows * width..]);
            tail_obs[r].extend_from_slice(chunk.final_obs[r]);
        }
        let (tail_values, _) = critic_in_batches_with(
            &self.nets.critic,
            team,
            [&tail_obs[0], &tail_obs[1]],
            &zero_actions,
            envs + finals,
            &mut self.value_caches,
        );
        // Next observations per team step.
        let mut next_obs = [Vec::new(), Vec::new()];
        for role in Role::ALL {
            let r = role.index();
            let width = team.count(role) * team.obs_len(role);
            next_obs[r].reserve(rows * width);
            for i in 0..rows {
                let source = match chunk.final_of(i) {
                    Some(f) => &chunk.final_obs[r][f * width..(f + 1) * width],
                    None => &chunk.obs[r][(i + envs) * width..(i + envs + 1) * width],
                };
                next_obs[r].extend_from_slice(source);
            }
        }
        // Curiosity rewards per agent step, from the ICM before this buffer's update.
        let mut curiosity = vec![0.0; rows * slots];
        if self.hyper.use_curiosity && self.nets.curiosity_updates > 0 {
            for role in Role::ALL {
                let r = role.index();
                let count = team.count(role);
                if count == 0 {
                    continue;
                }
                let actions = role_actions(team, role, rows, chunk.actions);
                let len = team.obs_len(role);
                const CURIOSITY_BATCH: usize = 512;
                let total = rows * count;
                let icm = &self.nets.curiosity[r];
                let (obs, next) = (chunk.obs[r], &next_obs[r]);
                let errors: Vec<f32> = over_caches(
                    &mut self.curiosity_caches,
                    total.div_ceil(CURIOSITY_BATCH),
                    |i, cache| {
                        let start = i * CURIOSITY_BATCH;
                        let n = CURIOSITY_BATCH.min(total - start);
                        icm.forward(
                            &obs[start * len..(start + n) * len],
                            &next[start * len..(start + n) * len],
                            &actions[start * ACTIONS..(start + n) * ACTIONS],
                            n,
                            cache,
                        );
                        let mut errors = Vec::new();
                        icm.prediction_errors(cache, &mut errors);
                        errors
                    },
                )
                .into_iter()
                .flatten()
                .collect();
                for (row, err) in errors.iter().enumerate() {
                    let (i, k) = (row / count, row % count);
                    let slot = team.slot(role, k);
                    curiosity[i * slots + slot] = (self.hyper.curiosity_strength * err).min(1.0);
                }
            }
        }
        // λ-returns per env and agent, cut at episode ends and at the chunk end.
        let gammas = [self.hyper.gamma, self.hyper.curiosity_gamma];
        let mut returns = vec![0.0; rows * slots * STREAMS];
        let mut advantages = vec![0.0; rows * slots];
        for e in 0..envs {
            let mut start = 0;
            while start < horizon {
                let mut end = start;
                while end < horizon - 1 && chunk.final_of(end * envs + e).is_none() {
                    end += 1;
                }
                // Segment start..=end of env e.
                let last = end * envs + e;
                let terminated = chunk.terminated[last] == 1.0;
                let interrupted = chunk.truncated[last] == 1.0;
                let next_value = |stream: usize| match chunk.final_of(last) {
                    Some(f) => tail_values[(envs + f) * STREAMS + stream],
                    None => tail_values[e * STREAMS + stream],
                };
                for s in 0..slots {
                    for k in 0..streams {
                        let ignore_done = k == 1;
                        // Every agent of a team ends together here (no agent leaves mid-episode).
                        let bootstrap = bootstrap_value(
                            terminated,
                            terminated,
                            interrupted,
                            ignore_done,
                            next_value(k),
                        );
                        let seg: Vec<usize> = (start..=end).map(|t| t * envs + e).collect();
                        let rewards: Vec<f32> = seg
                            .iter()
                            .map(|&i| {
                                if k == 0 {
                                    chunk.rewards[i]
                                } else {
                                    curiosity[i * slots + s]
                                }
                            })
                            .collect();
                        let vals: Vec<f32> = seg.iter().map(|&i| values[i * STREAMS + k]).collect();
                        let mut out = vec![0.0; seg.len()];
                        lambda_returns(
                            &rewards,
                            &vals,
                            bootstrap,
                            gammas[k],
                            self.hyper.lambd,
                            &mut out,
                        );
                        for (&i, g) in seg.iter().zip(&out) {
                            returns[(i * slots + s) * STREAMS + k] = *g;
                        }
                    }
                }
                start = end + 1;
            }
        }
        compute_advantages(&returns, &baselines, streams, &mut advantages);
        // Append to the update buffer, dropping the chunk's bootstrap row.
        let buffer = &mut self.buffer;
        for role in Role::ALL {
            let r = role.index();
            let width = team.count(role) * team.obs_len(role);
            buffer.obs[r].extend_from_slice(&chunk.obs[r][..rows * width]);
            buffer.next_obs[r].extend_from_slice(&next_obs[r]);
        }
        buffer.actions.extend_from_slice(chunk.actions);
        buffer.log_probs.extend_from_slice(chunk.log_probs);
        buffer.returns.extend_from_slice(&returns);
        buffer.old_values.extend_from_slice(&values);
        buffer.old_baselines.extend_from_slice(&baselines);
        buffer.advantages.extend_from_slice(&advantages);
        // Expert actions are kept while every chunk in the buffer has them.
        let labelled = buffer.expert.len() == buffer.team_steps * slots * ACTIONS;
        if labelled && chunk.expert.len() == rows * slots * ACTIONS {
            buffer.expert.extend_from_slice(chunk.expert);
        } else {
            buffer.expert.clear();
        }
        // Acting flags likewise; a chunk without them is all the policy's.
        if !chunk.acting.is_empty() || !buffer.acting.is_empty() {
            buffer.acting.resize(buffer.team_steps * slots, 1.0);
            if chunk.acting.len() == rows * slots {
                buffer.acting.extend_from_slice(chunk.acting);
            } else {
                buffer
                    .acting
                    .resize((buffer.team_steps + rows) * slots, 1.0);
            }
        }
        buffer.team_steps += rows;
        self.agent_steps += (rows * slots) as u64;
        if self.hyper.use_curiosity && self.nets.curiosity_updates > 0 {
            self.curiosity_sum += curiosity.iter().sum::<f32>();
            self.curiosity_count += curiosity.len();
        }
    }

    /// `num_epoch` passes of shuffled minibatches over the buffer, then clears it (`docs/algorithms.md` §2.7).
    /// The report covers the chunks accepted since the previous update.
    pub fn update(&mut self) -> UpdateReport {
        let team = self.team;
        let slots = team.slots();
        let h = &self.hyper;
        let (learning_rate, epsilon, beta) = scheduled(h, self.agent_steps);
        standardize(&mut self.buffer.advantages);
        let team_step_batch = (h.batch_size / slots).max(1);
        let total = self.buffer.team_steps;
        let minibatches = total / team_step_batch;
        let settings = StepSettings {
            epsilon,
            beta,
            streams: self.streams(),
            total_samples: team_step_batch * slots,
            use_curiosity: h.use_curiosity,
            imitation: h.imitation_weight(self.agent_steps),
            imitating: h.imitating_roles(),
        };
        let mut losses = LossReport::default();
        let mut order: Vec<usize> = (0..total).collect();
        let mut steps = 0;
        for _ in 0..h.num_epoch {
            shuffle(&mut order, &mut self.rng);
            for m in 0..minibatches {
                let report = update_minibatch(
                    &mut self.nets,
                    team,
                    &self.buffer,
                    &order[m * team_step_batch..(m + 1) * team_step_batch],
                    settings,
                    learning_rate,
                    h.curiosity_learning_rate,
                    &mut self.scratch,
                );
                losses.add(&report, 1.0);
                steps += 1;
            }
        }
        if steps > 0 {
            let mut mean = LossReport::default();
            mean.add(&losses, 1.0 / steps as f32);
            losses = mean;
        }
        self.buffer.clear();
        self.updates += 1;
        let mut report = UpdateReport {
            update: self.updates,
            agent_steps: self.agent_steps,
            losses,
            learning_rate,
            epsilon,
            beta,
            mean_curiosity_reward: if self.curiosity_count > 0 {
                self.curiosity_sum / self.curiosity_count as f32
            } else {
                0.0
            },
            ..Default::default()
        };
        (self.curiosity_sum, self.curiosity_count) = (0.0, 0);
        let ended = std::mem::take(&mut self.finished);
        report.episodes = ended.len();
        if !ended.is_empty() {
            let n = ended.len() as f32;
            report.mean_return = Some(ended.iter().map(|e| e.extrinsic_return).sum::<f32>() / n);
            report.mean_coverage = Some(ended.iter().map(|e| e.coverage).sum::<f64>() / n as f64);
            report.success_rate = Some(ended.iter().filter(|e| e.success).count() as f32 / n);
        }
        report.coverage_goal = self.goals.goal();
        report
    }
}

// ---------------------------------------------------------------------------------------------------------
// The trainer in one process: rollout and learner side by side

/// A training run in one process: the learner and its rollout worlds. Stepping it advances one update.
pub struct Trainer {
    pub learner: Learner,
    pub rollout: Rollout,
    chunk: Chunk,
}

impl Trainer {
    pub fn new(
        scenario: &Scenario,
        hyper: Hyperparameters,
        nets: Networks,
        agent_steps: u64,
        seed: u64,
    ) -> Trainer {
        Trainer {
            rollout: Rollout::new(scenario, &hyper, seed),
            learner: Learner::new(scenario, hyper, nets, agent_steps, seed),
            chunk: Chunk::default(),
        }
    }

    /// Resumes the coverage-goal curriculum at `level` (rollout and learner alike).
    pub fn set_goal_level(&mut self, level: usize) {
        let h = &self.learner.hyper;
        self.learner.goals = h.goal_curriculum(level);
        self.rollout.goals = self.learner.goals.clone();
    }

    /// Collects chunks until the buffer is full, then runs one update. Returns its report.
    pub fn step(&mut self) -> UpdateReport {
        while !self.learner.buffer_full() {
            collect_chunk(
                &mut self.rollout,
                &self.learner.nets.actors,
                &self.learner.hyper,
                &mut self.chunk,
            );
            self.learner.accept(&self.chunk.view());
        }
        self.learner.update()
    }
}
