//! `tender bench world`: environment steps and agent steps per second, per test case, with and without
//! observations, on one thread and on all cores (actions uniform random from a fixed seed); and what a
//! snapshot costs to write and to restore (checked), which every agent process pays per world and step.

use std::cell::Cell;
use std::time::{Duration, Instant};

use anyhow::Result;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::json;

use tender_world::scenario::builtin_names;
use tender_world::{Action, EnergyMode, Restored, Scenario, StepResult, World, WorldBatch};

use super::{Column, Report, column};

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
    /// Print one JSON object (the tables as arrays of rows) instead of markdown.
    #[arg(long)]
    json: bool,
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

/// What a snapshot costs, microseconds: written; restored (checked) onto a mirror one step behind, as an
/// agent process restores each new state of a world it follows (the coverage derived, not read:
/// `tender_world::Restored::NextStep`); and restored onto a mirror of another episode's state, which
/// changes everything and is read in full.
struct SnapshotCosts {
    write_us: f64,
    restore_next_us: f64,
    /// Of the restores onto a mirror one step behind, the share that derived the coverage (all but the
    /// jump back at the end of each lap of the sequence, if the derivation works).
    derived_share: f64,
    restore_other_us: f64,
}

/// Steps of the snapshot sequence the step-to-step restore cycles through.
const SNAPSHOT_SEQUENCE: usize = 64;

/// [`SnapshotCosts`] of `world` (already some steps into its episode) over about `seconds`, stepping it on
/// with `act` to record consecutive snapshots.
fn measure_snapshots(
    world: &mut World,
    mut act: impl FnMut(&World) -> Vec<Action>,
    seconds: f64,
) -> SnapshotCosts {
    let len = world.snapshot_len();
    let mut sequence = Vec::with_capacity(SNAPSHOT_SEQUENCE);
    for _ in 0..SNAPSHOT_SEQUENCE {
        let actions = act(world);
        world.step(&actions);
        let mut bytes = vec![0u8; len];
        world.write_snapshot(&mut bytes);
        sequence.push(bytes);
    }
    // Another episode's state: its start under another seed.
    let other = {
        let mut start = world.clone();
        start.reset(world.seed() + 1);
        let mut bytes = vec![0u8; len];
        start.write_snapshot(&mut bytes);
        bytes
    };
    let budget = Duration::from_secs_f64(seconds / 3.0);
    let time = |f: &mut dyn FnMut(usize)| {
        let start = Instant::now();
        let mut n = 0usize;
        while start.elapsed() < budget {
            for _ in 0..16 {
                f(n);
                n += 1;
            }
        }
        start.elapsed().as_secs_f64() * 1e6 / n as f64
    };
    let mut out = vec![0u8; len];
    let write_us = time(&mut |_| world.write_snapshot(std::hint::black_box(&mut out)));
    let mut mirror = world.clone();
    let (restores, derived) = (Cell::new(0u64), Cell::new(0u64));
    let restore = |mirror: &mut World, bytes: &[u8]| {
        let how = mirror
            .restore_snapshot(std::hint::black_box(bytes))
            .expect("a world's own snapshot restores");
        restores.set(restores.get() + 1);
        derived.set(derived.get() + u64::from(how == Restored::NextStep));
    };
    // One jump back per lap (the last snapshot to the first), as an episode's end is one in its length.
    let restore_next_us = time(&mut |n| restore(&mut mirror, &sequence[n % SNAPSHOT_SEQUENCE]));
    let derived_share = derived.get() as f64 / restores.get() as f64;
    let restore_other_us = time(&mut |n| {
        let bytes = if n % 2 == 0 { &other } else { &sequence[0] };
        restore(&mut mirror, bytes)
    });
    SnapshotCosts {
        write_us,
        restore_next_us,
        derived_share,
        restore_other_us,
    }
}

/// What writing a recording costs, per step of an episode in one process.
struct RecordingCosts {
    /// CPU of the whole process (the mcap crate's compression threads too) per step, over a run that
    /// records against the same run without.
    cpu_us: f64,
    /// Of that, time spent in [`Recorder::record_step`] on the stepping thread.
    calling_thread_us: f64,
    bytes_per_step: f64,
}

/// Steps of one recorded run of [`measure_recording`].
const RECORDING_STEPS: u32 = 2000;
/// Runs with and without the recorder, alternating; the medians are reported.
const RECORDING_ROUNDS: usize = 5;

/// [`RecordingCosts`] of `scenario`: [`RECORDING_STEPS`] steps of random actions from one seed, frames
/// every 5 steps (the default of `tender run --record` and `tender record`), written to a temporary file.
fn measure_recording(scenario: &Scenario) -> Result<RecordingCosts> {
    let map_built = World::new(scenario.clone(), EnergyMode::Soft);
    let path = std::env::temp_dir().join(format!(
        "tender-bench-recording-{}.mcap",
        std::process::id()
    ));
    let run = |record: bool| -> Result<(f64, f64, u64)> {
        let mut world = World::with_map(
            map_built.scenario_arc().clone(),
            map_built.map_arc().clone(),
            EnergyMode::Soft,
        );
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut recorder = record
            .then(|| crate::recording::Recorder::create(&path, &world, "bench", 5, None))
            .transpose()?;
        let mut in_recorder = Duration::ZERO;
        let cpu = super::cpu_seconds(libc::RUSAGE_SELF);
        for _ in 0..RECORDING_STEPS {
            let actions: Vec<Action> = (0..world.agent_count())
                .map(|_| [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)])
                .collect();
            let result = world.step(&actions);
            if let Some(recorder) = recorder.as_mut() {
                let start = Instant::now();
                recorder.record_step(&world, &actions, Some(result.reward), Vec::new)?;
                in_recorder += start.elapsed();
            }
            if result.terminated || result.truncated {
                break;
            }
        }
        let steps = world.steps();
        let mut bytes = 0;
        if let Some(recorder) = recorder {
            let start = Instant::now();
            recorder.finish(&world)?;
            in_recorder += start.elapsed();
            bytes = std::fs::metadata(&path)?.len();
            std::fs::remove_file(&path)?;
        }
        let cpu = super::cpu_seconds(libc::RUSAGE_SELF) - cpu;
        let per_step = |seconds: f64| seconds * 1e6 / f64::from(steps.max(1));
        Ok((
            per_step(cpu),
            per_step(in_recorder.as_secs_f64()),
            bytes / u64::from(steps.max(1)),
        ))
    };
    let (mut cpu, mut calling, mut bytes) = (Vec::new(), Vec::new(), 0);
    for _ in 0..RECORDING_ROUNDS {
        let (without, _, _) = run(false)?;
        let (with, in_recorder, per_step) = run(true)?;
        cpu.push(with - without);
        calling.push(in_recorder);
        bytes = per_step;
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    Ok(RecordingCosts {
        cpu_us: median(cpu),
        calling_thread_us: median(calling),
        bytes_per_step: bytes as f64,
    })
}

pub fn run(args: WorldBenchArgs) -> Result<()> {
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
    let mut report = Report::new(
        args.json,
        format!(
            "tender bench world: {} worlds per batch, {:.1} s per configuration, random actions, soft energy (as in training, so workers keep moving); {} threads for 'all cores'",
            args.worlds, args.seconds, threads
        ),
    );
    const COLUMNS: &[Column] = &[
        column("scenario", "scenario", 0),
        column("agents", "agents", 0),
        column("threads", "threads", 0),
        column("observations", "observations", 0),
        column("env_steps_per_second", "env-steps/s", 0),
        column("agent_steps_per_second", "agent-steps/s", 0),
    ];
    report.table("rates", None, COLUMNS);
    for (name, scenario) in names.iter().zip(scenarios.iter().cloned()) {
        let mut batch = WorldBatch::new(scenario, EnergyMode::Soft, args.worlds, 0);
        let agents = batch.agents_per_world();
        for observe in [false, true] {
            for parallel in [false, true] {
                let m = measure(&mut batch, parallel, observe, args.seconds);
                report.row(&[
                    json!(name),
                    json!(agents),
                    json!(if parallel { threads } else { 1 }),
                    json!(if observe { "full" } else { "none" }),
                    json!(m.env_steps_per_s),
                    json!(m.agent_steps_per_s),
                ]);
            }
        }
    }
    const SNAPSHOT_COLUMNS: &[Column] = &[
        column("scenario", "scenario", 0),
        column("snapshot_bytes", "bytes", 0),
        column("write_us", "write (us)", 2),
        column(
            "restore_next_us",
            "checked restore, the next step's (us)",
            2,
        ),
        column("derived_share", "of those, coverage derived (share)", 3),
        column(
            "restore_other_us",
            "checked restore, another episode's (us)",
            2,
        ),
    ];
    report.table(
        "snapshots",
        Some(
            "snapshots, one thread (a world after 200 random steps; restored onto a mirror one step behind, \
             over 64 consecutive steps, and alternately onto another episode's start)",
        ),
        SNAPSHOT_COLUMNS,
    );
    for (name, scenario) in names.iter().zip(scenarios.iter().cloned()) {
        let mut world = World::new(scenario, EnergyMode::Soft);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut act = |w: &World| -> Vec<Action> {
            (0..w.agent_count())
                .map(|_| [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)])
                .collect()
        };
        for _ in 0..200 {
            let actions = act(&world);
            world.step(&actions);
        }
        let costs = measure_snapshots(&mut world, act, args.seconds);
        report.row(&[
            json!(name),
            json!(world.snapshot_len()),
            json!(costs.write_us),
            json!(costs.restore_next_us),
            json!(costs.derived_share),
            json!(costs.restore_other_us),
        ]);
    }
    const RECORDING_COLUMNS: &[Column] = &[
        column("scenario", "scenario", 0),
        column(
            "cpu_us_per_step",
            "recorder CPU per step, all threads (us)",
            2,
        ),
        column(
            "calling_thread_us_per_step",
            "of which in record_step (us)",
            2,
        ),
        column("bytes_per_step", "file bytes per step", 0),
    ];
    report.table(
        "recording",
        Some(&format!(
            "writing a recording (`tender run --record`, what `tender record` does per state it draws), one \
             thread stepping: {RECORDING_STEPS} steps of random actions, frames every 5 steps, CPU of runs \
             with the recorder less the same runs without, medians of {RECORDING_ROUNDS}"
        )),
        RECORDING_COLUMNS,
    );
    for (name, scenario) in names.iter().zip(&scenarios) {
        let costs = measure_recording(scenario)?;
        report.row(&[
            json!(name),
            json!(costs.cpu_us),
            json!(costs.calling_thread_us),
            json!(costs.bytes_per_step),
        ]);
    }
    report.finish()
}
