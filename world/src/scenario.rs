//! Scenario files: the TOML schema, its defaults, and validation with errors that name the file, key and value.
//!
//! A scenario is plain data. [`Scenario::load`] reads a built-in test case by name or a TOML file by path,
//! rejects unknown keys and bad values, and returns a scenario the world can be built from.

use std::fmt;
use std::path::Path;

use glam::Vec2;
use serde::Deserialize;

use crate::geometry::{self, PolygonProblem};

/// Built-in test cases of the paper's Table II: `(name, TOML text)`.
pub const BUILTIN_SCENARIOS: [(&str, &str); 4] = [
    ("star", include_str!("../../scenarios/star.toml")),
    ("corridor", include_str!("../../scenarios/corridor.toml")),
    ("cuhksz-1", include_str!("../../scenarios/cuhksz-1.toml")),
    ("cuhksz-2", include_str!("../../scenarios/cuhksz-2.toml")),
];

/// Names of the built-in test cases, in Table II order.
pub fn builtin_names() -> impl Iterator<Item = &'static str> {
    BUILTIN_SCENARIOS.iter().map(|(name, _)| *name)
}

/// Why a scenario could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("{file}: cannot read the scenario file: {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: {message}")]
    Parse { file: String, message: String },
    #[error("{file}: `{key}` = {value}: {reason}")]
    Invalid {
        file: String,
        key: String,
        value: String,
        reason: String,
    },
    #[error(
        "unknown scenario `{0}`: built-in scenarios are star, corridor, cuhksz-1, cuhksz-2; or give a path to a .toml file"
    )]
    Unknown(String),
}

/// A start pose `[x, y, heading_degrees]` of a worker or station.
pub type StartPose = [f32; 3];

/// A whole scenario, as read from TOML. Every section but `area`, `workers`, `stations` has defaults.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name shown in results.
    pub name: String,
    pub area: Area,
    #[serde(default)]
    pub sim: Sim,
    pub workers: Workers,
    pub stations: Stations,
    #[serde(default)]
    pub interferers: Interferers,
    #[serde(default)]
    pub observation: Observation,
    #[serde(default)]
    pub reward: Reward,
    /// Where the scenario came from (file path or `builtin:NAME`); not a TOML key.
    #[serde(skip)]
    pub source: String,
    /// The TOML text it was read from (recordings embed it, so they replay without the file).
    #[serde(skip)]
    pub text: String,
}

/// The target area: an outer polygon and polygonal obstacles (holes), in metres, counter-clockwise or not.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Area {
    pub outer: Vec<[f32; 2]>,
    #[serde(default)]
    pub obstacles: Vec<Vec<[f32; 2]>>,
}

/// Simulation timing and coverage sampling.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Sim {
    /// Seconds per step.
    pub dt: f32,
    /// Steps before truncation.
    pub max_steps: u32,
    /// Metres between coverage sample points (the paper's m_rasterization).
    pub raster_resolution: f32,
}

impl Default for Sim {
    fn default() -> Self {
        Sim {
            dt: 0.1,
            max_steps: 20_000,
            raster_resolution: 0.25,
        }
    }
}

/// The workers: bodies, speeds, cover tool and battery (paper Eq. 1).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Workers {
    pub count: usize,
    pub start: Vec<StartPose>,
    #[serde(default = "default_worker_radius")]
    pub body_radius: f32,
    #[serde(default = "default_worker_speed")]
    pub max_linear_speed: f32,
    #[serde(default = "default_angular_speed")]
    pub max_angular_speed: f32,
    pub cover_radius: f32,
    #[serde(default = "default_capacity")]
    pub energy_capacity: f32,
    /// Energy lost per second away from a station.
    pub discharge_rate: f32,
    /// Energy gained per second while docked.
    pub charge_rate: f32,
    /// p_e: a worker below this charge fraction is exhausted.
    #[serde(default = "default_threshold")]
    pub exhausted_threshold: f32,
    /// eps: an exhausted worker this close (centre to centre) to a station docks.
    #[serde(default = "default_rendezvous")]
    pub rendezvous_radius: f32,
}

/// The stations: unlimited energy, carry docked workers.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stations {
    pub count: usize,
    pub start: Vec<StartPose>,
    #[serde(default = "default_station_radius")]
    pub body_radius: f32,
    #[serde(default = "default_station_speed")]
    pub max_linear_speed: f32,
    #[serde(default = "default_angular_speed")]
    pub max_angular_speed: f32,
}

/// Random interferers: straight at `speed` for `period` seconds, then a turn by a uniform random angle.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Interferers {
    #[serde(default)]
    pub count: usize,
    /// Start positions `[x, y]`; the initial heading is drawn from the episode seed.
    #[serde(default)]
    pub start: Vec<[f32; 2]>,
    #[serde(default = "default_interferer_radius")]
    pub body_radius: f32,
    #[serde(default = "default_interferer_speed")]
    pub speed: f32,
    #[serde(default = "default_period")]
    pub period: f32,
}

impl Default for Interferers {
    fn default() -> Self {
        Interferers {
            count: 0,
            start: Vec::new(),
            body_radius: default_interferer_radius(),
            speed: default_interferer_speed(),
            period: default_period(),
        }
    }
}

/// Observation images (paper Sec. IV-B): 20x20 perception and 30x30 communication images.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Observation {
    /// Metres per pixel of the 20x20 perception image (m_perc).
    pub perception_resolution: f32,
    /// Metres per pixel of the 30x30 communication image (m_comm).
    pub communication_resolution: f32,
    /// Robots farther than this (centre to centre) do not appear in the communication image.
    pub communication_range: f32,
}

impl Default for Observation {
    fn default() -> Self {
        Observation {
            perception_resolution: 0.5,
            communication_resolution: 2.0,
            communication_range: 30.0,
        }
    }
}

/// Largest `sim.dt`, seconds.
pub const MAX_DT: f32 = 1.0;
/// Largest `sim.max_steps` (a billion steps would be days of simulation).
pub const MAX_STEPS: u32 = 100_000_000;
/// Most polygon vertices of an area (outer boundary and obstacles together): validation compares every
/// pair of polygons and the map build tests every sample point against them.
pub const MAX_AREA_VERTICES: usize = 10_000;
/// Largest cover radius, in raster cells.
pub const MAX_COVER_CELLS: f32 = 64.0;

/// Reward constants (paper Eq. 4-6). The paper gives no numbers; these defaults are ours.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Reward {
    /// r_cover, per square metre newly covered (per point: this times raster_resolution squared).
    pub cover_per_m2: f32,
    /// How the cover reward is spread over an episode: `area` pays every square metre alike (Eq. 4); `log`
    /// pays the same total, `cover_per_m2` times the coverable area, but in proportion to the fall of
    /// `ln(u + cover_floor)`, `u` the uncovered fraction, so that every tenfold shrinking of what is left is
    /// worth the same (the last points of a nearly covered map pay as much as the first tenth).
    pub cover_form: CoverReward,
    /// The floor δ of the `log` cover reward, as a fraction of the coverable area (sets how much the last
    /// points are worth: the last δ of the area pays ln 2 / ln((1 + δ) / δ) of the total).
    pub cover_floor: f32,
    /// r_finish, once, when every coverable point is covered.
    pub finish: f32,
    /// r_collision, per blocked move (negative).
    pub collision: f32,
    /// r_time, per step while the task is not finished (negative).
    pub time: f32,
    /// Scale of the energy penalty per exhausted worker (charge fraction p < p_e) per step; its shape is
    /// `energy_form`.
    pub energy: f32,
    /// Shape of the energy penalty: `paper` is Eq. 6's `-min(1, exp(p - p_e))`, which shrinks as the charge
    /// falls; `deficit` is `-min(4, (p_e - p) / p_e)`, which grows with the deficit (so that in soft energy a
    /// worker far below p_e pays more for staying away from a station). See `docs/learning.md`.
    pub energy_form: EnergyPenalty,
    /// r_dock, once per docking (a worker below p_e reaching a station): 0 in the paper. Bounded by the
    /// batteries: a worker docks only when exhausted and is released only when full.
    pub dock: f32,
    /// Rendezvous shaping, per metre: the team is paid `F = Φ(s') - Φ(s)` with
    /// `Φ(s) = -rendezvous * Σ` (distance of each undocked exhausted worker to its nearest station), a
    /// potential-based shaping term (Ng, Harada, Russell 1999, "Policy invariance under reward
    /// transformations"), so it sums over an episode to `Φ(end) - Φ(start)` and cannot be farmed. 0 in the
    /// paper.
    pub rendezvous: f32,
}

/// How the cover reward is spread over the episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum CoverReward {
    /// Paper Eq. 4: proportional to the newly covered area.
    Area,
    /// Proportional to the fall of `ln(u + floor)`, normalized to the same episode total as `area`.
    Log,
}

impl CoverReward {
    /// The cover reward of a step that took the uncovered fraction from `before` to `after`, on a map whose
    /// coverable area is `total_area` square metres.
    pub fn reward(self, per_m2: f32, floor: f32, total_area: f32, before: f64, after: f64) -> f32 {
        match self {
            CoverReward::Area => per_m2 * total_area * (before - after) as f32,
            CoverReward::Log => {
                let floor = floor.max(1e-9) as f64;
                let fall = (before + floor).ln() - (after + floor).ln();
                let whole = (1.0 + floor).ln() - floor.ln();
                per_m2 * total_area * (fall / whole) as f32
            }
        }
    }
}

/// Shape of the per-step energy penalty of an exhausted worker.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum EnergyPenalty {
    /// Paper Eq. 6: `min(1, exp(p - p_e))`, at most 1 and falling towards 0 as p falls.
    Paper,
    /// `min(DEFICIT_PENALTY_CAP, (p_e - p) / p_e)`: 0 at p_e, 1 at an empty battery, growing below it.
    Deficit,
}

/// Cap of the `deficit` energy penalty (in units of `energy`): soft-mode charge can fall far below zero.
pub const DEFICIT_PENALTY_CAP: f32 = 4.0;

impl EnergyPenalty {
    /// The penalty's magnitude (before the `energy` scale) at charge fraction `p` below `threshold`.
    pub fn magnitude(self, p: f32, threshold: f32) -> f32 {
        match self {
            EnergyPenalty::Paper => (p - threshold).exp().min(1.0),
            EnergyPenalty::Deficit => {
                ((threshold - p) / threshold.max(1e-6)).min(DEFICIT_PENALTY_CAP)
            }
        }
    }
}

impl Default for Reward {
    fn default() -> Self {
        Reward {
            cover_per_m2: 0.1,
            cover_form: CoverReward::Area,
            cover_floor: 0.001,
            finish: 10.0,
            collision: -0.01,
            time: -0.005,
            energy: 0.01,
            energy_form: EnergyPenalty::Paper,
            dock: 0.0,
            rendezvous: 0.0,
        }
    }
}

fn default_worker_radius() -> f32 {
    0.35
}
fn default_station_radius() -> f32 {
    0.5
}
fn default_interferer_radius() -> f32 {
    0.4
}
fn default_worker_speed() -> f32 {
    1.0
}
fn default_station_speed() -> f32 {
    1.2
}
fn default_interferer_speed() -> f32 {
    0.6
}
fn default_angular_speed() -> f32 {
    1.5
}
fn default_capacity() -> f32 {
    100.0
}
fn default_threshold() -> f32 {
    0.25
}
fn default_rendezvous() -> f32 {
    1.5
}
fn default_period() -> f32 {
    5.0
}

struct Checker<'a> {
    file: &'a str,
}

impl Checker<'_> {
    fn fail(&self, key: &str, value: impl fmt::Display, reason: &str) -> ScenarioError {
        ScenarioError::Invalid {
            file: self.file.to_string(),
            key: key.to_string(),
            value: value.to_string(),
            reason: reason.to_string(),
        }
    }

    fn positive(&self, key: &str, value: f32) -> Result<(), ScenarioError> {
        if value.is_finite() && value > 0.0 {
            Ok(())
        } else {
            Err(self.fail(key, value, "must be a finite number greater than 0"))
        }
    }

    fn non_negative(&self, key: &str, value: f32) -> Result<(), ScenarioError> {
        if value.is_finite() && value >= 0.0 {
            Ok(())
        } else {
            Err(self.fail(key, value, "must be a finite number of at least 0"))
        }
    }

    fn finite(&self, key: &str, value: f32) -> Result<(), ScenarioError> {
        if value.is_finite() {
            Ok(())
        } else {
            Err(self.fail(key, value, "must be a finite number"))
        }
    }
}

fn fmt_points(points: &[[f32; 2]]) -> String {
    let shown: Vec<String> = points
        .iter()
        .take(6)
        .map(|p| format!("[{}, {}]", p[0], p[1]))
        .collect();
    let more = if points.len() > 6 { ", ..." } else { "" };
    format!("[{}{}]", shown.join(", "), more)
}

impl Scenario {
    /// Loads a built-in test case by name (`star`, `corridor`, `cuhksz-1`, `cuhksz-2`) or a TOML file by path.
    pub fn load(name_or_path: &str) -> Result<Scenario, ScenarioError> {
        if let Some((name, text)) = BUILTIN_SCENARIOS.iter().find(|(n, _)| *n == name_or_path) {
            return Scenario::from_toml(text, &format!("builtin:{name}"));
        }
        let path = Path::new(name_or_path);
        if path.extension().is_some_and(|e| e == "toml") || path.exists() {
            let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
                file: name_or_path.to_string(),
                source,
            })?;
            return Scenario::from_toml(&text, name_or_path);
        }
        Err(ScenarioError::Unknown(name_or_path.to_string()))
    }

    /// Parses and validates TOML text; `file` names the source in errors.
    pub fn from_toml(text: &str, file: &str) -> Result<Scenario, ScenarioError> {
        let mut scenario: Scenario = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            file: file.to_string(),
            message: e.to_string().trim_end().replace('\n', "\n  "),
        })?;
        scenario.source = file.to_string();
        scenario.text = text.to_string();
        scenario.validate()?;
        Ok(scenario)
    }

    /// Checks every value; the first problem found is returned with its key and value.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        let c = Checker { file: &self.source };
        self.check_sim(&c)?;
        self.check_area(&c)?;
        self.check_workers(&c)?;
        self.check_stations(&c)?;
        self.check_interferers(&c)?;
        self.check_step_lengths(&c)?;
        self.check_observation(&c)?;
        self.check_reward(&c)?;
        self.check_start_poses(&c)?;
        Ok(())
    }

    /// The simulation settings.
    fn check_sim(&self, c: &Checker) -> Result<(), ScenarioError> {
        let s = &self.sim;
        c.positive("sim.dt", s.dt)?;
        if s.dt > MAX_DT {
            return Err(c.fail(
                "sim.dt",
                s.dt,
                &format!("must be at most {MAX_DT} s (bodies move in straight steps of dt)"),
            ));
        }
        if s.max_steps == 0 {
            return Err(c.fail("sim.max_steps", s.max_steps, "must be at least 1"));
        }
        if s.max_steps > MAX_STEPS {
            return Err(c.fail(
                "sim.max_steps",
                s.max_steps,
                &format!("must be at most {MAX_STEPS}"),
            ));
        }
        c.positive("sim.raster_resolution", s.raster_resolution)?;
        Ok(())
    }

    /// The area: its polygons, and a raster of bounded size.
    fn check_area(&self, c: &Checker) -> Result<(), ScenarioError> {
        let s = &self.sim;
        let vertices =
            self.area.outer.len() + self.area.obstacles.iter().map(Vec::len).sum::<usize>();
        if vertices > MAX_AREA_VERTICES {
            return Err(c.fail(
                "area",
                format!("{vertices} vertices"),
                &format!(
                    "area.outer and area.obstacles may have at most {MAX_AREA_VERTICES} vertices in all"
                ),
            ));
        }
        check_polygon(c, "area.outer", &self.area.outer)?;
        for (i, hole) in self.area.obstacles.iter().enumerate() {
            let key = format!("area.obstacles[{i}]");
            check_polygon(c, &key, hole)?;
            if !hole
                .iter()
                .all(|p| geometry::point_in_polygon(*p, &self.area.outer))
            {
                return Err(c.fail(
                    &key,
                    fmt_points(hole),
                    "obstacle must lie inside area.outer",
                ));
            }
            if geometry::polygons_cross(hole, &self.area.outer) {
                return Err(c.fail(&key, fmt_points(hole), "obstacle crosses area.outer"));
            }
            for (j, other) in self.area.obstacles.iter().enumerate().take(i) {
                if geometry::polygons_cross(hole, other)
                    || geometry::point_in_polygon(hole[0], other)
                    || geometry::point_in_polygon(other[0], hole)
                {
                    return Err(c.fail(
                        &key,
                        fmt_points(hole),
                        &format!("obstacle overlaps area.obstacles[{j}]"),
                    ));
                }
            }
        }
        let (min, max) = geometry::bounds(&self.area.outer);
        let cells = ((max[0] - min[0]) / s.raster_resolution).ceil() as f64
            * ((max[1] - min[1]) / s.raster_resolution).ceil() as f64;
        if cells > 50_000_000.0 {
            return Err(c.fail(
                "sim.raster_resolution",
                s.raster_resolution,
                &format!("gives {cells:.0} sample points; at most 50,000,000 are allowed"),
            ));
        }
        Ok(())
    }

    /// The workers: sizes, speeds, energy, count and starts.
    fn check_workers(&self, c: &Checker) -> Result<(), ScenarioError> {
        let w = &self.workers;
        c.positive("workers.body_radius", w.body_radius)?;
        c.positive("workers.max_linear_speed", w.max_linear_speed)?;
        c.positive("workers.max_angular_speed", w.max_angular_speed)?;
        c.positive("workers.cover_radius", w.cover_radius)?;
        let raster = self.sim.raster_resolution;
        if w.cover_radius > MAX_COVER_CELLS * raster {
            return Err(c.fail(
                "workers.cover_radius",
                w.cover_radius,
                &format!(
                    "must be at most {MAX_COVER_CELLS} x sim.raster_resolution ({raster}): a disc of more sample points makes every step slow"
                ),
            ));
        }
        c.positive("workers.energy_capacity", w.energy_capacity)?;
        c.non_negative("workers.discharge_rate", w.discharge_rate)?;
        c.positive("workers.charge_rate", w.charge_rate)?;
        c.positive("workers.rendezvous_radius", w.rendezvous_radius)?;
        if !(w.exhausted_threshold.is_finite()
            && w.exhausted_threshold > 0.0
            && w.exhausted_threshold < 1.0)
        {
            return Err(c.fail(
                "workers.exhausted_threshold",
                w.exhausted_threshold,
                "must be a fraction strictly between 0 and 1",
            ));
        }
        if w.count == 0 {
            return Err(c.fail("workers.count", 0, "at least one worker is needed"));
        }
        if w.count > 64 {
            return Err(c.fail("workers.count", w.count, "at most 64 workers are supported"));
        }
        if w.start.len() != w.count {
            return Err(c.fail(
                "workers.start",
                format!("{} poses", w.start.len()),
                &format!(
                    "workers.count is {}, so exactly that many start poses are needed",
                    w.count
                ),
            ));
        }
        Ok(())
    }

    /// The stations: count and starts, and a rendezvous radius that two bodies can reach.
    fn check_stations(&self, c: &Checker) -> Result<(), ScenarioError> {
        let w = &self.workers;
        let st = &self.stations;
        c.positive("stations.body_radius", st.body_radius)?;
        c.positive("stations.max_linear_speed", st.max_linear_speed)?;
        c.positive("stations.max_angular_speed", st.max_angular_speed)?;
        if st.count > 16 {
            return Err(c.fail(
                "stations.count",
                st.count,
                "at most 16 stations are supported",
            ));
        }
        if st.start.len() != st.count {
            return Err(c.fail(
                "stations.start",
                format!("{} poses", st.start.len()),
                &format!(
                    "stations.count is {}, so exactly that many start poses are needed",
                    st.count
                ),
            ));
        }
        if w.rendezvous_radius <= w.body_radius + st.body_radius {
            return Err(c.fail(
                "workers.rendezvous_radius",
                w.rendezvous_radius,
                &format!(
                    "must exceed workers.body_radius + stations.body_radius = {}, or no worker could ever dock",
                    w.body_radius + st.body_radius
                ),
            ));
        }
        Ok(())
    }

    /// The interferers: count and starts.
    fn check_interferers(&self, c: &Checker) -> Result<(), ScenarioError> {
        let it = &self.interferers;
        c.positive("interferers.body_radius", it.body_radius)?;
        c.non_negative("interferers.speed", it.speed)?;
        c.positive("interferers.period", it.period)?;
        if it.count > 64 {
            return Err(c.fail(
                "interferers.count",
                it.count,
                "at most 64 interferers are supported",
            ));
        }
        if it.start.len() != it.count {
            return Err(c.fail(
                "interferers.start",
                format!("{} positions", it.start.len()),
                &format!(
                    "interferers.count is {}, so exactly that many start positions are needed",
                    it.count
                ),
            ));
        }
        Ok(())
    }

    /// A step must be shorter than every body radius, so that a move can never jump through a wall.
    fn check_step_lengths(&self, c: &Checker) -> Result<(), ScenarioError> {
        let s = &self.sim;
        let w = &self.workers;
        let st = &self.stations;
        let it = &self.interferers;
        for (key, speed, radius) in [
            (
                "workers.max_linear_speed",
                w.max_linear_speed,
                w.body_radius,
            ),
            (
                "stations.max_linear_speed",
                st.max_linear_speed,
                st.body_radius,
            ),
            ("interferers.speed", it.speed, it.body_radius),
        ] {
            if speed * s.dt >= radius {
                return Err(c.fail(
                    key,
                    speed,
                    &format!("one step ({speed} x sim.dt {}) must be shorter than the body radius {radius}", s.dt),
                ));
            }
        }
        Ok(())
    }

    /// The observation images.
    fn check_observation(&self, c: &Checker) -> Result<(), ScenarioError> {
        let o = &self.observation;
        c.positive("observation.perception_resolution", o.perception_resolution)?;
        c.positive(
            "observation.communication_resolution",
            o.communication_resolution,
        )?;
        if o.communication_resolution < self.sim.raster_resolution {
            return Err(c.fail(
                "observation.communication_resolution",
                o.communication_resolution,
                &format!(
                    "must be at least sim.raster_resolution ({}): a coarse cell holds sample points",
                    self.sim.raster_resolution
                ),
            ));
        }
        c.non_negative("observation.communication_range", o.communication_range)?;
        Ok(())
    }

    /// The reward terms.
    fn check_reward(&self, c: &Checker) -> Result<(), ScenarioError> {
        let r = &self.reward;
        c.finite("reward.cover_per_m2", r.cover_per_m2)?;
        c.finite("reward.finish", r.finish)?;
        c.finite("reward.collision", r.collision)?;
        c.finite("reward.time", r.time)?;
        c.finite("reward.energy", r.energy)?;
        c.finite("reward.dock", r.dock)?;
        c.finite("reward.rendezvous", r.rendezvous)?;
        if !(r.cover_floor.is_finite() && r.cover_floor > 0.0 && r.cover_floor <= 1.0) {
            return Err(c.fail(
                "reward.cover_floor",
                r.cover_floor,
                "must be in (0, 1] (a fraction of the coverable area)",
            ));
        }
        Ok(())
    }

    /// Start poses: finite, inside the area, clear of obstacles and of each other.
    fn check_start_poses(&self, c: &Checker) -> Result<(), ScenarioError> {
        let w = &self.workers;
        let st = &self.stations;
        let it = &self.interferers;
        let walls = geometry::Walls::new(&self.area.outer, &self.area.obstacles);
        let mut placed: Vec<([f32; 2], f32, String)> = Vec::new();
        let bodies =
            w.start
                .iter()
                .enumerate()
                .map(|(i, p)| {
                    (
                        format!("workers.start[{i}]"),
                        [p[0], p[1]],
                        Some(p[2]),
                        w.body_radius,
                    )
                })
                .chain(st.start.iter().enumerate().map(|(i, p)| {
                    (
                        format!("stations.start[{i}]"),
                        [p[0], p[1]],
                        Some(p[2]),
                        st.body_radius,
                    )
                }))
                .chain(
                    it.start.iter().enumerate().map(|(i, p)| {
                        (format!("interferers.start[{i}]"), *p, None, it.body_radius)
                    }),
                );
        for (key, pos, heading, radius) in bodies {
            let shown = match heading {
                Some(h) => format!("[{}, {}, {}]", pos[0], pos[1], h),
                None => format!("[{}, {}]", pos[0], pos[1]),
            };
            if !pos.iter().chain(heading.iter()).all(|v| v.is_finite()) {
                return Err(c.fail(&key, shown, "must be finite numbers"));
            }
            if !walls.inside(pos.into()) {
                return Err(c.fail(
                    &key,
                    shown,
                    "start lies outside the area or inside an obstacle",
                ));
            }
            let clearance = walls.distance(pos.into());
            if clearance < radius {
                return Err(c.fail(
                    &key,
                    shown,
                    &format!("body (radius {radius}) overlaps a wall or obstacle: clearance is {clearance:.3} m"),
                ));
            }
            for (other, other_radius, other_key) in &placed {
                let d = Vec2::from(pos).distance(Vec2::from(*other));
                if d < radius + other_radius {
                    return Err(c.fail(&key, shown, &format!("body overlaps {other_key}")));
                }
            }
            placed.push((pos, radius, key));
        }
        Ok(())
    }
}

fn check_polygon(c: &Checker, key: &str, polygon: &[[f32; 2]]) -> Result<(), ScenarioError> {
    match geometry::polygon_problem(polygon) {
        None => Ok(()),
        Some(PolygonProblem::TooFewVertices) => Err(c.fail(
            key,
            fmt_points(polygon),
            "a polygon needs at least 3 vertices",
        )),
        Some(PolygonProblem::NotFinite) => {
            Err(c.fail(key, fmt_points(polygon), "coordinates must be finite"))
        }
        Some(PolygonProblem::ZeroArea) => {
            Err(c.fail(key, fmt_points(polygon), "polygon has no area"))
        }
        Some(PolygonProblem::SelfIntersecting { edge_a, edge_b }) => Err(c.fail(
            key,
            fmt_points(polygon),
            &format!("polygon is self-intersecting: edge {edge_a} crosses edge {edge_b}"),
        )),
    }
}
