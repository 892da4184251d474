//! `tender`: run, measure and (later) train worker-station coverage planners.

mod bench;
mod cluster;
mod curves;
mod eval;
mod plan;
mod planners;
mod record;
mod render;
mod replay;
mod supervise;
mod train;
mod train_config;

/// mimalloc keeps freed blocks for reuse; with glibc's allocator the trainer's large per-minibatch
/// temporaries went back to the kernel and were page-faulted in again every step.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};

use tender_world::{Action, EnergyMode, Scenario, World};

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
    Run(RunArgs),
    /// Every planner on every scenario over several seeds: a markdown table (and a CSV).
    Eval(eval::EvalArgs),
    /// Step worlds for a cluster of agent processes over iceoryx2 shared memory.
    WorldServer(cluster::WorldServerArgs),
    /// Drive one role's agents of a cluster with a planner.
    Agent(cluster::AgentArgs),
    /// Start, inspect or stop a supervised local cluster.
    Cluster {
        #[command(subcommand)]
        what: ClusterWhat,
    },
    /// Record a running cluster's episode to MCAP, as an observer that never slows the world.
    Record(cluster::RecordArgs),
    /// Re-simulate a recording: picture, animation, bit-for-bit check.
    Replay(replay::ReplayArgs),
    /// Plan directly on a grid map.
    Plan {
        #[command(subcommand)]
        what: PlanWhat,
    },
    /// Train MA-POCA with curiosity on a scenario (curriculum stage 1 or 2).
    Train(train::TrainArgs),
    /// Draw learning curves of several training runs on the same axes.
    Curves(CurvesArgs),
    /// Print throughput figures.
    Bench {
        #[command(subcommand)]
        what: BenchWhat,
    },
}

#[derive(Subcommand)]
enum BenchWhat {
    /// Environment and agent steps per second for each test case, with and without observations.
    World(bench::WorldBenchArgs),
    /// Planning time of Naive and Balanced MSTC* on a 128x128 fine grid with 8 robots.
    Plan(bench::PlanBenchArgs),
    /// Step rate in-process versus across processes over iceoryx2, and the round-trip latency.
    Ipc(bench::IpcBenchArgs),
    /// Forward and train-step times of the actual networks at the batch sizes used in training.
    Nn(bench::NnBenchArgs),
}

#[derive(clap::Args)]
struct CurvesArgs {
    /// Runs as `label=folder` (each folder holds a metrics.csv), e.g. `poca=runs/a no-icm=runs/b`.
    #[arg(required = true)]
    runs: Vec<String>,
    /// Where to write the PNG.
    #[arg(long, default_value = "curves.png")]
    out: PathBuf,
}

#[derive(Subcommand)]
enum ClusterWhat {
    /// Start a world-server and one agent per role, supervise them (restart agents that die) until done.
    Up(supervise::UpArgs),
    /// Show a cluster's processes.
    Status(supervise::NameArgs),
    /// Stop a cluster.
    Down(supervise::NameArgs),
}

#[derive(Subcommand)]
enum PlanWhat {
    /// MSTC* on a MovingAI `.map` grid; robot i starts at depot i.
    MstcStar(plan::MstcStarArgs),
}

#[derive(Clone, Copy, ValueEnum)]
pub enum EnergyArg {
    Hard,
    Soft,
}

#[derive(clap::Args)]
struct RunArgs {
    /// Test-case name (star, corridor, cuhksz-1, cuhksz-2) or path to a scenario TOML file.
    #[arg(long, default_value = "star")]
    scenario: String,
    /// Planner: greedy, mobile-bcd, static-mstc, mobile-mstc, learned.
    #[arg(long, default_value = "greedy")]
    planner: String,
    /// Policy file for `--planner learned` (default: the shipped `policies/<scenario>.tck`).
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Episode seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Where to write the PNG picture of the episode.
    #[arg(long, default_value = "tender-run.png")]
    out: PathBuf,
    /// Energy model: hard (planning) or soft (training).
    #[arg(long, value_enum, default_value_t = EnergyArg::Hard)]
    energy: EnergyArg,
    /// Record the episode to this MCAP file (opens in Foxglove; `tender replay` re-simulates it).
    #[arg(long)]
    record: Option<PathBuf>,
    /// Steps between recorded frames (poses, scene, metrics); actions are recorded every step.
    #[arg(long, default_value_t = 5)]
    record_every: u32,
    /// Stop after this many steps (default: the scenario's max_steps).
    #[arg(long)]
    max_steps: Option<u32>,
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command.unwrap_or(Command::Run(RunArgs {
        scenario: "star".into(),
        planner: "greedy".into(),
        checkpoint: None,
        seed: 0,
        out: "tender-run.png".into(),
        energy: EnergyArg::Hard,
        record: None,
        record_every: 5,
        max_steps: None,
    })) {
        Command::Run(args) => run(args),
        Command::Eval(args) => eval::eval(args),
        Command::Replay(args) => replay::replay(args),
        Command::WorldServer(args) => cluster::world_server(args),
        Command::Agent(args) => cluster::agent(args),
        Command::Record(args) => cluster::record(args),
        Command::Cluster { what } => match what {
            ClusterWhat::Up(args) => supervise::up(args),
            ClusterWhat::Status(args) => supervise::status(args),
            ClusterWhat::Down(args) => supervise::down(args),
        },
        Command::Bench {
            what: BenchWhat::World(args),
        } => bench::world(args),
        Command::Bench {
            what: BenchWhat::Plan(args),
        } => bench::plan(args),
        Command::Bench {
            what: BenchWhat::Ipc(args),
        } => bench::ipc(args),
        Command::Bench {
            what: BenchWhat::Nn(args),
        } => bench::nn(args),
        Command::Train(args) => train::train(args),
        Command::Curves(args) => curves_command(args),
        Command::Plan {
            what: PlanWhat::MstcStar(args),
        } => plan::mstc_star(args),
    };
    if let Err(err) = result {
        eprintln!("error: {err:#}");
        std::process::exit(1);
    }
}

/// Writes `bytes` to `path` through a temporary file in the same folder and a rename, so that a reader
/// never sees half a file.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .with_context(|| format!("{}: not a file path", path.display()))?;
    let tmp = dir.join(format!(
        ".{}.tmp-{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let write = || -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    };
    write().map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        anyhow::anyhow!("{}: cannot write: {e}", path.display())
    })
}

fn curves_command(args: CurvesArgs) -> Result<()> {
    let mut runs = Vec::new();
    for spec in &args.runs {
        let (label, dir) = spec
            .split_once('=')
            .with_context(|| format!("run `{spec}`: give it as label=folder"))?;
        let csv = Path::new(dir).join("metrics.csv");
        let text = std::fs::read_to_string(&csv)
            .with_context(|| format!("run `{label}`: cannot read {}", csv.display()))?;
        runs.push((label.to_string(), text));
    }
    let png = curves::learning_curves(&runs)?;
    write_atomically(&args.out, &png)?;
    println!("wrote {}", args.out.display());
    Ok(())
}

fn run(args: RunArgs) -> Result<()> {
    let mut scenario = Scenario::load(&args.scenario)?;
    if let Some(max) = args.max_steps {
        if max == 0 {
            bail!("--max-steps 0: at least one step is needed");
        }
        // Keep the embedded scenario text consistent with the episode, for recordings.
        scenario.sim.max_steps = max;
        scenario.text = override_max_steps(&scenario.text, max);
    }
    if let Some(rec) = &args.record
        && rec.extension().is_none_or(|e| e != "mcap")
    {
        bail!("--record {}: give a path ending in .mcap", rec.display());
    }
    if let Some(ext) = args.out.extension()
        && !ext.eq_ignore_ascii_case("png")
    {
        bail!(
            "--out {}: the picture is a PNG; give a path ending in .png",
            args.out.display()
        );
    }
    let mut planner = planners::make(&args.planner, args.checkpoint.as_deref(), &scenario)
        .map_err(|e| anyhow::anyhow!("--planner: {e:#}"))?;
    let mode = match args.energy {
        EnergyArg::Hard => EnergyMode::Hard,
        EnergyArg::Soft => EnergyMode::Soft,
    };
    let name = scenario.name.clone();
    let mut world = World::new(scenario, mode);
    world.reset(args.seed);
    let map = world.map();
    println!(
        "scenario {name}: {} coverable sample points ({:.1} m2), {} dropped as unreachable; {} workers, {} stations, {} interferers",
        map.coverable_count,
        map.coverable_count as f32 * map.point_area,
        map.dropped_count,
        world.worker_count(),
        world.station_count(),
        world.interferer_count()
    );
    planner.reset(&world);
    let mut trails = render::Trails::new(&world, 5);
    let mut recorder = match &args.record {
        Some(path) => Some(record::Recorder::create(
            path,
            &world,
            planner.name(),
            args.record_every,
            None,
        )?),
        None => None,
    };
    let mut actions: Vec<Action> = vec![[0.0, 0.0]; world.agent_count()];
    while !world.terminated() && !world.truncated() {
        planner.act(&world, &mut actions);
        let result = world.step(&actions);
        trails.record(&world, false);
        if let Some(r) = recorder.as_mut() {
            r.record_step(&world, &actions, result.reward, || planner.planned_paths())?;
        }
    }
    trails.record(&world, true);
    let t_finish = match world.t_finish() {
        Some(t) => format!("{t:.1} s"),
        None => format!("unfinished (truncated at {:.1} s)", world.time()),
    };
    let bound = tender_world::lower_bound(world.scenario(), world.map());
    println!(
        "planner {} seed {} energy {}: T_finish {t_finish} | coverage {:.2}% | recharges {} | collisions {} | waits {} | steps {} | lower bound {:.1} s (sweep) / {:.1} s (with recharge)",
        planner.name(),
        args.seed,
        match mode {
            EnergyMode::Hard => "hard",
            EnergyMode::Soft => "soft",
        },
        world.coverage() * 100.0,
        world.total_recharges(),
        world.total_collisions(),
        planner.waits(),
        world.steps(),
        bound.sweep,
        bound.with_recharge
    );
    render::write_png(&world, &trails, &args.out)?;
    println!("wrote {}", args.out.display());
    if let Some(r) = recorder {
        let path = r.finish(&world)?;
        println!("recorded {}", path.display());
    }
    Ok(())
}

/// The scenario text with `max_steps` set, so that a recording re-simulates the same truncation.
fn override_max_steps(text: &str, max: u32) -> String {
    let mut out = String::new();
    let mut in_sim = false;
    let mut done = false;
    for line in text.lines() {
        let trimmed = line.trim_start();
        if trimmed.starts_with('[') {
            if in_sim && !done {
                out.push_str(&format!("max_steps = {max}\n"));
                done = true;
            }
            in_sim = trimmed.starts_with("[sim]");
        }
        if in_sim && trimmed.starts_with("max_steps") {
            out.push_str(&format!("max_steps = {max}\n"));
            done = true;
            continue;
        }
        out.push_str(line);
        out.push('\n');
    }
    if !done {
        let header = if in_sim { "" } else { "\n[sim]\n" };
        out.push_str(&format!("{header}max_steps = {max}\n"));
    }
    out
}
