//! `tender rollout --attach SERVER`: a rollout worker as the agent side of a world-server. It answers for
//! the server's whole team with the learner's actors (sampled actions, decisions every `decision_period`
//! server steps), follows the server's worlds with `tender_trainer::follow::Follower` (copies re-stepped
//! with the applied actions, so the rewards are the worlds' own), and sends the chunks it records to the
//! learner like any rollout worker. The server's episodes are the training episodes.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Result;
use tender_runtime::agent::{self, AgentConfig, Answer, ServerState, TeamDriver};
use tender_runtime::training::SendOutcome;
use tender_runtime::{RuntimeError, WakeUp};
use tender_trainer::follow::Follower;
use tender_world::{Action, EnergyMode, Role, Scenario};

use super::rollout::{Worker, worker_seed};
use super::{chunk_header, write_chunk};

/// How often, at most, the learner's newest run and weights are looked for between decisions.
const LEARNER_POLL: Duration = Duration::from_millis(20);

/// Runs until the world-server shuts down, the learner sends its last weights, or a signal sets `stop`.
pub(super) fn run(worker: &mut Worker<'_>, server: &str, stop: &AtomicBool) -> Result<()> {
    let config = AgentConfig {
        cluster: server.to_string(),
        roles: Role::ALL.to_vec(),
        idle_exit: worker.args.idle_exit.map(Duration::from_secs_f64),
        protocol_version: tender_runtime::PROTOCOL_VERSION,
        wake_up: WakeUp::default(),
    };
    let mut followed = None;
    let result = agent::run_driver(&config, |scenario| {
        Ok(AttachDriver {
            worker: &mut *worker,
            scenario: scenario.clone(),
            follower: None,
            stop,
            last_poll: None,
            applied: Vec::new(),
            followed: &mut followed,
        })
    });
    if let Some(s) = &followed {
        let s: &tender_trainer::follow::FollowStats = s;
        println!(
            "rollout {} attached to `{server}`: {} decisions recorded, {} episodes ended, {} rows cut for another process's actions, {} for a state that could not be re-stepped, {} snapshots rejected",
            worker.args.id, s.decisions, s.episodes, s.foreign, s.resynced, s.rejected
        );
    }
    let stats = result?;
    println!(
        "rollout {}: answered {} world-server steps",
        worker.args.id, stats.answered
    );
    Ok(())
}

/// The driver of an attached rollout worker.
struct AttachDriver<'w, 'a> {
    worker: &'w mut Worker<'a>,
    /// The scenario the world-server serves.
    scenario: Scenario,
    /// The follower of the current learner run, with the run, world count and energy it was built for.
    follower: Option<(u64, usize, EnergyMode, Follower)>,
    stop: &'w AtomicBool,
    last_poll: Option<Instant>,
    /// Each world's applied actions, decoded.
    applied: Vec<Vec<Action>>,
    /// The follower's totals, for the summary at exit.
    followed: &'w mut Option<tender_trainer::follow::FollowStats>,
}

fn failed(e: impl std::fmt::Display) -> RuntimeError {
    RuntimeError::Planner(format!("rollout worker: {e:#}"))
}

impl TeamDriver for AttachDriver<'_, '_> {
    fn act(
        &mut self,
        state: &ServerState<'_>,
        actions: &mut [Vec<Action>],
    ) -> Result<Answer, RuntimeError> {
        let stop = Answer {
            rejected: 0,
            stop: true,
        };
        if self.stop.load(Ordering::Relaxed) {
            return Ok(stop);
        }
        if state.first_world != 0 {
            return Err(RuntimeError::Planner(
                "rollout worker: the world-server pipelines its batch (`--pipeline`): a follower trains on \
                 whole batches; start the world-server without `--pipeline`"
                    .into(),
            ));
        }
        let period = self
            .worker
            .active
            .as_ref()
            .map_or(1, |a| a.hyper.decision_period.max(1) as u64);
        let waiting = self
            .follower
            .as_ref()
            .is_some_and(|f| f.3.take_chunk().is_some());
        if state.server_step.is_multiple_of(period)
            || waiting
            || self.last_poll.is_none_or(|t| t.elapsed() > LEARNER_POLL)
        {
            self.worker.poll_learner().map_err(failed)?;
            self.last_poll = Some(Instant::now());
        }
        if self.worker.shutdown {
            return Ok(stop);
        }
        let Some(active) = self.worker.active.as_mut() else {
            // No learner yet: the team stands still.
            for a in actions.iter_mut() {
                a.fill([0.0, 0.0]);
            }
            return Ok(Answer::default());
        };
        let worlds = state.worlds.len();
        let rebuild = self.follower.as_ref().is_none_or(|(run, envs, energy, _)| {
            (*run, *envs, *energy) != (active.learner_run, worlds, state.energy)
        });
        if rebuild {
            if self
                .follower
                .as_ref()
                .is_some_and(|f| f.3.take_chunk().is_some())
            {
                self.worker.stats.dropped += 1;
            }
            let follower = Follower::new(
                &self.scenario,
                state.energy,
                &active.hyper,
                active.team,
                worlds,
                worker_seed(active.learner_run, self.worker.args.id),
            )
            .map_err(failed)?;
            self.follower = Some((active.learner_run, worlds, state.energy, follower));
        }
        let follower = &mut self.follower.as_mut().expect("just built").3;
        self.applied.resize_with(worlds, Vec::new);
        for (decoded, (_, bytes)) in self.applied.iter_mut().zip(&state.worlds) {
            *decoded = tender_runtime::read_applied_actions(bytes);
        }
        let blocks: Vec<(&[u8], Vec<Action>)> = state
            .worlds
            .iter()
            .zip(self.applied.drain(..))
            .map(|((snapshot, _), applied)| (*snapshot, applied))
            .collect();
        // Recorded: with this run's weights, while this worker's share of the next update is not sent.
        let record = active
            .weights_version
            .filter(|_| active.quota == 0 || active.sent < active.quota as u64);
        follower.step(state.server_step, &blocks, &active.actors, record, actions);
        if active.weights_version.is_none() {
            // Shapes only, no weights yet: the team stands still rather than act on random actors.
            for a in actions.iter_mut() {
                a.fill([0.0, 0.0]);
            }
        }
        let rejected = follower
            .stats
            .rejected
            .saturating_sub(self.followed.as_ref().map_or(0, |s| s.rejected));
        *self.followed = Some(follower.stats.clone());
        if let Some((chunk, version)) = follower.take_chunk() {
            let header = chunk_header(
                chunk,
                active.team,
                active.learner_run,
                version,
                self.worker.args.id,
                active.sequence,
            );
            let started = Instant::now();
            match self
                .worker
                .ports
                .try_send_chunk(header, |sections| write_chunk(chunk, sections))?
            {
                SendOutcome::Delivered => {
                    let s = &mut self.worker.stats;
                    s.send_micros.push(started.elapsed().as_micros() as u64);
                    s.chunks += 1;
                    s.floats += header.payload_len().unwrap_or(0) as u64;
                    active.sequence += 1;
                    active.sent += header.horizon as u64 * header.worlds as u64;
                    follower.chunk_taken();
                }
                // Kept, and offered again at the next step; meanwhile the team acts unrecorded.
                SendOutcome::Full | SendOutcome::NoLearner => {}
            }
        }
        Ok(Answer {
            rejected: rejected.min(u32::MAX as u64) as u32,
            stop: false,
        })
    }
}
