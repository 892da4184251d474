//! Planner construction for the CLI: the named heuristics and baselines, and `learned` (trained actors from
//! a policy file; by default the one shipped for the scenario in `policies/`).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use tender_agents::{PLANNER_NAMES, Planner, planner_by_name};
use tender_trainer::LearnedPlanner;
use tender_world::Scenario;

/// `--planner` and `--checkpoint`, flattened into every subcommand that runs one planner, so that the flags
/// and their rule are the same everywhere.
#[derive(clap::Args, Clone, Debug)]
pub struct PlannerArgs {
    /// Planner: greedy, mobile-bcd, static-mstc, mobile-mstc, learned.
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
        if self.planner == "learned" {
            return Ok(());
        }
        if self.checkpoint.is_some() {
            bail!(
                "--checkpoint is only for `--planner learned` (got `{}`)",
                self.planner
            );
        }
        planner_by_name(&self.planner).map_err(|e| anyhow::anyhow!("--planner: {e}, learned"))?;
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

pub fn make(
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
