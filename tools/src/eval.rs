//! `tender eval`: every planner on every scenario over several seeds, in parallel, as a markdown table
//! (and optionally a CSV of single runs), with the lower bounds on T_finish beside the results.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde::Serialize;

use tender_agents::GIVE_UP_CHECK_STEPS;
use tender_world::generate::{Kind, Size, generate};
use tender_world::lower_bound;
use tender_world::scenario::builtin_names;
use tender_world::{Action, EnergyMode, Map, Scenario, World};

#[derive(clap::Args)]
pub struct EvalArgs {
    /// Test cases (comma separated names or TOML paths), or `all`.
    #[arg(long, default_value = "all", conflicts_with = "generated")]
    scenarios: String,
    /// Instead of `--scenarios`: the robustness suite, N generated scenarios (`tender gen`): kinds in turn
    /// (rooms, lanes, ring, field, random), every third round of them medium-sized, the others small. Runs
    /// that make no coverage progress for `--stall-seconds` end as stalled (a deadlock), and the table gains
    /// one summary row per planner.
    #[arg(long)]
    generated: Option<u64>,
    /// With `--generated`: simulated seconds without new coverage after which a run counts as stalled.
    #[arg(long, default_value_t = 600.0)]
    stall_seconds: f32,
    /// Planners (comma separated: greedy, mobile-bcd, static-mstc, mobile-mstc, learned, or a mixed team
    /// WORKERS/STATIONS such as `learned/greedy`), or `all` (every
    /// heuristic and baseline, plus `learned` on scenarios that have a shipped policy).
    #[arg(long, default_value = "all")]
    planners: String,
    /// Policy file for `learned` (default: the shipped `policies/<scenario>.tck` of each scenario).
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Seeds per scenario and planner: world seeds `--first-seed` onwards (0..N by default, the test seeds).
    #[arg(long, default_value_t = 10)]
    seeds: u64,
    /// World seed of the first run (e.g. 2000: `tender select`'s seeds, to tune on episodes apart from the
    /// test seeds 0-9).
    #[arg(long, default_value_t = 0)]
    first_seed: u64,
    /// Also write one CSV row per run to this file.
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Print the results as one JSON object (`rows`: the table, `runs`: every run) instead of the table.
    #[arg(long)]
    json: bool,
}

/// One episode's result.
#[derive(Serialize)]
struct Run {
    /// Indices of the scenario and the planner in this evaluation.
    #[serde(skip)]
    pair: (usize, usize),
    scenario: String,
    planner: String,
    seed: u64,
    /// `None`: not finished within the scenario's `max_steps`.
    t_finish: Option<f32>,
    coverage: f64,
    collisions: u64,
    waits: u32,
    recharges: u32,
    /// Workers with flat batteries away from a station when the run ended.
    stranded: usize,
    /// How the run ended.
    outcome: Outcome,
    /// Why the planner gave up (outcome `infeasible`).
    reason: Option<String>,
    /// T_finish over the scenario's lower bound (with recharge), when finished.
    #[serde(skip)]
    over_bound: Option<f64>,
}

/// How a run ended.
#[derive(Serialize, Clone, Copy, PartialEq, Eq, Debug)]
#[serde(rename_all = "snake_case")]
enum Outcome {
    /// Everything covered.
    Finished,
    /// The planner stated that the rest is beyond it, after covering what it could.
    Infeasible,
    /// No new coverage for the stall limit (only with `--generated`): a deadlock.
    Stalled,
    /// The scenario's `max_steps` ran out.
    OutOfTime,
}

impl Outcome {
    fn name(self) -> &'static str {
        match self {
            Outcome::Finished => "finished",
            Outcome::Infeasible => "infeasible",
            Outcome::Stalled => "stalled",
            Outcome::OutOfTime => "out_of_time",
        }
    }
}

/// One row of the table: a planner on a scenario over every seed.
#[derive(Serialize)]
struct Row {
    scenario: String,
    planner: String,
    episodes: usize,
    finished: usize,
    /// Mean and standard deviation of T_finish over the finished episodes (seconds).
    t_finish_mean: Option<f64>,
    t_finish_std: Option<f64>,
    coverage_percent: f64,
    collisions_mean: f64,
    waits_mean: f64,
    /// `t_finish_mean` over the larger lower bound.
    t_finish_over_lower_bound: Option<f64>,
    lower_bound_sweep: f64,
    lower_bound_with_recharge: f64,
}

/// A scenario with its map, built once for every run on it.
type Loaded = (Arc<Scenario>, Arc<Map>);

fn run_one(
    pair: (usize, usize),
    (scenario, map): &Loaded,
    planner_name: &str,
    checkpoint: Option<&std::path::Path>,
    seed: u64,
    stall_steps: Option<u32>,
) -> Result<Run> {
    let mut world = World::with_map(Arc::clone(scenario), Arc::clone(map), EnergyMode::Hard);
    world.reset(seed);
    let checkpoint = checkpoint.filter(|_| crate::planners::uses_learned(planner_name));
    let mut planner = crate::planners::make(planner_name, checkpoint, scenario)?;
    planner.reset(&world);
    let mut actions: Vec<Action> = vec![[0.0, 0.0]; world.agent_count()];
    let mut best_coverage = world.coverage();
    let mut steps_without_progress = 0u32;
    let mut stalled = false;
    let mut reason = None;
    while !world.terminated() && !world.truncated() {
        planner.act(&world, &mut actions);
        world.step(&actions);
        if world.steps().is_multiple_of(GIVE_UP_CHECK_STEPS)
            && let Some(why) = planner.give_up(&world)
        {
            reason = Some(why);
            break;
        }
        if let Some(limit) = stall_steps {
            if world.coverage() > best_coverage {
                best_coverage = world.coverage();
                steps_without_progress = 0;
            } else {
                steps_without_progress += 1;
                if steps_without_progress >= limit {
                    stalled = true;
                    break;
                }
            }
        }
    }
    let bound = lower_bound(scenario, map).with_recharge;
    Ok(Run {
        pair,
        scenario: scenario.name.clone(),
        planner: planner_name.to_string(),
        seed,
        t_finish: world.t_finish(),
        coverage: world.coverage(),
        collisions: world.total_collisions(),
        waits: planner.waits(),
        recharges: world.total_recharges(),
        stranded: world.stranded_workers(),
        outcome: if world.t_finish().is_some() {
            Outcome::Finished
        } else if reason.is_some() {
            Outcome::Infeasible
        } else if stalled {
            Outcome::Stalled
        } else {
            Outcome::OutOfTime
        },
        reason,
        over_bound: world.t_finish().map(|t| f64::from(t) / bound),
    })
}

fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

/// A comma-separated list, or every name for `all`.
fn names(list: &str, all: impl Fn() -> Vec<String>) -> Vec<String> {
    if list == "all" {
        all()
    } else {
        list.split(',').map(|s| s.trim().to_string()).collect()
    }
}

pub fn eval(args: EvalArgs) -> Result<()> {
    let scenario_names = names(&args.scenarios, || {
        builtin_names().map(str::to_string).collect()
    });
    let all_planners = args.planners == "all";
    let planner_names = names(&args.planners, || {
        crate::planners::names()
            .iter()
            .map(|s| s.to_string())
            .collect()
    });
    for p in &planner_names {
        crate::planners::check_spec(p).map_err(|e| anyhow::anyhow!("--planners: {e:#}"))?;
    }
    if args.seeds == 0 {
        bail!("--seeds 0: at least one seed is needed");
    }
    let mut loaded: Vec<Loaded> = Vec::new();
    match args.generated {
        Some(0) => bail!("--generated 0: at least one scenario is needed"),
        Some(count) => {
            for i in 0..count {
                let (kind, size, seed) = suite_member(i);
                let scenario = generate(kind, size, seed)?;
                let map = Arc::new(Map::build(&scenario));
                loaded.push((Arc::new(scenario), map));
            }
        }
        None => {
            for name in &scenario_names {
                let scenario = Scenario::load(name)?;
                let map = Arc::new(Map::build(&scenario));
                loaded.push((Arc::new(scenario), map));
            }
        }
    }
    let pairs = planned_pairs(&loaded, &planner_names, all_planners, &args)?;
    let runs = run_all(&loaded, &planner_names, &pairs, &args)?;
    let rows = summarize(&loaded, &planner_names, &pairs, &runs);
    if args.json {
        // Serialized directly (not through `serde_json::Value`), so f32 figures print as short as they are.
        #[derive(Serialize)]
        struct Output<'a> {
            rows: &'a [Row],
            runs: &'a [Run],
        }
        let output = Output {
            rows: &rows,
            runs: &runs,
        };
        println!("{}", serde_json::to_string_pretty(&output)?);
    } else {
        print_table(&rows);
        if args.generated.is_some() {
            println!();
            print_suite_summary(&planner_names, &runs);
        }
    }
    if let Some(path) = &args.csv {
        write_csv(path, &runs)?;
        if !args.json {
            println!("\nwrote {} ({} runs)", path.display(), runs.len());
        }
    }
    Ok(())
}

/// The (scenario, planner) index pairs that run. `learned` runs where a policy exists: the given checkpoint,
/// or the scenario's shipped one. With `all`, scenarios without a shipped policy skip it; named explicitly, a
/// missing policy is an error.
fn planned_pairs(
    loaded: &[Loaded],
    planner_names: &[String],
    all_planners: bool,
    args: &EvalArgs,
) -> Result<Vec<(usize, usize)>> {
    let mut pairs = Vec::new();
    for (s, (scenario, _)) in loaded.iter().enumerate() {
        for (p, name) in planner_names.iter().enumerate() {
            if crate::planners::uses_learned(name) {
                match crate::planners::make(name, args.checkpoint.as_deref(), scenario) {
                    Ok(_) => {}
                    Err(_) if all_planners => continue,
                    Err(e) => {
                        return Err(e.context(format!("--planners {name} on {}", scenario.name)));
                    }
                }
            }
            pairs.push((s, p));
        }
    }
    Ok(pairs)
}

/// Every run of every pair and seed, in parallel, with a progress bar.
fn run_all(
    loaded: &[Loaded],
    planner_names: &[String],
    pairs: &[(usize, usize)],
    args: &EvalArgs,
) -> Result<Vec<Run>> {
    let jobs: Vec<(usize, usize, u64)> = pairs
        .iter()
        .flat_map(|&(s, p)| {
            (args.first_seed..args.first_seed.saturating_add(args.seeds))
                .map(move |seed| (s, p, seed))
        })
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
            let (scenario, _) = &loaded[s];
            let stall_steps = args
                .generated
                .map(|_| (args.stall_seconds / scenario.sim.dt).ceil().max(1.0) as u32);
            let run = run_one(
                (s, p),
                &loaded[s],
                &planner_names[p],
                args.checkpoint.as_deref(),
                seed,
                stall_steps,
            );
            bar.inc(1);
            run
        })
        .collect();
    bar.finish_and_clear();
    runs.into_iter().collect()
}

/// One row per pair, in the order of the pairs.
fn summarize(
    loaded: &[Loaded],
    planner_names: &[String],
    pairs: &[(usize, usize)],
    runs: &[Run],
) -> Vec<Row> {
    pairs
        .iter()
        .map(|&(s, p)| {
            let (scenario, map) = &loaded[s];
            let lb = lower_bound(scenario, map);
            let planner = &planner_names[p];
            let mine: Vec<&Run> = runs.iter().filter(|r| r.pair == (s, p)).collect();
            let finished: Vec<f64> = mine
                .iter()
                .filter_map(|r| r.t_finish.map(f64::from))
                .collect();
            let (mean, std) = if finished.is_empty() {
                (None, None)
            } else {
                let (mean, std) = mean_std(&finished);
                (Some(mean), Some(std))
            };
            let average = |f: &dyn Fn(&Run) -> f64| {
                mine.iter().map(|r| f(r)).sum::<f64>() / mine.len() as f64
            };
            Row {
                scenario: scenario.name.clone(),
                planner: planner.clone(),
                episodes: mine.len(),
                finished: finished.len(),
                t_finish_mean: mean,
                t_finish_std: std,
                coverage_percent: average(&|r| r.coverage) * 100.0,
                collisions_mean: average(&|r| r.collisions as f64),
                waits_mean: average(&|r| f64::from(r.waits)),
                t_finish_over_lower_bound: mean.map(|m| m / lb.with_recharge),
                lower_bound_sweep: lb.sweep,
                lower_bound_with_recharge: lb.with_recharge,
            }
        })
        .collect()
}

fn print_table(rows: &[Row]) {
    let or_dash =
        |v: Option<f64>, digits: usize| v.map_or("-".to_string(), |v| format!("{v:.digits$}"));
    println!(
        "| scenario | planner | T_finish mean (s) | std (s) | finished | coverage % | collisions | waits | T_finish / LB | LB sweep (s) | LB with recharge (s) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for r in rows {
        println!(
            "| {} | {} | {} | {} | {}/{} | {:.2} | {:.1} | {:.1} | {} | {:.1} | {:.1} |",
            r.scenario,
            r.planner,
            or_dash(r.t_finish_mean, 1),
            or_dash(r.t_finish_std, 1),
            r.finished,
            r.episodes,
            r.coverage_percent,
            r.collisions_mean,
            r.waits_mean,
            or_dash(r.t_finish_over_lower_bound, 2),
            r.lower_bound_sweep,
            r.lower_bound_with_recharge
        );
    }
}

/// Member `i` of the robustness suite: the kinds in turn, every third round medium-sized, the seed the
/// round number (so `--generated 10` is the first ten of `--generated 50`).
fn suite_member(i: u64) -> (Kind, Size, u64) {
    let kinds = Kind::ALL.len() as u64;
    let round = i / kinds;
    let size = if round % 3 == 2 {
        Size::Medium
    } else {
        Size::Small
    };
    (Kind::ALL[(i % kinds) as usize], size, round)
}

/// One row per planner over the whole suite: finished, infeasible (with the planner's reasons below the
/// table), stalled (deadlocks) and out of time; and the runs that ended with workers stranded (flat
/// batteries away from a station).
fn print_suite_summary(planner_names: &[String], runs: &[Run]) {
    println!(
        "| planner | runs | finished | mean T_finish / LB | infeasible (stated) | stalled (no coverage progress) | out of time | mean coverage % | worst coverage % | runs with stranded workers (workers) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    let mut reasons = Vec::new();
    for (p, name) in planner_names.iter().enumerate() {
        let mine: Vec<&Run> = runs.iter().filter(|r| r.pair.1 == p).collect();
        if mine.is_empty() {
            continue;
        }
        let ratios: Vec<f64> = mine.iter().filter_map(|r| r.over_bound).collect();
        let count = |o: Outcome| mine.iter().filter(|r| r.outcome == o).count();
        let coverages: Vec<f64> = mine.iter().map(|r| r.coverage * 100.0).collect();
        let mean_ratio = if ratios.is_empty() {
            "-".to_string()
        } else {
            format!("{:.2}", ratios.iter().sum::<f64>() / ratios.len() as f64)
        };
        let stranded: usize = mine.iter().map(|r| r.stranded).sum();
        let stranded_runs = mine.iter().filter(|r| r.stranded > 0).count();
        println!(
            "| {name} | {} | {} | {mean_ratio} | {} | {} | {} | {:.2} | {:.2} | {stranded_runs} ({stranded}) |",
            mine.len(),
            count(Outcome::Finished),
            count(Outcome::Infeasible),
            count(Outcome::Stalled),
            count(Outcome::OutOfTime),
            coverages.iter().sum::<f64>() / coverages.len() as f64,
            coverages.iter().copied().fold(f64::MAX, f64::min),
        );
        for r in mine.iter().filter(|r| r.outcome == Outcome::Infeasible) {
            reasons.push(format!(
                "- {} on {} (covered {:.2}%): {}",
                name,
                r.scenario,
                r.coverage * 100.0,
                r.reason.as_deref().unwrap_or("")
            ));
        }
    }
    if !reasons.is_empty() {
        println!(
            "\nInfeasible, as the planners stated:\n{}",
            reasons.join("\n")
        );
    }
}

fn write_csv(path: &std::path::Path, runs: &[Run]) -> Result<()> {
    let mut text = String::from(
        "scenario,planner,seed,t_finish,coverage,collisions,waits,recharges,outcome,stranded\n",
    );
    for r in runs {
        let _ = writeln!(
            text,
            "{},{},{},{},{:.6},{},{},{},{},{}",
            r.scenario,
            r.planner,
            r.seed,
            r.t_finish.map_or(String::new(), |t| format!("{t:.1}")),
            r.coverage,
            r.collisions,
            r.waits,
            r.recharges,
            r.outcome.name(),
            r.stranded
        );
    }
    crate::write_atomically(path, text.as_bytes())
}
