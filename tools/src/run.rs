//! `tender run`: one episode of a scenario with a planner, printed as one line of figures and drawn as a PNG
//! (optionally recorded to MCAP).

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use serde::Serialize;

use tender_world::{Action, EnergyMode, Scenario, World};

use crate::{EnergyArg, planners, recording, render};

#[derive(clap::Args)]
pub struct RunArgs {
    /// Test-case name (star, corridor, cuhksz-1, cuhksz-2) or path to a scenario TOML file.
    #[arg(long, default_value = "star")]
    scenario: String,
    #[command(flatten)]
    planner: planners::PlannerArgs,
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
    /// Draw the trails only from this many simulated seconds on (to see an end game on its own).
    #[arg(long, default_value_t = 0.0)]
    trails_from: f32,
    /// Also draw what one agent observes when the run ends (with `--max-steps`: at that step) into this
    /// PNG: one grey panel per image channel, perception on top, communication below.
    #[arg(long)]
    observation: Option<PathBuf>,
    /// The agent whose observation `--observation` draws (workers first, then stations).
    #[arg(long, default_value_t = 0)]
    observe_agent: usize,
    /// Draw the observation with the middle-scale channel (`middle_scale`, docs/training-config.md).
    #[arg(long)]
    middle_scale: bool,
    /// Draw the observation with marked uncovered cells (`mark_uncovered`, docs/training-config.md).
    #[arg(long)]
    mark_uncovered: bool,
    /// Draw a station's observation with the workers' need of charge (`station_sees_need`,
    /// docs/training-config.md).
    #[arg(long)]
    station_sees_need: bool,
    /// Also write a trace of the episode to this CSV: every `--trace-every` steps, one row per agent with
    /// its pose, charge, dock, the action the planner chose, and the next point of its planned path (to
    /// see why a planner stalls or slows).
    #[arg(long)]
    trace: Option<PathBuf>,
    /// Steps between the rows of `--trace` (at least 1).
    #[arg(long, default_value_t = 10)]
    trace_every: u32,
    /// Print the result as one JSON object instead of the lines of text.
    #[arg(long)]
    json: bool,
}

/// The header of `tender run --trace`'s CSV.
const TRACE_HEADER: &str = "step,time,coverage,agent,role,x,y,heading,charge,docked_on,exhausted,linear,angular,next_x,next_y,path_points\n";

/// Appends one row per agent of `world`, about to act with `actions`, to `out` (`tender run --trace`).
fn trace_rows(
    world: &World,
    actions: &[Action],
    paths: &[(usize, Vec<glam::Vec2>)],
    out: &mut String,
) {
    use std::fmt::Write;
    for (agent, &[linear, angular]) in actions.iter().enumerate().take(world.agent_count()) {
        let p = world.position(agent);
        let worker = agent < world.worker_count();
        let role = if worker { "worker" } else { "station" };
        let (charge, docked, exhausted) = if worker {
            (
                format!("{:.4}", world.charge(agent)),
                world
                    .docked_on(agent)
                    .map_or(String::new(), |s| s.to_string()),
                world.is_exhausted(agent).to_string(),
            )
        } else {
            (String::new(), String::new(), String::new())
        };
        let path = paths.iter().find(|(a, _)| *a == agent).map(|(_, v)| v);
        let (next_x, next_y) = path
            .and_then(|v| v.first())
            .map_or((String::new(), String::new()), |q| {
                (format!("{:.3}", q.x), format!("{:.3}", q.y))
            });
        let _ = writeln!(
            out,
            "{},{:.1},{:.6},{agent},{role},{:.3},{:.3},{:.4},{charge},{docked},{exhausted},{linear:.4},{angular:.4},{next_x},{next_y},{}",
            world.steps(),
            world.time(),
            world.coverage(),
            p.x,
            p.y,
            world.heading(agent),
            path.map_or(0, Vec::len),
        );
    }
}

/// What `tender run` measured, as `--json` prints it.
#[derive(Serialize)]
struct RunResult {
    scenario: String,
    planner: String,
    seed: u64,
    energy: &'static str,
    /// `None`: not finished when the episode was truncated.
    t_finish: Option<f32>,
    /// Simulated seconds when the episode ended.
    time: f32,
    coverage: f64,
    recharges: u32,
    collisions: u64,
    waits: u32,
    /// Workers with flat batteries away from a station when the run ended.
    stranded: usize,
    steps: u32,
    coverable_points: u64,
    dropped_points: u64,
    lower_bound_sweep: f64,
    lower_bound_with_recharge: f64,
    /// Why the planner ended the run early, having covered all it could (the rest is beyond it).
    gave_up: Option<String>,
    picture: PathBuf,
    recording: Option<PathBuf>,
}

pub fn run(args: RunArgs) -> Result<()> {
    if args.trace.is_some() && args.trace_every == 0 {
        bail!("--trace-every 0: give at least 1 (steps between trace rows)");
    }
    let scenario = checked_scenario(&args)?;
    let mut planner = args.planner.make(&scenario)?;
    let mode = args.energy.mode();
    let mut world = World::new(scenario, mode);
    world.reset(args.seed);
    if !args.json {
        let map = world.map();
        println!(
            "scenario {}: {} coverable sample points ({:.1} m2), {} dropped as unreachable; {} workers, {} stations, {} interferers",
            world.scenario().name,
            map.coverable_count,
            map.coverable_count as f32 * map.point_area,
            map.dropped_count,
            world.worker_count(),
            world.station_count(),
            world.interferer_count()
        );
    }
    planner.reset(&world);
    let trails_from_step = (args.trails_from / world.scenario().sim.dt).ceil() as u32;
    let mut trails = render::Trails::new(&world, 5);
    let mut recorder = match &args.record {
        Some(path) => Some(recording::Recorder::create(
            path,
            &world,
            &args.planner.planner,
            args.record_every,
            None,
        )?),
        None => None,
    };
    let mut actions: Vec<Action> = vec![[0.0, 0.0]; world.agent_count()];
    let mut gave_up = None;
    let mut trace = args.trace.as_ref().map(|_| String::from(TRACE_HEADER));
    while !world.terminated() && !world.truncated() {
        planner.act(&world, &mut actions);
        if let Some(rows) = trace.as_mut()
            && world.steps().is_multiple_of(args.trace_every)
        {
            trace_rows(&world, &actions, &planner.planned_paths(), rows);
        }
        let result = world.step(&actions);
        if world.steps() == trails_from_step {
            trails.clear();
        }
        trails.record(&world, world.steps() == trails_from_step);
        if let Some(r) = recorder.as_mut() {
            r.record_step(&world, &actions, Some(result.reward), || {
                planner.planned_paths()
            })?;
        }
        if world
            .steps()
            .is_multiple_of(tender_agents::GIVE_UP_CHECK_STEPS)
            && let Some(reason) = planner.give_up(&world)
        {
            gave_up = Some(reason);
            break;
        }
    }
    if world.steps() < trails_from_step {
        trails.clear(); // the run ended before `--trails-from`: no trail to draw
    }
    trails.record(&world, true);
    render::write_png(&world, &trails, &args.out)?;
    if let (Some(path), Some(rows)) = (&args.trace, &trace) {
        crate::write_atomically(path, rows.as_bytes())?;
    }
    if let Some(path) = &args.observation {
        let options = tender_world::ObservationOptions {
            mark_uncovered: args.mark_uncovered,
            middle_scale: args.middle_scale,
            station_sees_need: args.station_sees_need,
        };
        render::write_observation_png(&world, args.observe_agent, options, path)?;
    }
    let recording = recorder.map(|r| r.finish(&world)).transpose()?;
    let bound = tender_world::lower_bound(world.scenario(), world.map());
    let result = RunResult {
        scenario: world.scenario().name.clone(),
        planner: args.planner.planner.clone(),
        seed: args.seed,
        energy: match mode {
            EnergyMode::Hard => "hard",
            EnergyMode::Soft => "soft",
        },
        t_finish: world.t_finish(),
        time: world.time(),
        coverage: world.coverage(),
        recharges: world.total_recharges(),
        collisions: world.total_collisions(),
        waits: planner.waits(),
        stranded: world.stranded_workers(),
        steps: world.steps(),
        coverable_points: world.map().coverable_count,
        dropped_points: world.map().dropped_count,
        lower_bound_sweep: bound.sweep,
        lower_bound_with_recharge: bound.with_recharge,
        gave_up,
        picture: args.out.clone(),
        recording,
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&result)?);
    } else {
        print_result(&result);
    }
    Ok(())
}

/// The scenario to run, with `--max-steps` applied; checks the output paths before any work.
fn checked_scenario(args: &RunArgs) -> Result<Scenario> {
    let mut scenario = Scenario::load(&args.scenario)?;
    if let Some(max) = args.max_steps {
        if max == 0 {
            bail!("--max-steps 0: at least one step is needed");
        }
        // Keep the embedded scenario text consistent with the episode, for recordings.
        scenario.sim.max_steps = max;
        scenario.text = override_max_steps(&scenario.text, max)?;
    }
    if !(args.trails_from.is_finite() && args.trails_from >= 0.0) {
        bail!(
            "--trails-from {}: give simulated seconds, 0 or more",
            args.trails_from
        );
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
    if let Some(path) = &args.observation
        && path
            .extension()
            .is_none_or(|e| !e.eq_ignore_ascii_case("png"))
    {
        bail!(
            "--observation {}: the picture is a PNG; give a path ending in .png",
            path.display()
        );
    }
    let agents = scenario.workers.count + scenario.stations.count;
    if args.observe_agent >= agents {
        bail!(
            "--observe-agent {}: {} has {agents} agents (0-{}: workers first, then stations)",
            args.observe_agent,
            scenario.name,
            agents - 1
        );
    }
    Ok(scenario)
}

fn print_result(r: &RunResult) {
    let t_finish = match (r.t_finish, &r.gave_up) {
        (Some(t), _) => format!("{t:.1} s"),
        (None, Some(_)) => format!(
            "unfinished (infeasible for this planner, ended at {:.1} s)",
            r.time
        ),
        (None, None) => format!("unfinished (truncated at {:.1} s)", r.time),
    };
    println!(
        "planner {} seed {} energy {}: T_finish {t_finish} | coverage {:.2}% | recharges {} | collisions {} | waits {} | steps {} | lower bound {:.1} s (sweep) / {:.1} s (with recharge)",
        r.planner,
        r.seed,
        r.energy,
        r.coverage * 100.0,
        r.recharges,
        r.collisions,
        r.waits,
        r.steps,
        r.lower_bound_sweep,
        r.lower_bound_with_recharge
    );
    if let Some(reason) = &r.gave_up {
        println!("infeasible: {reason}");
    }
    if r.stranded > 0 {
        println!(
            "stranded: {} worker(s) ended with a flat battery away from a station",
            r.stranded
        );
    }
    println!("wrote {}", r.picture.display());
    if let Some(path) = &r.recording {
        println!("recorded {}", path.display());
    }
}

/// The scenario text with `[sim] max_steps` set (every other line kept as it was), so that a recording
/// re-simulates the same truncation.
fn override_max_steps(text: &str, max: u32) -> Result<String> {
    let mut doc: toml_edit::DocumentMut = text
        .parse()
        .context("the scenario's TOML text does not parse")?;
    doc["sim"]["max_steps"] = toml_edit::value(i64::from(max));
    Ok(doc.to_string())
}

#[cfg(test)]
mod tests {
    use super::override_max_steps;
    use tender_world::Scenario;
    use tender_world::scenario::builtin_names;

    #[test]
    fn max_steps_override_changes_only_max_steps() {
        for name in builtin_names() {
            let original = Scenario::load(name).unwrap();
            let text = override_max_steps(&original.text, 123).unwrap();
            let edited = Scenario::from_toml(&text, name).unwrap();
            assert_eq!(edited.sim.max_steps, 123, "{name}");
            // Everything else reads back the same: only the one line changed.
            let changed: Vec<_> = original
                .text
                .lines()
                .zip(text.lines())
                .filter(|(a, b)| a != b)
                .collect();
            assert!(changed.len() <= 1, "{name}: {changed:?}");
            assert_eq!(
                original.text.lines().count(),
                text.lines().count(),
                "{name}"
            );
        }
    }

    #[test]
    fn max_steps_override_adds_a_missing_sim_table() {
        let star = Scenario::load("star").unwrap();
        let without_sim: String = {
            let mut doc: toml_edit::DocumentMut = star.text.parse().unwrap();
            doc.remove("sim");
            doc.to_string()
        };
        let text = override_max_steps(&without_sim, 77).unwrap();
        assert_eq!(
            Scenario::from_toml(&text, "star").unwrap().sim.max_steps,
            77
        );
        assert!(override_max_steps("not = [toml", 5).is_err());
    }
}
