//! `tender gen`: a seeded procedural scenario (`tender_world::generate`) written as a scenario TOML file,
//! with a picture of its layout and starts.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Result, anyhow};
use tender_world::generate::{Kind, Size, generate};
use tender_world::{EnergyMode, Map, World, lower_bound};

fn parse_kind(name: &str) -> Result<Kind, String> {
    Kind::parse(name).ok_or_else(|| {
        let names: Vec<&str> = Kind::ALL.iter().map(|k| k.name()).collect();
        format!("unknown kind `{name}`; kinds: {}", names.join(", "))
    })
}

fn parse_size(name: &str) -> Result<Size, String> {
    Size::parse(name).ok_or_else(|| format!("unknown size `{name}`; sizes: small, medium, large"))
}

#[derive(clap::Args)]
pub struct GenArgs {
    /// Layout family: rooms, lanes, ring, field, random.
    #[arg(long, value_parser = parse_kind)]
    kind: Kind,
    /// Scale of the area (a large field is about 400 x 300 m).
    #[arg(long, value_parser = parse_size, default_value = "small")]
    size: Size,
    /// Seed: the same kind, size and seed give the same file.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Scenario file to write.
    #[arg(long)]
    out: PathBuf,
    /// Also draw the layout and the start poses to this PNG.
    #[arg(long)]
    png: Option<PathBuf>,
}

pub fn run(args: GenArgs) -> Result<()> {
    let scenario = generate(args.kind, args.size, args.seed)?;
    crate::write_atomically(&args.out, scenario.text.as_bytes())?;
    let map = Arc::new(Map::build(&scenario));
    let bound = lower_bound(&scenario, &map);
    println!(
        "wrote {} ({}: {} workers, {} stations, {} interferers, {:.0} m2 coverable, lower bound {:.1} s)",
        args.out.display(),
        scenario.name,
        scenario.workers.count,
        scenario.stations.count,
        scenario.interferers.count,
        map.coverable_count as f64 * map.point_area as f64,
        bound.with_recharge
    );
    if let Some(png) = &args.png {
        let mut world = World::with_map(Arc::new(scenario), map, EnergyMode::Hard);
        world.reset(args.seed);
        let trails = crate::render::Trails::new(&world, 1);
        crate::render::write_png(&world, &trails, png)
            .map_err(|e| anyhow!("{}: cannot draw: {e:#}", png.display()))?;
        println!("wrote {}", png.display());
    }
    Ok(())
}
