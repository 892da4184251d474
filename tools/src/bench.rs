//! `tender bench world`: environment steps and agent steps per second, per test case, with and without
//! observations, on one thread and on all cores. Actions are uniform random from a fixed seed.

use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use tender_world::scenario::builtin_names;
use tender_world::{Action, EnergyMode, Role, Scenario, StepResult, WorldBatch};

#[derive(clap::Args)]
pub struct WorldBenchArgs {
    /// Seconds to measure each configuration.
    #[arg(long, default_value_t = 1.0)]
    seconds: f64,
    /// Worlds per batch.
    #[arg(long, default_value_t = 256)]
    worlds: usize,
    /// Only these test cases (comma separated); all by default.
    #[arg(long, value_delimiter = ',')]
    scenarios: Vec<String>,
}

struct Measured {
    env_steps_per_s: f64,
    agent_steps_per_s: f64,
}

fn measure(batch: &mut WorldBatch, parallel: bool, observe: bool, seconds: f64) -> Measured {
    let agents = batch.agents_per_world();
    let worlds = batch.len();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    // A table of random actions, cycled, so the generator is not what is measured.
    let table: Vec<Action> = (0..agents * worlds * 16)
        .map(|_| [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)])
        .collect();
    let obs_len = batch.worlds()[0].observations_len();
    let mut observations = vec![0.0f32; if observe { obs_len * worlds } else { 0 }];
    let mut results = vec![
        StepResult {
            reward: 0.0,
            parts: Default::default(),
            terminated: false,
            truncated: false,
            newly_covered: 0,
            collisions: 0,
        };
        worlds
    ];
    let budget = Duration::from_secs_f64(seconds);
    let start = Instant::now();
    let mut iterations = 0u64;
    while start.elapsed() < budget {
        for _ in 0..4 {
            let offset = (iterations as usize % 16) * agents * worlds;
            let actions = &table[offset..offset + agents * worlds];
            if parallel {
                batch.par_step(actions, &mut results);
                if observe {
                    batch.par_observe_all(&mut observations);
                }
            } else {
                batch.step(actions, &mut results);
                if observe {
                    batch.observe_all(&mut observations);
                }
            }
            for (i, r) in results.iter().enumerate() {
                if r.terminated || r.truncated {
                    let w = &mut batch.worlds_mut()[i];
                    let seed = w.seed() + 1000;
                    w.reset(seed);
                }
            }
            iterations += 1;
        }
    }
    std::hint::black_box(&observations);
    let elapsed = start.elapsed().as_secs_f64();
    let env_steps = iterations as f64 * worlds as f64;
    Measured {
        env_steps_per_s: env_steps / elapsed,
        agent_steps_per_s: env_steps * agents as f64 / elapsed,
    }
}

pub fn world(args: WorldBenchArgs) -> Result<()> {
    let names: Vec<String> = if args.scenarios.is_empty() {
        builtin_names().map(str::to_string).collect()
    } else {
        args.scenarios.clone()
    };
    if !(args.seconds.is_finite() && args.seconds > 0.0) {
        anyhow::bail!("--seconds {}: must be a positive number", args.seconds);
    }
    if args.worlds == 0 {
        anyhow::bail!("--worlds 0: at least one world is needed");
    }
    let scenarios = names
        .iter()
        .map(|n| Scenario::load(n))
        .collect::<Result<Vec<_>, _>>()?;
    let threads = rayon::current_num_threads();
    println!(
        "tender bench world: {} worlds per batch, {:.1} s per configuration, random actions, soft energy (as in training, so workers keep moving); {} threads for 'all cores'",
        args.worlds, args.seconds, threads
    );
    println!();
    println!("| scenario | agents | threads | observations | env-steps/s | agent-steps/s |");
    println!("|---|---|---|---|---|---|");
    for (name, scenario) in names.iter().zip(scenarios) {
        let mut batch = WorldBatch::new(scenario, EnergyMode::Soft, args.worlds, 0);
        let agents = batch.agents_per_world();
        for observe in [false, true] {
            for parallel in [false, true] {
                let m = measure(&mut batch, parallel, observe, args.seconds);
                println!(
                    "| {name} | {agents} | {} | {} | {:.0} | {:.0} |",
                    if parallel { threads } else { 1 },
                    if observe { "full" } else { "none" },
                    m.env_steps_per_s,
                    m.agent_steps_per_s
                );
            }
        }
    }
    Ok(())
}

#[derive(clap::Args)]
pub struct PlanBenchArgs {
    /// Repetitions per planner (the median is printed).
    #[arg(long, default_value_t = 15)]
    repeats: usize,
}

/// A 128x128 fine grid with a few rectangular obstacles (deterministic), and 8 depots spread over it.
fn bench_grid() -> (tender_agents::grid::FineGrid, Vec<usize>) {
    let (rows, cols) = (128, 128);
    let mut free = vec![true; rows * cols];
    for &(r0, c0, h, w) in &[
        (20, 20, 10, 30),
        (60, 10, 24, 8),
        (50, 70, 8, 40),
        (90, 40, 20, 20),
        (10, 90, 30, 6),
    ] {
        for r in r0..r0 + h {
            for c in c0..c0 + w {
                free[r * cols + c] = false;
            }
        }
    }
    let grid = tender_agents::grid::FineGrid { rows, cols, free };
    let depots = [
        (0, 0),
        (0, 64),
        (0, 126),
        (40, 100),
        (80, 0),
        (126, 0),
        (126, 64),
        (126, 126),
    ]
    .iter()
    .map(|&(r, c)| grid.index(r, c))
    .collect();
    (grid, depots)
}

pub fn plan(args: PlanBenchArgs) -> Result<()> {
    use tender_agents::mstc::{Split, plan};
    let (grid, depots) = bench_grid();
    println!(
        "tender bench plan: MSTC* on a 128x128 fine grid (64x64 coarse) with 5 obstacles and 8 robots; median of {} runs",
        args.repeats
    );
    println!();
    println!("| planner | median ms | min ms | max cost | sum cost |");
    println!("|---|---|---|---|---|");
    for (name, split) in [
        ("MSTC-NB", Split::NonBacktracking),
        ("Naive-MSTC*", Split::Naive),
        ("Balanced-MSTC*", Split::Balanced),
    ] {
        let mut times = Vec::new();
        let mut last = None;
        for _ in 0..args.repeats.max(1) {
            let t = Instant::now();
            let p = plan(&grid, &depots, split)?;
            times.push(t.elapsed().as_secs_f64() * 1e3);
            last = Some(p);
        }
        times.sort_by(f64::total_cmp);
        let p = last.expect("at least one run");
        println!(
            "| {name} | {:.2} | {:.2} | {:.1} | {:.1} |",
            times[times.len() / 2],
            times[0],
            p.max_cost(),
            p.sum_cost()
        );
    }
    Ok(())
}

#[derive(clap::Args)]
pub struct IpcBenchArgs {
    /// Steps of the batch per measurement.
    #[arg(long, default_value_t = 1500)]
    steps: u64,
    /// Batch sizes (worlds per message), comma separated.
    #[arg(long, value_delimiter = ',', default_values_t = [1usize, 16])]
    worlds: Vec<usize>,
    /// Test cases, comma separated.
    #[arg(long, value_delimiter = ',', default_values_t = ["star".to_string(), "cuhksz-2".to_string()])]
    scenarios: Vec<String>,
    /// Planner the agents run.
    #[arg(long, default_value = "greedy")]
    planner: String,
}

/// Environment steps per second of `worlds` worlds driven by `planner` in this process.
fn in_process_rate(scenario: &Scenario, planner: &str, worlds: usize, steps: u64) -> Result<f64> {
    let mut batch = WorldBatch::new(scenario.clone(), EnergyMode::Hard, worlds, 0);
    let agents = batch.agents_per_world();
    let mut planners = Vec::new();
    for w in batch.worlds() {
        let mut p = tender_agents::planner_by_name(planner).map_err(anyhow::Error::msg)?;
        p.reset(w);
        planners.push(p);
    }
    let mut actions: Vec<Action> = vec![[0.0, 0.0]; agents];
    let start = Instant::now();
    for _ in 0..steps {
        for (w, p) in batch.worlds_mut().iter_mut().zip(planners.iter_mut()) {
            p.act(w, &mut actions);
            w.step(&actions);
            if w.terminated() || w.truncated() {
                let seed = w.seed() + worlds as u64;
                w.reset(seed);
                p.reset(w);
            }
        }
    }
    Ok((steps * worlds as u64) as f64 / start.elapsed().as_secs_f64())
}

/// Runs a world-server and two agent processes; returns (env-steps/s, round-trip p50 us, p99 us).
fn cross_process_rate(
    scenario: &str,
    planner: &str,
    worlds: usize,
    steps: u64,
    observations: bool,
    recorder: bool,
) -> Result<(f64, f64, f64)> {
    use std::process::{Command, Stdio};
    let exe = std::env::current_exe()?;
    let cluster = format!("bench-{}-{scenario}-{worlds}", std::process::id());
    let server = Command::new(&exe)
        .args([
            "world-server",
            "--cluster",
            &cluster,
            "--scenario",
            scenario,
            "--worlds",
            &worlds.to_string(),
        ])
        .args([
            "--steps",
            &steps.to_string(),
            "--episodes",
            "1000000",
            "--action-timeout",
            "1000",
        ])
        .args(if observations {
            &[][..]
        } else {
            &["--no-observations"][..]
        })
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()?;
    let recording = std::env::temp_dir().join(format!("{cluster}.mcap"));
    let recorder = recorder
        .then(|| {
            Command::new(&exe)
                .args([
                    "record",
                    "--cluster",
                    &cluster,
                    "--out",
                    recording.to_str().unwrap_or("bench.mcap"),
                ])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
        })
        .transpose()?;
    let agents: Vec<_> = ["worker", "station"]
        .iter()
        .map(|role| {
            Command::new(&exe)
                .args([
                    "agent",
                    "--role",
                    role,
                    "--planner",
                    planner,
                    "--cluster",
                    &cluster,
                    "--idle-exit",
                    "30",
                ])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
        })
        .collect::<Result<_, _>>()?;
    let out = server.wait_with_output()?;
    for mut a in agents.into_iter().chain(recorder) {
        let _ = a.wait();
    }
    let _ = std::fs::remove_file(&recording);
    let text = String::from_utf8_lossy(&out.stdout);
    if !out.status.success() {
        anyhow::bail!(
            "world-server failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let line = text.lines().last().unwrap_or_default();
    let number_after = |key: &str| -> Option<f64> {
        let rest = &line[line.find(key)? + key.len()..];
        rest.split(|c: char| !(c.is_ascii_digit() || c == '.'))
            .find(|s| !s.is_empty())?
            .parse()
            .ok()
    };
    let rate = number_after("s (").context("no rate in the world-server's output")?;
    Ok((
        rate,
        number_after("p50 ").unwrap_or(f64::NAN),
        number_after("p99 ").unwrap_or(f64::NAN),
    ))
}

pub fn ipc(args: IpcBenchArgs) -> Result<()> {
    tender_agents::planner_by_name(&args.planner).map_err(|e| anyhow::anyhow!("--planner: {e}"))?;
    if args.steps == 0 || args.worlds.contains(&0) {
        anyhow::bail!("--steps and every --worlds value must be at least 1");
    }
    let scenarios = args
        .scenarios
        .iter()
        .map(|n| Scenario::load(n))
        .collect::<Result<Vec<_>, _>>()?;
    println!(
        "tender bench ipc: planner {} in both, {} steps of the batch; cross-process = world-server + worker agent + station agent processes over iceoryx2",
        args.planner, args.steps
    );
    println!();
    println!(
        "| scenario | worlds per message | observations published | in-process env-steps/s | cross-process env-steps/s | ratio | round trip p50 (us) | p99 (us) |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for (name, scenario) in args.scenarios.iter().zip(&scenarios) {
        for &worlds in &args.worlds {
            let inside = in_process_rate(scenario, &args.planner, worlds, args.steps)?;
            for observations in [false, true] {
                let (across, p50, p99) = cross_process_rate(
                    name,
                    &args.planner,
                    worlds,
                    args.steps,
                    observations,
                    false,
                )?;
                println!(
                    "| {name} | {worlds} | {} | {inside:.0} | {across:.0} | {:.2} | {p50:.0} | {p99:.0} |",
                    if observations { "yes" } else { "no" },
                    across / inside
                );
            }
        }
    }
    println!();
    println!(
        "Live recorder (`tender record --cluster`) attached, observations not published, world 0 recorded:"
    );
    println!();
    println!(
        "| scenario | worlds per message | without recorder env-steps/s | with recorder | ratio |"
    );
    println!("|---|---|---|---|---|");
    for name in &args.scenarios {
        for &worlds in &args.worlds {
            let (without, _, _) =
                cross_process_rate(name, &args.planner, worlds, args.steps, false, false)?;
            let (with, _, _) =
                cross_process_rate(name, &args.planner, worlds, args.steps, false, true)?;
            println!(
                "| {name} | {worlds} | {without:.0} | {with:.0} | {:.2} |",
                with / without
            );
        }
    }
    Ok(())
}

#[derive(clap::Args)]
pub struct NnBenchArgs {
    /// Test case whose team shapes the batches (star: 2 workers, 1 station).
    #[arg(long, default_value = "star")]
    scenario: String,
    /// Seconds per measurement.
    #[arg(long, default_value_t = 1.0)]
    seconds: f64,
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

pub fn nn(args: NnBenchArgs) -> Result<()> {
    use tender_trainer::nets::*;
    use tender_trainer::nn::Module;
    use tender_trainer::poca::*;
    let scenario = Scenario::load(&args.scenario)?;
    let team = Team::of(&scenario);
    let hyper = Hyperparameters::default();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut obs_of = |role: Role, rows: usize| -> Vec<f32> {
        let len = Team::obs_len(role);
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
    println!(
        "parameters: {}",
        sizes
            .iter()
            .map(|(n, c)| format!("{n} {c}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    println!("| network | pass | batch | ms per call | samples/s |");
    println!("|---|---|---|---|---|");
    let row = |name: &str, pass: &str, batch: usize, ms: f64| {
        println!(
            "| {name} | {pass} | {batch} | {ms:.3} | {:.0} |",
            batch as f64 / (ms / 1e3)
        );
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
    };
    let settings = StepSettings {
        epsilon: 0.2,
        beta: 5e-3,
        streams: STREAMS,
        total_samples: team_step_batch * team.slots(),
        use_curiosity: true,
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
    Ok(())
}
