//! `tender rollout`: a rollout worker. It waits for a learner on the cluster, builds its worlds from the
//! learner's run description, and then, chunk after chunk, steps them with the newest actor weights
//! (sampled actions, soft or hard energy as the run says, the learner's coverage-goal level) and publishes
//! each chunk. A learner that is gone or full holds it back (it keeps one chunk and waits, so its memory is
//! bounded); a new learner run (a restarted learner, the next stage) replaces its worlds.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};

use tender_runtime::WeightsHeader;
use tender_runtime::training::{RolloutPorts, SendOutcome};
use tender_trainer::nets::Actor;
use tender_trainer::poca::{Chunk, Hyperparameters, Networks, Rollout, Team, collect_chunk};

use super::{RunDescription, chunk_header, read_actor_weights, write_chunk};

#[derive(clap::Args)]
pub struct RolloutArgs {
    /// Cluster name (the learner's `--cluster`).
    #[arg(long)]
    pub cluster: String,
    /// This worker's number: its worlds' seeds derive from the run's seed and it, so give each worker its
    /// own (0-15).
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u32).range(0..16))]
    pub id: u32,
    /// Worlds this worker steps (default: the run's `envs`).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=1024))]
    pub worlds: Option<u32>,
    /// One of K workers sharing the run's worlds: step `envs / K` of them, rounded up (instead of
    /// `--worlds`).
    #[arg(long, conflicts_with = "worlds", value_parser = clap::value_parser!(u32).range(1..=16))]
    pub share: Option<u32>,
    /// Threads for stepping the worlds and the actors (default: every core).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=256))]
    pub threads: Option<u32>,
    /// Exit after this many seconds without a learner (default: wait for one forever).
    #[arg(long)]
    pub idle_exit: Option<f64>,
    /// Be the agent side of the world-server of cluster SERVER (the same name as `--cluster`, or
    /// another) instead of stepping worlds of its own: drive its whole team with the actors and train on its
    /// episodes (`docs/runtime.md`, "Training on a live cluster"). `--worlds`, `--share` do not apply: the
    /// world-server's worlds are the worlds.
    #[arg(long, value_name = "SERVER", conflicts_with_all = ["worlds", "share"])]
    pub attach: Option<String>,
}

/// What a worker did, printed when it exits.
#[derive(Debug, Default)]
pub(super) struct RolloutStats {
    pub chunks: u64,
    pub floats: u64,
    /// Chunks thrown away because the learner's run changed while they waited.
    pub dropped: u64,
    /// Time spent waiting for room at the learner or for a learner.
    pub waited: Duration,
    pub runs: u64,
    /// Microseconds of each delivered send: loan the sample, copy the chunk in, send.
    pub send_micros: Vec<u64>,
}

impl RolloutStats {
    /// The `q`-quantile of the send times, in microseconds.
    fn send_quantile(&self, q: f64) -> u64 {
        let mut sorted = self.send_micros.clone();
        sorted.sort_unstable();
        sorted
            .get(((sorted.len() as f64 - 1.0) * q).round() as usize)
            .copied()
            .unwrap_or(0)
    }
}

/// A worker's state within one learner run.
pub(super) struct Active {
    pub learner_run: u64,
    pub hyper: Hyperparameters,
    pub team: Team,
    /// The worker's own worlds (`None` when it is attached to a world-server's).
    rollout: Option<Rollout>,
    pub actors: [Actor; 2],
    /// The weights version the actors hold (`None` until the first weights of this run arrive).
    pub weights_version: Option<u64>,
    pub sequence: u64,
    /// Team steps this worker may send on the current weights (0: no limit), and has sent.
    pub quota: u32,
    pub sent: u64,
}

/// The seed of worker `id`'s worlds in a run seeded `seed`: distinct per worker, the same on a restart.
pub(super) fn worker_seed(seed: u64, id: u32) -> u64 {
    seed.wrapping_add((id as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

impl Active {
    fn new(learner_run: u64, description: &RunDescription, args: &RolloutArgs) -> Result<Active> {
        let scenario = description.scenario()?;
        let mut hyper = description.hyperparameters.clone();
        if let Some(worlds) = args.worlds {
            hyper.envs = worlds as usize;
        } else if let Some(k) = args.share {
            hyper.envs = hyper.envs.div_ceil(k as usize);
        }
        let rollout = args
            .attach
            .is_none()
            .then(|| Rollout::new(&scenario, &hyper, worker_seed(description.seed, args.id)));
        Ok(Active {
            learner_run,
            team: Team::of(&scenario).observing(hyper.observation_options()),
            rollout,
            // Shapes only: the learner's weights replace every value before the first chunk.
            actors: Networks::observing(0, hyper.observation_options()).actors,
            hyper,
            weights_version: None,
            sequence: 0,
            quota: 0,
            sent: 0,
        })
    }
}

pub fn run(args: RolloutArgs) -> Result<()> {
    tender_runtime::check_cluster_name(&args.cluster)?;
    if let Some(seconds) = args.idle_exit
        && !(seconds.is_finite() && seconds > 0.0)
    {
        bail!("--idle-exit {seconds}: give a positive number of seconds");
    }
    if let Some(threads) = args.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads as usize)
            .build_global()
            .context("setting up the worker threads")?;
    }
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .context("installing the signal handler")?;
    }
    if let Some(server) = &args.attach {
        tender_runtime::check_cluster_name(server)?;
    }
    let ports = RolloutPorts::open(&args.cluster, args.id)?;
    let mut worker = Worker {
        args: &args,
        ports,
        active: None,
        stats: RolloutStats::default(),
        last_learner: Instant::now(),
        shutdown: false,
        pending: None,
        started: Instant::now(),
        ready_run: None,
        joined: Default::default(),
    };
    let result = match &args.attach {
        Some(server) => super::attach::run(&mut worker, server, &stop),
        None => worker.work(&stop),
    };
    let s = &worker.stats;
    println!(
        "rollout {}: {} chunks ({:.1} MB) in {} learner runs, {} dropped for a new run, {:.1} s waiting for the learner, send p50 {} us p99 {} us",
        args.id,
        s.chunks,
        s.floats as f64 * 4.0 / 1e6,
        s.runs,
        s.dropped,
        s.waited.as_secs_f64(),
        s.send_quantile(0.5),
        s.send_quantile(0.99)
    );
    result
}

pub(super) struct Worker<'a> {
    pub args: &'a RolloutArgs,
    pub ports: RolloutPorts,
    pub active: Option<Active>,
    pub stats: RolloutStats,
    /// When a learner was last connected (for `--idle-exit`).
    last_learner: Instant,
    pub shutdown: bool,
    /// Weights of a learner run whose description has not arrived yet.
    pending: Option<(WeightsHeader, Vec<f32>)>,
    /// When this process started working, and the last learner run it announced it is ready for.
    started: Instant,
    ready_run: Option<u64>,
    /// When the current run's description arrived and its worlds were built (from `started`).
    joined: (Duration, Duration),
}

/// How long a worker sleeps between checks while it has nothing to do.
const IDLE_POLL: Duration = Duration::from_millis(20);
/// How long it waits before offering a chunk to a full learner again.
const FULL_RETRY: Duration = Duration::from_millis(2);
/// After waiting this long for room, a worker also checks whether the learner died.
const DEAD_LEARNER_CHECK: Duration = Duration::from_millis(500);

impl Worker<'_> {
    fn work(&mut self, stop: &AtomicBool) -> Result<()> {
        let mut chunk = Chunk::default();
        while !stop.load(Ordering::Relaxed) && !self.shutdown {
            self.poll_learner()?;
            if self.shutdown {
                break;
            }
            // Ready: weights of this run, and this worker's share of the next update not sent yet.
            let ready = self.active.as_ref().is_some_and(|a| {
                a.weights_version.is_some() && (a.quota == 0 || a.sent < a.quota as u64)
            });
            if !ready {
                self.wait_idle()?;
                continue;
            }
            let active = self.active.as_mut().expect("ready");
            collect_chunk(
                active
                    .rollout
                    .as_mut()
                    .expect("a worker that is not attached steps its own worlds"),
                &active.actors,
                &active.hyper,
                &mut chunk,
            );
            let header = chunk_header(
                &chunk,
                active.team,
                active.learner_run,
                active.weights_version.expect("ready"),
                self.args.id,
                active.sequence,
            );
            let run = active.learner_run;
            let waiting_since = Instant::now();
            let mut last_check = waiting_since;
            loop {
                let send_started = Instant::now();
                match self
                    .ports
                    .try_send_chunk(header, |sections| write_chunk(&chunk, sections))?
                {
                    SendOutcome::Delivered => {
                        self.stats
                            .send_micros
                            .push(send_started.elapsed().as_micros() as u64);
                        self.stats.chunks += 1;
                        self.stats.floats += header.payload_len().unwrap_or(0) as u64;
                        if let Some(a) = self.active.as_mut() {
                            a.sequence += 1;
                            a.sent += (header.horizon as u64) * (header.worlds as u64);
                        }
                        self.last_learner = Instant::now();
                        break;
                    }
                    SendOutcome::Full => {
                        // A learner killed with SIGKILL stays "connected" (with a full buffer) until
                        // someone removes its dead node; check now and then.
                        if last_check.elapsed() > DEAD_LEARNER_CHECK {
                            self.ports.learner_present();
                            last_check = Instant::now();
                        }
                        std::thread::sleep(FULL_RETRY)
                    }
                    SendOutcome::NoLearner => self.wait_idle()?,
                }
                if stop.load(Ordering::Relaxed) {
                    break;
                }
                // A chunk of an earlier learner run is no use to the next one.
                self.poll_learner()?;
                if self.shutdown {
                    break;
                }
                if self.active.as_ref().map(|a| a.learner_run) != Some(run) {
                    self.stats.dropped += 1;
                    break;
                }
            }
            self.stats.waited += waiting_since.elapsed();
        }
        Ok(())
    }

    /// Sleeps a little while there is no learner or no weights; errors out after `--idle-exit`.
    fn wait_idle(&mut self) -> Result<()> {
        if self.ports.learner_present() {
            self.last_learner = Instant::now();
        } else if let Some(limit) = self.args.idle_exit
            && self.last_learner.elapsed().as_secs_f64() > limit
        {
            bail!(
                "cluster `{}`: no learner for {limit} s (--idle-exit); this rollout worker exits",
                self.args.cluster
            );
        }
        std::thread::sleep(IDLE_POLL);
        Ok(())
    }

    /// Takes the learner's newest run description and weights, if any arrived.
    pub(super) fn poll_learner(&mut self) -> Result<()> {
        self.poll_run()?;
        let Some(learner_run) = self.active.as_ref().map(|a| a.learner_run) else {
            return Ok(());
        };
        // Weights are read in place when they belong to this worker's run; weights of a run it has not
        // seen yet (their description raced them here) are kept until it has.
        let outcome = self.ports.newest_weights(|header, payload| {
            let payload = payload.map_err(|e| anyhow::anyhow!("the learner's weights: {e}"))?;
            if header.learner_run == learner_run {
                let active = self.active.as_mut().expect("checked");
                Ok::<_, anyhow::Error>(Some(load_weights(active, header, payload)?))
            } else {
                self.pending = Some((*header, payload.to_vec()));
                Ok(None)
            }
        })?;
        if let Some(result) = outcome
            && let Some(shutdown) = result?
        {
            self.shutdown = shutdown;
        }
        if let Some((header, _)) = &self.pending {
            let run = header.learner_run;
            self.poll_run()?;
            if let Some(active) = self.active.as_mut()
                && active.learner_run == run
            {
                let (header, payload) = self.pending.take().expect("checked");
                self.shutdown = load_weights(active, &header, &payload)?;
            }
        }
        if let Some(active) = &self.active
            && let Some(version) = active.weights_version
            && self.ready_run != Some(active.learner_run)
        {
            // `tender bench rollout` times a restarted worker's rejoin by this line.
            self.ready_run = Some(active.learner_run);
            println!(
                "rollout {} (pid {}): ready with weights version {version} of learner run {}, {} ms after start (its description at {} ms, worlds built at {} ms)",
                self.args.id,
                std::process::id(),
                active.learner_run,
                self.started.elapsed().as_millis(),
                self.joined.0.as_millis(),
                self.joined.1.as_millis()
            );
        }
        Ok(())
    }

    /// Replaces the worlds when a new learner run is published.
    fn poll_run(&mut self) -> Result<()> {
        if let Some(run) = self.ports.newest_run()?
            && self.active.as_ref().map(|a| a.learner_run) != Some(run.learner_run)
        {
            let arrived = self.started.elapsed();
            let description = RunDescription::from_json(&run.description)?;
            self.active = Some(Active::new(run.learner_run, &description, self.args)?);
            self.joined = (arrived, self.started.elapsed());
            self.stats.runs += 1;
            if self.pending.as_ref().map(|(h, _)| h.learner_run) != Some(run.learner_run) {
                self.pending = None;
            }
        }
        Ok(())
    }
}

/// Loads weights of the worker's run into its actors and follows their goal level; returns whether they
/// are the learner's last (shutdown).
fn load_weights(active: &mut Active, header: &WeightsHeader, payload: &[f32]) -> Result<bool> {
    read_actor_weights(&mut active.actors, payload)
        .map_err(|e| anyhow::anyhow!("the learner's weights: {e}"))?;
    if active.weights_version != Some(header.version) {
        active.sent = 0;
    }
    active.weights_version = Some(header.version);
    active.quota = header.chunk_quota;
    let level = header.goal_level as usize;
    if let Some(rollout) = active.rollout.as_mut()
        && level != rollout.goals.level()
    {
        let h = &active.hyper;
        rollout.goals = h.goal_curriculum(level);
    }
    Ok(header.shutdown == 1)
}
