//! `tender eval`: every planner on every scenario over several seeds, in parallel, as a markdown table
//! (and optionally a CSV of single runs), with the lower bounds on T_finish beside the results.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;

use tender_world::lower_bound;
use tender_world::scenario::builtin_names;
use tender_world::{Action, EnergyMode, Map, Scenario, World};

#[derive(clap::Args)]
pub struct EvalArgs {
    /// Test cases (comma separated names or TOML paths), or `all`.
    #[arg(long, default_value = "all")]
    scenarios: String,
    /// Planners (comma separated: greedy, mobile-bcd, static-mstc, mobile-mstc, learned), or `all` (every
    /// heuristic and baseline, plus `learned` on scenarios that have a shipped policy).
    #[arg(long, default_value = "all")]
    planners: String,
    /// Policy file for `learned` (default: the shipped `policies/<scenario>.tck` of each scenario).
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Seeds 0..N per scenario and planner.
    #[arg(long, default_value_t = 10)]
    seeds: u64,
    /// Also write one CSV row per run to this file.
    #[arg(long)]
    csv: Option<PathBuf>,
}

struct Run {
    scenario: usize,
    planner: usize,
    seed: u64,
    t_finish: Option<f32>,
    coverage: f64,
    collisions: u64,
    waits: u32,
    recharges: u32,
}

fn run_one(
    scenario: &Arc<Scenario>,
    map: &Arc<Map>,
    planner: &str,
    checkpoint: Option<&std::path::Path>,
    seed: u64,
) -> Result<(Option<f32>, f64, u64, u32, u32)> {
    let mut world = World::with_map(Arc::clone(scenario), Arc::clone(map), EnergyMode::Hard);
    world.reset(seed);
    let checkpoint = checkpoint.filter(|_| planner == "learned");
    let mut planner = crate::planners::make(planner, checkpoint, scenario)?;
    planner.reset(&world);
    let mut actions: Vec<Action> = vec![[0.0, 0.0]; world.agent_count()];
    while !world.terminated() && !world.truncated() {
        planner.act(&world, &mut actions);
        world.step(&actions);
    }
    Ok((
        world.t_finish(),
        world.coverage(),
        world.total_collisions(),
        planner.waits(),
        world.total_recharges(),
    ))
}

fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

pub fn eval(args: EvalArgs) -> Result<()> {
    let scenario_names: Vec<String> = if args.scenarios == "all" {
        builtin_names().map(str::to_string).collect()
    } else {
        args.scenarios
            .split(',')
            .map(|s| s.trim().to_string())
            .collect()
    };
    let all = args.planners == "all";
    let planner_names: Vec<String> = if all {
        crate::planners::names()
            .iter()
            .map(|s| s.to_string())
            .collect()
    } else {
        args.planners
            .split(',')
            .map(|s| s.trim().to_string())
            .collect()
    };
    for p in &planner_names {
        if !crate::planners::names().contains(&p.as_str()) {
            bail!(
                "--planners: unknown planner `{p}`; available: {}",
                crate::planners::names().join(", ")
            );
        }
    }
    if args.seeds == 0 {
        bail!("--seeds 0: at least one seed is needed");
    }
    let mut loaded = Vec::new();
    for name in &scenario_names {
        let scenario = Scenario::load(name)?;
        let map = Arc::new(Map::build(&scenario));
        loaded.push((Arc::new(scenario), map));
    }
    // `learned` runs where a policy exists: the given checkpoint, or the scenario's shipped one. With
    // `all`, scenarios without a shipped policy skip it; named explicitly, a missing policy is an error.
    let mut skip = vec![vec![false; planner_names.len()]; loaded.len()];
    for (s, (scenario, _)) in loaded.iter().enumerate() {
        for (p, name) in planner_names.iter().enumerate() {
            if name == "learned" {
                match crate::planners::make(name, args.checkpoint.as_deref(), scenario) {
                    Ok(_) => {}
                    Err(_) if all => skip[s][p] = true,
                    Err(e) => {
                        return Err(e.context(format!("--planners learned on {}", scenario.name)));
                    }
                }
            }
        }
    }
    let jobs: Vec<(usize, usize, u64)> = (0..loaded.len())
        .flat_map(|s| {
            (0..planner_names.len())
                .flat_map(move |p| (0..args.seeds).map(move |seed| (s, p, seed)))
        })
        .filter(|&(s, p, _)| !skip[s][p])
        .collect();
    let bar = ProgressBar::new(jobs.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} runs {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    let runs: Vec<Result<Run>> = jobs
        .par_iter()
        .map(|&(s, p, seed)| {
            let (scenario, map) = &loaded[s];
            let (t_finish, coverage, collisions, waits, recharges) = run_one(
                scenario,
                map,
                &planner_names[p],
                args.checkpoint.as_deref(),
                seed,
            )?;
            bar.inc(1);
            Ok(Run {
                scenario: s,
                planner: p,
                seed,
                t_finish,
                coverage,
                collisions,
                waits,
                recharges,
            })
        })
        .collect();
    bar.finish_and_clear();
    let runs: Vec<Run> = runs.into_iter().collect::<Result<_>>()?;

    println!(
        "| scenario | planner | T_finish mean (s) | std (s) | finished | coverage % | collisions | waits | T_finish / LB | LB sweep (s) | LB with recharge (s) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for (s, (scenario, map)) in loaded.iter().enumerate() {
        let lb = lower_bound(scenario, map);
        for (p, planner) in planner_names.iter().enumerate() {
            if skip[s][p] {
                continue;
            }
            let mine: Vec<&Run> = runs
                .iter()
                .filter(|r| r.scenario == s && r.planner == p)
                .collect();
            let finished: Vec<f64> = mine
                .iter()
                .filter_map(|r| r.t_finish.map(f64::from))
                .collect();
            let (mean, std) = if finished.is_empty() {
                (f64::NAN, f64::NAN)
            } else {
                mean_std(&finished)
            };
            let coverage = mine.iter().map(|r| r.coverage).sum::<f64>() / mine.len() as f64 * 100.0;
            let collisions =
                mine.iter().map(|r| r.collisions as f64).sum::<f64>() / mine.len() as f64;
            let waits = mine.iter().map(|r| r.waits as f64).sum::<f64>() / mine.len() as f64;
            println!(
                "| {} | {planner} | {} | {} | {}/{} | {coverage:.2} | {collisions:.1} | {waits:.1} | {} | {:.1} | {:.1} |",
                scenario.name,
                if mean.is_nan() {
                    "-".to_string()
                } else {
                    format!("{mean:.1}")
                },
                if std.is_nan() {
                    "-".to_string()
                } else {
                    format!("{std:.1}")
                },
                finished.len(),
                mine.len(),
                if mean.is_nan() {
                    "-".to_string()
                } else {
                    format!("{:.2}", mean / lb.with_recharge)
                },
                lb.sweep,
                lb.with_recharge
            );
        }
    }
    if let Some(path) = &args.csv {
        let mut text =
            String::from("scenario,planner,seed,t_finish,coverage,collisions,waits,recharges\n");
        for r in &runs {
            let _ = writeln!(
                text,
                "{},{},{},{},{:.6},{},{},{}",
                loaded[r.scenario].0.name,
                planner_names[r.planner],
                r.seed,
                r.t_finish.map_or(String::new(), |t| format!("{t:.1}")),
                r.coverage,
                r.collisions,
                r.waits,
                r.recharges
            );
        }
        crate::write_atomically(path, text.as_bytes())?;
        println!("\nwrote {} ({} runs)", path.display(), runs.len());
    }
    Ok(())
}
