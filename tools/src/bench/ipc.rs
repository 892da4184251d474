//! `tender bench ipc`: the step rate of worlds driven by a planner in this process against the same worlds
//! driven by agent processes of a local cluster over iceoryx2, and the cluster's round-trip latency.

use std::time::Instant;

use anyhow::{Context, Result};
use serde_json::json;

use tender_world::{Action, EnergyMode, Scenario, WorldBatch};

use super::{Column, Report, column};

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
    /// Print one JSON object (the tables as arrays of rows) instead of markdown.
    #[arg(long)]
    json: bool,
}

/// The echo side of the transport floor (`tender bench floor-echo`, started by `tender bench ipc`).
#[derive(clap::Args)]
pub struct FloorEchoArgs {
    #[arg(long)]
    cluster: String,
    #[arg(long, value_parser = ["worker", "station"])]
    role: String,
}

pub fn floor_echo(args: FloorEchoArgs) -> Result<()> {
    let role = if args.role == "worker" {
        tender_world::Role::Worker
    } else {
        tender_world::Role::Station
    };
    tender_runtime::floor::echo(&args.cluster, role, std::time::Duration::from_secs(30))?;
    Ok(())
}

/// Round trips of the cluster's services with empty payloads (`tender_runtime::floor`): two echo processes
/// and this one, `rounds` steps; (p50 us, p99 us).
fn transport_floor(rounds: u64) -> Result<(f64, f64)> {
    use std::process::{Command, Stdio};
    let exe = std::env::current_exe()?;
    let cluster = format!("bench-floor-{}", std::process::id());
    let echoes: Vec<_> = ["worker", "station"]
        .iter()
        .map(|role| {
            Command::new(&exe)
                .args(["bench", "floor-echo", "--cluster", &cluster, "--role", role])
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()
        })
        .collect::<Result<_, _>>()?;
    let stats = tender_runtime::floor::ping(&cluster, rounds);
    for echo in echoes {
        let out = echo.wait_with_output()?;
        if !out.status.success() {
            anyhow::bail!(
                "a transport-floor echo failed: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
    }
    let stats = stats?;
    Ok((stats.quantile(0.5), stats.quantile(0.99)))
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
            "--json",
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
    let summary: serde_json::Value =
        serde_json::from_str(&text).context("the world-server's --json summary does not parse")?;
    let number = |key: &str| summary[key].as_f64();
    let rate = number("world_steps_per_second").context("no rate in the world-server's summary")?;
    Ok((
        rate,
        number("round_trip_p50_us").unwrap_or(f64::NAN),
        number("round_trip_p99_us").unwrap_or(f64::NAN),
    ))
}

pub fn run(args: IpcBenchArgs) -> Result<()> {
    tender_agents::planner_by_name(&args.planner).map_err(|e| anyhow::anyhow!("--planner: {e}"))?;
    if args.steps == 0 || args.worlds.contains(&0) {
        anyhow::bail!("--steps and every --worlds value must be at least 1");
    }
    let scenarios = args
        .scenarios
        .iter()
        .map(|n| Scenario::load(n))
        .collect::<Result<Vec<_>, _>>()?;
    let mut report = Report::new(
        args.json,
        format!(
            "tender bench ipc: planner {} in both, {} steps of the batch; cross-process = world-server + worker agent + station agent processes over iceoryx2; floor = the same services and processes with empty payloads and no work (tender_runtime::floor), measured after each row",
            args.planner, args.steps
        ),
    );
    const RATES: &[Column] = &[
        column("scenario", "scenario", 0),
        column("worlds", "worlds per message", 0),
        column("observations", "observations published", 0),
        column("in_process", "in-process env-steps/s", 0),
        column("cross_process", "cross-process env-steps/s", 0),
        column("ratio", "ratio", 2),
        column("round_trip_p50_us", "round trip p50 (us)", 0),
        column("round_trip_p99_us", "p99 (us)", 0),
        column("floor_p50_us", "floor p50 (us)", 0),
        column("floor_p99_us", "floor p99 (us)", 0),
        column("p50_over_floor", "p50 / floor", 2),
        column("p99_over_floor", "p99 / floor", 2),
    ];
    report.table("cross_process", None, RATES);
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
                // The floor right after the row, on the same machine state.
                let (floor50, floor99) = transport_floor(args.steps)?;
                report.row(&[
                    json!(name),
                    json!(worlds),
                    json!(if observations { "yes" } else { "no" }),
                    json!(inside),
                    json!(across),
                    json!(across / inside),
                    json!(p50),
                    json!(p99),
                    json!(floor50),
                    json!(floor99),
                    json!(p50 / floor50),
                    json!(p99 / floor99),
                ]);
            }
        }
    }
    const RECORDER: &[Column] = &[
        column("scenario", "scenario", 0),
        column("worlds", "worlds per message", 0),
        column("without_recorder", "without recorder env-steps/s", 0),
        column("with_recorder", "with recorder", 0),
        column("ratio", "ratio", 2),
    ];
    report.table(
        "recorder",
        Some(
            "Live recorder (`tender record --cluster`) attached, observations not published, world 0 recorded:",
        ),
        RECORDER,
    );
    for name in &args.scenarios {
        for &worlds in &args.worlds {
            let (without, _, _) =
                cross_process_rate(name, &args.planner, worlds, args.steps, false, false)?;
            let (with, _, _) =
                cross_process_rate(name, &args.planner, worlds, args.steps, false, true)?;
            report.row(&[
                json!(name),
                json!(worlds),
                json!(without),
                json!(with),
                json!(with / without),
            ]);
        }
    }
    report.finish()
}
