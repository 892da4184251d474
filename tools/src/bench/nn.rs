//! `tender bench nn`: forward and train-step times of the actual networks at the batch sizes used in training.

use std::time::Instant;

use anyhow::{Context, Result};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::json;

use tender_world::{Role, Scenario};

use super::{Column, Report, column};

#[derive(clap::Args)]
pub struct NnBenchArgs {
    /// Test case whose team shapes the batches (star: 2 workers, 1 station).
    #[arg(long, default_value = "star")]
    scenario: String,
    /// Seconds per measurement.
    #[arg(long, default_value_t = 1.0)]
    seconds: f64,
    /// Print one JSON object (the tables as arrays of rows) instead of markdown.
    #[arg(long)]
    json: bool,
}

/// Repeats `f` for about `seconds` and returns the mean time per call in milliseconds.
fn time_ms(seconds: f64, mut f: impl FnMut()) -> f64 {
    f();
    let start = Instant::now();
    let mut calls = 0u32;
    while start.elapsed().as_secs_f64() < seconds || calls < 3 {
        f();
        calls += 1;
    }
    start.elapsed().as_secs_f64() * 1e3 / calls as f64
}

pub fn run(args: NnBenchArgs) -> Result<()> {
    use tender_trainer::nets::*;
    use tender_trainer::nn::Module;
    use tender_trainer::poca::*;
    let scenario = Scenario::load(&args.scenario)?;
    let team = Team::of(&scenario);
    let hyper = Hyperparameters::default();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut obs_of = |role: Role, rows: usize| -> Vec<f32> {
        let len = team.obs_len(role);
        (0..rows * len)
            .map(|i| {
                if i % len < 8 {
                    rng.random_range(-1.0f32..1.0)
                } else if rng.random_bool(0.3) {
                    1.0
                } else {
                    0.0
                }
            })
            .collect()
    };
    let mut nets = Networks::new(0);
    nets.critic
        .observe_team_sizes(&vec![0.0; team.slots()], team.slots());
    let sizes = [
        ("actor worker", nets.actors[0].parameter_count()),
        ("actor station", nets.actors[1].parameter_count()),
        ("critic", nets.critic.parameter_count()),
        ("curiosity worker", nets.curiosity[0].parameter_count()),
    ];
    let mut report = Report::new(
        args.json,
        format!(
            "tender bench nn: the networks of {} ({} workers, {} stations), {:.1} s per measurement",
            scenario.name, team.workers, team.stations, args.seconds
        ),
    );
    const PARAMETERS: &[Column] = &[
        column("network", "network", 0),
        column("parameters", "parameters", 0),
    ];
    report.table("parameters", None, PARAMETERS);
    for (name, count) in sizes {
        report.row(&[json!(name), json!(count)]);
    }
    const TIMES: &[Column] = &[
        column("network", "network", 0),
        column("pass", "pass", 0),
        column("batch", "batch", 0),
        column("ms_per_call", "ms per call", 3),
        column("samples_per_second", "samples/s", 0),
    ];
    report.table("times", None, TIMES);
    let mut row = |name: &str, pass: &str, batch: usize, ms: f64| {
        report.row(&[
            json!(name),
            json!(pass),
            json!(batch),
            json!(ms),
            json!(batch as f64 / (ms / 1e3)),
        ]);
    };
    for batch in [1, hyper.envs * team.workers] {
        let obs = obs_of(Role::Worker, batch);
        let mut cache = ActorCache::default();
        let ms = time_ms(args.seconds, || {
            nets.actors[0].forward(&obs, batch, &mut cache)
        });
        row("actor (worker)", "forward", batch, ms);
    }
    let team_steps = 256;
    let obs = [
        obs_of(Role::Worker, team_steps * team.workers),
        obs_of(Role::Station, team_steps * team.stations),
    ];
    let actions = vec![0.1f32; team_steps * team.slots() * ACTIONS];
    let ms = time_ms(args.seconds, || {
        critic_in_batches(&nets.critic, team, &obs, &actions, team_steps);
    });
    row(
        "critic V + baselines (team steps)",
        "forward, both cores",
        team_steps,
        ms,
    );
    let rows = 512;
    let (o, n) = (obs_of(Role::Worker, rows), obs_of(Role::Worker, rows));
    let a = vec![0.1f32; rows * ACTIONS];
    let mut cache = CuriosityCache::default();
    let ms = time_ms(args.seconds, || {
        nets.curiosity[0].forward(&o, &n, &a, rows, &mut cache)
    });
    row("curiosity (worker)", "forward", rows, ms);
    // One optimizer step on a minibatch of `batch_size` agent samples, as in training.
    let team_step_batch = hyper.batch_size / team.slots();
    let buffer = UpdateBuffer {
        team_steps: team_step_batch,
        obs: [
            obs_of(Role::Worker, team_step_batch * team.workers),
            obs_of(Role::Station, team_step_batch * team.stations),
        ],
        next_obs: [
            obs_of(Role::Worker, team_step_batch * team.workers),
            obs_of(Role::Station, team_step_batch * team.stations),
        ],
        actions: vec![0.1; team_step_batch * team.slots() * ACTIONS],
        log_probs: vec![-1.0; team_step_batch * team.slots() * ACTIONS],
        returns: vec![0.5; team_step_batch * team.slots() * STREAMS],
        old_values: vec![0.4; team_step_batch * STREAMS],
        old_baselines: vec![0.4; team_step_batch * team.slots() * STREAMS],
        advantages: vec![0.3; team_step_batch * team.slots()],
        expert: Vec::new(),
        acting: Vec::new(),
    };
    let settings = StepSettings {
        epsilon: 0.2,
        beta: 5e-3,
        streams: STREAMS,
        total_samples: team_step_batch * team.slots(),
        use_curiosity: true,
        imitation: 0.0,
        imitating: [false, false],
    };
    let indices: Vec<usize> = (0..team_step_batch).collect();
    let mut scratch = StepScratch::default();
    let ms = time_ms(args.seconds, || {
        update_minibatch(
            &mut nets,
            team,
            &buffer,
            &indices,
            settings,
            1e-6,
            1e-6,
            &mut scratch,
        );
    });
    row(
        "train step: actors + critic + ICM",
        "forward+backward+Adam, both cores",
        team_step_batch * team.slots(),
        ms,
    );
    let single = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .context("thread pool")?;
    let ms = single.install(|| {
        time_ms(args.seconds, || {
            update_minibatch(
                &mut nets,
                team,
                &buffer,
                &indices,
                settings,
                1e-6,
                1e-6,
                &mut scratch,
            );
        })
    });
    row(
        "train step: actors + critic + ICM",
        "forward+backward+Adam, one core",
        team_step_batch * team.slots(),
        ms,
    );
    report.finish()
}
