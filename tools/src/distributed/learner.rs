//! The learner's side of distributed training: the trainer's [`Learner`] fed with chunks from rollout
//! workers instead of its own worlds. `tender train`'s loop drives it (progress, evaluation, metrics,
//! checkpoints are the same code); this file takes chunks, checks them, and publishes weights.
//!
//! A chunk is trained on only if it is whole and well formed (the runtime's header and length checks, then
//! `ChunkView::check`), belongs to this learner run, and was collected with weights at most `max_lag`
//! updates old (PPO's ratio uses the chunk's own log-probs, so a little lag is sound). Every other chunk is
//! dropped and counted by reason.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Result;
use serde::Serialize;

use tender_runtime::WeightsHeader;
use tender_runtime::training::LearnerPorts;
use tender_trainer::poca::{Learner, UpdateReport};

use super::{RunDescription, actor_floats, chunk_view, write_actor_weights};

/// Chunks received from one rollout worker.
#[derive(Clone, Debug, Default, Serialize)]
pub struct RolloutCounts {
    /// The process that sent the last chunk.
    pub pid: u32,
    pub accepted: u64,
    /// The weights version of its last chunk, and how many updates behind the learner it was.
    pub last_weights_version: u64,
    pub last_lag: u64,
}

/// What the learner did with the chunks it received.
#[derive(Clone, Debug, Default, Serialize)]
pub struct ChunkCounts {
    pub accepted: u64,
    /// Collected with weights more than `max_lag` updates old.
    pub stale: u64,
    /// From another learner run (a killed learner's, an earlier stage's).
    pub foreign: u64,
    /// Malformed: wrong protocol version or shape, a length that does not match, non-finite numbers.
    pub rejected: u64,
    pub last_rejection: Option<String>,
    /// Payload and header bytes of accepted chunks.
    pub bytes: u64,
    pub per_rollout: BTreeMap<u32, RolloutCounts>,
}

/// What happened to one received chunk.
enum Verdict {
    Accepted {
        rollout: u32,
        pid: u32,
        version: u64,
        lag: u64,
        bytes: usize,
    },
    Stale,
    Foreign,
    Rejected(String),
}

/// A learner on a cluster: the trainer's learner plus its ports.
pub struct DistributedLearner {
    pub learner: Learner,
    ports: LearnerPorts,
    learner_run: u64,
    max_lag: u64,
    weights: Vec<f32>,
    /// Team steps each worker sends on the current weights (see `WeightsHeader::chunk_quota`).
    quota: u32,
    pub counts: ChunkCounts,
    cluster: String,
}

/// How long the learner waits for a chunk before checking on its rollout workers.
const CHUNK_WAIT: Duration = Duration::from_millis(100);
/// After this long without a chunk, the learner says it is waiting.
const QUIET_NOTICE: Duration = Duration::from_secs(5);
/// After this long without a chunk while its buffer is not full (a worker died, or joined late), the
/// learner doubles the workers' quota on the same weights.
const QUOTA_RAISE: Duration = Duration::from_secs(1);
/// How often a busy learner serves rollout workers that joined (see [`DistributedLearner::serving`]).
const SERVE_PERIOD: Duration = Duration::from_millis(10);

impl DistributedLearner {
    /// Opens the learner's ports on `cluster`, publishes `description` and the current weights.
    pub fn new(
        cluster: &str,
        mut learner: Learner,
        description: &RunDescription,
        max_lag: u64,
    ) -> Result<DistributedLearner> {
        // A fresh number per learner start: nothing of an earlier learner's run is ever trained on.
        let learner_run = rand::random::<u64>();
        let floats = actor_floats(&mut learner.nets.actors);
        let ports = LearnerPorts::open(cluster, learner_run, &description.to_json(), floats)?;
        let mut this = DistributedLearner {
            learner,
            ports,
            learner_run,
            max_lag,
            weights: vec![0.0; floats],
            quota: 0,
            counts: ChunkCounts::default(),
            cluster: cluster.to_string(),
        };
        this.quota = this.fair_quota();
        this.publish_weights(false)?;
        Ok(this)
    }

    /// Each connected worker's share of the team steps the buffer still needs, rounded up: what it sends on
    /// the current weights before it waits for the next ones. Collection then stops while the learner
    /// updates, instead of producing chunks that would be dropped as stale.
    fn fair_quota(&self) -> u32 {
        let needed = (self.learner.hyper.buffer_size / self.learner.team.slots() + 1)
            .saturating_sub(self.learner.buffer.team_steps);
        let workers = self.ports.rollout_workers().iter().sum::<usize>().max(1);
        needed.div_ceil(workers).clamp(1, u32::MAX as usize) as u32
    }

    /// Publishes the current actor weights (with `shutdown`, the last ones: rollout workers exit).
    pub fn publish_weights(&mut self, shutdown: bool) -> Result<()> {
        write_actor_weights(&mut self.learner.nets.actors, &mut self.weights);
        let weights = &self.weights;
        let header = WeightsHeader {
            version: self.learner.updates,
            agent_steps: self.learner.agent_steps,
            floats: weights.len() as u64,
            goal_level: self.learner.goals.level() as u32,
            shutdown: shutdown as u32,
            chunk_quota: self.quota,
            ..Default::default()
        };
        self.ports
            .publish_weights(header, |out| out.copy_from_slice(weights))?;
        Ok(())
    }

    /// Takes chunks until the buffer is full, runs one update, publishes the new weights.
    /// Runs `work` on the learner on another thread while this one keeps serving rollout workers that join
    /// meanwhile (the run description and the newest weights), so that a restarted worker is back within
    /// moments, not after the update or evaluation in progress (seconds, minutes on a campus map).
    /// A failure to serve them is reported once and ends the serving, not the work.
    pub fn serving<R: Send>(&mut self, work: impl FnOnce(&mut Learner) -> R + Send) -> R {
        let (learner, ports) = (&mut self.learner, &self.ports);
        std::thread::scope(|scope| {
            let handle = scope.spawn(move || work(learner));
            let mut serve = true;
            while !handle.is_finished() {
                if serve && let Err(e) = ports.serve_late_joiners() {
                    eprintln!("learner: cannot serve rollout workers that join now: {e}");
                    serve = false;
                }
                std::thread::sleep(SERVE_PERIOD);
            }
            handle
                .join()
                .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
        })
    }

    pub fn step(&mut self, stop: &AtomicBool) -> Result<Option<UpdateReport>> {
        let mut quiet_since = Instant::now();
        let mut told = false;
        let mut raises = 1u32;
        while !self.learner.buffer_full() {
            if stop.load(Ordering::Relaxed) {
                return Ok(None);
            }
            let (learner, run, max_lag) = (&mut self.learner, self.learner_run, self.max_lag);
            let verdict = self.ports.receive_chunk(|header, sections, bytes| {
                if header.learner_run != run {
                    return Verdict::Foreign;
                }
                let sections = match sections {
                    Ok(s) => s,
                    Err(e) => return Verdict::Rejected(e.to_string()),
                };
                let view = match chunk_view(header, sections, learner.team) {
                    Ok(v) => v,
                    Err(e) => return Verdict::Rejected(e),
                };
                if header.weights_version > learner.updates {
                    return Verdict::Rejected(format!(
                        "weights version {} is ahead of this learner's {}",
                        header.weights_version, learner.updates
                    ));
                }
                let lag = learner.updates - header.weights_version;
                if lag > max_lag {
                    return Verdict::Stale;
                }
                learner.accept(&view);
                Verdict::Accepted {
                    rollout: header.rollout_id,
                    pid: header.pid,
                    version: header.weights_version,
                    lag,
                    bytes,
                }
            })?;
            let Some(verdict) = verdict else {
                if quiet_since.elapsed() > QUOTA_RAISE * raises.clamp(1, 8) {
                    // Fewer workers than the quota was cut for, or one that died with its share unsent.
                    raises += 1;
                    self.quota = self.quota.saturating_mul(2).max(self.fair_quota());
                    self.publish_weights(false)?;
                }
                if !told && quiet_since.elapsed() > QUIET_NOTICE {
                    let workers = self.ports.rollout_workers();
                    eprintln!(
                        "learner: no chunk for {:.0} s; {} rollout worker(s) on cluster `{}` (start some with `tender rollout --cluster {} --id N`)",
                        quiet_since.elapsed().as_secs_f64(),
                        workers.iter().sum::<usize>(),
                        self.cluster,
                        self.cluster
                    );
                    told = true;
                }
                self.ports.wait_for_chunk(CHUNK_WAIT)?;
                continue;
            };
            quiet_since = Instant::now();
            told = false;
            let c = &mut self.counts;
            match verdict {
                Verdict::Accepted {
                    rollout,
                    pid,
                    version,
                    lag,
                    bytes,
                } => {
                    c.accepted += 1;
                    c.bytes += bytes as u64;
                    let r = c.per_rollout.entry(rollout).or_default();
                    r.accepted += 1;
                    r.pid = pid;
                    r.last_weights_version = version;
                    r.last_lag = lag;
                }
                Verdict::Stale => c.stale += 1,
                Verdict::Foreign => c.foreign += 1,
                Verdict::Rejected(why) => {
                    c.rejected += 1;
                    if c.last_rejection.is_none() {
                        eprintln!("learner: rejected a chunk: {why}");
                    }
                    c.last_rejection = Some(why);
                }
            }
        }
        let report = self.serving(|learner| learner.update());
        self.quota = self.fair_quota();
        self.publish_weights(false)?;
        Ok(Some(report))
    }
}

impl DistributedLearner {
    /// Writes the cluster's status file (`tender cluster status --name CLUSTER`): this learner and every
    /// rollout worker it has heard from, with their chunks, weights versions and lag. `restarts` maps a
    /// worker id to its restarts when a fleet supervises the workers.
    pub fn write_status(&self, state: &str, restarts: &dyn Fn(u32) -> Option<u64>) -> Result<()> {
        let mut processes = vec![serde_json::json!({
            "role": "learner",
            "pid": std::process::id(),
            "restarts": 0,
            "chunks": self.counts.accepted,
            "weights_version": self.learner.updates,
        })];
        for (id, r) in &self.counts.per_rollout {
            processes.push(serde_json::json!({
                "role": format!("rollout-{id}"),
                "pid": r.pid,
                "restarts": restarts(*id),
                "chunks": r.accepted,
                "weights_version": r.last_weights_version,
                "lag": r.last_lag,
            }));
        }
        let value = serde_json::json!({
            "cluster": self.cluster,
            "state": state,
            "supervisor_pid": std::process::id(),
            "processes": processes,
        });
        let path = crate::cluster::supervise::status_path(&self.cluster);
        std::fs::create_dir_all(path.parent().expect("has a parent"))?;
        crate::write_atomically(&path, serde_json::to_string_pretty(&value)?.as_bytes())
    }
}
