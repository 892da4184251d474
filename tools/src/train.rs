//! `tender train`: MA-POCA with curiosity on one scenario and curriculum stage, with a progress bar,
//! periodic deterministic evaluation (hard energy), metrics as CSV and PNG curves, and atomic checkpoints.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};

use tender_trainer::central::CentralTrainer;
use tender_trainer::checkpoint::{Checkpoint, CheckpointMeta};
use tender_trainer::planner::{EvalOutcome, evaluate_actors};
use tender_trainer::poca::{Hyperparameters, Networks, Trainer, stage_scenario};
use tender_world::Scenario;

use crate::curves;

#[derive(clap::Args)]
pub struct TrainArgs {
    /// Test-case name or scenario TOML path.
    #[arg(long, default_value = "star")]
    scenario: String,
    /// Curriculum stage: 1 trains one worker and one station on the scenario's map, 2 the full team.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=2))]
    stage: u32,
    /// Agent steps to train in this stage (the schedules reach their floors here).
    #[arg(long, default_value_t = 2_000_000)]
    steps: u64,
    /// Output folder: checkpoint.tck, policy.tck, best.tck, metrics.csv, curves.png.
    #[arg(long)]
    out: PathBuf,
    /// Start from this checkpoint: a training checkpoint of the same scenario and stage resumes it; any
    /// other (a stage-1 checkpoint for stage 2, a policy file) provides the starting weights.
    #[arg(long)]
    from: Option<PathBuf>,
    /// Seed of the initial weights, the rollouts and the minibatch order.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Parallel training environments.
    #[arg(long, default_value_t = 16)]
    envs: usize,
    /// Ablation: train without the curiosity module.
    #[arg(long)]
    no_curiosity: bool,
    /// Ablation: one centralized PPO policy over a map-wide image instead of MA-POCA's decentralized actors.
    #[arg(long)]
    centralized: bool,
    /// Evaluate (deterministic actions, hard energy) every this many updates.
    #[arg(long, default_value_t = 4)]
    eval_every: u64,
    /// Evaluation episodes (seeds 1000..1000+N).
    #[arg(long, default_value_t = 4)]
    eval_seeds: u64,
    /// Agent steps per update buffer.
    #[arg(long)]
    buffer_size: Option<usize>,
    /// Agent samples per minibatch.
    #[arg(long)]
    batch_size: Option<usize>,
    /// Steps per trajectory chunk.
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
}

pub const CSV_HEADER: &str = "update,agent_steps,wall_seconds,agent_steps_per_second,episodes,mean_return,mean_coverage,eval_t_finish,eval_finished,eval_coverage,policy_loss,value_loss,baseline_loss,entropy,curiosity_forward_loss,curiosity_inverse_loss,curiosity_reward,learning_rate";

fn opt<T: std::fmt::Display>(v: Option<T>) -> String {
    v.map_or(String::new(), |v| v.to_string())
}

impl MetricsRow {
    fn csv(&self) -> String {
        format!(
            "{},{},{:.1},{:.1},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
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
            self.learning_rate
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

/// The algorithm being trained: MA-POCA (the method) or the centralized-PPO ablation.
enum Learner {
    Poca(Box<Trainer>),
    Central(Box<CentralTrainer>),
}

impl Learner {
    fn agent_steps(&self) -> u64 {
        match self {
            Learner::Poca(t) => t.agent_steps,
            Learner::Central(t) => t.agent_steps,
        }
    }
    fn step(&mut self) -> tender_trainer::poca::UpdateReport {
        match self {
            Learner::Poca(t) => t.step(),
            Learner::Central(t) => t.step(),
        }
    }
    fn evaluate(&self, scenario: &Scenario, seeds: &[u64]) -> Vec<EvalOutcome> {
        match self {
            Learner::Poca(t) => evaluate_actors(&t.nets.actors, scenario, seeds),
            Learner::Central(t) => t.evaluate(scenario, seeds),
        }
    }
    /// Writes the training checkpoint and the policy file (and `best.tck` if asked).
    fn save(&mut self, out: &Path, meta: CheckpointMeta, best: bool) -> Result<()> {
        match self {
            Learner::Poca(t) => {
                if best {
                    Checkpoint::policy(&mut t.nets, meta.clone()).write(&out.join("best.tck"))?;
                }
                Checkpoint::training(&mut t.nets, meta.clone())
                    .write(&out.join("checkpoint.tck"))?;
                Checkpoint::policy(&mut t.nets, meta).write(&out.join("policy.tck"))?;
            }
            Learner::Central(t) => {
                let checkpoint = Checkpoint::from_module(&mut t.nets, meta);
                if best {
                    checkpoint.write(&out.join("best.tck"))?;
                }
                checkpoint.write(&out.join("checkpoint.tck"))?;
            }
        }
        Ok(())
    }
}

pub fn train(args: TrainArgs) -> Result<()> {
    if args.centralized && args.from.is_some() {
        bail!("--centralized trains from scratch; --from is for MA-POCA checkpoints");
    }
    if args.steps == 0 {
        bail!("--steps 0: nothing to train");
    }
    if args.envs == 0 {
        bail!("--envs 0: at least one environment is needed");
    }
    if args.eval_every == 0 {
        bail!("--eval-every 0: give a number of updates of at least 1");
    }
    let base = Scenario::load(&args.scenario)?;
    let scenario = stage_scenario(base, args.stage);
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("--out {}: cannot create the folder", args.out.display()))?;

    let mut hyper = Hyperparameters {
        max_steps: args.steps,
        envs: args.envs,
        ..Default::default()
    };
    let mut nets = Networks::new(args.seed);
    let mut start_steps = 0;
    let mut updates = 0;
    let mut previous_rows: Vec<String> = Vec::new();
    if let Some(from) = &args.from {
        let checkpoint = Checkpoint::read(from)?;
        let resumes = checkpoint.header.scenario == scenario.name
            && checkpoint.header.stage == args.stage
            && checkpoint.header.optimizer_steps.is_some();
        let had_training_state = checkpoint.load_networks(&mut nets)?;
        if resumes && had_training_state {
            start_steps = checkpoint.header.agent_steps;
            updates = checkpoint.header.updates;
            if let Some(h) = &checkpoint.header.hyperparameters {
                hyper = Hyperparameters {
                    max_steps: args.steps,
                    envs: args.envs,
                    ..h.clone()
                };
            }
            let csv = args.out.join("metrics.csv");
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
                "resuming {} stage {} at {} agent steps (update {updates})",
                scenario.name, args.stage, start_steps
            );
        } else {
            // New stage: weights (and critic, if present) carry over; optimizers and counters restart.
            nets.optimizer = Default::default();
            nets.curiosity_optimizers = Default::default();
            println!(
                "starting {} stage {} from {} (trained on {} stage {}, {} agent steps)",
                scenario.name,
                args.stage,
                from.display(),
                checkpoint.header.scenario,
                checkpoint.header.stage,
                checkpoint.header.agent_steps
            );
        }
    }
    if let Some(v) = args.buffer_size {
        hyper.buffer_size = v;
    }
    if let Some(v) = args.batch_size {
        hyper.batch_size = v;
    }
    if let Some(v) = args.time_horizon {
        hyper.time_horizon = v;
    }
    if let Some(v) = args.learning_rate {
        hyper.learning_rate = v;
    }
    if let Some(v) = args.beta {
        hyper.beta = v;
    }
    if let Some(v) = args.num_epoch {
        hyper.num_epoch = v;
    }
    if let Some(v) = args.curiosity_strength {
        hyper.curiosity_strength = v;
    }
    hyper.use_curiosity = !args.no_curiosity;
    if hyper.time_horizon == 0
        || hyper.batch_size == 0
        || hyper.buffer_size == 0
        || hyper.num_epoch == 0
    {
        bail!("--time-horizon, --batch-size, --buffer-size and --num-epoch must be at least 1");
    }
    if start_steps >= args.steps {
        println!(
            "already at {start_steps} agent steps (--steps {}): nothing to do",
            args.steps
        );
        return Ok(());
    }
    println!(
        "training {} stage {} ({}): {} workers, {} stations, {} envs, {} agent steps, curiosity {}",
        scenario.name,
        args.stage,
        if args.centralized {
            "centralized PPO"
        } else {
            "MA-POCA"
        },
        scenario.workers.count,
        scenario.stations.count,
        hyper.envs,
        args.steps,
        if hyper.use_curiosity && !args.centralized {
            "on"
        } else {
            "off"
        }
    );
    let mut trainer = if args.centralized {
        Learner::Central(Box::new(CentralTrainer::new(
            &scenario,
            hyper.clone(),
            args.seed,
        )))
    } else {
        let mut t = Trainer::new(
            &scenario,
            hyper.clone(),
            nets,
            start_steps,
            args.seed.wrapping_add(updates),
        );
        t.updates = updates;
        Learner::Poca(Box::new(t))
    };
    let bar = ProgressBar::new(args.steps);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} agent steps {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_position(start_steps);
    let started = Instant::now();
    let mut rows: Vec<MetricsRow> = Vec::new();
    let mut best = f64::INFINITY;
    let mut last_eval = String::from("eval pending");
    let eval_seeds: Vec<u64> = (1000..1000 + args.eval_seeds).collect();
    while trainer.agent_steps() < args.steps {
        let before = trainer.agent_steps();
        let update_started = Instant::now();
        let report = trainer.step();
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
        };
        let last = trainer.agent_steps() >= args.steps;
        if report.update.is_multiple_of(args.eval_every) || last {
            let outcomes = trainer.evaluate(&scenario, &eval_seeds);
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
                stage: args.stage,
                agent_steps: trainer.agent_steps(),
                updates: report.update,
                seed: args.seed,
                hyperparameters: Some(hyper.clone()),
            };
            if bar.is_hidden() {
                // No terminal (a log file): one line per evaluation instead of the bar.
                println!(
                    "update {} | {} agent steps | {:.0} s | {rate:.0} steps/s | {last_eval}",
                    report.update,
                    trainer.agent_steps(),
                    started.elapsed().as_secs_f64()
                );
            }
            let score = eval_score(t, finished, coverage);
            let improved = score < best;
            if improved {
                best = score;
            }
            trainer.save(&args.out, meta, improved)?;
        }
        bar.set_position(trainer.agent_steps().min(args.steps));
        bar.set_message(format!(
            "| {:.0} steps/s | return {} | coverage {} | {last_eval}",
            rate,
            report.mean_return.map_or("-".into(), |r| format!("{r:.2}")),
            report
                .mean_coverage
                .map_or("-".into(), |c| format!("{:.1}%", c * 100.0)),
        ));
        rows.push(row);
        write_metrics(&args.out, &previous_rows, &rows)?;
    }
    bar.finish();
    let total = started.elapsed().as_secs_f64();
    println!(
        "trained {} agent steps in {:.0} s ({:.0} agent-steps/s end to end); {last_eval}",
        trainer.agent_steps() - start_steps,
        total,
        (trainer.agent_steps() - start_steps) as f64 / total
    );
    println!("wrote {}", args.out.display());
    Ok(())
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
