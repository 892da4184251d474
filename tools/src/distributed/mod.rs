//! Distributed training: `tender rollout` processes collect trajectory chunks with the latest actor weights
//! and publish them over iceoryx2; `tender learner` (or `tender train --rollout-workers K`) takes them, runs
//! the same MA-POCA update as `tender train`, and publishes new weights. The algorithm is the trainer's
//! (`tender_trainer::poca::{collect_chunk, Learner}`), the transport the runtime's
//! (`tender_runtime::training`); this module converts between the two and nothing else.
//!
//! Data flow: learner --run, weights--> rollout workers --trajectory chunks--> learner.

mod attach;
pub mod fleet;
pub mod learner;
pub mod rollout;

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};

use tender_runtime::{
    EPISODE_END_FLOATS, TRAJECTORY_ACTION_FLOATS, TrajectoryHeader, TrajectorySections,
};
use tender_trainer::nets::{ACTIONS, Actor};
use tender_trainer::nn::Module;
use tender_trainer::poca::{Chunk, ChunkView, EpisodeEnd, Hyperparameters, Team, stage_scenario};
use tender_world::{Role, Scenario};

// The runtime's message layout and the trainer's chunk must agree on these.
const _: () = assert!(EPISODE_END_FLOATS == EpisodeEnd::FLOATS);
const _: () = assert!(TRAJECTORY_ACTION_FLOATS == ACTIONS);

/// What the learner trains, published as JSON on `training/run` for rollout workers.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RunDescription {
    /// The stage's scenario as TOML (with the stage's reward and worker overrides applied).
    pub scenario_text: String,
    pub scenario_source: String,
    /// 1: the curriculum's first stage (one worker, one station; `poca::stage_scenario`), 2: the full team.
    pub team_stage: u32,
    /// The run's seed; each rollout worker derives its worlds' seeds from it and its id.
    pub seed: u64,
    pub hyperparameters: Hyperparameters,
}

impl RunDescription {
    pub fn to_json(&self) -> Vec<u8> {
        serde_json::to_vec(self).expect("a run description serializes")
    }

    /// Reads a description from the learner, naming what is wrong.
    pub fn from_json(bytes: &[u8]) -> Result<RunDescription> {
        let description: RunDescription = serde_json::from_slice(bytes)
            .context("the learner's run description (training/run) does not parse")?;
        description
            .hyperparameters
            .validate()
            .map_err(|(key, value, rule)| {
                anyhow::anyhow!(
                    "the learner's run description: hyperparameter `{key}` = {value}: {rule}"
                )
            })?;
        Ok(description)
    }

    /// The scenario the stage trains on.
    pub fn scenario(&self) -> Result<Scenario> {
        let scenario = Scenario::from_toml(&self.scenario_text, &self.scenario_source)
            .map_err(|e| anyhow::anyhow!("the learner's scenario: {e}"))?;
        Ok(stage_scenario(scenario, self.team_stage))
    }
}

/// Parameters of both actors, in the order weights samples carry them (worker actor, then station actor,
/// each in `Module::visit` order).
pub fn actor_floats(actors: &mut [Actor; 2]) -> usize {
    let mut n = 0;
    for actor in actors.iter_mut() {
        actor.visit("", &mut |_, p| n += p.value.len());
    }
    n
}

/// Writes both actors' parameters into a weights payload of [`actor_floats`] floats.
pub fn write_actor_weights(actors: &mut [Actor; 2], out: &mut [f32]) {
    let mut at = 0;
    for actor in actors.iter_mut() {
        actor.visit("", &mut |_, p| {
            out[at..at + p.value.len()].copy_from_slice(&p.value);
            at += p.value.len();
        });
    }
}

/// Loads both actors from a weights payload; refuses (and changes nothing) on a length that is not the
/// actors' or a non-finite number.
pub fn read_actor_weights(actors: &mut [Actor; 2], weights: &[f32]) -> Result<(), String> {
    let expected = actor_floats(actors);
    if weights.len() != expected {
        return Err(format!(
            "{} floats, the actors have {expected} parameters (another network shape?)",
            weights.len()
        ));
    }
    if let Some(bad) = weights.iter().find(|v| !v.is_finite()) {
        return Err(format!("a non-finite weight ({bad})"));
    }
    let mut at = 0;
    for actor in actors.iter_mut() {
        actor.visit("", &mut |_, p| {
            let n = p.value.len();
            p.value.copy_from_slice(&weights[at..at + n]);
            at += n;
        });
    }
    Ok(())
}

/// The trajectory header of `chunk` (shape from `team`), echoing the run and weights it was collected with.
pub fn chunk_header(
    chunk: &Chunk,
    team: Team,
    learner_run: u64,
    weights_version: u64,
    rollout_id: u32,
    sequence: u64,
) -> TrajectoryHeader {
    TrajectoryHeader {
        protocol_version: tender_runtime::PROTOCOL_VERSION,
        header_size: size_of::<TrajectoryHeader>() as u32,
        learner_run,
        weights_version,
        sequence,
        rollout_id,
        horizon: chunk.horizon as u32,
        worlds: chunk.envs as u32,
        workers: team.workers as u32,
        stations: team.stations as u32,
        worker_obs_len: team.obs_len(Role::Worker) as u32,
        station_obs_len: team.obs_len(Role::Station) as u32,
        finals: chunk.view().finals() as u32,
        pid: std::process::id(),
        reserved: 0,
    }
}

/// Copies `chunk` into a loaned sample's sections (the one copy between a rollout worker's chunk and the
/// learner, which reads the sample in place).
pub fn write_chunk(chunk: &Chunk, out: TrajectorySections<&mut [f32]>) {
    out.worker_obs.copy_from_slice(&chunk.obs[0]);
    out.station_obs.copy_from_slice(&chunk.obs[1]);
    out.actions.copy_from_slice(&chunk.actions);
    out.log_probs.copy_from_slice(&chunk.log_probs);
    out.rewards.copy_from_slice(&chunk.rewards);
    out.terminated.copy_from_slice(&chunk.terminated);
    out.truncated.copy_from_slice(&chunk.truncated);
    out.final_index.copy_from_slice(&chunk.final_index);
    out.final_worker_obs.copy_from_slice(&chunk.final_obs[0]);
    out.final_station_obs.copy_from_slice(&chunk.final_obs[1]);
    out.episodes.copy_from_slice(&chunk.episodes);
}

/// A received sample's sections as the trainer's chunk view (no copy), or why they do not fit `team`.
pub fn chunk_view<'a>(
    header: &TrajectoryHeader,
    sections: TrajectorySections<&'a [f32]>,
    team: Team,
) -> Result<ChunkView<'a>, String> {
    let shape = (
        header.workers as usize,
        header.stations as usize,
        header.worker_obs_len as usize,
        header.station_obs_len as usize,
    );
    let expected = (
        team.workers,
        team.stations,
        team.obs_len(Role::Worker),
        team.obs_len(Role::Station),
    );
    if shape != expected {
        return Err(format!(
            "team shape (workers, stations, observation floats) {shape:?}, this run's is {expected:?}"
        ));
    }
    let view = ChunkView {
        envs: header.worlds as usize,
        horizon: header.horizon as usize,
        obs: [sections.worker_obs, sections.station_obs],
        actions: sections.actions,
        log_probs: sections.log_probs,
        rewards: sections.rewards,
        terminated: sections.terminated,
        truncated: sections.truncated,
        final_index: sections.final_index,
        final_obs: [sections.final_worker_obs, sections.final_station_obs],
        episodes: sections.episodes,
        // Imitation labels and the mop-up are in-process only.
        expert: &[],
        acting: &[],
    };
    view.check(team)?;
    Ok(view)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tender_trainer::poca::{Networks, Rollout, collect_chunk};

    #[test]
    fn a_chunk_survives_the_message_layout_and_weights_round_trip() {
        let scenario = Scenario::load("star").unwrap();
        let hyper = Hyperparameters {
            envs: 2,
            time_horizon: 3,
            ..Default::default()
        };
        let team = Team::of(&scenario);
        let mut rollout = Rollout::new(&scenario, &hyper, 1);
        let mut nets = Networks::new(2);
        let mut chunk = Chunk::default();
        collect_chunk(&mut rollout, &nets.actors, &hyper, &mut chunk);
        let header = chunk_header(&chunk, team, 9, 4, 1, 0);
        let mut payload = vec![0.0; header.payload_len().unwrap()];
        write_chunk(&chunk, header.split_mut(&mut payload).unwrap());
        let view = chunk_view(&header, header.split(&payload).unwrap(), team).unwrap();
        let original = chunk.view();
        assert_eq!(view.obs, original.obs);
        assert_eq!(view.actions, original.actions);
        assert_eq!(view.log_probs, original.log_probs);
        assert_eq!(view.rewards, original.rewards);
        // Another team's learner refuses it.
        let mut single = team;
        single.workers = 1;
        assert!(chunk_view(&header, header.split(&payload).unwrap(), single).is_err());

        let n = actor_floats(&mut nets.actors);
        let mut weights = vec![0.0; n];
        write_actor_weights(&mut nets.actors, &mut weights);
        let mut other = Networks::new(3).actors;
        read_actor_weights(&mut other, &weights).unwrap();
        let mut again = vec![0.0; n];
        write_actor_weights(&mut other, &mut again);
        assert_eq!(weights, again);
        assert!(read_actor_weights(&mut other, &weights[1..]).is_err());
        weights[7] = f32::NAN;
        assert!(read_actor_weights(&mut other, &weights).is_err());
    }
}
