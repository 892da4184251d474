//! Training configs: `configs/<scenario>.toml` files that hold everything one `tender train --config F`
//! needs to rebuild a shipped policy (scenario, seed, curriculum stages, every hyperparameter, reward
//! overrides), and `--set key=value` overrides on top. Keys are documented in `docs/training-config.md`.
//!
//! Hyperparameters and rewards are merged as TOML tables over their defaults (the trainer's
//! [`Hyperparameters::default`], the scenario's own `[reward]` table), so every key keeps exactly one
//! definition: the struct it configures. Unknown keys and bad values name the file, the key and the value.

use std::path::Path;

use anyhow::{Context, Result, bail};
use serde::Deserialize;
use tender_trainer::poca::{Hyperparameters, stage_scenario};
use tender_world::Scenario;

/// The file as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ConfigFile {
    scenario: String,
    #[serde(default)]
    seed: u64,
    #[serde(default = "default_eval_every")]
    eval_every: u64,
    #[serde(default = "default_eval_seeds")]
    eval_seeds: u64,
    #[serde(default)]
    hyperparameters: toml::Table,
    #[serde(default)]
    reward: toml::Table,
    stages: Vec<StageFile>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct StageFile {
    name: String,
    team: Team,
    steps: u64,
    #[serde(default)]
    centralized: bool,
    #[serde(default)]
    start_from: StartFrom,
    #[serde(default)]
    hyperparameters: toml::Table,
    #[serde(default)]
    reward: toml::Table,
    /// Overrides of the scenario's `[workers]` table for this stage (e.g. a shorter battery, so that
    /// exhaustion and docking come often); not `count` or `start` (the team is `team`).
    #[serde(default)]
    workers: toml::Table,
}

/// Which file of the previous stage a stage starts from.
#[derive(Clone, Copy, Debug, Default, Deserialize, serde::Serialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum StartFrom {
    /// `best-training.tck`: the best evaluation's actors, critic and curiosity.
    #[default]
    Best,
    /// `best.tck`: the best evaluation's actors only (a fresh critic).
    BestPolicy,
    /// `checkpoint.tck`: the previous stage's last training state.
    Last,
}

impl StartFrom {
    /// The file in the previous stage's folder.
    pub fn file_name(self) -> &'static str {
        match self {
            StartFrom::Best => "best-training.tck",
            StartFrom::BestPolicy => "best.tck",
            StartFrom::Last => "checkpoint.tck",
        }
    }
}

fn default_eval_every() -> u64 {
    4
}
fn default_eval_seeds() -> u64 {
    4
}

/// Who trains in a stage: the paper's curriculum trains one worker and one station first.
#[derive(Clone, Copy, Debug, Deserialize, serde::Serialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Team {
    /// The first worker and the first station of the scenario.
    Single,
    /// The scenario's whole team.
    Full,
}

/// One stage, resolved: the scenario as trained (team and reward overrides applied) and its settings.
#[derive(Clone, Debug)]
pub struct Stage {
    /// 1-based position in the config (recorded in checkpoints as the curriculum stage).
    pub index: u32,
    pub name: String,
    pub team: Team,
    pub steps: u64,
    pub centralized: bool,
    pub start_from: StartFrom,
    pub scenario: Scenario,
    pub hyper: Hyperparameters,
    /// The reward table in force (the scenario's, with the overrides), for the copy in the run folder.
    pub reward: toml::Table,
    /// The stage's `[workers]` overrides, for the copy in the run folder.
    pub workers: toml::Table,
}

/// A whole training plan.
#[derive(Clone, Debug)]
pub struct TrainPlan {
    pub source: String,
    pub seed: u64,
    pub eval_every: u64,
    pub eval_seeds: u64,
    pub stages: Vec<Stage>,
}

/// What `--set key=value` and the single-stage flags add on top of a file (or make up without one).
#[derive(Clone, Debug, Default)]
pub struct Overrides {
    /// `(key, TOML value text)`; keys are hyperparameter names or `reward.<key>`.
    pub set: Vec<(String, String)>,
}

impl Overrides {
    /// Splits `key=value` (the value in TOML syntax: `0.995`, `true`, `"clip"`, `[0.9, 0.97]`).
    pub fn push_assignment(&mut self, text: &str) -> Result<()> {
        let Some((key, value)) = text.split_once('=') else {
            bail!(
                "--set {text}: expected key=value, e.g. --set gamma=0.995 or --set reward.time=-0.001"
            );
        };
        self.set
            .push((key.trim().to_string(), value.trim().to_string()));
        Ok(())
    }

    fn tables(&self) -> Result<(toml::Table, toml::Table)> {
        let (mut hyper, mut reward) = (toml::Table::new(), toml::Table::new());
        for (key, text) in &self.set {
            let value = parse_value(text)
                .with_context(|| format!("--set {key}={text}: `{text}` is not a TOML value"))?;
            match key.strip_prefix("reward.") {
                Some(k) => reward.insert(k.to_string(), value),
                None => hyper.insert(key.clone(), value),
            };
        }
        Ok((hyper, reward))
    }
}

fn parse_value(text: &str) -> Result<toml::Value> {
    // A bare word that is not a TOML literal (e.g. clip) is taken as a string.
    let doc: std::result::Result<toml::Table, _> = format!("v = {text}").parse();
    match doc {
        Ok(mut t) => Ok(t.remove("v").expect("parsed key")),
        Err(_)
            if text
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_') =>
        {
            Ok(toml::Value::String(text.to_string()))
        }
        Err(e) => Err(anyhow::anyhow!("{e}")),
    }
}

/// Reads a config file and applies the overrides.
pub fn load(path: &Path, overrides: &Overrides) -> Result<TrainPlan> {
    let source = path.display().to_string();
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{source}: cannot read the training config"))?;
    let file: ConfigFile = toml::from_str(&text).map_err(|e| anyhow::anyhow!("{source}: {e}"))?;
    if file.stages.is_empty() {
        bail!("{source}: `stages` is empty: give at least one [[stages]] table");
    }
    if file.eval_every == 0 {
        bail!("{source}: `eval_every` = 0: give a number of updates of at least 1");
    }
    let (set_hyper, set_reward) = overrides.tables()?;
    let base = Scenario::load(&file.scenario)
        .map_err(|e| anyhow::anyhow!("{source}: `scenario` = {:?}: {e}", file.scenario))?;
    let mut stages = Vec::new();
    for (i, stage) in file.stages.iter().enumerate() {
        let at = format!("stages[{i}]");
        if stage.steps == 0 {
            bail!("{source}: `{at}.steps` = 0: a stage needs at least one agent decision");
        }
        if stages.iter().any(|s: &Stage| s.name == stage.name) || stage.name.is_empty() {
            bail!(
                "{source}: `{at}.name` = {:?}: stage names must be distinct and not empty",
                stage.name
            );
        }
        let mut hyper_table = file.hyperparameters.clone();
        overlay(&mut hyper_table, &stage.hyperparameters);
        overlay(&mut hyper_table, &set_hyper);
        let mut reward_table = file.reward.clone();
        overlay(&mut reward_table, &stage.reward);
        overlay(&mut reward_table, &set_reward);
        for key in ["count", "start"] {
            if stage.workers.contains_key(key) {
                bail!(
                    "{source}: `{at}.workers.{key}`: the team of a stage is its `team`, not a workers override"
                );
            }
        }
        let stage_base = with_section(
            &source,
            &base,
            "workers",
            &stage.workers,
            "workers overrides",
        )?;
        let mut resolved = resolve(
            &source,
            &stage_base,
            i as u32 + 1,
            &stage.name,
            stage.team,
            stage.steps,
            stage.centralized,
            &hyper_table,
            &reward_table,
        )?;
        resolved.start_from = stage.start_from;
        resolved.workers = stage.workers.clone();
        stages.push(resolved);
    }
    Ok(TrainPlan {
        source,
        seed: file.seed,
        eval_every: file.eval_every,
        eval_seeds: file.eval_seeds,
        stages,
    })
}

/// One stage made from flags alone (no config file): the old `--scenario --stage --steps` form.
pub fn single_stage(
    scenario: &str,
    stage: u32,
    steps: u64,
    centralized: bool,
    overrides: &Overrides,
) -> Result<Stage> {
    let base = Scenario::load(scenario)?;
    let (hyper, reward) = overrides.tables()?;
    let team = if stage == 1 { Team::Single } else { Team::Full };
    resolve(
        "--set",
        &base,
        stage,
        &format!("stage{stage}"),
        team,
        steps,
        centralized,
        &hyper,
        &reward,
    )
}

fn overlay(base: &mut toml::Table, over: &toml::Table) {
    for (k, v) in over {
        base.insert(k.clone(), v.clone());
    }
}

#[allow(clippy::too_many_arguments)]
fn resolve(
    source: &str,
    base: &Scenario,
    index: u32,
    name: &str,
    team: Team,
    steps: u64,
    centralized: bool,
    hyper_overrides: &toml::Table,
    reward_overrides: &toml::Table,
) -> Result<Stage> {
    let hyper = merge_hyperparameters(source, hyper_overrides)?;
    let (scenario, reward) = with_reward(source, base, reward_overrides)?;
    let scenario = stage_scenario(scenario, if team == Team::Single { 1 } else { 2 });
    let hyper = Hyperparameters {
        max_steps: steps,
        ..hyper
    };
    Ok(Stage {
        index,
        name: name.to_string(),
        team,
        steps,
        centralized,
        start_from: StartFrom::Best,
        scenario,
        hyper,
        reward,
        workers: toml::Table::new(),
    })
}

/// The default hyperparameters with `overrides` on top; each key must be a hyperparameter.
pub fn merge_hyperparameters(source: &str, overrides: &toml::Table) -> Result<Hyperparameters> {
    let defaults = Hyperparameters::default();
    let base = toml::Table::try_from(&defaults).expect("hyperparameters serialize to TOML");
    let mut merged = base.clone();
    for (key, value) in overrides {
        if key == "max_steps" {
            bail!(
                "{source}: `hyperparameters.max_steps`: set a stage's `steps` (or --steps) instead"
            );
        }
        if !base.contains_key(key) {
            let known: Vec<&str> = base.keys().map(String::as_str).collect();
            bail!(
                "{source}: unknown key `hyperparameters.{key}` = {value} (known: {})",
                known.join(", ")
            );
        }
        merged.insert(key.clone(), value.clone());
    }
    let hyper: Hyperparameters = match merged.clone().try_into() {
        Ok(h) => h,
        Err(e) => {
            // Name the offending key: the first override that fails on its own.
            for (key, value) in overrides {
                let mut one = base.clone();
                one.insert(key.clone(), value.clone());
                if let Err(e) = one.try_into::<Hyperparameters>() {
                    bail!("{source}: `hyperparameters.{key}` = {value}: {e}");
                }
            }
            bail!("{source}: hyperparameters: {e}");
        }
    };
    if let Err((key, value, reason)) = hyper.validate() {
        bail!("{source}: `hyperparameters.{key}` = {value}: {reason}");
    }
    Ok(hyper)
}

/// The scenario with its `section` table overlaid by `overrides`, validated as any scenario file (`what`
/// names the overrides in errors).
fn with_section(
    source: &str,
    scenario: &Scenario,
    section: &str,
    overrides: &toml::Table,
    what: &str,
) -> Result<Scenario> {
    if overrides.is_empty() {
        return Ok(scenario.clone());
    }
    let mut doc: toml::Table = scenario
        .text
        .parse()
        .with_context(|| format!("scenario {}: text does not parse", scenario.name))?;
    let mut table = match doc.remove(section) {
        Some(toml::Value::Table(t)) => t,
        _ => toml::Table::new(),
    };
    overlay(&mut table, overrides);
    doc.insert(section.into(), toml::Value::Table(table));
    let text = toml::to_string(&doc).expect("a TOML table serializes");
    let label = format!("{source} ({what} on scenario {})", scenario.name);
    Scenario::from_toml(&text, &label).map_err(|e| anyhow::anyhow!("{e}"))
}

/// The scenario with its `[reward]` table overlaid by `overrides` (validated as any scenario file).
fn with_reward(
    source: &str,
    scenario: &Scenario,
    overrides: &toml::Table,
) -> Result<(Scenario, toml::Table)> {
    let mut doc: toml::Table = scenario
        .text
        .parse()
        .with_context(|| format!("scenario {}: text does not parse", scenario.name))?;
    let mut reward = match doc.remove("reward") {
        Some(toml::Value::Table(t)) => t,
        _ => toml::Table::new(),
    };
    if overrides.is_empty() {
        return Ok((scenario.clone(), reward));
    }
    overlay(&mut reward, overrides);
    doc.insert("reward".into(), toml::Value::Table(reward.clone()));
    let text = toml::to_string(&doc).expect("a TOML table serializes");
    let label = format!("{source} (reward overrides on scenario {})", scenario.name);
    let merged = Scenario::from_toml(&text, &label).map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok((merged, reward))
}

/// The resolved stage as a TOML file: written into the run folder so that the run can be repeated.
pub fn resolved_text(plan_source: &str, seed: u64, stage: &Stage) -> String {
    #[derive(serde::Serialize)]
    struct Resolved<'a> {
        config: &'a str,
        scenario: &'a str,
        stage: u32,
        name: &'a str,
        team: Team,
        steps: u64,
        centralized: bool,
        start_from: StartFrom,
        seed: u64,
        hyperparameters: &'a Hyperparameters,
        reward: &'a toml::Table,
        #[serde(skip_serializing_if = "toml::Table::is_empty")]
        workers: &'a toml::Table,
    }
    let resolved = Resolved {
        config: plan_source,
        scenario: &stage.scenario.name,
        stage: stage.index,
        name: &stage.name,
        team: stage.team,
        steps: stage.steps,
        centralized: stage.centralized,
        start_from: stage.start_from,
        seed,
        hyperparameters: &stage.hyper,
        reward: &stage.reward,
        workers: &stage.workers,
    };
    format!(
        "# The settings this stage ran with (resolved from {plan_source} and the command line).\n{}",
        toml::to_string(&resolved).expect("resolved config serializes")
    )
}
