//! `tender world-server`: steps a batch of worlds for a cluster of agent processes over iceoryx2 shared
//! memory (the loop itself is `tender_runtime::server`).

use std::time::Duration;

use anyhow::{Result, bail};
use serde::Serialize;
use tender_runtime::server::{self, ServerConfig};
use tender_world::Scenario;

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
    /// Print the episodes and the totals as one JSON object at the end, instead of lines of text.
    #[arg(long)]
    json: bool,
    /// Energy model.
    #[arg(long, value_enum, default_value_t = crate::EnergyArg::Hard)]
    energy: crate::EnergyArg,
    /// How the server sleeps while it waits for actions: `event`, `waitset` or `spin:US` (poll for up to
    /// US microseconds, then sleep on the event). `tender bench ipc` measures them.
    #[arg(long, default_value_t = tender_runtime::WakeUp::default())]
    wake_up: tender_runtime::WakeUp,
    /// Step the batch as two halves in a pipeline (with `--worlds` 2 or more): the server steps one half
    /// while the agents plan for the other. Every episode is the same as without it; `tender bench ipc`
    /// measures both. Not with `tender rollout --attach`, which trains on whole batches.
    #[arg(long)]
    pipeline: bool,
}

/// One finished episode, as `--json` prints it.
#[derive(Serialize)]
struct Episode {
    world: usize,
    seed: u64,
    t_finish: Option<f32>,
    coverage: f64,
    steps: u32,
    /// Steps in which each agent's role sent no valid action in time, per agent.
    misses: Vec<u64>,
}

/// What `--json` prints when the server ends.
#[derive(Serialize)]
struct Summary<'a> {
    cluster: &'a str,
    scenario: &'a str,
    worlds: usize,
    episodes: Vec<Episode>,
    world_steps: u64,
    seconds: f64,
    world_steps_per_second: f64,
    round_trip_p50_us: Option<f32>,
    round_trip_p99_us: Option<f32>,
    /// Share of `seconds` spent waiting for the agents' actions (the rest is stepping and publishing).
    waiting_for_agents: f64,
    rejected_action_samples: u64,
}

pub fn run(args: WorldServerArgs) -> Result<()> {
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
        mode: args.energy.mode(),
        worlds: args.worlds,
        seed: args.seed,
        episodes: args.episodes,
        action_timeout: Duration::from_secs_f64(args.action_timeout / 1000.0),
        startup_timeout: Duration::from_secs_f64(args.startup_timeout.max(0.0)),
        max_steps: args.steps,
        publish_observations: !args.no_observations,
        wake_up: args.wake_up,
        pipeline: args.pipeline,
    };
    if !args.json {
        println!(
            "world-server: cluster {}, scenario {}, {} world(s)",
            args.cluster, config.scenario.name, args.worlds
        );
    }
    let mut episodes = Vec::new();
    let stats = server::run(&config, |e| {
        if args.json {
            episodes.push(Episode {
                world: e.world,
                seed: e.seed,
                t_finish: e.t_finish,
                coverage: e.coverage,
                steps: e.steps,
                misses: e.misses.clone(),
            });
        } else {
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
        }
    })?;
    let seconds = stats.elapsed.as_secs_f64();
    let rate = stats.rate();
    let p50 = stats.round_trip_quantile(0.5);
    let p99 = stats.round_trip_quantile(0.99);
    let waiting = stats.waiting.as_secs_f64() / seconds.max(1e-9);
    if args.json {
        let summary = Summary {
            cluster: &args.cluster,
            scenario: &config.scenario.name,
            worlds: args.worlds,
            episodes,
            world_steps: stats.steps,
            seconds,
            world_steps_per_second: rate,
            round_trip_p50_us: p50,
            round_trip_p99_us: p99,
            waiting_for_agents: waiting,
            rejected_action_samples: stats.rejected,
        };
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        println!(
            "world-server: {} world-steps in {seconds:.3} s ({rate:.0} per second) | round trip p50 {:.0} us p99 {:.0} us | waiting for the agents {:.0}% of the time | {} rejected action samples",
            stats.steps,
            p50.unwrap_or(f32::NAN),
            p99.unwrap_or(f32::NAN),
            100.0 * waiting,
            stats.rejected
        );
    }
    Ok(())
}
