//! How a team's data is laid out for the update (`docs/algorithms.md` §2.7): the team's slots (workers,
//! then stations), the update buffer of processed team steps, and gathering minibatches from it.

use tender_world::{ObservationLayout, ObservationOptions, Role, Scenario};

use crate::nets::{ACTIONS, STREAMS};

/// Who is in a team: `workers` then `stations` agent slots, and what they observe.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Team {
    pub workers: usize,
    pub stations: usize,
    /// The additions to the paper's observation the team's actors were trained with (they size it).
    pub observation: ObservationOptions,
}

impl Team {
    /// The scenario's team, observing as in the paper.
    pub fn of(scenario: &Scenario) -> Team {
        Team {
            workers: scenario.workers.count,
            stations: scenario.stations.count,
            observation: ObservationOptions::default(),
        }
    }
    /// The same team observing with `options`.
    pub fn observing(self, options: ObservationOptions) -> Team {
        Team {
            observation: options,
            ..self
        }
    }
    pub fn slots(&self) -> usize {
        self.workers + self.stations
    }
    /// Agents of `role` in the team.
    pub fn count(&self, role: Role) -> usize {
        match role {
            Role::Worker => self.workers,
            Role::Station => self.stations,
        }
    }
    /// The slot (and world agent index) of the `k`-th agent of `role`.
    pub fn slot(&self, role: Role, k: usize) -> usize {
        match role {
            Role::Worker => k,
            Role::Station => self.workers + k,
        }
    }
    /// `(role, index within the role)` of slot `s`.
    pub fn slot_role(&self, s: usize) -> (Role, usize) {
        if s < self.workers {
            (Role::Worker, s)
        } else {
            (Role::Station, s - self.workers)
        }
    }
    /// Length of one observation of a `role` agent.
    pub fn obs_len(&self, role: Role) -> usize {
        ObservationLayout::with(role, self.observation).len()
    }
}

/// Team steps ready for the update: per team step the observations and next observations of every agent
/// (per role, slot order), raw actions, old log-probs, per-stream λ-returns, old values and baselines, and
/// advantages. Rows are team steps; agent rows are `team_step · count(role) + k`.
#[derive(Clone, Debug, Default)]
pub struct UpdateBuffer {
    pub team_steps: usize,
    pub obs: [Vec<f32>; 2],
    pub next_obs: [Vec<f32>; 2],
    /// `(team_steps · slots, ACTIONS)`.
    pub actions: Vec<f32>,
    pub log_probs: Vec<f32>,
    /// `(team_steps · slots, STREAMS)`.
    pub returns: Vec<f32>,
    /// `(team_steps, STREAMS)`.
    pub old_values: Vec<f32>,
    /// `(team_steps · slots, STREAMS)`.
    pub old_baselines: Vec<f32>,
    /// `(team_steps · slots)`.
    pub advantages: Vec<f32>,
    /// `(team_steps · slots, ACTIONS)` the imitation expert's actions, or empty.
    pub expert: Vec<f32>,
    /// `(team_steps · slots)`: 1 where the agent's own policy chose the action, 0 where the training
    /// worlds' mop-up drove it (left out of the actor's loss); empty: the policy chose every action.
    pub acting: Vec<f32>,
}

impl UpdateBuffer {
    pub fn clear(&mut self) {
        *self = UpdateBuffer::default();
    }
}

/// Gathers the team steps numbered in `picked` from the buffer into a contiguous minibatch.
pub fn gather(buffer: &UpdateBuffer, team: Team, picked: &[usize]) -> UpdateBuffer {
    let mut out = UpdateBuffer::default();
    gather_into(buffer, team, picked, &mut out);
    out
}

/// [`gather`] into an existing buffer, reusing its memory.
pub fn gather_into(buffer: &UpdateBuffer, team: Team, picked: &[usize], out: &mut UpdateBuffer) {
    let slots = team.slots();
    out.team_steps = picked.len();
    for role in Role::ALL {
        let r = role.index();
        out.obs[r].clear();
        out.next_obs[r].clear();
        let width = team.count(role) * team.obs_len(role);
        for &t in picked {
            out.obs[r].extend_from_slice(&buffer.obs[r][t * width..(t + 1) * width]);
            out.next_obs[r].extend_from_slice(&buffer.next_obs[r][t * width..(t + 1) * width]);
        }
    }
    let per_slot = |v: &mut Vec<f32>, source: &[f32], width: usize| {
        v.clear();
        for &t in picked {
            v.extend_from_slice(&source[t * width..(t + 1) * width]);
        }
    };
    per_slot(&mut out.actions, &buffer.actions, slots * ACTIONS);
    per_slot(&mut out.log_probs, &buffer.log_probs, slots * ACTIONS);
    per_slot(&mut out.returns, &buffer.returns, slots * STREAMS);
    per_slot(&mut out.old_values, &buffer.old_values, STREAMS);
    per_slot(
        &mut out.old_baselines,
        &buffer.old_baselines,
        slots * STREAMS,
    );
    per_slot(&mut out.advantages, &buffer.advantages, slots);
    if buffer.expert.is_empty() {
        out.expert.clear();
    } else {
        per_slot(&mut out.expert, &buffer.expert, slots * ACTIONS);
    }
    if buffer.acting.is_empty() {
        out.acting.clear();
    } else {
        per_slot(&mut out.acting, &buffer.acting, slots);
    }
}

/// The raw actions of one role's agents, `(team_steps · count, ACTIONS)`, from slot-ordered actions.
pub fn role_actions(team: Team, role: Role, team_steps: usize, actions: &[f32]) -> Vec<f32> {
    let slots = team.slots();
    let count = team.count(role);
    let first = team.slot(role, 0);
    let mut out = Vec::with_capacity(team_steps * count * ACTIONS);
    for g in 0..team_steps {
        for k in 0..count {
            let s = g * slots + first + k;
            out.extend_from_slice(&actions[s * ACTIONS..(s + 1) * ACTIONS]);
        }
    }
    out
}
