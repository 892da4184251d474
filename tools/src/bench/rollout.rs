//! `tender bench rollout`: training throughput of `tender train --rollout-workers K` (rollout worker
//! processes and a learner over iceoryx2) against in-process `tender train`, same config and seed,
//! alternated so that both see the same machine; and per chunk, what the transport moves and costs.
//!
//! Each run is a real `tender train` child process (the code users run). Its rate is agent decisions per
//! second of update time (from its `metrics.csv`: every update's decisions over its duration, so the start
//! and the final evaluation are left out); the wall time is shown beside it.

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use serde_json::json;

use super::{Column, Report, column};

#[derive(clap::Args)]
pub struct RolloutBenchArgs {
    /// Test case (or scenario TOML path) to train on.
    #[arg(long, default_value = "star")]
    scenario: String,
    /// Curriculum stage: 1 (one worker, one station) or 2 (the full team).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=2))]
    stage: u32,
    /// Agent decisions per run (default: 6 updates of the default buffer).
    #[arg(long, default_value_t = 61_440)]
    steps: u64,
    /// Rollout worker processes of the distributed runs.
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(1..=16))]
    workers: u32,
    /// In-process / distributed pairs.
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(1..=20))]
    repeats: u32,
    /// SIGKILLs of rollout worker 0 in a separate distributed run, each timed until the restarted worker
    /// holds the learner's newest weights (0: skip).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(0..=20))]
    kills: u32,
    /// Print one JSON object (the tables as arrays of rows) instead of markdown.
    #[arg(long)]
    json: bool,
}

const RUNS: &[Column] = &[
    column("repeat", "repeat", 0),
    column("mode", "mode", 0),
    column("decisions", "agent decisions", 0),
    column("rate", "decisions/s (updates)", 0),
    column("wall_s", "wall s", 1),
    column("ratio", "distributed / in-process", 2),
];

const CHUNKS: &[Column] = &[
    column("repeat", "repeat", 0),
    column("chunks", "chunks accepted", 0),
    column("mb_per_chunk", "MB per chunk", 2),
    column("copies", "copies per chunk", 0),
    column("send_p50_us", "send p50 us", 0),
    column("send_p99_us", "send p99 us", 0),
    column("stale", "stale", 0),
    column("rejected", "rejected", 0),
];

const REJOINS: &[Column] = &[
    column("kill", "kill", 0),
    column("rejoin_ms", "SIGKILL to ready, ms", 0),
    column("ready_ms", "of which the new process, ms", 0),
    column("version", "its weights version", 0),
    column("updates", "learner's updates then", 0),
];

/// One `tender train` run: (agent decisions, decisions per second of update time, wall seconds).
fn train_run(
    out: &Path,
    args: &RolloutBenchArgs,
    seed: u32,
    workers: Option<u32>,
) -> Result<(u64, f64, f64)> {
    let exe = std::env::current_exe().context("finding the tender binary")?;
    let mut command = Command::new(exe);
    command.args([
        "train",
        "--scenario",
        &args.scenario,
        "--stage",
        &args.stage.to_string(),
        "--steps",
        &args.steps.to_string(),
        "--seed",
        &seed.to_string(),
        "--eval-every",
        "1000000",
        "--eval-seeds",
        "1",
        "--out",
        &out.display().to_string(),
    ]);
    if let Some(k) = workers {
        command.args(["--rollout-workers", &k.to_string()]);
    }
    let started = Instant::now();
    let output = command.output().context("running tender train")?;
    let wall = started.elapsed().as_secs_f64();
    if !output.status.success() {
        bail!(
            "tender train failed: {}{}",
            String::from_utf8_lossy(&output.stdout),
            String::from_utf8_lossy(&output.stderr)
        );
    }
    let metrics = std::fs::read_to_string(out.join("metrics.csv"))
        .with_context(|| format!("{}: no metrics", out.display()))?;
    let (mut decisions, mut seconds, mut previous) = (0u64, 0.0, 0u64);
    for line in metrics.lines().skip(1) {
        let fields: Vec<&str> = line.split(',').collect();
        let steps: u64 = fields[1].parse()?;
        let rate: f64 = fields[3].parse()?;
        seconds += (steps - previous) as f64 / rate;
        decisions += steps - previous;
        previous = steps;
    }
    Ok((decisions, decisions as f64 / seconds, wall))
}

/// The send quantiles every rollout worker's log reports, the mean over workers.
fn send_quantiles(out: &Path, workers: u32) -> (f64, f64) {
    let (mut p50, mut p99, mut n) = (0.0, 0.0, 0.0f64);
    for id in 0..workers {
        let Ok(log) = std::fs::read_to_string(out.join(format!("rollout-{id}.log"))) else {
            continue;
        };
        let Some(line) = log.lines().rev().find(|l| l.contains("send p50")) else {
            continue;
        };
        let number_after = |key: &str| -> Option<f64> {
            line.split(key)
                .nth(1)?
                .split_whitespace()
                .next()?
                .parse()
                .ok()
        };
        if let (Some(a), Some(b)) = (number_after("send p50 "), number_after("p99 ")) {
            p50 += a;
            p99 += b;
            n += 1.0;
        }
    }
    (p50 / n.max(1.0), p99 / n.max(1.0))
}

/// The `ready with weights` lines of a rollout worker's log (the worker prints one per learner run it
/// joins): (pid, weights version, ms from its start).
fn ready_lines(log: &Path) -> Vec<(u32, u64, u64)> {
    let text = std::fs::read_to_string(log).unwrap_or_default();
    text.lines()
        .filter(|l| l.contains("): ready with weights version "))
        .filter_map(|line| {
            let after = |key: &str| -> Option<u64> {
                line.split(key)
                    .nth(1)?
                    .split([' ', ')', ','])
                    .next()?
                    .parse()
                    .ok()
            };
            Some((
                after("(pid ")? as u32,
                after("weights version ")?,
                after(", ")?,
            ))
        })
        .collect()
}

/// Waits up to `limit` for `done`, polling every 2 ms; the time it took.
fn wait_for(limit: std::time::Duration, what: &str, mut done: impl FnMut() -> bool) -> Result<f64> {
    let start = Instant::now();
    while !done() {
        if start.elapsed() > limit {
            bail!("{what}: not within {} s", limit.as_secs());
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    Ok(start.elapsed().as_secs_f64())
}

/// A distributed run in which rollout worker 0 is SIGKILLed `args.kills` times: per kill, the time until
/// its replacement (started by the fleet) holds the learner's newest weights, and that version.
fn rejoins(out: &Path, args: &RolloutBenchArgs) -> Result<Vec<Vec<serde_json::Value>>> {
    let exe = std::env::current_exe().context("finding the tender binary")?;
    std::fs::create_dir_all(out)?;
    let log = std::fs::File::create(out.join("train.log"))?;
    let mut child = Command::new(exe)
        .args([
            "train",
            "--scenario",
            &args.scenario,
            "--stage",
            &args.stage.to_string(),
            "--steps",
            "1000000000",
            "--eval-every",
            "1000000",
            "--eval-seeds",
            "1",
            "--rollout-workers",
            &args.workers.to_string(),
            "--out",
            &out.display().to_string(),
        ])
        .stdout(log.try_clone()?)
        .stderr(log)
        .spawn()
        .context("running tender train")?;
    let worker_log = out.join("rollout-0.log");
    let result = (|| {
        let limit = std::time::Duration::from_secs(120);
        wait_for(limit, "rollout worker 0 ready", || {
            !ready_lines(&worker_log).is_empty()
        })?;
        let mut rows = Vec::new();
        for kill in 0..args.kills {
            // Let the worker deliver a chunk or two between kills.
            std::thread::sleep(std::time::Duration::from_secs(2));
            let before = ready_lines(&worker_log);
            let (pid, _, _) = *before.last().expect("waited for it");
            let killed = Command::new("kill")
                .args(["-KILL", &pid.to_string()])
                .status()
                .context("running kill")?;
            if !killed.success() {
                bail!("kill -KILL {pid} failed");
            }
            let seconds = wait_for(limit, "the restarted rollout worker ready", || {
                ready_lines(&worker_log).len() > before.len()
            })?;
            let (_, version, ready_ms) = *ready_lines(&worker_log).last().expect("waited for it");
            // The learner's metrics have one row per finished update (its weights version after it).
            let updates = std::fs::read_to_string(out.join("metrics.csv"))
                .map_or(0, |t| t.lines().count().saturating_sub(1));
            rows.push(vec![
                serde_json::json!(kill + 1),
                serde_json::json!(seconds * 1e3),
                serde_json::json!(ready_ms),
                serde_json::json!(version),
                serde_json::json!(updates),
            ]);
        }
        Ok(rows)
    })();
    // A graceful stop (the learner writes its checkpoint and stops its workers).
    let _ = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
    let _ = child.wait();
    result
}

pub fn run(args: RolloutBenchArgs) -> Result<()> {
    let scratch = std::env::temp_dir().join(format!("tender-bench-rollout-{}", std::process::id()));
    let mut report = Report::new(
        args.json,
        format!(
            "tender train in one process vs --rollout-workers {} ({} stage {}, {} agent decisions per run)",
            args.workers, args.scenario, args.stage, args.steps
        ),
    );
    let mut runs = Vec::new();
    let mut chunk_rows = Vec::new();
    for repeat in 0..args.repeats {
        let local = scratch.join(format!("local-{repeat}"));
        let remote = scratch.join(format!("distributed-{repeat}"));
        let (d0, r0, w0) = train_run(&local, &args, repeat, None)?;
        let (d1, r1, w1) = train_run(&remote, &args, repeat, Some(args.workers))?;
        runs.push(vec![
            json!(repeat),
            json!("in-process"),
            json!(d0),
            json!(r0),
            json!(w0),
            json!(null),
        ]);
        runs.push(vec![
            json!(repeat),
            json!(format!("{} rollout workers", args.workers)),
            json!(d1),
            json!(r1),
            json!(w1),
            json!(r1 / r0),
        ]);
        let counts: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(remote.join("chunks.json"))
                .context("the learner's chunks.json")?,
        )?;
        let accepted = counts["accepted"].as_f64().unwrap_or(0.0);
        let (p50, p99) = send_quantiles(&remote, args.workers);
        chunk_rows.push(vec![
            json!(repeat),
            json!(accepted),
            json!(counts["bytes"].as_f64().unwrap_or(0.0) / accepted.max(1.0) / 1e6),
            // The worker's chunk buffer into the loaned sample; the learner reads the sample in place.
            json!(1),
            json!(p50),
            json!(p99),
            counts["stale"].clone(),
            counts["rejected"].clone(),
        ]);
        let _ = std::fs::remove_dir_all(&local);
        let _ = std::fs::remove_dir_all(&remote);
    }
    report.table("runs", None, RUNS);
    for row in &runs {
        report.row(row);
    }
    report.table(
        "chunks",
        Some("Per chunk (distributed runs): what a trajectory sample carries and what sending it costs"),
        CHUNKS,
    );
    for row in &chunk_rows {
        report.row(row);
    }
    if args.kills > 0 {
        let rows = rejoins(&scratch.join("rejoin"), &args)?;
        report.table(
            "rejoins",
            Some("SIGKILL of rollout worker 0 during a distributed run, until its replacement holds the newest weights (polled every 2 ms)"),
            REJOINS,
        );
        for row in &rows {
            report.row(row);
        }
    }
    let _ = std::fs::remove_dir_all(&scratch);
    report.finish()
}
