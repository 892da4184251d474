//! `tender world-server` and `tender agent`: the processes of a local cluster (see `tender-runtime`).

use std::time::Duration;

use anyhow::{Result, bail};
use tender_agents::planner_by_name;
use tender_runtime::agent::{self, AgentConfig};
use tender_runtime::server::{self, ServerConfig};
use tender_world::{EnergyMode, Role, Scenario};

#[derive(clap::Args)]
pub struct WorldServerArgs {
    /// Test-case name or scenario TOML path.
    #[arg(long, default_value = "star")]
    scenario: String,
    /// Cluster name: processes of one cluster find each other by it.
    #[arg(long)]
    cluster: String,
    /// Worlds stepped together (one message per step carries all of them).
    #[arg(long, default_value_t = 1)]
    worlds: usize,
    /// Exit after this many episodes (over all worlds).
    #[arg(long, default_value_t = 1)]
    episodes: u64,
    /// Seed of world 0's first episode.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Milliseconds to wait for each role's actions; then its agents stop for that step (a miss).
    #[arg(long, default_value_t = 5.0)]
    action_timeout: f64,
    /// Seconds the first step waits for agent processes to attach.
    #[arg(long, default_value_t = 10.0)]
    startup_timeout: f64,
    /// Also exit after this many steps of the batch.
    #[arg(long)]
    steps: Option<u64>,
    /// Do not publish observations (agents that plan on the mirrored worlds do not read them).
    #[arg(long)]
    no_observations: bool,
    /// Energy model.
    #[arg(long, value_enum, default_value_t = crate::EnergyArg::Hard)]
    energy: crate::EnergyArg,
}

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum RoleArg {
    Worker,
    Station,
}

#[derive(clap::Args)]
pub struct AgentArgs {
    /// Which agents this process drives.
    #[arg(long, value_enum)]
    role: RoleArg,
    /// Planner: greedy, mobile-bcd, static-mstc, mobile-mstc, learned.
    #[arg(long, default_value = "greedy")]
    planner: String,
    /// Policy file for `--planner learned` (default: the shipped `policies/<scenario>.tck` of the scenario the
    /// world-server publishes, as in `tender run` and `tender eval`).
    #[arg(long)]
    checkpoint: Option<std::path::PathBuf>,
    /// Cluster name.
    #[arg(long)]
    cluster: String,
    /// Exit after this many seconds without a state from the world-server (default: wait forever).
    #[arg(long)]
    idle_exit: Option<f64>,
}

pub fn world_server(args: WorldServerArgs) -> Result<()> {
    if !(args.action_timeout.is_finite() && args.action_timeout > 0.0) {
        bail!(
            "--action-timeout {}: must be a positive number of milliseconds",
            args.action_timeout
        );
    }
    if args.worlds == 0 || args.episodes == 0 {
        bail!("--worlds and --episodes must be at least 1");
    }
    let config = ServerConfig {
        cluster: args.cluster.clone(),
        scenario: Scenario::load(&args.scenario)?,
        mode: match args.energy {
            crate::EnergyArg::Hard => EnergyMode::Hard,
            crate::EnergyArg::Soft => EnergyMode::Soft,
        },
        worlds: args.worlds,
        seed: args.seed,
        episodes: args.episodes,
        action_timeout: Duration::from_secs_f64(args.action_timeout / 1000.0),
        startup_timeout: Duration::from_secs_f64(args.startup_timeout.max(0.0)),
        max_steps: args.steps,
        publish_observations: !args.no_observations,
    };
    println!(
        "world-server: cluster {}, scenario {}, {} world(s)",
        args.cluster, config.scenario.name, args.worlds
    );
    let stats = server::run(&config, |e| {
        println!(
            "episode: world {} seed {} | T_finish {} | coverage {:.2}% | steps {} | misses per agent {:?}",
            e.world,
            e.seed,
            e.t_finish
                .map_or("unfinished".to_string(), |t| format!("{t:.1} s")),
            e.coverage * 100.0,
            e.steps,
            e.misses
        );
    })?;
    println!(
        "world-server: {} world-steps in {:.3} s ({:.0} per second) | round trip p50 {:.0} us p99 {:.0} us | {} rejected action samples",
        stats.steps,
        stats.elapsed.as_secs_f64(),
        stats.steps as f64 / stats.elapsed.as_secs_f64().max(1e-9),
        stats.round_trip_quantile(0.5).unwrap_or(f32::NAN),
        stats.round_trip_quantile(0.99).unwrap_or(f32::NAN),
        stats.rejected
    );
    Ok(())
}

pub fn agent(args: AgentArgs) -> Result<()> {
    // The same rule as `tender run` and `tender eval`: `learned` takes --checkpoint, or else the shipped
    // policy of the scenario the server publishes (known only once attached, so checked there).
    if args.planner != "learned" {
        if args.checkpoint.is_some() {
            bail!(
                "--checkpoint is only for `--planner learned` (got `{}`)",
                args.planner
            );
        }
        planner_by_name(&args.planner).map_err(|e| anyhow::anyhow!("--planner: {e}, learned"))?;
    }
    let config = AgentConfig {
        cluster: args.cluster,
        role: match args.role {
            RoleArg::Worker => Role::Worker,
            RoleArg::Station => Role::Station,
        },
        idle_exit: args.idle_exit.map(Duration::from_secs_f64),
    };
    let stats = agent::run(&config, |scenario| {
        crate::planners::make(&args.planner, args.checkpoint.as_deref(), scenario)
            .map_err(|e| format!("{e:#}"))
    })?;
    println!(
        "agent: answered {} steps, rejected {} state samples",
        stats.answered, stats.rejected
    );
    Ok(())
}

#[derive(clap::Args)]
pub struct RecordArgs {
    /// Cluster to observe.
    #[arg(long)]
    cluster: String,
    /// The MCAP file to write (one episode of one world).
    #[arg(long)]
    out: std::path::PathBuf,
    /// Which world of the batch to record.
    #[arg(long, default_value_t = 0)]
    world: usize,
    /// Steps between recorded frames; actions are recorded every step.
    #[arg(long, default_value_t = 5)]
    record_every: u32,
    /// Give up after this many seconds without a state.
    #[arg(long, default_value_t = 30.0)]
    idle_exit: f64,
}

/// Records one episode of a running cluster: from the first state it sees to the episode's end (or the
/// server's shutdown). It steps its own copy of the world with the applied actions the server publishes,
/// checks the copy against every snapshot, and records the copy, so the file replays and verifies.
pub fn record(args: RecordArgs) -> Result<()> {
    use tender_runtime::observer::{Observed, StateObserver};
    use tender_world::World;
    if args.out.extension().is_none_or(|e| e != "mcap") {
        bail!("--out {}: give a path ending in .mcap", args.out.display());
    }
    // A reader thread (iceoryx2 ports stay on the thread that made them) drains the state stream as fast as it
    // arrives, so that compressing the file never lets the bounded subscriber buffer overflow.
    enum Message {
        Scenario(Box<tender_world::Scenario>),
        State(Observed),
    }
    let (sender, messages) = std::sync::mpsc::channel();
    let (cluster, index) = (args.cluster.clone(), args.world);
    let idle = Some(Duration::from_secs_f64(args.idle_exit.max(0.1)));
    let reader = std::thread::spawn(move || -> Result<u64, tender_runtime::RuntimeError> {
        let mut observer = StateObserver::attach(&cluster, idle)?;
        if sender
            .send(Message::Scenario(Box::new(observer.scenario().clone())))
            .is_err()
        {
            return Ok(observer.rejected);
        }
        while let Some(observed) = observer.next(index)? {
            let shutdown = observed.shutdown;
            if sender.send(Message::State(observed)).is_err() || shutdown {
                break;
            }
        }
        Ok(observer.rejected)
    });
    let finish_reader = |reader: std::thread::JoinHandle<
        Result<u64, tender_runtime::RuntimeError>,
    >|
     -> Result<u64> {
        Ok(reader
            .join()
            .map_err(|_| anyhow::anyhow!("the state reader thread panicked"))??)
    };
    let scenario = match messages.recv() {
        Ok(Message::Scenario(s)) => *s,
        _ => {
            finish_reader(reader)?;
            bail!("cluster {}: the state reader stopped", args.cluster);
        }
    };
    let first = match messages.recv() {
        Ok(Message::State(o)) => o,
        _ => {
            finish_reader(reader)?;
            bail!(
                "cluster {}: no state arrived within {} s",
                args.cluster,
                args.idle_exit
            );
        }
    };
    let mut world = World::new(scenario, first.mode);
    world
        .restore_snapshot(&first.snapshot)
        .map_err(|e| anyhow::anyhow!("cluster {}: {e}", args.cluster))?;
    let mut recorder = crate::record::Recorder::create(
        &args.out,
        &world,
        "live",
        args.record_every,
        Some(&first.snapshot),
    )?;
    let mut last = first.server_step;
    let mut check = vec![0u8; world.snapshot_len()];
    let mut mismatches = 0u64;
    let mut note = "episode finished";
    while !world.terminated() && !world.truncated() {
        let Ok(Message::State(observed)) = messages.recv() else {
            note = "no more states (idle)";
            break;
        };
        if observed.server_step != last + 1 {
            eprintln!(
                "warning: missed states {}..{} (the recorder fell behind); the recording ends before them",
                last + 1,
                observed.server_step - 1
            );
            note = "gap";
            break;
        }
        last = observed.server_step;
        let result = world.step(&observed.applied);
        recorder.record_step(&world, &observed.applied, result.reward, Vec::new)?;
        if observed.shutdown {
            if !world.terminated() && !world.truncated() {
                note = "server shut down";
            }
            break;
        }
        // The server resets a finished world before publishing; otherwise our copy must match bit for bit.
        if !world.terminated() && !world.truncated() {
            world.write_snapshot(&mut check);
            if check != observed.snapshot {
                mismatches += 1;
                world
                    .restore_snapshot(&observed.snapshot)
                    .map_err(|e| anyhow::anyhow!("{e}"))?;
            }
        }
    }
    drop(messages);
    let path = recorder.finish(&world)?;
    let rejected = finish_reader(reader)?;
    println!(
        "recorded {} ({note}): steps {} | T_finish {} | coverage {:.2}% | {} mismatches, {} rejected samples",
        path.display(),
        world.steps(),
        world
            .t_finish()
            .map_or("unfinished".to_string(), |t| format!("{t:.1} s")),
        world.coverage() * 100.0,
        mismatches,
        rejected
    );
    Ok(())
}
