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
//! See `docs/learning.md` for what each of these did in our runs.

use std::collections::VecDeque;

use tender_world::{Action, World};

/// Training-episode settings, taken from the hyperparameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodeRules {
    /// World steps per decision (at least 1).
    pub decision_period: u32,
    /// Decisions after which a training episode is cut (0: only the scenario's `max_steps`).
    pub episode_decisions: u32,
    /// Decisions without any new coverage after which a training episode is cut (0: never).
    pub stall_decisions: u32,
}

/// Where one training episode stands.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EpisodeClock {
    pub decisions: u32,
    pub decisions_without_coverage: u32,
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
pub fn step_decision(
    world: &mut World,
    actions: &[Action],
    rules: EpisodeRules,
    goal: f64,
    clock: &mut EpisodeClock,
) -> Decision {
    let mut decision = Decision::default();
    let mut newly_covered = 0u64;
    for _ in 0..rules.decision_period.max(1) {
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
    if !decision.ended() {
        if goal < 1.0 && world.coverage() >= goal {
            decision.terminated = true;
            decision.reward += world.scenario().reward.finish;
        } else if (rules.episode_decisions > 0 && clock.decisions >= rules.episode_decisions)
            || (rules.stall_decisions > 0
                && clock.decisions_without_coverage >= rules.stall_decisions)
        {
            decision.truncated = true;
        }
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
    /// `goals` below 1.0, rising; 1.0 is appended. `level` resumes a saved curriculum.
    pub fn new(goals: &[f64], promote_at: f32, level: usize) -> GoalCurriculum {
        let mut all: Vec<f64> = goals.iter().copied().filter(|&g| g < 1.0).collect();
        all.push(1.0);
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
