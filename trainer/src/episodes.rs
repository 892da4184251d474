//! How a training episode advances by one decision and how it ends.
//!
//! - **Decision period** `k`: the policy acts every `k` world steps; the action is held in between and the
//!   `k` rewards are summed into one decision's reward (ML-Agents' `DecisionRequester.DecisionPeriod`,
//!   default 5, Unity package `com.unity.ml-agents/Runtime/DecisionRequester.cs`). Discounting is per
//!   decision. The learned planner holds its actions the same way (`crate::planner`).
//! - **Ends**: the world's own ends (every coverable point covered: a termination; `max_steps`: a truncation),
//!   plus three training-only ends: reaching the current *coverage goal* (a success, so a termination, with
//!   the scenario's finish bonus; the goals rise as the team masters them), a cap on decisions per training
//!   episode, and a cut after a number of decisions without new coverage (both truncations, so they
//!   bootstrap on the value of the state where they were cut). Coverage-goal curricula and the no-progress
//!   cut follow Jonnarth, Zhao and Felsberg, "Learning coverage paths in unknown environments with deep
//!   reinforcement learning", ICML 2024 (`max_non_new_steps`, goal coverage raised from 0.9).
//!
//! - **Frontier shaping** (ours, off by default): potential-based shaping (Ng, Harada and Russell, "Policy
//!   invariance under reward transformations", ICML 1999) with `Φ(s) = -frontier_shaping · Σ_workers` the
//!   geodesic distance of each worker to the nearest uncovered point (`tender_world::frontier`). A decision
//!   from `s` to `s'` adds `γ Φ(s') - Φ(s)`, with `Φ = 0` at a success (a terminal state) and the real
//!   `Φ(s')` at a cut (which bootstraps), so the optimal policy is unchanged while workers are paid at once
//!   for heading to the work that is left.
//!
//! See `docs/learning.md` for what each of these did in our runs.

use std::collections::VecDeque;
use std::sync::Arc;

use tender_agents::mop_up::MopUpTakeover;
use tender_world::{Action, Frontier, FrontierGraph, World};

/// Training-episode settings, taken from the hyperparameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodeRules {
    /// World steps per decision (at least 1).
    pub decision_period: u32,
    /// Decisions after which a training episode is cut (0: only the scenario's `max_steps`).
    pub episode_decisions: u32,
    /// Decisions without any new coverage after which a training episode is cut (0: never).
    pub stall_decisions: u32,
    /// Decisions after which an episode that started late is cut, instead of `episode_decisions` (0: the
    /// same cap as every episode).
    pub endgame_decisions: u32,
    /// Scale of the frontier shaping's potential, per metre (0: off).
    pub frontier_shaping: f32,
    /// Discount per decision (the shaping's `γ`).
    pub gamma: f32,
}

/// One world's frontier shaping: the distance search and `Σ` distances at the current decision's start.
#[derive(Debug, Clone)]
pub struct FrontierShaping {
    frontier: Frontier,
    scratch: Vec<f32>,
    start: Option<f32>,
}

impl FrontierShaping {
    /// `graph` built from the world's map (`FrontierGraph::build`), shared by the worlds of a rollout.
    pub fn new(graph: Arc<FrontierGraph>) -> FrontierShaping {
        FrontierShaping {
            frontier: Frontier::new(graph),
            scratch: Vec::new(),
            start: None,
        }
    }

    /// One shaping state per world of a rollout on `map`, or `None`s when `scale` is 0 (off).
    pub fn for_worlds(
        map: &tender_world::Map,
        scale: f32,
        worlds: usize,
    ) -> Vec<Option<FrontierShaping>> {
        if scale == 0.0 {
            return vec![None; worlds];
        }
        let graph = Arc::new(FrontierGraph::build(map));
        (0..worlds)
            .map(|_| Some(FrontierShaping::new(Arc::clone(&graph))))
            .collect()
    }

    fn distance_sum(&mut self, world: &World) -> f32 {
        self.frontier.distance_sum(world, &mut self.scratch)
    }
}

/// Where one training episode stands.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EpisodeClock {
    pub decisions: u32,
    pub decisions_without_coverage: u32,
    /// The episode started late (an end-game start): `EpisodeRules::endgame_decisions` caps it.
    pub late_start: bool,
}

/// What one decision did to one world.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Decision {
    /// Sum of the world-step rewards, plus the finish bonus when a coverage goal below 1 was reached.
    pub reward: f32,
    /// World steps taken (fewer than `k` when the episode ended inside the decision).
    pub steps: u32,
    /// The episode succeeded: every coverable point covered, or the current coverage goal reached.
    pub terminated: bool,
    /// The episode was cut: `max_steps`, the decision cap or the no-progress cut.
    pub truncated: bool,
}

impl Decision {
    pub fn ended(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// Steps `world` with `actions` held for one decision and applies the training ends. `goal` is the current
/// coverage goal (1.0: every coverable point). The clock is reset when the decision ends the episode.
/// `shaping` (with `rules.frontier_shaping` not 0) adds the frontier shaping term to the reward.
pub fn step_decision(
    world: &mut World,
    actions: &[Action],
    rules: EpisodeRules,
    goal: f64,
    clock: &mut EpisodeClock,
    shaping: Option<&mut FrontierShaping>,
) -> Decision {
    let mut held = actions.to_vec();
    step_decision_with(world, &mut held, rules, goal, clock, shaping, None)
}

/// [`step_decision`] with the training worlds' mop-up (`Hyperparameters::mop_up_seconds`): before every
/// world step `takeover` counts the workers' new ground and drives each switched worker with greedy's
/// rule. `actions` keeps the policy's actions of the other agents; a switched worker's entry holds the
/// rule's action of the decision's last step when this returns.
pub fn step_decision_with(
    world: &mut World,
    actions: &mut [Action],
    rules: EpisodeRules,
    goal: f64,
    clock: &mut EpisodeClock,
    shaping: Option<&mut FrontierShaping>,
    mut takeover: Option<&mut MopUpTakeover>,
) -> Decision {
    let mut shaping = shaping.filter(|_| rules.frontier_shaping != 0.0);
    let before = shaping
        .as_mut()
        .map(|s| s.start.take().unwrap_or_else(|| s.distance_sum(world)));
    let mut decision = Decision::default();
    let mut newly_covered = 0u64;
    for _ in 0..rules.decision_period.max(1) {
        if let Some(takeover) = takeover.as_deref_mut() {
            takeover.act(world, actions);
        }
        let result = world.step(actions);
        decision.reward += result.reward;
        decision.steps += 1;
        newly_covered += result.newly_covered as u64;
        if result.terminated || result.truncated {
            decision.terminated = result.terminated;
            decision.truncated = result.truncated && !result.terminated;
            break;
        }
    }
    clock.decisions += 1;
    if newly_covered > 0 {
        clock.decisions_without_coverage = 0;
    } else {
        clock.decisions_without_coverage += 1;
    }
    let cap = if clock.late_start && rules.endgame_decisions > 0 {
        rules.endgame_decisions
    } else {
        rules.episode_decisions
    };
    if !decision.ended() {
        if goal < 1.0 && world.coverage() >= goal {
            decision.terminated = true;
            decision.reward += world.scenario().reward.finish;
        } else if (cap > 0 && clock.decisions >= cap)
            || (rules.stall_decisions > 0
                && clock.decisions_without_coverage >= rules.stall_decisions)
        {
            decision.truncated = true;
        }
    }
    if let (Some(s), Some(before)) = (shaping, before) {
        let after = if decision.terminated {
            0.0
        } else {
            s.distance_sum(world)
        };
        decision.reward += rules.frontier_shaping * (before - rules.gamma * after);
        // An ended episode's world is reset before its next decision.
        s.start = (!decision.ended()).then_some(after);
    }
    if decision.ended() {
        *clock = EpisodeClock::default();
    }
    decision
}

/// Ended training episodes over which the success rate for the next coverage goal is measured.
pub const GOAL_WINDOW: usize = 32;

/// The coverage-goal curriculum: a list of rising goals (the last one is always 1.0, every point), moving
/// to the next when at least `promote_at` of the last [`GOAL_WINDOW`] training episodes reached the goal.
#[derive(Clone, Debug, PartialEq)]
pub struct GoalCurriculum {
    goals: Vec<f64>,
    level: usize,
    promote_at: f64,
    recent: VecDeque<bool>,
}

impl GoalCurriculum {
    /// `goals` below `last`, rising; `last` (the episode's success, 1.0 unless training a sweep for a
    /// mop-up: `Hyperparameters::success_coverage`) is appended. `level` resumes a saved curriculum.
    pub fn new(goals: &[f64], last: f64, promote_at: f32, level: usize) -> GoalCurriculum {
        let mut all: Vec<f64> = goals.iter().copied().filter(|&g| g < last).collect();
        all.push(last);
        GoalCurriculum {
            level: level.min(all.len() - 1),
            goals: all,
            promote_at: promote_at as f64,
            recent: VecDeque::with_capacity(GOAL_WINDOW),
        }
    }

    pub fn goal(&self) -> f64 {
        self.goals[self.level]
    }

    pub fn level(&self) -> usize {
        self.level
    }

    /// Records one ended episode; returns true when this promoted the curriculum to a higher goal.
    pub fn record(&mut self, success: bool) -> bool {
        if self.recent.len() == GOAL_WINDOW {
            self.recent.pop_front();
        }
        self.recent.push_back(success);
        let rate = self.recent.iter().filter(|&&s| s).count() as f64 / GOAL_WINDOW as f64;
        if self.level + 1 < self.goals.len()
            && self.recent.len() == GOAL_WINDOW
            && rate >= self.promote_at
        {
            self.level += 1;
            self.recent.clear();
            true
        } else {
            false
        }
    }
}
