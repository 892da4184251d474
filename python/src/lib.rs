//! `tender._tender`: the Rust core under Tender's Python package (`python/tender/`). Three classes, each a
//! thin wrapper over what the Rust crates already do: [`PyWorld`] (one world, for the PettingZoo
//! `ParallelEnv`), [`PyVectorWorld`] (many worlds stepped in one call, writing into caller-owned numpy
//! arrays) and [`PyPlanner`] (the heuristics, baselines and learned policies of `tender run`).
//!
//! Every check of what Python hands in (names, shapes, finite numbers) happens here and raises
//! `tender.TenderError` (a `ValueError`), so that no input reaches a Rust `assert!`.

use std::sync::Arc;

use numpy::ndarray::{ArrayView2, ArrayView3};
use numpy::{
    IntoPyArray, PyArray1, PyArray3, PyArrayMethods, PyReadonlyArray2, PyReadonlyArray3,
    PyReadwriteArray1, PyReadwriteArray3, PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use rayon::prelude::*;

use tender_agents::Planner;
use tender_tools::render::{Trails, draw};
use tender_world::{
    Action, COMMUNICATION_SIZE, EnergyMode, Map, ObservationLayout, PERCEPTION_SIZE, Role,
    Scenario, World, ZERO_RANGE_LEN,
};

pyo3::create_exception!(
    _tender,
    TenderError,
    PyValueError,
    "A bad input to Tender: an unknown scenario or planner, a malformed file, an action of the wrong shape or not a finite number."
);

/// Steps between trail points of `render()`, as `tender run` samples them.
const TRAIL_STRIDE: u32 = 5;

fn error(message: impl std::fmt::Display) -> PyErr {
    TenderError::new_err(message.to_string())
}

fn energy_mode(energy: &str) -> PyResult<EnergyMode> {
    match energy {
        "hard" => Ok(EnergyMode::Hard),
        "soft" => Ok(EnergyMode::Soft),
        other => Err(error(format!(
            "energy `{other}`: must be `hard` (planning: an empty battery stops a worker) or `soft` (training)"
        ))),
    }
}

fn load_scenario(scenario: &str) -> PyResult<Scenario> {
    Scenario::load(scenario).map_err(|e| error(format!("scenario `{scenario}`: {e}")))
}

fn check_decision_period(decision_period: u32) -> PyResult<u32> {
    if decision_period == 0 {
        return Err(error(
            "decision_period 0: must be at least 1 (world steps per decision)",
        ));
    }
    Ok(decision_period)
}

/// Copies one world's `(agents, 2)` actions out of a numpy view, refusing numbers that are not finite
/// (the world would quietly read them as 0). Values outside [-1, 1] are clipped by the world.
fn read_actions(
    view: ArrayView2<'_, f32>,
    world_index: Option<usize>,
    out: &mut [Action],
) -> PyResult<()> {
    for (agent, (row, action)) in view.outer_iter().zip(out.iter_mut()).enumerate() {
        let (v, w) = (row[0], row[1]);
        if !(v.is_finite() && w.is_finite()) {
            let place = match world_index {
                Some(i) => format!("world {i}, agent {agent}"),
                None => format!("agent {agent}"),
            };
            return Err(error(format!(
                "action of {place} is [{v}, {w}]: actions must be finite numbers (clipped to [-1, 1])"
            )));
        }
        *action = [v, w];
    }
    Ok(())
}

fn check_shape(what: &str, got: &[usize], want: &[usize]) -> PyResult<()> {
    if got != want {
        return Err(error(format!(
            "{what} has shape {got:?}, expected {want:?}"
        )));
    }
    Ok(())
}

/// The sum of the rewards of up to `decision_period` world steps with the same actions, stopping at the
/// episode's end.
fn step_held(world: &mut World, actions: &[Action], decision_period: u32) -> f32 {
    let mut reward = 0.0;
    for _ in 0..decision_period {
        let result = world.step(actions);
        reward += result.reward;
        if result.terminated || result.truncated {
            break;
        }
    }
    reward
}

/// One world of a scenario: reset, step, observations, the critic's global state and a picture.
#[pyclass(name = "World", module = "tender._tender")]
pub struct PyWorld {
    world: World,
    trails: Trails,
    decision_period: u32,
    actions: Vec<Action>,
    /// Counts resets, so that a planner knows when a new episode began.
    episode: u64,
}

impl PyWorld {
    fn of(world: World, decision_period: u32) -> PyWorld {
        let trails = Trails::new(&world, TRAIL_STRIDE);
        let actions = vec![[0.0; 2]; world.agent_count()];
        PyWorld {
            world,
            trails,
            decision_period,
            actions,
            episode: 0,
        }
    }
}

#[pymethods]
impl PyWorld {
    /// `scenario`: a built-in test case (star, corridor, cuhksz-1, cuhksz-2) or a scenario TOML path.
    #[new]
    #[pyo3(signature = (scenario, energy = "soft", decision_period = 1))]
    fn new(scenario: &str, energy: &str, decision_period: u32) -> PyResult<PyWorld> {
        let mode = energy_mode(energy)?;
        let decision_period = check_decision_period(decision_period)?;
        let scenario = load_scenario(scenario)?;
        Ok(PyWorld::of(World::new(scenario, mode), decision_period))
    }

    /// A world of the scenario in TOML `text` (what a world-server publishes); `source` names it in errors.
    #[staticmethod]
    #[pyo3(signature = (text, source, energy = "hard"))]
    fn from_toml(text: &str, source: &str, energy: &str) -> PyResult<PyWorld> {
        let mode = energy_mode(energy)?;
        let scenario = Scenario::from_toml(text, source).map_err(|e| error(format!("{e}")))?;
        Ok(PyWorld::of(World::new(scenario, mode), 1))
    }

    /// Overwrites this world with a snapshot (`World::write_snapshot`, as in a world-server's state
    /// samples); a snapshot that does not fit is refused and changes nothing. A snapshot with fewer steps
    /// than the world had begins a new episode (the `episode` counter moves on, so planners reset).
    fn restore_snapshot(&mut self, snapshot: numpy::PyReadonlyArray1<'_, u8>) -> PyResult<()> {
        let bytes = snapshot
            .as_slice()
            .map_err(|_| error("snapshot: must be a contiguous uint8 array"))?;
        let steps_before = self.world.steps();
        self.world
            .restore_snapshot(bytes)
            .map_err(|e| error(format!("snapshot: {e}")))?;
        if self.episode == 0 || self.world.steps() < steps_before {
            self.episode += 1;
            self.trails = Trails::new(&self.world, TRAIL_STRIDE);
        }
        Ok(())
    }

    #[getter]
    fn snapshot_len(&self) -> usize {
        self.world.snapshot_len()
    }

    fn reset(&mut self, seed: u64) {
        self.world.reset(seed);
        self.trails = Trails::new(&self.world, TRAIL_STRIDE);
        self.episode += 1;
    }

    /// Applies `actions` (float32, shape `(agents, 2)`, workers then stations) for `decision_period` world
    /// steps; returns `(reward, terminated, truncated)` with the rewards of those steps summed.
    fn step(&mut self, actions: PyReadonlyArray2<'_, f32>) -> PyResult<(f32, bool, bool)> {
        check_shape("actions", actions.shape(), &[self.world.agent_count(), 2])?;
        read_actions(actions.as_array(), None, &mut self.actions)?;
        let mut reward = 0.0;
        for _ in 0..self.decision_period {
            let result = self.world.step(&self.actions);
            self.trails.record(&self.world, false);
            reward += result.reward;
            if result.terminated || result.truncated {
                break;
            }
        }
        Ok((reward, self.world.terminated(), self.world.truncated()))
    }

    /// Agent `agent`'s observation, a new float32 array in the Table I layout: the zero-range vector, then
    /// the perception image (channels x 20 x 20), then the communication image (channels x 30 x 30).
    fn observe<'py>(&self, py: Python<'py>, agent: usize) -> PyResult<Bound<'py, PyArray1<f32>>> {
        if agent >= self.world.agent_count() {
            return Err(error(format!(
                "agent {agent}: this world has {} agents",
                self.world.agent_count()
            )));
        }
        let mut out = vec![0.0f32; self.world.observation_layout(agent).len()];
        self.world.observe(agent, &mut out);
        Ok(out.into_pyarray(py))
    }

    /// The global state the centralized critic sees (float32, `state_len`).
    fn state<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        let mut out = vec![0.0f32; self.world.global_state_len()];
        self.world.global_state(&mut out);
        out.into_pyarray(py)
    }

    /// The picture `tender run --out` draws (area, coverage, trails, poses) as an RGB uint8 array of shape
    /// `(height, width, 3)`, the longest side `max_side` pixels.
    #[pyo3(signature = (max_side = 800.0))]
    fn render<'py>(&self, py: Python<'py>, max_side: f32) -> PyResult<Bound<'py, PyArray3<u8>>> {
        if !(max_side.is_finite() && (16.0..=8192.0).contains(&max_side)) {
            return Err(error(format!(
                "max_side {max_side}: must be between 16 and 8192 pixels"
            )));
        }
        let mut trails = Trails {
            stride: self.trails.stride,
            points: self.trails.points.clone(),
        };
        trails.record(&self.world, true);
        let pixmap = draw(&self.world, &trails, max_side).map_err(|e| error(format!("{e:#}")))?;
        let (w, h) = (pixmap.width() as usize, pixmap.height() as usize);
        // The picture is opaque, so premultiplied RGBA is plain RGBA; drop alpha.
        let rgb: Vec<u8> = pixmap
            .data()
            .chunks_exact(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect();
        let array = rgb.into_pyarray(py);
        array
            .reshape([h, w, 3])
            .map_err(|e| error(format!("render: {e}")))
    }

    #[getter]
    fn name(&self) -> String {
        self.world.scenario().name.clone()
    }
    #[getter]
    fn workers(&self) -> usize {
        self.world.worker_count()
    }
    #[getter]
    fn stations(&self) -> usize {
        self.world.station_count()
    }
    #[getter]
    fn interferers(&self) -> usize {
        self.world.interferer_count()
    }
    #[getter]
    fn agents(&self) -> usize {
        self.world.agent_count()
    }
    #[getter]
    fn energy(&self) -> &'static str {
        match self.world.energy_mode() {
            EnergyMode::Hard => "hard",
            EnergyMode::Soft => "soft",
        }
    }
    #[getter]
    fn decision_period(&self) -> u32 {
        self.decision_period
    }
    #[getter]
    fn state_len(&self) -> usize {
        self.world.global_state_len()
    }
    #[getter]
    fn max_steps(&self) -> u32 {
        self.world.scenario().sim.max_steps
    }
    #[getter]
    fn dt(&self) -> f32 {
        self.world.scenario().sim.dt
    }
    #[getter]
    fn seed(&self) -> u64 {
        self.world.seed()
    }
    #[getter]
    fn steps(&self) -> u32 {
        self.world.steps()
    }
    #[getter]
    fn time(&self) -> f32 {
        self.world.time()
    }
    #[getter]
    fn coverage(&self) -> f64 {
        self.world.coverage()
    }
    #[getter]
    fn t_finish(&self) -> Option<f32> {
        self.world.t_finish()
    }
    #[getter]
    fn recharges(&self) -> u32 {
        self.world.total_recharges()
    }
    #[getter]
    fn collisions(&self) -> u64 {
        self.world.total_collisions()
    }
    #[getter]
    fn terminated(&self) -> bool {
        self.world.terminated()
    }
    #[getter]
    fn truncated(&self) -> bool {
        self.world.truncated()
    }
    #[getter]
    fn episode(&self) -> u64 {
        self.episode
    }
    /// The lowest charge a worker can reach in an episode (see [`min_charge`]).
    #[getter]
    fn min_charge(&self) -> f32 {
        min_charge(&self.world)
    }
    /// Charge of each worker (energy over capacity; below 0 only in soft energy).
    #[getter]
    fn charges(&self) -> Vec<f32> {
        (0..self.world.worker_count())
            .map(|w| self.world.charge(w))
            .collect()
    }
}

/// The lowest charge a worker can reach in an episode: 0 in hard energy; in soft energy a worker starts
/// full and loses at most `discharge_rate * dt` per step for at most `max_steps` steps.
fn min_charge(world: &World) -> f32 {
    match world.energy_mode() {
        EnergyMode::Hard => 0.0,
        EnergyMode::Soft => {
            let s = world.scenario();
            let drain = s.workers.discharge_rate as f64 * s.sim.dt as f64 * s.sim.max_steps as f64;
            (1.0 - drain / s.workers.energy_capacity as f64).min(0.0) as f32
        }
    }
}

/// `(zero-range length, perception channels, perception size, communication channels, communication size)`
/// of a role's observation, for the Python side's spaces.
#[pyfunction]
fn observation_layout(role: &str) -> PyResult<(usize, usize, usize, usize, usize)> {
    let role = match role {
        "worker" => Role::Worker,
        "station" => Role::Station,
        other => {
            return Err(error(format!(
                "role `{other}`: must be `worker` or `station`"
            )));
        }
    };
    let layout = ObservationLayout::for_role(role);
    Ok((
        ZERO_RANGE_LEN,
        layout.perception_channels,
        PERCEPTION_SIZE,
        layout.communication_channels,
        COMMUNICATION_SIZE,
    ))
}

/// `num_envs` worlds of one scenario on one shared map, stepped together in Rust (on all cores, without the
/// GIL) and observed into numpy arrays the caller owns.
///
/// Same-step autoreset: a world whose episode ends in a `step` is reset at once with its next seed, and the
/// observation written for it is the new episode's first; `terminated`/`truncated` flag the step that ended
/// the old one, whose coverage and T_finish are in `episode_coverage`/`episode_t_finish` (NaN: not finished).
#[pyclass(name = "VectorWorld", module = "tender._tender")]
pub struct PyVectorWorld {
    worlds: Vec<World>,
    /// Episodes begun per world: world `i`'s `e`-th episode has seed `seed + i + e * num_envs`.
    episodes: Vec<u64>,
    seed: u64,
    decision_period: u32,
    actions: Vec<Action>,
    rewards: Vec<f32>,
}

impl PyVectorWorld {
    fn episode_seed(&self, world: usize) -> u64 {
        let n = self.worlds.len() as u64;
        self.seed
            .wrapping_add(world as u64)
            .wrapping_add(self.episodes[world].wrapping_mul(n))
    }

    fn agents_per_world(&self) -> usize {
        self.worlds[0].agent_count()
    }

    /// Writes every world's observations into the two role arrays (shape `(num_envs, count, len)`).
    fn observe_into(&self, workers_out: &mut [f32], stations_out: &mut [f32]) {
        let m = self.worlds[0].worker_count();
        let n = self.worlds[0].station_count();
        let worker_len = ObservationLayout::for_role(Role::Worker).len();
        let station_len = ObservationLayout::for_role(Role::Station).len();
        self.worlds
            .par_iter()
            .zip(workers_out.par_chunks_mut((m * worker_len).max(1)))
            .zip(stations_out.par_chunks_mut((n * station_len).max(1)))
            .for_each(|((world, w_out), s_out)| {
                for k in 0..m {
                    world.observe(k, &mut w_out[k * worker_len..(k + 1) * worker_len]);
                }
                for k in 0..n {
                    world.observe(m + k, &mut s_out[k * station_len..(k + 1) * station_len]);
                }
            });
    }

    fn check_observation_arrays(
        &self,
        workers: &PyReadwriteArray3<'_, f32>,
        stations: &PyReadwriteArray3<'_, f32>,
    ) -> PyResult<()> {
        let b = self.worlds.len();
        let w0 = &self.worlds[0];
        check_shape(
            "worker observations",
            workers.shape(),
            &[
                b,
                w0.worker_count(),
                ObservationLayout::for_role(Role::Worker).len(),
            ],
        )?;
        check_shape(
            "station observations",
            stations.shape(),
            &[
                b,
                w0.station_count(),
                ObservationLayout::for_role(Role::Station).len(),
            ],
        )
    }
}

fn contiguous<'a, T: numpy::Element, D: numpy::ndarray::Dimension>(
    what: &str,
    array: &'a mut numpy::PyReadwriteArray<'_, T, D>,
) -> PyResult<&'a mut [T]> {
    array
        .as_slice_mut()
        .map_err(|_| error(format!("{what}: must be a C-contiguous numpy array")))
}

#[pymethods]
impl PyVectorWorld {
    #[new]
    #[pyo3(signature = (scenario, num_envs, energy = "soft", decision_period = 1, seed = 0))]
    fn new(
        scenario: &str,
        num_envs: usize,
        energy: &str,
        decision_period: u32,
        seed: u64,
    ) -> PyResult<PyVectorWorld> {
        const MAX_ENVS: usize = 65_536;
        if !(1..=MAX_ENVS).contains(&num_envs) {
            return Err(error(format!(
                "num_envs {num_envs}: must be between 1 and {MAX_ENVS}"
            )));
        }
        let mode = energy_mode(energy)?;
        let decision_period = check_decision_period(decision_period)?;
        let scenario = load_scenario(scenario)?;
        let map = Arc::new(Map::build(&scenario));
        let scenario = Arc::new(scenario);
        let worlds: Vec<World> = (0..num_envs)
            .map(|_| World::with_map(Arc::clone(&scenario), Arc::clone(&map), mode))
            .collect();
        let agents = worlds[0].agent_count();
        let mut vector = PyVectorWorld {
            worlds,
            episodes: vec![0; num_envs],
            seed,
            decision_period,
            actions: vec![[0.0; 2]; num_envs * agents],
            rewards: vec![0.0; num_envs],
        };
        vector.reset_all(seed);
        Ok(vector)
    }

    /// Resets every world: world `i` with `seed + i`, the episode counters back to zero.
    fn reset_all(&mut self, seed: u64) {
        self.seed = seed;
        self.episodes.fill(0);
        for i in 0..self.worlds.len() {
            let s = self.episode_seed(i);
            self.worlds[i].reset(s);
        }
    }

    /// Writes every world's current observations into `workers` `(num_envs, workers, worker_len)` and
    /// `stations` `(num_envs, stations, station_len)`.
    fn observe(
        &self,
        py: Python<'_>,
        mut workers: PyReadwriteArray3<'_, f32>,
        mut stations: PyReadwriteArray3<'_, f32>,
    ) -> PyResult<()> {
        self.check_observation_arrays(&workers, &stations)?;
        let w = contiguous("worker observations", &mut workers)?;
        let s = contiguous("station observations", &mut stations)?;
        py.detach(|| self.observe_into(w, s));
        Ok(())
    }

    /// Steps every world with its actions (`(num_envs, agents, 2)` float32) for `decision_period` world steps
    /// and writes, in place: the new observations (if `workers`/`stations` are given), the summed rewards,
    /// the end flags and, for worlds whose episode just ended, its coverage and T_finish.
    ///
    /// With `final_workers`/`final_stations` (the shapes of the observation arrays), a world whose episode
    /// just ended also gets that episode's last observation written there before it is reset (rows of the
    /// other worlds are left as they were), for learners that bootstrap a truncated episode.
    #[allow(clippy::too_many_arguments)]
    #[pyo3(signature = (actions, rewards, terminated, truncated, episode_coverage, episode_t_finish, workers = None, stations = None, final_workers = None, final_stations = None))]
    fn step(
        &mut self,
        py: Python<'_>,
        actions: PyReadonlyArray3<'_, f32>,
        mut rewards: PyReadwriteArray1<'_, f32>,
        mut terminated: PyReadwriteArray1<'_, bool>,
        mut truncated: PyReadwriteArray1<'_, bool>,
        mut episode_coverage: PyReadwriteArray1<'_, f32>,
        mut episode_t_finish: PyReadwriteArray1<'_, f32>,
        workers: Option<PyReadwriteArray3<'_, f32>>,
        stations: Option<PyReadwriteArray3<'_, f32>>,
        final_workers: Option<PyReadwriteArray3<'_, f32>>,
        final_stations: Option<PyReadwriteArray3<'_, f32>>,
    ) -> PyResult<()> {
        let b = self.worlds.len();
        let agents = self.agents_per_world();
        check_shape("actions", actions.shape(), &[b, agents, 2])?;
        let view: ArrayView3<'_, f32> = actions.as_array();
        for (i, chunk) in self.actions.chunks_mut(agents).enumerate() {
            read_actions(view.index_axis(numpy::ndarray::Axis(0), i), Some(i), chunk)?;
        }
        for (what, shape) in [
            ("rewards", rewards.shape()),
            ("terminated", terminated.shape()),
            ("truncated", truncated.shape()),
            ("episode_coverage", episode_coverage.shape()),
            ("episode_t_finish", episode_t_finish.shape()),
        ] {
            check_shape(what, shape, &[b])?;
        }
        let mut observation_arrays = match (workers, stations) {
            (Some(w), Some(s)) => {
                self.check_observation_arrays(&w, &s)?;
                Some((w, s))
            }
            (None, None) => None,
            _ => {
                return Err(error(
                    "workers and stations: give both observation arrays or neither",
                ));
            }
        };
        let mut final_arrays = match (final_workers, final_stations) {
            (Some(w), Some(s)) => {
                self.check_observation_arrays(&w, &s)?;
                Some((w, s))
            }
            (None, None) => None,
            _ => {
                return Err(error(
                    "final_workers and final_stations: give both arrays or neither",
                ));
            }
        };
        let finals = match final_arrays.as_mut() {
            Some((w, s)) => Some((
                contiguous("final worker observations", w)?,
                contiguous("final station observations", s)?,
            )),
            None => None,
        };
        let rewards_out = contiguous("rewards", &mut rewards)?;
        let terminated_out = contiguous("terminated", &mut terminated)?;
        let truncated_out = contiguous("truncated", &mut truncated)?;
        let coverage_out = contiguous("episode_coverage", &mut episode_coverage)?;
        let t_finish_out = contiguous("episode_t_finish", &mut episode_t_finish)?;
        let observations = match observation_arrays.as_mut() {
            Some((w, s)) => Some((
                contiguous("worker observations", w)?,
                contiguous("station observations", s)?,
            )),
            None => None,
        };
        let (m, n) = (self.workers(), self.stations());
        let worker_len = ObservationLayout::for_role(Role::Worker).len();
        let station_len = ObservationLayout::for_role(Role::Station).len();
        let mut finals = finals;
        py.detach(|| {
            let period = self.decision_period;
            self.worlds
                .par_iter_mut()
                .zip(self.actions.par_chunks(agents))
                .zip(self.rewards.par_iter_mut())
                .for_each(|((world, a), r)| *r = step_held(world, a, period));
            for i in 0..b {
                let world = &self.worlds[i];
                rewards_out[i] = self.rewards[i];
                terminated_out[i] = world.terminated();
                truncated_out[i] = world.truncated();
                if world.terminated() || world.truncated() {
                    if let Some((fw, fs)) = finals.as_mut() {
                        for k in 0..m {
                            let at = (i * m + k) * worker_len;
                            world.observe(k, &mut fw[at..at + worker_len]);
                        }
                        for k in 0..n {
                            let at = (i * n + k) * station_len;
                            world.observe(m + k, &mut fs[at..at + station_len]);
                        }
                    }
                    coverage_out[i] = world.coverage() as f32;
                    t_finish_out[i] = world.t_finish().unwrap_or(f32::NAN);
                    self.episodes[i] += 1;
                    let seed = self.episode_seed(i);
                    self.worlds[i].reset(seed);
                } else {
                    coverage_out[i] = f32::NAN;
                    t_finish_out[i] = f32::NAN;
                }
            }
            if let Some((w, s)) = observations {
                self.observe_into(w, s);
            }
        });
        Ok(())
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.worlds.len()
    }
    #[getter]
    fn workers(&self) -> usize {
        self.worlds[0].worker_count()
    }
    #[getter]
    fn stations(&self) -> usize {
        self.worlds[0].station_count()
    }
    #[getter]
    fn agents(&self) -> usize {
        self.agents_per_world()
    }
    #[getter]
    fn decision_period(&self) -> u32 {
        self.decision_period
    }
    #[getter]
    fn min_charge(&self) -> f32 {
        min_charge(&self.worlds[0])
    }
    /// The seed each world's current episode was reset with.
    #[getter]
    fn seeds(&self) -> Vec<u64> {
        (0..self.worlds.len())
            .map(|i| self.episode_seed(i))
            .collect()
    }
    /// Coverage of each world's current episode.
    #[getter]
    fn coverages(&self) -> Vec<f64> {
        self.worlds.iter().map(World::coverage).collect()
    }
}

/// A planner of `tender run`: greedy, mobile-bcd, static-mstc, mobile-mstc, or learned (a policy file; by
/// default the shipped one of the world's scenario).
#[pyclass(name = "Planner", module = "tender._tender")]
pub struct PyPlanner {
    // A `Mutex` only because Python objects must be shareable between threads; calls hold the GIL anyway.
    planner: std::sync::Mutex<Box<dyn Planner>>,
    actions: Vec<Action>,
}

impl PyPlanner {
    fn planner(&self) -> std::sync::MutexGuard<'_, Box<dyn Planner>> {
        // A panic inside a planner poisons the lock; the planner's state is still what it was.
        self.planner.lock().unwrap_or_else(|p| p.into_inner())
    }
}

#[pymethods]
impl PyPlanner {
    #[new]
    #[pyo3(signature = (name, world, checkpoint = None))]
    fn new(name: &str, world: PyRef<'_, PyWorld>, checkpoint: Option<&str>) -> PyResult<PyPlanner> {
        let planner = tender_tools::planners::make(
            name,
            checkpoint.map(std::path::Path::new),
            world.world.scenario(),
        )
        .map_err(|e| error(format!("planner `{name}`: {e:#}")))?;
        Ok(PyPlanner {
            planner: std::sync::Mutex::new(planner),
            actions: Vec::new(),
        })
    }

    /// Called after every reset of the world, before the first `act`.
    fn reset(&mut self, world: PyRef<'_, PyWorld>) {
        self.planner().reset(&world.world);
    }

    /// The actions for the world's next step, float32 `(agents, 2)`.
    fn act<'py>(
        &mut self,
        py: Python<'py>,
        world: PyRef<'_, PyWorld>,
    ) -> PyResult<Bound<'py, numpy::PyArray2<f32>>> {
        let w = &world.world;
        self.actions.resize(w.agent_count(), [0.0; 2]);
        self.planner
            .get_mut()
            .unwrap_or_else(|p| p.into_inner())
            .act(w, &mut self.actions);
        let flat: Vec<f32> = self.actions.iter().flatten().copied().collect();
        flat.into_pyarray(py)
            .reshape([w.agent_count(), 2])
            .map_err(|e| error(format!("act: {e}")))
    }

    /// `None`, or why the planner has done all it can (the rest of the area is beyond it).
    fn give_up(&self, world: PyRef<'_, PyWorld>) -> Option<String> {
        self.planner().give_up(&world.world)
    }

    #[getter]
    fn name(&self) -> &'static str {
        self.planner().name()
    }
    #[getter]
    fn waits(&self) -> u32 {
        self.planner().waits()
    }
}

/// The runtime's message headers as `{type_name: (size, alignment, [(field, offset, size), ...])}`, for the
/// ctypes mirrors of the Python agent (`tender/agent.py`).
#[pyfunction]
fn message_layouts()
-> std::collections::BTreeMap<&'static str, (usize, usize, Vec<tender_runtime::FieldLayout>)> {
    tender_runtime::message_layouts()
        .into_iter()
        .map(|(name, size, align, fields)| (name, (size, align, fields)))
        .collect()
}

/// The settings every process of a cluster opens the services with (they must agree).
#[pyfunction]
fn service_settings() -> std::collections::BTreeMap<&'static str, usize> {
    std::collections::BTreeMap::from([
        (
            "protocol_version",
            tender_runtime::PROTOCOL_VERSION as usize,
        ),
        ("max_ports", tender_runtime::MAX_PORTS),
        ("state_buffer", tender_runtime::STATE_BUFFER),
        ("observation_buffer", tender_runtime::OBSERVATION_BUFFER),
        ("action_buffer", tender_runtime::ACTION_BUFFER),
        ("applied_action_bytes", tender_runtime::APPLIED_ACTION_BYTES),
    ])
}

/// Names `Planner` accepts.
#[pyfunction]
fn planner_names() -> Vec<&'static str> {
    tender_tools::planners::names()
}

/// Names of the built-in test cases.
#[pyfunction]
fn scenario_names() -> Vec<&'static str> {
    tender_world::scenario::builtin_names().collect()
}

#[pymodule]
fn _tender(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyWorld>()?;
    m.add_class::<PyVectorWorld>()?;
    m.add_class::<PyPlanner>()?;
    m.add_function(wrap_pyfunction!(observation_layout, m)?)?;
    m.add_function(wrap_pyfunction!(planner_names, m)?)?;
    m.add_function(wrap_pyfunction!(message_layouts, m)?)?;
    m.add_function(wrap_pyfunction!(service_settings, m)?)?;
    m.add_function(wrap_pyfunction!(scenario_names, m)?)?;
    m.add("TenderError", m.py().get_type::<TenderError>())?;
    m.add("GIVE_UP_CHECK_STEPS", tender_agents::GIVE_UP_CHECK_STEPS)?;
    Ok(())
}
