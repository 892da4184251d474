//! `tender train`: MA-POCA with curiosity on one scenario and curriculum stage, with a progress bar,
//! periodic deterministic evaluation (hard energy), metrics as CSV and PNG curves, and atomic checkpoints.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};

use tender_trainer::central::CentralTrainer;
use tender_trainer::checkpoint::{Checkpoint, CheckpointMeta};
use tender_trainer::planner::{Acting, EvalOutcome, evaluate_actors};
use tender_trainer::poca::{Learner, Networks, Trainer};
use tender_world::Scenario;

use crate::curves;
use crate::distributed::RunDescription;
use crate::distributed::fleet::Fleet;
use crate::distributed::learner::DistributedLearner;
use crate::train_config::{self, Overrides, Stage, single_stage};

#[derive(clap::Args)]
pub struct TrainArgs {
    /// Training config (e.g. `configs/star.toml`): scenario, seed, stages, hyperparameters and reward
    /// overrides; every stage runs in turn into `OUT/<stage name>/`, each starting from the previous
    /// stage's `best.tck`, and a stage whose folder holds a checkpoint resumes. Flags override the file.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Test-case name or scenario TOML path (without --config; default star).
    #[arg(long)]
    scenario: Option<String>,
    /// Without --config: curriculum stage, 1 trains one worker and one station on the scenario's map, 2 the
    /// full team (default 1). With --config: run only this stage (1-based) of the file.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    stage: Option<u32>,
    /// Agent decisions to train in this stage (the schedules reach their floors here); with --config it
    /// replaces the steps of every stage that runs. Without --config the default is 2,000,000.
    #[arg(long)]
    steps: Option<u64>,
    /// Output folder: checkpoint.tck, policy.tck, best.tck, metrics.csv, curves.png, config.toml (with
    /// --config, one such folder per stage).
    #[arg(long)]
    out: PathBuf,
    /// Start from this checkpoint: a training checkpoint of the same scenario and stage resumes it; any
    /// other (a stage-1 checkpoint for stage 2, a policy file) provides the starting weights. With
    /// --config it applies to the first stage that runs.
    #[arg(long)]
    from: Option<PathBuf>,
    /// Seed of the initial weights, the rollouts and the minibatch order (default: the config's, or 0).
    #[arg(long)]
    seed: Option<u64>,
    /// Parallel training environments.
    #[arg(long)]
    envs: Option<usize>,
    /// Ablation: train without the curiosity module.
    #[arg(long)]
    no_curiosity: bool,
    /// Ablation: one centralized PPO policy over a map-wide image instead of MA-POCA's decentralized actors.
    #[arg(long)]
    centralized: bool,
    /// Evaluate (deterministic actions, hard energy) every this many updates (default: the config's, or 4).
    #[arg(long)]
    eval_every: Option<u64>,
    /// Evaluation episodes, seeds 1000..1000+N (default: the config's, or 4).
    #[arg(long)]
    eval_seeds: Option<u64>,
    /// Agent decisions per update buffer.
    #[arg(long)]
    buffer_size: Option<usize>,
    /// Agent samples per minibatch.
    #[arg(long)]
    batch_size: Option<usize>,
    /// Decisions per trajectory chunk.
    #[arg(long)]
    time_horizon: Option<usize>,
    /// Initial learning rate.
    #[arg(long)]
    learning_rate: Option<f32>,
    /// Initial entropy bonus.
    #[arg(long)]
    beta: Option<f32>,
    /// Epochs per update.
    #[arg(long)]
    num_epoch: Option<usize>,
    /// Curiosity strength.
    #[arg(long)]
    curiosity_strength: Option<f32>,
    /// World steps per decision (the action is held in between).
    #[arg(long)]
    decision_period: Option<u32>,
    /// Distributed: collect trajectories in this many `tender rollout` processes (supervised: a worker that
    /// dies is restarted) and learn from their chunks over iceoryx2, instead of stepping worlds in this
    /// process. Each worker steps `envs / K` worlds (rounded up).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=16))]
    rollout_workers: Option<u32>,
    /// Distributed: the cluster whose rollout workers feed this learner (default with --rollout-workers:
    /// `train-<pid>`). `tender learner` requires it.
    #[arg(long)]
    cluster: Option<String>,
    /// Distributed: chunks collected with weights more than this many updates old are dropped and counted.
    /// 0 (the default) trains on-policy, as in one process; chunks one update old slowed learning on the
    /// tiny square (README, "Distributed training").
    #[arg(long, default_value_t = 0)]
    max_policy_lag: u64,
    /// Also keep every evaluated policy as `<stage folder>/policies/<agent decisions>.tck`, so that
    /// `tender select` can pick among them on more episodes than the training evaluations have. Training is
    /// unchanged by it.
    #[arg(long)]
    keep_policies: bool,
    /// Any hyperparameter or reward override, `key=value` in TOML syntax (repeatable):
    /// `--set gamma=0.995`, `--set action_mapping=clip`, `--set reward.time=-0.001`. Keys:
    /// docs/training-config.md.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
}

/// One row of metrics.csv.
#[derive(Clone, Debug)]
pub struct MetricsRow {
    pub update: u64,
    pub agent_steps: u64,
    pub wall_seconds: f64,
    pub agent_steps_per_second: f64,
    pub episodes: usize,
    pub mean_return: Option<f32>,
    pub mean_coverage: Option<f64>,
    pub eval_t_finish: Option<f32>,
    pub eval_finished: Option<f32>,
    pub eval_coverage: Option<f64>,
    pub policy_loss: f32,
    pub value_loss: f32,
    pub baseline_loss: f32,
    pub entropy: f32,
    pub curiosity_forward_loss: f32,
    pub curiosity_inverse_loss: f32,
    pub curiosity_reward: f32,
    pub learning_rate: f32,
    pub success_rate: Option<f32>,
    pub coverage_goal: f64,
}

pub const CSV_HEADER: &str = "update,agent_steps,wall_seconds,agent_steps_per_second,episodes,mean_return,mean_coverage,eval_t_finish,eval_finished,eval_coverage,policy_loss,value_loss,baseline_loss,entropy,curiosity_forward_loss,curiosity_inverse_loss,curiosity_reward,learning_rate,success_rate,coverage_goal";

fn opt<T: std::fmt::Display>(v: Option<T>) -> String {
    v.map_or(String::new(), |v| v.to_string())
}

impl MetricsRow {
    fn csv(&self) -> String {
        format!(
            "{},{},{:.1},{:.1},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            self.update,
            self.agent_steps,
            self.wall_seconds,
            self.agent_steps_per_second,
            self.episodes,
            opt(self.mean_return),
            opt(self.mean_coverage),
            opt(self.eval_t_finish),
            opt(self.eval_finished),
            opt(self.eval_coverage),
            self.policy_loss,
            self.value_loss,
            self.baseline_loss,
            self.entropy,
            self.curiosity_forward_loss,
            self.curiosity_inverse_loss,
            self.curiosity_reward,
            self.learning_rate,
            opt(self.success_rate),
            self.coverage_goal
        )
    }
}

/// Mean T_finish of the finished episodes, the finished fraction, and the mean coverage.
pub fn summarize(outcomes: &[EvalOutcome]) -> (Option<f32>, f32, f64) {
    let finished: Vec<f32> = outcomes.iter().filter_map(|o| o.t_finish).collect();
    let n = outcomes.len().max(1);
    let mean_t =
        (!finished.is_empty()).then(|| finished.iter().sum::<f32>() / finished.len() as f32);
    let coverage = outcomes.iter().map(|o| o.coverage).sum::<f64>() / n as f64;
    (mean_t, finished.len() as f32 / n as f32, coverage)
}

/// Lower is better: every episode finished and early, else more coverage.
fn eval_score(t: Option<f32>, finished: f32, coverage: f64) -> f64 {
    match t {
        Some(t) if finished >= 1.0 => t as f64,
        _ => 1e9 - coverage * 1e6,
    }
}

/// The best evaluation score among metrics rows kept from before a resume (infinite if none), so that a
/// resumed stage replaces `best.tck` only with a better policy.
fn best_score_of(rows: &[String]) -> f64 {
    rows.iter()
        .filter_map(|row| {
            let cells: Vec<&str> = row.split(',').collect();
            let t = cells.get(7)?.parse::<f32>().ok();
            let finished = cells.get(8)?.parse::<f32>().ok()?;
            let coverage = cells.get(9)?.parse::<f64>().ok()?;
            Some(eval_score(t, finished, coverage))
        })
        .fold(f64::INFINITY, f64::min)
}

/// The error of a training run stopped by SIGINT or SIGTERM after writing a checkpoint; `tender` exits
/// with 130 for it.
#[derive(Debug)]
pub struct Interrupted {
    pub out: PathBuf,
    pub agent_steps: u64,
}

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "stopped by a signal at {} agent decisions: wrote {} (the same command resumes it, with `--from` that \
             file for a run without --config)",
            self.agent_steps,
            self.out.join("checkpoint.tck").display()
        )
    }
}

impl std::error::Error for Interrupted {}

/// Sets the returned flag on SIGINT or SIGTERM, so that training stops after the current update with a
/// checkpoint; a second signal ends the process at once (exit 130).
fn stop_on_signals() -> Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register_conditional_shutdown(signal, 130, Arc::clone(&stop))
            .context("installing the signal handler")?;
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .context("installing the signal handler")?;
    }
    Ok(stop)
}

/// The algorithm being trained: MA-POCA (the method) in this process or fed by rollout workers, or the
/// centralized-PPO ablation.
enum Algorithm {
    Poca(Box<Trainer>),
    Distributed(Box<DistributedLearner>),
    Central(Box<CentralTrainer>),
}

impl Algorithm {
    /// The MA-POCA learner, wherever its chunks come from.
    fn poca(&mut self) -> Option<&mut Learner> {
        match self {
            Algorithm::Poca(t) => Some(&mut t.learner),
            Algorithm::Distributed(d) => Some(&mut d.learner),
            Algorithm::Central(_) => None,
        }
    }
    fn goal_level(&mut self) -> usize {
        self.poca().map_or(0, |l| l.goals.level())
    }
    fn agent_steps(&mut self) -> u64 {
        match self {
            Algorithm::Central(t) => t.agent_steps,
            other => other.poca().expect("MA-POCA").agent_steps,
        }
    }
    /// One round of collection and update; `None` if `stop` was set before the update could run (only a
    /// learner waiting for rollout workers' chunks notices it before the update).
    fn step(&mut self, stop: &AtomicBool) -> Result<Option<tender_trainer::poca::UpdateReport>> {
        Ok(match self {
            Algorithm::Poca(t) => Some(t.step()),
            Algorithm::Distributed(d) => d.step(stop)?,
            Algorithm::Central(t) => Some(t.step()),
        })
    }
    fn updates(&mut self) -> u64 {
        match self {
            Algorithm::Central(t) => t.updates,
            other => other.poca().expect("MA-POCA").updates,
        }
    }
    fn evaluate(&mut self, scenario: &Scenario, seeds: &[u64]) -> Vec<EvalOutcome> {
        match self {
            Algorithm::Central(t) => t.evaluate(scenario, seeds),
            Algorithm::Distributed(d) => d.serving(|l| {
                evaluate_actors(&l.nets.actors, Acting::of(&l.hyper), scenario, seeds)
            }),
            other => {
                let l = other.poca().expect("MA-POCA");
                evaluate_actors(&l.nets.actors, Acting::of(&l.hyper), scenario, seeds)
            }
        }
    }
    /// Writes the evaluated policy alone to `path` (`--keep-policies`): the actors, or for the centralized
    /// ablation its whole network.
    fn save_policy(&mut self, path: &Path, meta: CheckpointMeta) -> Result<()> {
        match self {
            Algorithm::Central(t) => Checkpoint::from_module(&mut t.nets, meta).write(path)?,
            other => {
                let nets = &mut other.poca().expect("MA-POCA").nets;
                Checkpoint::policy(nets, meta).write(path)?;
            }
        }
        Ok(())
    }
    /// Writes the training checkpoint and the policy file (and `best.tck` if asked).
    fn save(&mut self, out: &Path, meta: CheckpointMeta, best: bool) -> Result<()> {
        match self {
            Algorithm::Central(t) => {
                let checkpoint = Checkpoint::from_module(&mut t.nets, meta);
                if best {
                    checkpoint.write(&out.join("best.tck"))?;
                }
                checkpoint.write(&out.join("checkpoint.tck"))?;
            }
            other => {
                let nets = &mut other.poca().expect("MA-POCA").nets;
                let training = Checkpoint::training(nets, meta.clone());
                if best {
                    Checkpoint::policy(nets, meta.clone()).write(&out.join("best.tck"))?;
                    // The next stage of a config starts from the best policy with its critic.
                    training.write(&out.join("best-training.tck"))?;
                }
                training.write(&out.join("checkpoint.tck"))?;
                Checkpoint::policy(nets, meta).write(&out.join("policy.tck"))?;
            }
        }
        Ok(())
    }
}

pub fn train(args: TrainArgs) -> Result<()> {
    let overrides = flag_overrides(&args)?;
    let stop = stop_on_signals()?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("--out {}: cannot create the folder", args.out.display()))?;
    let mut distributed = distributed_settings(&args)?;
    // Started before the learner: they wait for its run description, then start collecting.
    let fleet = match (args.rollout_workers, &mut distributed) {
        (Some(k), Some(d)) => {
            println!(
                "starting {k} rollout worker(s) on cluster `{}` (logs: {}/rollout-<i>.log)",
                d.cluster,
                args.out.display()
            );
            let fleet = Fleet::start(&d.cluster, k, &args.out)?;
            d.restarts = Some(fleet.restart_counters());
            Some(fleet)
        }
        _ => None,
    };
    let result = match &args.config {
        None => train_from_flags(&args, &overrides, distributed, stop),
        Some(config) => train_from_config(&args, config, &overrides, distributed, stop),
    };
    if let Some(fleet) = fleet
        && fleet.restarts() > 0
    {
        println!("rollout workers restarted: {}", fleet.restarts());
    }
    result
}

/// `tender learner`: `tender train` fed by the rollout workers of `--cluster` (started separately with
/// `tender rollout`, or with `--rollout-workers K`).
pub fn learner(args: TrainArgs) -> Result<()> {
    if args.cluster.is_none() {
        bail!(
            "tender learner: give --cluster NAME, the cluster its rollout workers join (`tender rollout --cluster NAME`)"
        );
    }
    train(args)
}

/// Where chunks come from: rollout workers on a cluster (with `--cluster` or `--rollout-workers`), or this
/// process (neither).
fn distributed_settings(args: &TrainArgs) -> Result<Option<DistributedSettings>> {
    let cluster = match (&args.cluster, args.rollout_workers) {
        (Some(c), _) => c.clone(),
        (None, Some(_)) => format!("train-{}", std::process::id()),
        (None, None) => return Ok(None),
    };
    tender_runtime::check_cluster_name(&cluster)
        .map_err(|e| anyhow::anyhow!("--cluster {cluster}: {e}"))?;
    if args.centralized {
        bail!(
            "--centralized trains in one process; drop --rollout-workers/--cluster (distributed training is MA-POCA's)"
        );
    }
    Ok(Some(DistributedSettings {
        cluster,
        max_lag: args.max_policy_lag,
        restarts: None,
    }))
}

/// Checks the flags that need no file, and turns the hyperparameter flags, `--no-curiosity` and `--set` into
/// overrides (applied over a config's values, or over the defaults without one).
fn flag_overrides(args: &TrainArgs) -> Result<Overrides> {
    if args.centralized && args.from.is_some() {
        bail!("--centralized trains from scratch; --from is for MA-POCA checkpoints");
    }
    if args.steps == Some(0) {
        bail!("--steps 0: nothing to train");
    }
    if args.eval_every == Some(0) {
        bail!("--eval-every 0: give a number of updates of at least 1");
    }
    let mut overrides = Overrides::default();
    let flags: [(&str, Option<String>); 9] = [
        ("envs", args.envs.map(|v| v.to_string())),
        ("buffer_size", args.buffer_size.map(|v| v.to_string())),
        ("batch_size", args.batch_size.map(|v| v.to_string())),
        ("time_horizon", args.time_horizon.map(|v| v.to_string())),
        ("learning_rate", args.learning_rate.map(|v| v.to_string())),
        ("beta", args.beta.map(|v| v.to_string())),
        ("num_epoch", args.num_epoch.map(|v| v.to_string())),
        (
            "curiosity_strength",
            args.curiosity_strength.map(|v| v.to_string()),
        ),
        (
            "decision_period",
            args.decision_period.map(|v| v.to_string()),
        ),
    ];
    for (key, value) in flags {
        if let Some(value) = value {
            overrides.set.push((key.to_string(), value));
        }
    }
    if args.no_curiosity {
        overrides.set.push(("use_curiosity".into(), "false".into()));
    }
    for assignment in &args.set {
        overrides.push_assignment(assignment)?;
    }
    if args.envs == Some(0) {
        bail!("--envs 0: at least one environment is needed");
    }
    Ok(overrides)
}

/// One stage from flags alone, written straight into `--out`.
fn train_from_flags(
    args: &TrainArgs,
    overrides: &Overrides,
    distributed: Option<DistributedSettings>,
    stop: Arc<AtomicBool>,
) -> Result<()> {
    let scenario = args.scenario.as_deref().unwrap_or("star");
    let stage_number = args.stage.unwrap_or(1);
    if stage_number > 2 {
        bail!(
            "--stage {stage_number}: without --config the stages are 1 (one worker and one station) and 2 (the full team)"
        );
    }
    let stage = single_stage(
        scenario,
        stage_number,
        args.steps.unwrap_or(2_000_000),
        args.centralized,
        overrides,
    )?;
    let settings = RunSettings {
        seed: args.seed.unwrap_or(0),
        eval_every: args.eval_every.unwrap_or(4),
        eval_seeds: args.eval_seeds.unwrap_or(4),
        source: "command line".into(),
        keep_policies: args.keep_policies,
        distributed,
        stop,
    };
    run_stage(&stage, &settings, &args.out, args.from.as_deref(), true)
}

/// Every stage of a training config (or the one `--stage` names), each into `--out/<stage name>/`.
fn train_from_config(
    args: &TrainArgs,
    config: &Path,
    overrides: &Overrides,
    distributed: Option<DistributedSettings>,
    stop: Arc<AtomicBool>,
) -> Result<()> {
    if args.scenario.is_some() {
        bail!("--scenario and --config: the config names the scenario; drop one of them");
    }
    let plan = train_config::load(config, overrides)?;
    let settings = RunSettings {
        seed: args.seed.unwrap_or(plan.seed),
        eval_every: args.eval_every.unwrap_or(plan.eval_every),
        eval_seeds: args.eval_seeds.unwrap_or(plan.eval_seeds),
        source: plan.source.clone(),
        keep_policies: args.keep_policies,
        distributed,
        stop,
    };
    if let Some(n) = args.stage
        && n as usize > plan.stages.len()
    {
        bail!(
            "--stage {n}: {} has {} stages",
            plan.source,
            plan.stages.len()
        );
    }
    let original = std::fs::read(config)
        .with_context(|| format!("{}: cannot read the training config", plan.source))?;
    crate::write_atomically(&args.out.join("config.toml"), &original)?;
    let mut from = args.from.clone();
    for (i, stage) in plan.stages.iter().enumerate() {
        if args.stage.is_some_and(|n| n as usize != i + 1) {
            continue;
        }
        let mut stage = stage.clone();
        if let Some(steps) = args.steps {
            stage.steps = steps;
            stage.hyper.max_steps = steps;
        }
        if args.centralized {
            stage.centralized = true;
        }
        let dir = args.out.join(&stage.name);
        // A stage folder that already holds a training checkpoint resumes it.
        let own = dir.join("checkpoint.tck");
        let start = match from.take() {
            _ if own.exists() => Some(own),
            Some(f) => Some(f),
            None if i > 0 && !stage.centralized => {
                Some(previous_stage_file(&args.out, &plan.stages[i - 1], &stage)?)
            }
            None => None,
        };
        println!(
            "== stage {} `{}` -> {}",
            stage.index,
            stage.name,
            dir.display()
        );
        let last_stage = match args.stage {
            Some(_) => true,
            None => i + 1 == plan.stages.len(),
        };
        run_stage(&stage, &settings, &dir, start.as_deref(), last_stage)?;
    }
    Ok(())
}

/// The file of the previous stage that `stage` starts from (its `start_from`), which must exist.
fn previous_stage_file(out: &Path, previous: &Stage, stage: &Stage) -> Result<std::path::PathBuf> {
    let path = out.join(&previous.name).join(stage.start_from.file_name());
    if !path.exists() {
        bail!(
            "stage `{}` starts from stage `{}`'s {}, and {} does not exist: run that stage first (or give --from)",
            stage.name,
            previous.name,
            stage.start_from.file_name(),
            path.display()
        );
    }
    Ok(path)
}

/// Settings shared by every stage of a plan.
struct RunSettings {
    seed: u64,
    eval_every: u64,
    eval_seeds: u64,
    /// Where the stage came from (config file or command line), for the copy in the run folder.
    source: String,
    /// Keep every evaluated policy in `<stage folder>/policies/` (`--keep-policies`).
    keep_policies: bool,
    /// Learn from rollout workers on a cluster instead of stepping worlds here.
    distributed: Option<DistributedSettings>,
    /// Set by SIGINT/SIGTERM: stop after the current update with a checkpoint.
    stop: Arc<AtomicBool>,
}

struct DistributedSettings {
    cluster: String,
    max_lag: u64,
    /// Restarts per worker id, when this process supervises the workers (`--rollout-workers`).
    restarts: Option<Arc<Vec<AtomicU64>>>,
}

impl DistributedSettings {
    fn restarts_of(&self, id: u32) -> Option<u64> {
        let counters = self.restarts.as_ref()?;
        Some(counters.get(id as usize)?.load(Ordering::Relaxed))
    }
}

/// Trains one stage into `out`, starting from (or resuming) `from`.
fn run_stage(
    stage: &Stage,
    settings: &RunSettings,
    out: &Path,
    from: Option<&Path>,
    last_stage: bool,
) -> Result<()> {
    std::fs::create_dir_all(out)
        .with_context(|| format!("{}: cannot create the folder", out.display()))?;
    let scenario = &stage.scenario;
    let hyper = stage.hyper.clone();
    let steps = stage.steps;
    let seed = settings.seed;
    if stage.centralized && (hyper.mark_uncovered || hyper.middle_scale || hyper.station_sees_need)
    {
        bail!(
            "stage {}: mark_uncovered, middle_scale and station_sees_need are additions to the decentralized actors' observation; the centralized ablation sees the whole map already (drop them or --centralized)",
            stage.index
        );
    }
    if stage.centralized && hyper.endgame_starts > 0.0 {
        bail!(
            "stage {}: endgame_starts = {} is for the decentralized trainer; the centralized ablation starts every episode from the scenario's start (set it to 0)",
            stage.index,
            hyper.endgame_starts
        );
    }
    if stage.centralized && hyper.region_starts > 0.0 {
        bail!(
            "stage {}: region_starts = {} is for the decentralized trainer; the centralized ablation starts every episode from the scenario's start (set it to 0)",
            stage.index,
            hyper.region_starts
        );
    }
    if stage.centralized && !hyper.imitation_expert.is_empty() {
        bail!(
            "stage {}: imitation_expert = {:?} is for the decentralized actors; the centralized ablation has one joint policy (leave it empty)",
            stage.index,
            hyper.imitation_expert
        );
    }
    if stage.centralized && hyper.mop_up_seconds > 0.0 {
        bail!(
            "stage {}: mop_up_seconds = {} is for the decentralized actors; the centralized ablation has one joint policy (set it to 0)",
            stage.index,
            hyper.mop_up_seconds
        );
    }
    if let (true, Some(from)) = (stage.centralized, from) {
        bail!(
            "{}: the centralized ablation trains from scratch (it neither starts from nor resumes a checkpoint); give it a new folder",
            from.display()
        );
    }
    crate::write_atomically(
        &out.join("config.toml"),
        train_config::resolved_text(&settings.source, seed, stage).as_bytes(),
    )?;
    let mut nets = Networks::observing(seed, hyper.observation_options());
    let mut start_steps = 0;
    let mut updates = 0;
    let mut goal_level = 0;
    let mut previous_rows: Vec<String> = Vec::new();
    if let Some(from) = from {
        let mut checkpoint = Checkpoint::read(from)?;
        let trained_middle = checkpoint
            .header
            .hyperparameters
            .as_ref()
            .is_some_and(|h| h.middle_scale);
        match (trained_middle, hyper.middle_scale) {
            (false, true) => {
                let widened = checkpoint.add_middle_scale_channel()?;
                println!(
                    "{}: trained without the middle scale; the first layers reading the worker's communication image ({widened} tensors) get zero weights for it",
                    from.display()
                );
            }
            (true, false) => bail!(
                "{}: trained with middle_scale = true, and stage {} has middle_scale = false: its workers would lose an image channel they were trained on (set middle_scale = true)",
                from.display(),
                stage.index
            ),
            _ => {}
        }
        let resumes = checkpoint.header.scenario == scenario.name
            && checkpoint.header.stage == stage.index
            && checkpoint.header.optimizer_steps.is_some();
        let had_training_state = checkpoint.load_networks(&mut nets)?;
        if resumes && had_training_state {
            start_steps = checkpoint.header.agent_steps;
            updates = checkpoint.header.updates;
            goal_level = checkpoint.header.coverage_goal_level;
            let csv = out.join("metrics.csv");
            if let Ok(text) = std::fs::read_to_string(&csv) {
                previous_rows = text
                    .lines()
                    .skip(1)
                    .filter(|l| {
                        l.split(',')
                            .next()
                            .and_then(|u| u.parse::<u64>().ok())
                            .is_some_and(|u| u <= updates)
                    })
                    .map(str::to_string)
                    .collect();
            }
            println!(
                "resuming {} stage {} at {} agent decisions (update {updates})",
                scenario.name, stage.index, start_steps
            );
        } else {
            // New stage: weights (and critic, if present) carry over; optimizers and counters restart.
            nets.optimizer = Default::default();
            nets.curiosity_optimizers = Default::default();
            println!(
                "starting {} stage {} from {} (trained on {} stage {}, {} agent decisions)",
                scenario.name,
                stage.index,
                from.display(),
                checkpoint.header.scenario,
                checkpoint.header.stage,
                checkpoint.header.agent_steps
            );
        }
    }
    if start_steps >= steps {
        println!("already at {start_steps} agent decisions (--steps {steps}): nothing to do");
        return Ok(());
    }
    println!(
        "training {} stage {} ({}): {} workers, {} stations, {} envs, {} agent decisions of {} world steps, gamma {}, curiosity {}",
        scenario.name,
        stage.index,
        if stage.centralized {
            "centralized PPO"
        } else {
            "MA-POCA"
        },
        scenario.workers.count,
        scenario.stations.count,
        hyper.envs,
        steps,
        hyper.decision_period,
        hyper.gamma,
        if hyper.use_curiosity && !stage.centralized {
            "on"
        } else {
            "off"
        }
    );
    let mut trainer = if stage.centralized {
        Algorithm::Central(Box::new(CentralTrainer::new(scenario, hyper.clone(), seed)))
    } else if let Some(distributed) = &settings.distributed {
        let mut learner = Learner::new(
            scenario,
            hyper.clone(),
            nets,
            start_steps,
            seed.wrapping_add(updates),
        );
        learner.updates = updates;
        learner.goals = hyper.goal_curriculum(goal_level);
        let description = RunDescription {
            scenario_text: scenario.text.clone(),
            scenario_source: scenario.source.clone(),
            team_stage: match stage.team {
                train_config::Team::Single => 1,
                train_config::Team::Full => 2,
            },
            seed: seed.wrapping_add(updates),
            hyperparameters: hyper.clone(),
        };
        if !hyper.imitation_expert.is_empty() {
            bail!(
                "imitation_expert = {:?}: the expert's labels are computed in-process only; train without --rollout-workers/--cluster, or leave it empty",
                hyper.imitation_expert
            );
        }
        if hyper.mop_up_seconds > 0.0 {
            bail!(
                "mop_up_seconds = {}: the training worlds' mop-up runs in-process only; train without --rollout-workers/--cluster, or set it to 0",
                hyper.mop_up_seconds
            );
        }
        println!(
            "learning from rollout workers on cluster `{}` (chunks at most {} update(s) behind)",
            distributed.cluster, distributed.max_lag
        );
        Algorithm::Distributed(Box::new(DistributedLearner::new(
            &distributed.cluster,
            learner,
            &description,
            distributed.max_lag,
        )?))
    } else {
        let mut t = Trainer::new(
            scenario,
            hyper.clone(),
            nets,
            start_steps,
            seed.wrapping_add(updates),
        );
        t.learner.updates = updates;
        t.set_goal_level(goal_level);
        Algorithm::Poca(Box::new(t))
    };
    let bar = ProgressBar::new(steps);
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} agent decisions {msg}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar.set_position(start_steps);
    let started = Instant::now();
    let mut rows: Vec<MetricsRow> = Vec::new();
    let mut best = best_score_of(&previous_rows);
    let mut last_eval = String::from("eval pending");
    let eval_seeds: Vec<u64> = (1000..1000 + settings.eval_seeds).collect();
    while trainer.agent_steps() < steps {
        if settings.stop.load(Ordering::Relaxed) {
            return Err(stop_with_checkpoint(
                &mut trainer,
                out,
                scenario,
                stage,
                seed,
                &hyper,
            ));
        }
        let before = trainer.agent_steps();
        let update_started = Instant::now();
        let Some(report) = trainer.step(&settings.stop)? else {
            continue; // stopped while waiting for chunks: the check above writes the checkpoint
        };
        let rate = (trainer.agent_steps() - before) as f64 / update_started.elapsed().as_secs_f64();
        let mut row = MetricsRow {
            update: report.update,
            agent_steps: report.agent_steps,
            wall_seconds: started.elapsed().as_secs_f64(),
            agent_steps_per_second: rate,
            episodes: report.episodes,
            mean_return: report.mean_return,
            mean_coverage: report.mean_coverage,
            eval_t_finish: None,
            eval_finished: None,
            eval_coverage: None,
            policy_loss: report.losses.policy,
            value_loss: report.losses.value,
            baseline_loss: report.losses.baseline,
            entropy: report.losses.entropy,
            curiosity_forward_loss: report.losses.curiosity_forward,
            curiosity_inverse_loss: report.losses.curiosity_inverse,
            curiosity_reward: report.mean_curiosity_reward,
            learning_rate: report.learning_rate,
            success_rate: report.success_rate,
            coverage_goal: report.coverage_goal,
        };
        let last = trainer.agent_steps() >= steps;
        let mut checkpoint = None;
        if report.update.is_multiple_of(settings.eval_every) || last {
            let outcomes = trainer.evaluate(scenario, &eval_seeds);
            let (t, finished, coverage) = summarize(&outcomes);
            row.eval_t_finish = t;
            row.eval_finished = Some(finished);
            row.eval_coverage = Some(coverage);
            last_eval = format!(
                "eval T_finish {} ({:.0}% finished), coverage {:.1}%",
                t.map_or("-".to_string(), |t| format!("{t:.1} s")),
                finished * 100.0,
                coverage * 100.0
            );
            let meta = CheckpointMeta {
                scenario: scenario.name.clone(),
                stage: stage.index,
                agent_steps: trainer.agent_steps(),
                updates: report.update,
                seed,
                hyperparameters: Some(hyper.clone()),
                coverage_goal_level: trainer.goal_level(),
            };
            if bar.is_hidden() {
                // No terminal (a log file): one line per evaluation instead of the bar.
                println!(
                    "update {} | {} agent decisions | {:.0} s | {rate:.0} decisions/s | return {} | success {} | goal {:.2} | {last_eval}",
                    report.update,
                    trainer.agent_steps(),
                    started.elapsed().as_secs_f64(),
                    report.mean_return.map_or("-".into(), |r| format!("{r:.2}")),
                    report
                        .success_rate
                        .map_or("-".into(), |r| format!("{:.0}%", r * 100.0)),
                    report.coverage_goal,
                );
            }
            let score = eval_score(t, finished, coverage);
            let improved = score < best;
            if improved {
                best = score;
            }
            checkpoint = Some((meta, improved));
        }
        bar.set_position(trainer.agent_steps().min(steps));
        bar.set_message(format!(
            "| {:.0} decisions/s | return {} | coverage {} | {last_eval}",
            rate,
            report.mean_return.map_or("-".into(), |r| format!("{r:.2}")),
            report
                .mean_coverage
                .map_or("-".into(), |c| format!("{:.1}%", c * 100.0)),
        ));
        rows.push(row);
        // The metrics first, then the checkpoint: a run killed in between resumes from the previous
        // checkpoint and drops the newer rows, so every update appears in metrics.csv once.
        write_metrics(out, &previous_rows, &rows)?;
        if let Some((meta, improved)) = checkpoint {
            if settings.keep_policies {
                let path = kept_policy_path(out, meta.agent_steps);
                trainer.save_policy(&path, meta.clone())?;
            }
            trainer.save(out, meta, improved)?;
        }
        if let (Algorithm::Distributed(d), Some(settings)) = (&trainer, &settings.distributed) {
            crate::write_atomically(
                &out.join("chunks.json"),
                &serde_json::to_vec_pretty(&d.counts)?,
            )?;
            d.write_status("running", &|id| settings.restarts_of(id))?;
        }
    }
    bar.finish();
    if let Algorithm::Distributed(d) = &mut trainer {
        let c = &d.counts;
        println!(
            "chunks: {} accepted ({:.1} MB), {} stale, {} from another learner run, {} rejected{}",
            c.accepted,
            c.bytes as f64 / 1e6,
            c.stale,
            c.foreign,
            c.rejected,
            c.last_rejection
                .as_ref()
                .map_or(String::new(), |why| format!(" (last: {why})"))
        );
        if last_stage {
            // The last weights tell the rollout workers to exit.
            d.publish_weights(true)?;
            d.write_status("stopped", &|_| None)?;
        }
    }
    let total = started.elapsed().as_secs_f64();
    println!(
        "trained {} agent decisions in {:.0} s ({:.0} agent-steps/s end to end); {last_eval}",
        trainer.agent_steps() - start_steps,
        total,
        (trainer.agent_steps() - start_steps) as f64 / total
    );
    println!("wrote {}", out.display());
    Ok(())
}

/// Where `--keep-policies` keeps the policy evaluated after `agent_steps` decisions (zero-padded, so that
/// the names sort in training order).
pub fn kept_policy_path(stage_dir: &Path, agent_steps: u64) -> std::path::PathBuf {
    stage_dir
        .join("policies")
        .join(format!("{agent_steps:010}.tck"))
}

/// Writes the training checkpoint of a run stopped by a signal (the metrics rows are already written up to
/// its last update) and the error that says so. `best.tck` is left alone: this state has not been evaluated.
/// Chunks a learner had accepted into a partly filled buffer are not kept (they were never trained on).
fn stop_with_checkpoint(
    trainer: &mut Algorithm,
    out: &Path,
    scenario: &Scenario,
    stage: &Stage,
    seed: u64,
    hyper: &tender_trainer::poca::Hyperparameters,
) -> anyhow::Error {
    let meta = CheckpointMeta {
        scenario: scenario.name.clone(),
        stage: stage.index,
        agent_steps: trainer.agent_steps(),
        updates: trainer.updates(),
        seed,
        hyperparameters: Some(hyper.clone()),
        coverage_goal_level: trainer.goal_level(),
    };
    let agent_steps = meta.agent_steps;
    if let Err(e) = trainer.save(out, meta, false) {
        return e.context("stopped by a signal, but the checkpoint could not be written");
    }
    if let Algorithm::Distributed(d) = trainer
        && let Err(e) = d.write_status("stopped", &|_| None)
    {
        return e;
    }
    Interrupted {
        out: out.to_path_buf(),
        agent_steps,
    }
    .into()
}

fn write_metrics(out: &Path, previous: &[String], rows: &[MetricsRow]) -> Result<()> {
    let mut text = String::from(CSV_HEADER);
    text.push('\n');
    for line in previous {
        text.push_str(line);
        text.push('\n');
    }
    for row in rows {
        text.push_str(&row.csv());
        text.push('\n');
    }
    crate::write_atomically(&out.join("metrics.csv"), text.as_bytes())?;
    let png = curves::learning_curves(&[("this run".to_string(), text)])?;
    crate::write_atomically(&out.join("curves.png"), &png)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_resumed_stage_keeps_the_best_evaluation_of_its_earlier_rows() {
        let row = |eval: &str| {
            format!("1,448,1.0,400.0,2,0.5,0.4,{eval},0.1,0.2,0.3,1.4,0.01,0.5,0.001,0.0003,,1")
        };
        assert_eq!(best_score_of(&[row(",,")]), f64::INFINITY, "no evaluation");
        let half = row(",0,0.5");
        let finished = row("100.5,1,1");
        let most = row("90,0.5,0.99");
        assert_eq!(
            best_score_of(std::slice::from_ref(&half)),
            eval_score(None, 0.0, 0.5)
        );
        assert_eq!(
            best_score_of(&[half, finished.clone(), most.clone()]),
            100.5
        );
        // Half the episodes finished is scored by coverage, below any all-finished evaluation.
        assert_eq!(best_score_of(&[most]), eval_score(Some(90.0), 0.5, 0.99));
        assert!(best_score_of(&[finished]) < eval_score(Some(90.0), 0.5, 0.99));
    }
}
