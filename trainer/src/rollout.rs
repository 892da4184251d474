//! The training worlds of a rollout: parallel worlds of one team (soft or hard energy, the episode rules and
//! the coverage-goal curriculum of `crate::episodes`), their per-role observation rows, and how each training
//! episode ended. `poca.rs` steps them (`poca::collect_chunk`).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use tender_world::{Role, Scenario, World};

use crate::episodes::{EpisodeClock, EpisodeRules, FrontierShaping, GoalCurriculum};
use crate::nn::fit;
use crate::poca::Hyperparameters;
use crate::team::Team;

/// Parallel worlds and the observations of their current states.
pub struct Rollout {
    pub team: Team,
    pub worlds: Vec<World>,
    /// Per role `(envs · count, obs len)`.
    pub obs: [Vec<f32>; 2],
    pub rng: ChaCha8Rng,
    pub next_seed: u64,
    /// Running episode return of each env.
    pub episode_returns: Vec<f32>,
    /// Decision counters of each env's episode (for the decision cap and the no-progress cut).
    pub clocks: Vec<EpisodeClock>,
    /// Each env's frontier shaping state (`None` with the shaping off).
    pub shaping: Vec<Option<FrontierShaping>>,
    pub rules: EpisodeRules,
    pub goals: GoalCurriculum,
    /// How often a training episode starts in the end game.
    pub endgame: EndgameStarts,
    /// One imitation expert per world ([`Hyperparameters::imitation_expert`]), reset with its world's
    /// episodes; empty without one.
    pub experts: Vec<crate::expert::Expert>,
    /// One mop-up per world ([`Hyperparameters::mop_up_seconds`]), reset with its world's episodes; empty
    /// without one.
    pub takeovers: Vec<tender_agents::mop_up::MopUpTakeover>,
}

/// Starts other than the scenario's: end-game starts ([`Hyperparameters::endgame_starts`],
/// [`Hyperparameters::endgame_holes`]) and part starts ([`Hyperparameters::region_starts`],
/// [`Hyperparameters::region_radius`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EndgameStarts {
    /// Fraction of episodes that start in the end game.
    pub fraction: f32,
    /// Most holes per end-game start.
    pub holes: u32,
    /// Fraction of episodes that are a part of the area (drawn after the end-game share).
    pub regions: f32,
    /// Radius of a part start's region, in metres.
    pub region_radius: f32,
}

/// Least and most radius of a hole, in cover radii: from a sliver a worker clips in passing to a patch
/// it must sweep (the leftovers seen at the end of corridor and campus episodes are slivers along walls
/// and corners of up to about one cover disc; `docs/learning.md`).
const HOLE_RADIUS: (f32, f32) = (0.25, 1.0);
/// Tries to draw a raster cell that a start state accepts (a free spot, an uncovered point).
const CELL_DRAWS: usize = 10_000;

/// A raster cell drawn uniformly until `accept` takes one (at most [`CELL_DRAWS`] tries).
fn draw_cell(
    rng: &mut ChaCha8Rng,
    raster: &tender_world::map::Grid,
    mut accept: impl FnMut(usize, usize) -> bool,
) -> Option<(usize, usize)> {
    use rand::RngExt;
    (0..CELL_DRAWS).find_map(|_| {
        let (col, row) = (
            rng.random_range(0..raster.cols),
            rng.random_range(0..raster.rows),
        );
        accept(col, row).then_some((col, row))
    })
}
/// Salt of the end-game draws' generator, so that they do not share a stream with the world's.
const ENDGAME_SALT: u64 = 0xE17D_6A3E_5EED_0001;

/// Resets `world` to episode `seed`; with `endgame` on, a drawn share of episodes then starts late: the
/// workers and stations at drawn free spots, each worker's charge drawn from empty to full, and the area
/// covered except 1 to `endgame.holes` discs around uncovered coverable points
/// ([`World::precover_except`]). A further drawn share (`endgame.regions`) is a part of the area: all of
/// it covered but one disc of `endgame.region_radius` around a drawn uncovered point, the whole team at
/// drawn free spots inside that disc with full batteries ([`begin_region`]). Every draw flows from
/// `seed`, so an episode is the same whenever it is played. Returns whether the episode started late.
pub fn begin_episode(world: &mut World, seed: u64, endgame: EndgameStarts) -> bool {
    use rand::RngExt;
    world.reset(seed);
    if endgame.fraction <= 0.0 && endgame.regions <= 0.0 {
        return false;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ ENDGAME_SALT);
    let draw = rng.random::<f32>();
    if draw >= endgame.fraction {
        return draw < endgame.fraction + endgame.regions
            && begin_region(world, &mut rng, endgame.region_radius);
    }
    // Bodies anywhere, batteries anywhere from empty to full: the end game of a real episode finds the
    // team spread out and spent.
    let raster = world.map().raster;
    scatter_team(world, &mut rng, |_| true);
    for worker in 0..world.worker_count() {
        let charge = rng.random_range(0.0..=1.0f32);
        world.set_charge(worker, charge);
    }
    let count = rng.random_range(1..=endgame.holes.max(1));
    let cover = world.scenario().workers.cover_radius;
    let mut holes = Vec::with_capacity(count as usize);
    for _ in 0..count {
        let centre = draw_cell(&mut rng, &raster, |col, row| world.is_uncovered(col, row))
            .map(|(col, row)| raster.centre(col, row));
        let Some(centre) = centre else { break };
        let radius = cover * rng.random_range(HOLE_RADIUS.0..HOLE_RADIUS.1);
        holes.push((centre, radius));
    }
    if !holes.is_empty() {
        world.precover_except(&holes);
    }
    true
}

/// A part start (a decomposed task): the area covered but one disc of `radius` metres around a drawn
/// uncovered point, the team (workers and stations; the scenario's batteries, full) at drawn free spots
/// inside it, so that the sweep of one region is seen to its end, finish bonus included, many times per
/// stage. The campus teams sweep for a thousand simulated seconds before any end (`docs/learning.md`).
/// `false` (the scenario's own start, as reset) when no uncovered point is drawn.
fn begin_region(world: &mut World, rng: &mut ChaCha8Rng, radius: f32) -> bool {
    let raster = world.map().raster;
    let Some(centre) = draw_cell(rng, &raster, |col, row| world.is_uncovered(col, row))
        .map(|(col, row)| raster.centre(col, row))
    else {
        return false;
    };
    scatter_team(world, rng, |p| p.distance(centre) <= radius);
    world.precover_except(&[(centre, radius)]);
    true
}

/// Every agent to a drawn free spot (a raster cell centre that `within` takes), facing a drawn heading;
/// an agent for which no spot is drawn stays where it is.
fn scatter_team(world: &mut World, rng: &mut ChaCha8Rng, within: impl Fn(glam::Vec2) -> bool) {
    use rand::RngExt;
    let raster = world.map().raster;
    for agent in 0..world.agent_count() {
        let spot = draw_cell(rng, &raster, |col, row| {
            let p = raster.centre(col, row);
            within(p) && world.spot_is_free(agent, p)
        })
        .map(|(col, row)| raster.centre(col, row));
        let heading = rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
        if let Some(p) = spot {
            world.place_agent(agent, p, heading);
        }
    }
}

/// How one training episode ended.
#[derive(Clone, Copy, Debug)]
pub struct EpisodeEnd {
    pub extrinsic_return: f32,
    pub coverage: f64,
    pub t_finish: Option<f32>,
    pub steps: u32,
    /// Ended as a success (full coverage or the coverage goal of the time).
    pub success: bool,
}

impl EpisodeEnd {
    /// Floats of one episode end in a chunk ([`EpisodeEnd::to_floats`]).
    pub const FLOATS: usize = 5;

    /// Return, coverage, T_finish (-1: not finished), world steps, success (0 or 1). Steps are exact in an
    /// `f32` up to 2^24, far beyond any episode's step cap.
    pub fn to_floats(&self) -> [f32; Self::FLOATS] {
        [
            self.extrinsic_return,
            self.coverage as f32,
            self.t_finish.unwrap_or(-1.0),
            self.steps as f32,
            self.success as u8 as f32,
        ]
    }

    /// Reads what [`EpisodeEnd::to_floats`] wrote (coverage comes back at `f32` precision).
    pub fn from_floats(f: &[f32]) -> EpisodeEnd {
        EpisodeEnd {
            extrinsic_return: f[0],
            coverage: f[1] as f64,
            t_finish: (f[2] >= 0.0).then_some(f[2]),
            steps: f[3].clamp(0.0, u32::MAX as f32) as u32,
            success: f[4] == 1.0,
        }
    }
}

impl Rollout {
    pub fn new(scenario: &Scenario, hyper: &Hyperparameters, seed: u64) -> Rollout {
        let envs = hyper.envs;
        let team = Team::of(scenario).observing(hyper.observation_options());
        let base = World::new(scenario.clone(), hyper.energy_mode());
        let worlds_map = std::sync::Arc::clone(base.map_arc());
        let mut worlds = vec![base; envs];
        let endgame = EndgameStarts {
            fraction: hyper.endgame_starts,
            holes: hyper.endgame_holes,
            regions: hyper.region_starts,
            region_radius: hyper.region_radius,
        };
        let mut clocks = vec![EpisodeClock::default(); envs];
        for (i, w) in worlds.iter_mut().enumerate() {
            clocks[i].late_start = begin_episode(
                w,
                seed.wrapping_mul(1_000_003).wrapping_add(i as u64),
                endgame,
            );
        }
        let mut rollout = Rollout {
            team,
            worlds,
            obs: [Vec::new(), Vec::new()],
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x5eed),
            next_seed: seed.wrapping_mul(1_000_003).wrapping_add(envs as u64),
            episode_returns: vec![0.0; envs],
            clocks,
            shaping: FrontierShaping::for_worlds(&worlds_map, hyper.frontier_shaping, envs),
            rules: hyper.episode_rules(),
            goals: hyper.goal_curriculum(0),
            endgame,
            experts: Vec::new(),
            takeovers: Vec::new(),
        };
        if let Some(rule) = hyper.mop_up_rule() {
            for world in &rollout.worlds {
                let mut takeover = tender_agents::mop_up::MopUpTakeover::new(rule);
                takeover.reset(world);
                rollout.takeovers.push(takeover);
            }
        }
        if !hyper.imitation_expert.is_empty() {
            for world in &rollout.worlds {
                // `validate` has checked the name.
                let mut expert = crate::expert::Expert::new(
                    &hyper.imitation_expert,
                    hyper.imitation_from_coverage,
                )
                .expect("a validated expert name");
                expert.reset(world);
                rollout.experts.push(expert);
            }
        }
        rollout.observe();
        rollout
    }

    /// Resets world `e` to episode `seed` ([`begin_episode`]) with its expert and its mop-up, if any.
    pub(crate) fn begin(&mut self, e: usize, seed: u64) {
        self.clocks[e].late_start = begin_episode(&mut self.worlds[e], seed, self.endgame);
        if let Some(expert) = self.experts.get_mut(e) {
            expert.reset(&self.worlds[e]);
        }
        if let Some(takeover) = self.takeovers.get_mut(e) {
            takeover.reset(&self.worlds[e]);
        }
    }

    pub(crate) fn observe(&mut self) {
        let team = self.team;
        for role in Role::ALL {
            let r = role.index();
            let len = team.obs_len(role);
            let count = team.count(role);
            fit(&mut self.obs[r], self.worlds.len() * count * len);
        }
        let [worker_obs, station_obs] = &mut self.obs;
        let w_len = team.obs_len(Role::Worker) * team.workers;
        let s_len = team.obs_len(Role::Station) * team.stations;
        let worker_chunks: Vec<&mut [f32]> = if w_len > 0 {
            worker_obs.chunks_mut(w_len).collect()
        } else {
            Vec::new()
        };
        let station_chunks: Vec<&mut [f32]> = if s_len > 0 {
            station_obs.chunks_mut(s_len).collect()
        } else {
            Vec::new()
        };
        let mut worker_iter = worker_chunks.into_iter();
        let mut station_iter = station_chunks.into_iter();
        let jobs: Vec<ObserveJob> = self
            .worlds
            .iter()
            .map(|w| (w, worker_iter.next(), station_iter.next()))
            .collect();
        jobs.into_par_iter()
            .for_each(|(world, wo, so)| observe_team(world, team, wo, so));
    }
}

/// One world and where its workers' and stations' observations go.
type ObserveJob<'a> = (&'a World, Option<&'a mut [f32]>, Option<&'a mut [f32]>);

/// Writes one world's agent observations into per-role rows, with the team's observation options.
pub fn observe_team(
    world: &World,
    team: Team,
    workers: Option<&mut [f32]>,
    stations: Option<&mut [f32]>,
) {
    let options = team.observation;
    if let Some(out) = workers {
        let len = team.obs_len(Role::Worker);
        for k in 0..team.workers {
            world.observe_with(k, options, &mut out[k * len..(k + 1) * len]);
        }
    }
    if let Some(out) = stations {
        let len = team.obs_len(Role::Station);
        for k in 0..team.stations {
            world.observe_with(team.workers + k, options, &mut out[k * len..(k + 1) * len]);
        }
    }
}
