//! Planner construction for the CLI: the named heuristics and baselines, and `learned` (trained actors from
//! a policy file; by default the one shipped for the scenario in `policies/`).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use tender_agents::mixed::MixedTeam;
use tender_agents::mop_up::{MOP_UP_SUFFIX, MopUp, MopUpRule};
use tender_agents::{PLANNER_NAMES, Planner, planner_by_name};
use tender_trainer::LearnedPlanner;
use tender_world::Scenario;

/// `--planner` and `--checkpoint`, flattened into every subcommand that runs one planner, so that the flags
/// and their rule are the same everywhere.
#[derive(clap::Args, Clone, Debug)]
pub struct PlannerArgs {
    /// Planner: greedy, mobile-bcd, static-mstc, mobile-mstc, learned; or a mixed team, `WORKERS/STATIONS`
    /// (e.g. `learned/greedy`: the learned workers with greedy's stations); either with `+mop-up` (e.g.
    /// `learned+mop-up`): a worker that stops finding new ground (less than 20 m² in 40 s of being free)
    /// follows greedy's mop-up from then on; `+mop-up:SECONDS:AREA` for another rule.
    #[arg(long, default_value = "greedy")]
    pub planner: String,
    /// Policy file for `--planner learned` (default: the shipped `policies/<scenario>.tck` of the scenario).
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
}

impl PlannerArgs {
    /// The planner for `scenario`, or an error naming the flag.
    pub fn make(&self, scenario: &Scenario) -> Result<Box<dyn Planner>> {
        make(&self.planner, self.checkpoint.as_deref(), scenario)
            .map_err(|e| anyhow::anyhow!("--planner: {e:#}"))
    }

    /// Checks what can be checked before the scenario is known: the name, and `--checkpoint` only with
    /// `learned`.
    pub fn check_name(&self) -> Result<()> {
        check_spec(&self.planner).map_err(|e| anyhow::anyhow!("--planner: {e:#}"))?;
        if self.checkpoint.is_some() && !uses_learned(&self.planner) {
            bail!(
                "--checkpoint is only for `--planner learned` (got `{}`)",
                self.planner
            );
        }
        Ok(())
    }
}

/// Every planner name `make` accepts.
pub fn names() -> Vec<&'static str> {
    let mut names = PLANNER_NAMES.to_vec();
    names.push("learned");
    names
}

/// Where the shipped policy of a scenario lives: `$TENDER_POLICIES/<name>.tck` if set, else the
/// repository's `policies/` folder.
pub fn shipped_policy(scenario: &str) -> PathBuf {
    let dir = std::env::var_os("TENDER_POLICIES")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../policies"));
    dir.join(format!("{scenario}.tck"))
}

/// A spec without its `+mop-up[:SECONDS:AREA]` suffix, and the mop-up rule if it had one.
fn split_mop_up(spec: &str) -> Result<(&str, Option<MopUpRule>)> {
    match spec.find(MOP_UP_SUFFIX) {
        Some(at) => {
            let rule = MopUpRule::parse(&spec[at + MOP_UP_SUFFIX.len()..])
                .map_err(|e| anyhow::anyhow!(e))?;
            Ok((&spec[..at], Some(rule)))
        }
        None => Ok((spec, None)),
    }
}

/// For a spec that is the learned team alone, with or without the mop-up (`tender select --planner`):
/// the mop-up's rule, if any. Anything else is an error naming the spec.
pub fn learned_mop_up(spec: &str) -> Result<Option<MopUpRule>> {
    match split_mop_up(spec)? {
        ("learned", rule) => Ok(rule),
        _ => bail!("`{spec}`: expected `learned` or `learned{MOP_UP_SUFFIX}[:SECONDS:AREA]`"),
    }
}

/// Checks a planner spec's names without building it: an error names the unknown one and lists the known.
pub fn check_spec(spec: &str) -> Result<()> {
    let (spec, _) = split_mop_up(spec)?;
    for half in halves(spec)? {
        if !names().contains(&half) {
            bail!(
                "unknown planner `{half}`; available: {} (or WORKERS/STATIONS, e.g. `learned/greedy`; either with `+mop-up`)",
                names().join(", ")
            );
        }
    }
    Ok(())
}

/// Whether a spec has a `learned` half (or is `learned`): the planners that take `--checkpoint`.
pub fn uses_learned(spec: &str) -> bool {
    let team = split_mop_up(spec).map_or(spec, |(team, _)| team);
    team.split('/').any(|half| half == "learned")
}

/// The planner names of a spec: one (`greedy`), or the workers' and the stations' of a mixed team
/// (`learned/greedy`).
fn halves(spec: &str) -> Result<Vec<&str>> {
    let halves: Vec<&str> = spec.split('/').collect();
    if halves.len() > 2 || halves.iter().any(|h| h.is_empty()) {
        bail!("`{spec}` is neither a planner name nor WORKERS/STATIONS (e.g. `learned/greedy`)");
    }
    Ok(halves)
}

/// The planner of a spec ([`PlannerArgs::planner`]); `checkpoint` is for its `learned` half or halves.
pub fn make(
    spec: &str,
    checkpoint: Option<&Path>,
    scenario: &Scenario,
) -> Result<Box<dyn Planner>> {
    let (team, mop_up) = split_mop_up(spec)?;
    Ok(with_mop_up(make_team(team, checkpoint, scenario)?, mop_up))
}

/// `planner` with the mop-up after it when there is a rule, else `planner` itself.
pub fn with_mop_up(planner: Box<dyn Planner>, rule: Option<MopUpRule>) -> Box<dyn Planner> {
    match rule {
        Some(rule) => Box::new(MopUp::with_rule(planner, rule)),
        None => planner,
    }
}

/// The planner of a spec without `+mop-up`.
fn make_team(
    spec: &str,
    checkpoint: Option<&Path>,
    scenario: &Scenario,
) -> Result<Box<dyn Planner>> {
    match halves(spec)?[..] {
        [workers, stations] => {
            if checkpoint.is_some() && !uses_learned(spec) {
                bail!("--checkpoint is only for a `learned` planner (got `{spec}`)");
            }
            let make_half =
                |name| make_one(name, checkpoint.filter(|_| name == "learned"), scenario);
            Ok(Box::new(MixedTeam::new(
                make_half(workers).with_context(|| format!("the workers' planner of `{spec}`"))?,
                make_half(stations)
                    .with_context(|| format!("the stations' planner of `{spec}`"))?,
            )))
        }
        _ => make_one(spec, checkpoint, scenario),
    }
}

fn make_one(
    name: &str,
    checkpoint: Option<&Path>,
    scenario: &Scenario,
) -> Result<Box<dyn Planner>> {
    if name == "learned" {
        let path = match checkpoint {
            Some(p) => p.to_path_buf(),
            None => {
                let p = shipped_policy(&scenario.name);
                if !p.exists() {
                    bail!(
                        "no shipped policy for scenario `{}` ({} does not exist); train one with `tender train` and pass --checkpoint",
                        scenario.name,
                        p.display()
                    );
                }
                p
            }
        };
        let planner = LearnedPlanner::from_checkpoint(&path)
            .with_context(|| format!("loading learned planner from {}", path.display()))?;
        return Ok(Box::new(planner));
    }
    if checkpoint.is_some() {
        bail!("--checkpoint is only for `--planner learned` (got `{name}`)");
    }
    planner_by_name(name).map_err(|e| anyhow::anyhow!("{e}, learned"))
}
