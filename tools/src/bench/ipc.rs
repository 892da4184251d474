//! `tender bench ipc`: the step rate of worlds driven by a planner in this process against the same worlds
//! driven by agent processes of a local cluster over iceoryx2, and the cluster's round-trip latency.

use std::time::Instant;

use anyhow::{Context, Result};
use serde_json::json;

use tender_runtime::WakeUp;
use tender_world::{Action, EnergyMode, Scenario, WorldBatch};

use super::{Column, Report, column};
use crate::cluster::AgentLayout;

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
    /// Ways of waiting compared in the wake-up table (no observations), comma separated: `event`,
    /// `waitset`, `spin:US`. The other tables use `--wake-up`.
    #[arg(long, value_delimiter = ',', default_values_t = [WakeUp::Event, WakeUp::WaitSet, "spin:5".parse().expect("valid"), "spin:50".parse().expect("valid"), "spin:200".parse().expect("valid")])]
    wake_ups: Vec<WakeUp>,
    /// How the processes of the other tables wait (`event`, `waitset` or `spin:US`).
    #[arg(long, default_value_t = WakeUp::default())]
    wake_up: WakeUp,
    /// Agent processes of the cross-process table, comma separated: `roles` (a worker agent and a station
    /// agent, planning in parallel) and `team` (one agent process for the whole team, `--role team`).
    #[arg(long, value_delimiter = ',', default_values_t = [AgentLayout::Roles, AgentLayout::Team])]
    agents: Vec<AgentLayout>,
    /// Tables to measure, comma separated (all by default): `cross-process`, `recorder`, `wake-up`.
    #[arg(long, value_delimiter = ',', default_values_t = [IpcTable::CrossProcess, IpcTable::Recorder, IpcTable::WakeUp])]
    tables: Vec<IpcTable>,
    /// Alternating pairs of runs per row of the cross-process and recorder tables (in-process and
    /// cross-process, or without and with the recorder): the figures are their medians. On the 2-core
    /// machine of docs/runtime.md one run moved from the next by a fifth and more (one star world per
    /// message stepped 14-36k times a second), so a ratio read against a target wants more pairs.
    #[arg(long, default_value_t = 3)]
    pairs: usize,
    /// Steps between the recorded frames of the recorder table (`tender record --record-every`), comma
    /// separated: one row per value. Actions are recorded every step whatever the value; fewer frames
    /// cost the recorder less (the trade-off is measured in docs/runtime.md).
    #[arg(long, value_delimiter = ',', default_values_t = [5u32], value_parser = clap::value_parser!(u32).range(1..))]
    record_every: Vec<u32>,
    /// Print one JSON object (the tables as arrays of rows) instead of markdown.
    #[arg(long)]
    json: bool,
}

/// A table of `tender bench ipc`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum IpcTable {
    /// In-process against cross-process, every layout, with the transport floor.
    CrossProcess,
    /// The cluster without and with a live recorder attached.
    Recorder,
    /// The ways of waiting (`--wake-ups`).
    WakeUp,
}

impl std::fmt::Display for IpcTable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        use clap::ValueEnum as _;
        let value = self.to_possible_value().expect("no variant is skipped");
        f.write_str(value.get_name())
    }
}

/// The echo side of the transport floor (`tender bench floor-echo`, started by `tender bench ipc`).
#[derive(clap::Args)]
pub struct FloorEchoArgs {
    #[arg(long)]
    cluster: String,
    #[arg(long, value_parser = ["worker", "station"])]
    role: String,
    #[arg(long, default_value_t = WakeUp::default())]
    wake_up: WakeUp,
}

pub fn floor_echo(args: FloorEchoArgs) -> Result<()> {
    let role = if args.role == "worker" {
        tender_world::Role::Worker
    } else {
        tender_world::Role::Station
    };
    tender_runtime::floor::echo(
        &args.cluster,
        role,
        std::time::Duration::from_secs(30),
        args.wake_up,
    )?;
    Ok(())
}

/// Round trips of the cluster's services with empty payloads (`tender_runtime::floor`): two echo processes
/// and this one, `rounds` steps, all three waiting as `wake_up` says; (p50 us, p99 us).
fn transport_floor(rounds: u64, wake_up: WakeUp) -> Result<(f64, f64)> {
    use std::process::{Command, Stdio};
    let exe = std::env::current_exe()?;
    let cluster = format!("bench-floor-{}", std::process::id());
    let echoes: Vec<_> = ["worker", "station"]
        .iter()
        .map(|role| {
            Command::new(&exe)
                .args(["bench", "floor-echo", "--cluster", &cluster, "--role", role])
                .args(["--wake-up", &wake_up.to_string()])
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()
        })
        .collect::<Result<_, _>>()?;
    let stats = tender_runtime::floor::ping(&cluster, rounds, wake_up);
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

/// Environment steps per second of `worlds` worlds driven by `planner` in this process; with `observe`,
/// every world also writes every agent's observation after each step, as the world-server does when it
/// publishes them (and as a team that reads them in-process, the learned one, needs).
fn in_process_rate(
    scenario: &Scenario,
    planner: &str,
    worlds: usize,
    steps: u64,
    observe: bool,
) -> Result<f64> {
    let mut batch = WorldBatch::new(scenario.clone(), EnergyMode::Hard, worlds, 0);
    let agents = batch.agents_per_world();
    let mut planners = Vec::new();
    for w in batch.worlds() {
        let mut p = tender_agents::planner_by_name(planner).map_err(anyhow::Error::msg)?;
        p.reset(w);
        planners.push(p);
    }
    let mut actions: Vec<Action> = vec![[0.0, 0.0]; agents];
    let mut observations = vec![0.0f32; batch.worlds()[0].observations_len()];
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
            if observe {
                w.observe_all(&mut observations);
            }
        }
    }
    Ok((steps * worlds as u64) as f64 / start.elapsed().as_secs_f64())
}

/// Each role's planning of every world at every step in this process, microseconds: one planner per role
/// and world, each planning only its role ([`tender_agents::Planner::plan_only`]), as the cluster's worker
/// and station agents do. A message's round trip holds the transport and the planning of the worlds it
/// carries (the slower role's, when a worker and a station agent plan in parallel; both roles', one after
/// the other, in a team agent), so floor plus that planning estimates the least round trip the cluster
/// could show; an estimate, not a bound, since the floor is measured after the row and moves with the
/// machine.
struct RolePlanning {
    worlds: usize,
    /// `[worker, station]` microseconds, step-major: world `w` of step `s` at `s * worlds + w`.
    us: Vec<[f64; 2]>,
}

impl RolePlanning {
    fn measure(scenario: &Scenario, planner: &str, worlds: usize, steps: u64) -> Result<Self> {
        use tender_world::Role;
        let mut batch = WorldBatch::new(scenario.clone(), EnergyMode::Hard, worlds, 0);
        let agents = batch.agents_per_world();
        let build =
            |role: Role, world: &tender_world::World| -> Result<Box<dyn tender_agents::Planner>> {
                let mut p = tender_agents::planner_by_name(planner).map_err(anyhow::Error::msg)?;
                p.plan_only(role);
                p.reset(world);
                Ok(p)
            };
        let mut planners = Vec::new();
        for w in batch.worlds() {
            planners.push([build(Role::Worker, w)?, build(Role::Station, w)?]);
        }
        let (mut actions, mut station_actions): (Vec<Action>, Vec<Action>) =
            (vec![[0.0, 0.0]; agents], vec![[0.0, 0.0]; agents]);
        let mut us = Vec::with_capacity(steps as usize * worlds);
        for _ in 0..steps {
            for (w, [workers, stations]) in batch.worlds_mut().iter_mut().zip(planners.iter_mut()) {
                let m = w.worker_count();
                let t = Instant::now();
                workers.act(w, &mut actions);
                let worker = t.elapsed();
                let t = Instant::now();
                stations.act(w, &mut station_actions);
                let station = t.elapsed();
                us.push([worker.as_secs_f64() * 1e6, station.as_secs_f64() * 1e6]);
                actions[m..].copy_from_slice(&station_actions[m..]);
                w.step(&actions);
                if w.terminated() || w.truncated() {
                    let seed = w.seed() + worlds as u64;
                    w.reset(seed);
                    workers.reset(w);
                    stations.reset(w);
                }
            }
        }
        Ok(RolePlanning { worlds, us })
    }

    /// The planning each message of `carried` worlds holds for `layout`, microseconds: (mean, p99) over
    /// the messages (a batch's first `carried` worlds, and the rest when it is pipelined in halves).
    fn per_message(&self, carried: usize, layout: AgentLayout) -> (f64, f64) {
        let mut messages = Vec::new();
        for step in self.us.chunks(self.worlds) {
            for message in step.chunks(carried.max(1)) {
                let [worker, station] = message
                    .iter()
                    .fold([0.0, 0.0], |[a, b], [w, s]| [a + w, b + s]);
                messages.push(match layout {
                    AgentLayout::Roles => worker.max(station),
                    AgentLayout::Team => worker + station,
                });
            }
        }
        let mean = messages.iter().sum::<f64>() / messages.len().max(1) as f64;
        (mean, quantile(messages, 0.99))
    }
}

/// One cross-process measurement: what runs.
#[derive(Clone, Copy)]
struct Cluster<'a> {
    scenario: &'a str,
    planner: &'a str,
    worlds: usize,
    steps: u64,
    observations: bool,
    /// A live recorder attached, recording a frame every this many steps.
    recorder: Option<u32>,
    wake_up: WakeUp,
    /// The world-server pipelines its batch (`--pipeline`).
    pipeline: bool,
    agents: AgentLayout,
}

/// The plain measurement that the rows vary: `--wake-up`, no observations, no recorder.
fn plain_cluster<'a>(args: &'a IpcBenchArgs, scenario: &'a str, worlds: usize) -> Cluster<'a> {
    Cluster {
        scenario,
        planner: &args.planner,
        worlds,
        steps: args.steps,
        observations: false,
        recorder: None,
        wake_up: args.wake_up,
        pipeline: false,
        agents: AgentLayout::Roles,
    }
}

/// The agent layout of the recorder table: the team agent if `--agents` has it (the faster layout on this
/// 2-core machine, `docs/runtime.md`), else the first given.
fn recorder_agents(layouts: &[AgentLayout]) -> AgentLayout {
    if layouts.contains(&AgentLayout::Team) {
        AgentLayout::Team
    } else {
        layouts.first().copied().unwrap_or(AgentLayout::Roles)
    }
}

/// One pair of the cross-process table: the in-process rate (and, with observations, the rate writing
/// them), then the cluster's, then the transport floor right after it (p50 us, p99 us): each round trip is
/// read against the floor of its own pair, since the floor moves with the machine as much as the round trip
/// does (docs/runtime.md).
struct Pair {
    inside: f64,
    observing: Option<f64>,
    across: Measured,
    floor: (f64, f64),
}

/// The median of the pairs' `ratios`, then the lowest and the highest of them (how far the pairs of a row
/// are apart); NaN for none.
fn median_and_spread(ratios: Vec<f64>) -> (f64, f64, f64) {
    let low = ratios.iter().copied().reduce(f64::min).unwrap_or(f64::NAN);
    let high = ratios.iter().copied().reduce(f64::max).unwrap_or(f64::NAN);
    (median(ratios), low, high)
}

/// The `q`-quantile: the value at index `len * q` once sorted (the upper middle of an even count for
/// `q = 0.5`); NaN without any.
fn quantile(mut values: Vec<f64>, q: f64) -> f64 {
    values.sort_by(f64::total_cmp);
    let at = ((values.len() as f64 * q) as usize).min(values.len().saturating_sub(1));
    values.get(at).copied().unwrap_or(f64::NAN)
}

/// The middle value (the upper one of an even count).
fn median(values: Vec<f64>) -> f64 {
    quantile(values, 0.5)
}

/// What one cross-process measurement gave.
struct Measured {
    rate: f64,
    p50_us: f64,
    p99_us: f64,
    /// CPU time (user + system) of all the cluster's processes per step of the batch, microseconds.
    cpu_per_step_us: f64,
}

/// Waits until a recorder has built its world and started reading (its "recording ..." line), so that the
/// rate measured once the agents attach is the recorder's steady cost, not its start (building a campus
/// map, tens of milliseconds of a core); its other lines are drained in the background.
fn wait_until_recording(mut recorder: std::process::Child) -> Result<std::process::Child> {
    use std::io::BufRead;
    let stderr = recorder
        .stderr
        .take()
        .context("the recorder's stderr is not piped")?;
    let mut lines = std::io::BufReader::new(stderr);
    let mut line = String::new();
    loop {
        line.clear();
        if lines.read_line(&mut line)? == 0 {
            let status = recorder.wait()?;
            anyhow::bail!("the recorder exited ({status}) before it started recording");
        }
        if line.starts_with("recording world") {
            break;
        }
    }
    std::thread::spawn(move || std::io::copy(&mut lines, &mut std::io::sink()));
    Ok(recorder)
}

/// Runs a world-server and its agent processes (and a recorder if asked), waits for all of them.
fn cross_process_rate(c: Cluster) -> Result<Measured> {
    use std::process::{Command, Stdio};
    let Cluster {
        scenario,
        planner,
        worlds,
        steps,
        observations,
        recorder,
        wake_up,
        pipeline,
        agents,
    } = c;
    let exe = std::env::current_exe()?;
    let cpu_before = super::cpu_seconds(libc::RUSAGE_CHILDREN);
    let wake_up = wake_up.to_string();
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
            "--wake-up",
            &wake_up,
        ])
        .args(if observations {
            &[][..]
        } else {
            &["--no-observations"][..]
        })
        .args(if pipeline {
            &["--pipeline"][..]
        } else {
            &[][..]
        })
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()?;
    // The recorder records every episode of world 0 for as long as the server runs, one file each, into a
    // folder removed afterwards.
    let recordings = std::env::temp_dir().join(format!("{cluster}-recordings"));
    if recorder.is_some() {
        std::fs::create_dir_all(&recordings)
            .with_context(|| format!("{}: cannot create", recordings.display()))?;
    }
    let recording = recordings.join("episode-{episode}.mcap");
    let recorder = recorder
        .map(|every| {
            Command::new(&exe)
                .args([
                    "record",
                    "--cluster",
                    &cluster,
                    "--episodes",
                    "0",
                    "--record-every",
                    &every.to_string(),
                    "--out",
                    recording.to_str().unwrap_or("episode-{episode}.mcap"),
                ])
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()
        })
        .transpose()?
        .map(wait_until_recording)
        .transpose()?;
    let agents: Vec<_> = agents
        .processes()
        .iter()
        .map(|(role, _)| {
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
                    "--wake-up",
                    &wake_up,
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
    let _ = std::fs::remove_dir_all(&recordings);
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
    Ok(Measured {
        rate,
        p50_us: number("round_trip_p50_us").unwrap_or(f64::NAN),
        p99_us: number("round_trip_p99_us").unwrap_or(f64::NAN),
        cpu_per_step_us: (super::cpu_seconds(libc::RUSAGE_CHILDREN) - cpu_before) * 1e6
            / steps as f64,
    })
}

pub fn run(args: IpcBenchArgs) -> Result<()> {
    tender_agents::planner_by_name(&args.planner).map_err(|e| anyhow::anyhow!("--planner: {e}"))?;
    if args.steps == 0 || args.worlds.contains(&0) || args.pairs == 0 {
        anyhow::bail!("--steps, --pairs and every --worlds value must be at least 1");
    }
    let scenarios = args
        .scenarios
        .iter()
        .map(|n| Scenario::load(n))
        .collect::<Result<Vec<_>, _>>()?;
    let mut report = Report::new(
        args.json,
        format!(
            "tender bench ipc: planner {} in both, {} steps of the batch; cross-process = world-server + agent processes over iceoryx2 (`roles`: a worker agent and a station agent; `team`: one agent for the team); floor = the same services and processes with empty payloads and no work (tender_runtime::floor), measured right after each cross-process run; in-process, cross-process and floor alternate {} times per row (medians; a ratio is the median of each pair's, and the lowest and highest pair's ratio show the spread)",
            args.planner, args.steps, args.pairs
        ),
    );
    const RATES: &[Column] = &[
        column("scenario", "scenario", 0),
        column("worlds", "worlds per message", 0),
        column("observations", "observations published", 0),
        column("pipeline", "pipelined (`--pipeline`)", 0),
        column("agents", "agent processes", 0),
        column("in_process", "in-process env-steps/s", 0),
        column("cross_process", "cross-process env-steps/s", 0),
        column("ratio", "ratio", 2),
        column("ratio_low", "lowest pair's ratio", 2),
        column("ratio_high", "highest pair's ratio", 2),
        column(
            "in_process_observing",
            "in-process, observations written (env-steps/s)",
            0,
        ),
        column("ratio_observing", "ratio to it", 2),
        column("ratio_observing_low", "lowest pair's", 2),
        column("ratio_observing_high", "highest pair's", 2),
        column("round_trip_p50_us", "round trip p50 (us)", 0),
        column("round_trip_p99_us", "p99 (us)", 0),
        column("floor_p50_us", "floor p50 (us)", 0),
        column("floor_p99_us", "floor p99 (us)", 0),
        column("p50_over_floor", "p50 / floor", 2),
        column("p99_over_floor", "p99 / floor", 2),
        column(
            "planning_us",
            "agents' planning per message (the slower role's, or the team's), in-process (us)",
            1,
        ),
        column("least_p50_over_floor", "(floor + planning) / floor", 2),
        column(
            "planning_p99_us",
            "its planning per message, p99, in-process (us)",
            1,
        ),
        column(
            "least_p99_over_floor",
            "(floor p99 + planning p99) / floor p99",
            2,
        ),
    ];
    let cluster = |scenario, worlds| plain_cluster(&args, scenario, worlds);
    if args.tables.contains(&IpcTable::CrossProcess) {
        report.table("cross_process", None, RATES);
        for (name, scenario) in args.scenarios.iter().zip(&scenarios) {
            for &worlds in &args.worlds {
                let planning = RolePlanning::measure(scenario, &args.planner, worlds, args.steps)?;
                // With two or more worlds, the pipelined server too (its halves are the messages).
                let pipelines: &[bool] = if worlds >= 2 {
                    &[false, true]
                } else {
                    &[false]
                };
                let mut rows = Vec::new();
                for &pipeline in pipelines {
                    for observations in [false, true] {
                        rows.extend(args.agents.iter().map(|&a| (pipeline, observations, a)));
                    }
                }
                for (pipeline, observations, agents) in rows {
                    // In-process and cross-process alternate, `--pairs` times: the machine's speed moved
                    // one process's star rate from 162k to 256k steps/s between two runs a minute apart.
                    let mut pairs = Vec::new();
                    for _ in 0..args.pairs {
                        let inside =
                            in_process_rate(scenario, &args.planner, worlds, args.steps, false)?;
                        let observing = observations
                            .then(|| {
                                in_process_rate(scenario, &args.planner, worlds, args.steps, true)
                            })
                            .transpose()?;
                        let across = cross_process_rate(Cluster {
                            observations,
                            pipeline,
                            agents,
                            ..cluster(name, worlds)
                        })?;
                        let floor = transport_floor(args.steps, args.wake_up)?;
                        pairs.push(Pair {
                            inside,
                            observing,
                            across,
                            floor,
                        });
                    }
                    let of = |f: &dyn Fn(&Pair) -> f64| median(pairs.iter().map(f).collect());
                    let inside = of(&|p| p.inside);
                    let across = of(&|p| p.across.rate);
                    let (p50, p99) = (of(&|p| p.across.p50_us), of(&|p| p.across.p99_us));
                    let (ratio, ratio_low, ratio_high) =
                        median_and_spread(pairs.iter().map(|p| p.across.rate / p.inside).collect());
                    let observing = observations.then(|| of(&|p| p.observing.unwrap_or(f64::NAN)));
                    let observing_ratios = observations.then(|| {
                        median_and_spread(
                            pairs
                                .iter()
                                .map(|p| p.across.rate / p.observing.unwrap_or(f64::NAN))
                                .collect(),
                        )
                    });
                    let (floor50, floor99) = (of(&|p| p.floor.0), of(&|p| p.floor.1));
                    // A message carries the whole batch, or a pipelined half of it (the larger).
                    let carried = tender_runtime::server::pipeline_groups(worlds, pipeline)
                        .iter()
                        .map(|g| g.len())
                        .max()
                        .unwrap_or(worlds);
                    let (planning_us, planning_p99_us) = planning.per_message(carried, agents);
                    report.row(&[
                        json!(name),
                        json!(worlds),
                        json!(if observations { "yes" } else { "no" }),
                        json!(if pipeline { "yes" } else { "no" }),
                        json!(agents.to_string()),
                        json!(inside),
                        json!(across),
                        json!(ratio),
                        json!(ratio_low),
                        json!(ratio_high),
                        json!(observing),
                        json!(observing_ratios.map(|(median, _, _)| median)),
                        json!(observing_ratios.map(|(_, low, _)| low)),
                        json!(observing_ratios.map(|(_, _, high)| high)),
                        json!(p50),
                        json!(p99),
                        json!(floor50),
                        json!(floor99),
                        json!(of(&|p| p.across.p50_us / p.floor.0)),
                        json!(of(&|p| p.across.p99_us / p.floor.1)),
                        json!(planning_us),
                        json!((floor50 + planning_us) / floor50),
                        json!(planning_p99_us),
                        json!((floor99 + planning_p99_us) / floor99),
                    ]);
                }
            }
        }
    }
    const RECORDER: &[Column] = &[
        column("scenario", "scenario", 0),
        column("worlds", "worlds per message", 0),
        column("record_every", "frame every (steps)", 0),
        column("without_recorder", "without recorder env-steps/s", 0),
        column("with_recorder", "with recorder", 0),
        column("ratio", "ratio", 2),
        column("ratio_low", "lowest pair's ratio", 2),
        column("ratio_high", "highest pair's ratio", 2),
        column("cpu_per_step_without_us", "CPU per step without (us)", 1),
        column("cpu_per_step_with_us", "with (us)", 1),
        column(
            "recorder_cpu_per_step_us",
            "recorder's CPU per step (us)",
            1,
        ),
    ];
    if args.tables.contains(&IpcTable::Recorder) {
        report.table(
        "recorder",
        Some(&format!(
            "Live recorder (`tender record --cluster`) attached, observations not published, world 0 recorded (a frame every `frame every` steps, the actions of every step), {} agent processes, the server pipelined with 2 or more worlds, the agents started once the recorder records (its start, building the map, is not measured), every episode of the run recorded; medians of {} runs without and with it, alternating (the ratio is the median of each pair's ratio, beside the lowest and highest pair's; CPU is all processes' user + system time per step of the batch):",
            recorder_agents(&args.agents),
            args.pairs
        )),
        RECORDER,
    );
        for name in &args.scenarios {
            for (&worlds, &every) in args
                .worlds
                .iter()
                .flat_map(|w| args.record_every.iter().map(move |e| (w, e)))
            {
                let (mut without, mut with, mut ratios) = (Vec::new(), Vec::new(), Vec::new());
                for _ in 0..args.pairs {
                    let plain = Cluster {
                        pipeline: worlds >= 2,
                        agents: recorder_agents(&args.agents),
                        ..cluster(name, worlds)
                    };
                    let alone = cross_process_rate(plain)?;
                    let recorded = cross_process_rate(Cluster {
                        recorder: Some(every),
                        ..plain
                    })?;
                    ratios.push(recorded.rate / alone.rate);
                    without.push(alone);
                    with.push(recorded);
                }
                let rate = |m: &[Measured]| median(m.iter().map(|m| m.rate).collect());
                let cpu = |m: &[Measured]| median(m.iter().map(|m| m.cpu_per_step_us).collect());
                let (ratio, ratio_low, ratio_high) = median_and_spread(ratios);
                report.row(&[
                    json!(name),
                    json!(worlds),
                    json!(every),
                    json!(rate(&without)),
                    json!(rate(&with)),
                    json!(ratio),
                    json!(ratio_low),
                    json!(ratio_high),
                    json!(cpu(&without)),
                    json!(cpu(&with)),
                    json!(cpu(&with) - cpu(&without)),
                ]);
            }
        }
    }
    const WAKE_UPS: &[Column] = &[
        column("scenario", "scenario", 0),
        column("worlds", "worlds per message", 0),
        column("wake_up", "wake-up", 0),
        column("cross_process", "cross-process env-steps/s", 0),
        column("round_trip_p50_us", "round trip p50 (us)", 0),
        column("round_trip_p99_us", "p99 (us)", 0),
        column("cpu_per_step_us", "CPU per step, all processes (us)", 1),
        column("floor_p50_us", "floor p50 (us)", 0),
        column("floor_p99_us", "floor p99 (us)", 0),
        column("p50_over_floor", "p50 / floor", 2),
        column("p50_over_event_floor", "p50 / event floor", 2),
    ];
    if args.tables.contains(&IpcTable::WakeUp) {
        report.table(
        "wake_up",
        Some(
            "Wake-ups: no observations; server, agents and floor all wait the same way (`--wake-up`); the event floor is the floor measured with `event` for the same scenario and batch:",
        ),
        WAKE_UPS,
    );
        for (name, &worlds) in args
            .scenarios
            .iter()
            .flat_map(|n| args.worlds.iter().map(move |w| (n, w)))
        {
            let event_floor = transport_floor(args.steps, WakeUp::Event)?.0;
            for &wake_up in &args.wake_ups {
                let m = cross_process_rate(Cluster {
                    wake_up,
                    ..cluster(name, worlds)
                })?;
                let (floor50, floor99) = transport_floor(args.steps, wake_up)?;
                report.row(&[
                    json!(name),
                    json!(worlds),
                    json!(wake_up.to_string()),
                    json!(m.rate),
                    json!(m.p50_us),
                    json!(m.p99_us),
                    json!(m.cpu_per_step_us),
                    json!(floor50),
                    json!(floor99),
                    json!(m.p50_us / floor50),
                    json!(m.p50_us / event_floor),
                ]);
            }
        }
    }
    report.finish()
}
