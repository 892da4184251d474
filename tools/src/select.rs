//! `tender select`: rank policy files by an evaluation on episodes of their own, and copy the best.
//!
//! Training picks `best.tck` on its few evaluation episodes (world seeds 1000, 1001, ...), and policies
//! this close in quality are ranked differently by two episodes than by ten (`docs/learning.md`). With
//! `tender train --keep-policies` every evaluated policy is kept; this command evaluates each on more
//! episodes, on seeds apart from both the training evaluations and the test seeds 0-9 that `tender eval`
//! reports, so that the pick and the reported result do not share episodes. The best policy finishes the
//! most episodes, then has the earliest mean T_finish, then covers the most.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use tender_trainer::LearnedPlanner;
use tender_trainer::checkpoint::Checkpoint;
use tender_trainer::planner::{evaluate_planner, load_actors};
use tender_world::Scenario;

use crate::train::summarize;

/// First world seed of the selection episodes: apart from the test seeds 0.. and training's 1000...
pub const SELECTION_FIRST_SEED: u64 = 2000;

#[derive(clap::Args)]
pub struct SelectArgs {
    /// Policy files, or folders of them (every `*.tck` inside, e.g. a stage's `policies/` written by
    /// `tender train --keep-policies`).
    #[arg(required = true)]
    policies: Vec<PathBuf>,
    /// Scenario to evaluate on (test-case name or TOML path; default: the one the policies were trained on).
    #[arg(long)]
    scenario: Option<String>,
    /// Episodes per policy.
    #[arg(long, default_value_t = 10)]
    seeds: u64,
    /// World seed of the first episode (the others follow).
    #[arg(long, default_value_t = SELECTION_FIRST_SEED)]
    first_seed: u64,
    /// Copy the best policy to this file.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Also write one CSV row per policy to this file.
    #[arg(long)]
    csv: Option<PathBuf>,
    /// How each policy plays: `learned` (the team as it is), or `learned+mop-up[:SECONDS:AREA]` (with
    /// greedy's mop-up after it: `--planner` of `tender run`), to pick a sweep for the mop-up.
    #[arg(long, default_value = "learned")]
    planner: String,
}

/// One policy's result.
struct Ranked {
    path: PathBuf,
    agent_steps: u64,
    t_finish: Option<f32>,
    finished: f32,
    coverage: f64,
}

/// The `*.tck` files of `paths` (folders listed, files kept), in name order per folder.
fn policy_files(paths: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    for path in paths {
        if path.is_dir() {
            let mut inside: Vec<PathBuf> = std::fs::read_dir(path)
                .with_context(|| format!("{}: cannot list the folder", path.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "tck"))
                .collect();
            if inside.is_empty() {
                bail!("{}: the folder holds no .tck policy files", path.display());
            }
            inside.sort();
            files.extend(inside);
        } else if path.exists() {
            files.push(path.clone());
        } else {
            bail!("{}: no such policy file or folder", path.display());
        }
    }
    Ok(files)
}

pub fn run(args: SelectArgs) -> Result<()> {
    if args.seeds == 0 {
        bail!("--seeds 0: evaluate at least one episode per policy");
    }
    let mop_up = crate::planners::learned_mop_up(&args.planner)
        .map_err(|e| anyhow::anyhow!("--planner: {e:#}"))?;
    let files = policy_files(&args.policies)?;
    let seeds: Vec<u64> = (args.first_seed..args.first_seed.saturating_add(args.seeds)).collect();
    let mut scenario: Option<Scenario> = match &args.scenario {
        Some(s) => Some(Scenario::load(s)?),
        None => None,
    };
    let bar = ProgressBar::new(files.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} policies {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    let mut ranked = Vec::with_capacity(files.len());
    for path in &files {
        let checkpoint = Checkpoint::read(path).with_context(|| path.display().to_string())?;
        let trained_on = &checkpoint.header.scenario;
        let scenario = match &mut scenario {
            Some(s) => s,
            None => scenario.insert(Scenario::load(trained_on).with_context(|| {
                format!(
                    "{}: trained on scenario `{trained_on}`, which is not a test case; give it with --scenario",
                    path.display()
                )
            })?),
        };
        let actors = load_actors(&checkpoint)
            .with_context(|| format!("{}: no MA-POCA actors", path.display()))?;
        let acting = checkpoint.header.acting();
        let name = scenario.name.clone();
        let make = || {
            let team = LearnedPlanner::new(actors.clone(), acting, name.clone());
            crate::planners::with_mop_up(Box::new(team), mop_up)
        };
        let outcomes = evaluate_planner(make, scenario, &seeds);
        let (t_finish, finished, coverage) = summarize(&outcomes);
        ranked.push(Ranked {
            path: path.clone(),
            agent_steps: checkpoint.header.agent_steps,
            t_finish,
            finished,
            coverage,
        });
        bar.inc(1);
        if bar.is_hidden() {
            // No terminal (a log file): one line per policy instead of the bar.
            println!(
                "{}: {:.0}% finished, mean T_finish {}, {:.3}% covered",
                path.display(),
                finished * 100.0,
                t_finish.map_or("-".into(), |t| format!("{t:.1} s")),
                coverage * 100.0
            );
        }
        bar.set_message(format!(
            "| last: {:.0}% finished, {:.2}% covered",
            finished * 100.0,
            coverage * 100.0
        ));
    }
    bar.finish_and_clear();
    if let Some(csv) = &args.csv {
        let mut text = String::from("policy,agent_steps,seeds,finished,t_finish_mean,coverage\n");
        for r in &ranked {
            text.push_str(&format!(
                "{},{},{},{},{},{}\n",
                r.path.display(),
                r.agent_steps,
                seeds.len(),
                r.finished,
                r.t_finish.map_or(String::new(), |t| t.to_string()),
                r.coverage
            ));
        }
        crate::write_atomically(csv, text.as_bytes())?;
    }
    // More episodes finished first, then the earlier mean T_finish, then more coverage; ties keep the
    // earlier policy. (Training's rule, `eval_score`, ranks runs that do not all finish by coverage alone:
    // on two episodes that is all there is, on twenty the finished share says more.)
    let mut order: Vec<usize> = (0..ranked.len()).collect();
    order.sort_by(|&a, &b| {
        let (x, y) = (&ranked[a], &ranked[b]);
        y.finished
            .total_cmp(&x.finished)
            .then(
                x.t_finish
                    .unwrap_or(f32::INFINITY)
                    .total_cmp(&y.t_finish.unwrap_or(f32::INFINITY)),
            )
            .then(y.coverage.total_cmp(&x.coverage))
    });
    println!(
        "{} policies as `{}`, world seeds {}..{} (best first: most episodes finished, then mean T_finish, then coverage)",
        ranked.len(),
        args.planner,
        seeds[0],
        seeds[seeds.len() - 1]
    );
    println!("| rank | policy | agent decisions | finished | mean T_finish (s) | coverage % |");
    println!("|---|---|---|---|---|---|");
    for (rank, &i) in order.iter().enumerate().take(10) {
        let r = &ranked[i];
        println!(
            "| {} | {} | {} | {:.0}% | {} | {:.3} |",
            rank + 1,
            r.path.display(),
            r.agent_steps,
            r.finished * 100.0,
            r.t_finish.map_or("-".into(), |t| format!("{t:.1}")),
            r.coverage * 100.0
        );
    }
    let best = &ranked[order[0]];
    if let Some(out) = &args.out {
        copy_policy(&best.path, out)?;
        println!("best: {} -> {}", best.path.display(), out.display());
    } else {
        println!("best: {}", best.path.display());
    }
    Ok(())
}

fn copy_policy(from: &Path, to: &Path) -> Result<()> {
    let bytes = std::fs::read(from).with_context(|| format!("{}: cannot read", from.display()))?;
    crate::write_atomically(to, &bytes)
}
