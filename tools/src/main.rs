//! `tender`: run, measure, train and soak-test worker-station coverage planners.

use tender_tools::{
    bench, cluster, curves, distributed, eval, generate, plan, replay, run, select, soak, train,
};

/// mimalloc keeps freed blocks for reuse; with glibc's allocator the trainer's large per-minibatch
/// temporaries went back to the kernel and were page-faulted in again every step.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "tender",
    version,
    about = "Worker-station multi-robot coverage: run, measure, train."
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Run one episode with a planner and draw it.
    Run(run::RunArgs),
    /// Every planner on every scenario over several seeds: a markdown table (and a CSV).
    Eval(eval::EvalArgs),
    /// Write a seeded procedural scenario (rooms, lanes, ring, field, random) as a scenario TOML file.
    Gen(generate::GenArgs),
    /// Step worlds for a cluster of agent processes over iceoryx2 shared memory.
    WorldServer(cluster::world_server::WorldServerArgs),
    /// Drive one role's agents of a cluster with a planner.
    Agent(cluster::agent::AgentArgs),
    /// Start, inspect or stop a supervised local cluster.
    Cluster {
        #[command(subcommand)]
        what: ClusterWhat,
    },
    /// Record a running cluster's episode to MCAP, as an observer that never slows the world.
    Record(cluster::record::RecordArgs),
    /// Serve a running cluster live to Foxglove over its WebSocket protocol (the recording's channels).
    View(cluster::view::ViewArgs),
    /// Re-simulate a recording: picture, animation, bit-for-bit check.
    Replay(replay::ReplayArgs),
    /// Plan directly on a grid map.
    Plan {
        #[command(subcommand)]
        what: PlanWhat,
    },
    /// Run a cluster for a while, SIGKILLing and restarting agents at random; check memory and shared memory.
    Soak(soak::SoakArgs),
    /// Train MA-POCA with curiosity on a scenario (curriculum stage 1 or 2).
    Train(train::TrainArgs),
    /// `tender train` learning from the rollout workers of a cluster (`--cluster` required).
    Learner(train::TrainArgs),
    /// Collect trajectory chunks for a cluster's learner with its latest weights.
    Rollout(distributed::rollout::RolloutArgs),
    /// Rank policy files on episodes of their own and copy the best (after `tender train --keep-policies`).
    Select(select::SelectArgs),
    /// Draw learning curves of several training runs on the same axes.
    Curves(curves::CurvesArgs),
    /// Print throughput figures.
    Bench {
        #[command(subcommand)]
        what: BenchWhat,
    },
}

#[derive(Subcommand)]
enum BenchWhat {
    /// Environment and agent steps per second for each test case, with and without observations.
    World(bench::world::WorldBenchArgs),
    /// Planning time of Naive and Balanced MSTC* on a 128x128 fine grid with 8 robots.
    Plan(bench::plan::PlanBenchArgs),
    /// How the planners' cost grows with the area: planning time and world steps per second on generated
    /// fields of growing size.
    Planners(bench::planners::PlannersBenchArgs),
    /// Step rate in-process versus across processes over iceoryx2, and the round-trip latency.
    Ipc(bench::ipc::IpcBenchArgs),
    /// Forward and train-step times of the actual networks at the batch sizes used in training.
    Nn(bench::nn::NnBenchArgs),
    /// Training throughput with rollout worker processes against in-process training, and the cost per
    /// trajectory chunk.
    Rollout(bench::rollout::RolloutBenchArgs),
    /// The echo side of `tender bench ipc`'s transport floor (started by it).
    #[command(hide = true)]
    FloorEcho(bench::ipc::FloorEchoArgs),
}

#[derive(Subcommand)]
enum ClusterWhat {
    /// Start a world-server and one agent per role, supervise them (restart agents that die) until done.
    Up(cluster::supervise::UpArgs),
    /// Show a cluster's processes.
    Status(cluster::supervise::StatusArgs),
    /// Stop a cluster.
    Down(cluster::supervise::NameArgs),
}

#[derive(Subcommand)]
enum PlanWhat {
    /// MSTC* on a MovingAI `.map` grid; robot i starts at depot i.
    MstcStar(plan::MstcStarArgs),
}

fn main() {
    let cli = Cli::parse();
    // No subcommand: `tender run` with its defaults (star, greedy, seed 0), as the README says.
    let command = match cli.command {
        Some(command) => command,
        None => Cli::parse_from(["tender", "run"])
            .command
            .expect("`run` parses as a subcommand"),
    };
    // Printing commands end quietly when their reader goes away (`tender eval | head`), as Unix tools do;
    // the cluster's long-lived processes keep Rust's default (a write error, not a signal).
    if !matches!(
        command,
        Command::WorldServer(_)
            | Command::Agent(_)
            | Command::Record(_)
            | Command::View(_)
            | Command::Cluster { .. }
            | Command::Soak(_)
            | Command::Rollout(_)
            | Command::Learner(_)
    ) {
        // SAFETY: called before any other thread exists; setting SIGPIPE's disposition back to the
        // default touches no memory of ours and has no preconditions.
        unsafe {
            libc::signal(libc::SIGPIPE, libc::SIG_DFL);
        }
    }
    let result = match command {
        Command::Run(args) => run::run(args),
        Command::Eval(args) => eval::eval(args),
        Command::Gen(args) => generate::run(args),
        Command::Replay(args) => replay::replay(args),
        Command::WorldServer(args) => cluster::world_server::run(args),
        Command::Agent(args) => cluster::agent::run(args),
        Command::Record(args) => cluster::record::run(args),
        Command::View(args) => cluster::view::run(args),
        Command::Cluster { what } => match what {
            ClusterWhat::Up(args) => cluster::supervise::up(args),
            ClusterWhat::Status(args) => cluster::supervise::status(args),
            ClusterWhat::Down(args) => cluster::supervise::down(args),
        },
        Command::Bench {
            what: BenchWhat::World(args),
        } => bench::world::run(args),
        Command::Bench {
            what: BenchWhat::Plan(args),
        } => bench::plan::run(args),
        Command::Bench {
            what: BenchWhat::Ipc(args),
        } => bench::ipc::run(args),
        Command::Bench {
            what: BenchWhat::Planners(args),
        } => bench::planners::run(args),
        Command::Bench {
            what: BenchWhat::Nn(args),
        } => bench::nn::run(args),
        Command::Bench {
            what: BenchWhat::Rollout(args),
        } => bench::rollout::run(args),
        Command::Bench {
            what: BenchWhat::FloorEcho(args),
        } => bench::ipc::floor_echo(args),
        Command::Train(args) => train::train(args),
        Command::Learner(args) => train::learner(args),
        Command::Rollout(args) => distributed::rollout::run(args),
        Command::Soak(args) => soak::run(args),
        Command::Curves(args) => curves::command(args),
        Command::Select(args) => select::run(args),
        Command::Plan {
            what: PlanWhat::MstcStar(args),
        } => plan::mstc_star(args),
    };
    if let Err(err) = result {
        if let Some(stopped) = err.downcast_ref::<train::Interrupted>() {
            eprintln!("{stopped}");
            std::process::exit(130);
        }
        eprintln!("error: {err:#}");
        std::process::exit(1);
    }
}
