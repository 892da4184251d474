//! `tender bench planners`: how the planners' cost grows with the area. Generated open fields
//! (`tender gen --kind field`) of growing size, each planner on one thread: the time of `reset` (planning)
//! and the world steps per second of the first simulated seconds (acting, the world's own step included).

use std::sync::Arc;
use std::time::Instant;

use anyhow::{Result, bail};
use serde_json::json;
use tender_agents::{PLANNER_NAMES, planner_by_name};
use tender_world::generate::{Kind, Size, generate};
use tender_world::{Action, EnergyMode, Map, World};

use super::{Column, Report, column};

#[derive(clap::Args)]
pub struct PlannersBenchArgs {
    /// Simulated seconds to act for, per planner and field.
    #[arg(long, default_value_t = 100.0)]
    seconds: f32,
    /// Field sizes (comma separated: small, medium, large; a large field is about 400 x 300 m).
    #[arg(long, default_value = "small,medium,large")]
    sizes: String,
    /// Planners (comma separated).
    #[arg(long, default_value = "greedy,mobile-bcd,static-mstc,mobile-mstc")]
    planners: String,
    /// Seed of the generated fields.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print one JSON object (the tables as arrays of rows) instead of markdown.
    #[arg(long)]
    json: bool,
}

const COLUMNS: &[Column] = &[
    column("field", "field", 0),
    column("area_m2", "coverable m2", 0),
    column("workers", "workers", 0),
    column("stations", "stations", 0),
    column("planner", "planner", 0),
    column("reset_ms", "reset (ms)", 1),
    column("steps_per_second", "world steps/s", 0),
    column("coverage_percent", "covered %", 2),
];

pub fn run(args: PlannersBenchArgs) -> Result<()> {
    if !(args.seconds.is_finite() && args.seconds > 0.0) {
        bail!("--seconds {}: must be a positive number", args.seconds);
    }
    let mut sizes = Vec::new();
    for name in args.sizes.split(',').map(str::trim) {
        match Size::parse(name) {
            Some(size) => sizes.push(size),
            None => bail!("--sizes: unknown size `{name}`; sizes: small, medium, large"),
        }
    }
    let planners: Vec<&str> = args.planners.split(',').map(str::trim).collect();
    for p in &planners {
        if !PLANNER_NAMES.contains(p) {
            bail!(
                "--planners: unknown planner `{p}`; available: {}",
                PLANNER_NAMES.join(", ")
            );
        }
    }
    let mut report = Report::new(
        args.json,
        format!(
            "tender bench planners: generated fields (seed {}), {} simulated seconds per planner, one thread",
            args.seed, args.seconds
        ),
    );
    report.table("planners", None, COLUMNS);
    for size in sizes {
        let scenario = Arc::new(generate(Kind::Field, size, args.seed)?);
        let map = Arc::new(Map::build(&scenario));
        let area = map.coverable_count as f64 * map.point_area as f64;
        let steps = (args.seconds / scenario.sim.dt).ceil() as u32;
        for &name in &planners {
            let mut world =
                World::with_map(Arc::clone(&scenario), Arc::clone(&map), EnergyMode::Hard);
            world.reset(0);
            let mut planner = planner_by_name(name).map_err(anyhow::Error::msg)?;
            let start = Instant::now();
            planner.reset(&world);
            let reset = start.elapsed().as_secs_f64();
            let mut actions: Vec<Action> = vec![[0.0, 0.0]; world.agent_count()];
            let start = Instant::now();
            let mut done = 0u32;
            while done < steps && !world.terminated() && !world.truncated() {
                planner.act(&world, &mut actions);
                world.step(&actions);
                done += 1;
            }
            let rate = done as f64 / start.elapsed().as_secs_f64();
            report.row(&[
                json!(size.name()),
                json!(area),
                json!(scenario.workers.count),
                json!(scenario.stations.count),
                json!(name),
                json!(reset * 1000.0),
                json!(rate),
                json!(world.coverage() * 100.0),
            ]);
        }
    }
    report.finish()
}
