//! Route following, shared by the three baselines: ride when docked, return to a station in time, follow
//! the route, then mop up; and the stations' rule of serving the needy worker or shadowing the worker with
//! the least energy to spare.
//!
//! Shared choices (ours, where the paper is silent; `docs/algorithms.md` §5.5):
//! - Energy becomes travel time (Sec. V-B of Tang, Gao, Lam 2022): a worker heads for the nearest station once
//!   its charge, less the energy of the trip there (path length / max speed x discharge rate x 1.3), reaches
//!   p_e; beside a station that never moves it waits until exhausted (only exhausted workers dock), beside
//!   one that moves it works on until then; it docks, recharges and resumes its route where it left it.
//! - Points the grid plan cannot reach (partly blocked blocks near walls) are mopped up at the end by the
//!   greedy planner's nearest-uncovered rule, so that every planner finishes with 100% coverage.

use glam::Vec2;

use tender_world::{Action, Role, World};

use crate::route::{
    Mover, REACHED, RETURN_TRIP_FACTOR, SHADOW_DISTANCE, dock_approach, make_way, must_return,
    nearest_station, return_slack, segment_distance,
};
use crate::{GreedyPlanner, Planner};

/// A returning worker of a team whose stations never move changes the station it heads for only when
/// another's path is shorter than this fraction of the one it heads for, less [`RETURN_SWITCH_SLACK`]
/// metres (the choice is measured again whenever the trip is).
const RETURN_SWITCH_FACTOR: f32 = 0.9;
const RETURN_SWITCH_SLACK: f32 = 1.0;

/// A returning worker this close (metres, centre to centre) to a station that moves goes on working until
/// it is exhausted ([`worker_action`]); the station, serving it, keeps within reach.
const WORK_NEAR_STATION: f32 = 4.0;

/// Steps between refreshes of each worker's trip length to the nearest station, at the least...
const TRIP_REFRESH_STEPS: u32 = 10;
/// ... and at the most.
const TRIP_REFRESH_MAX_STEPS: u32 = 600;

/// How many steps can pass before worker `w` could have to head back, given its trip of `trip` metres now:
/// each step its charge falls by at most `discharge x dt`, and the trip grows by at most what the worker and
/// a station drive in a step, so the return rule (`must_return`) cannot fire sooner. A path search over a
/// large map is the dearest part of a step; far from its return, a worker needs it rarely.
fn steps_before_return_possible(world: &World, w: usize, trip: f32) -> u32 {
    let s = world.scenario();
    let workers = &s.workers;
    if !trip.is_finite() || world.is_exhausted(w) {
        return TRIP_REFRESH_STEPS;
    }
    let per_metre = workers.discharge_rate / workers.max_linear_speed * RETURN_TRIP_FACTOR;
    let slack = return_slack(world, w, trip);
    let growth = (workers.max_linear_speed + s.stations.max_linear_speed) * s.sim.dt * per_metre;
    let fall = workers.discharge_rate * s.sim.dt;
    let steps = (slack / (growth + fall)).floor();
    if steps.is_finite() && steps > 0.0 {
        (steps as u32).clamp(TRIP_REFRESH_STEPS, TRIP_REFRESH_MAX_STEPS)
    } else {
        TRIP_REFRESH_STEPS
    }
}

/// One worker's progress along its route, and its energy state.
#[derive(Default, Clone)]
pub(crate) struct WorkerRoute {
    pub(crate) waypoints: Vec<Vec2>,
    pub(crate) next: usize,
    pub(crate) returning: bool,
    trip_checked_at: Option<u32>,
    trip: f32,
    /// Steps until the trip is measured again.
    trip_wait: u32,
    /// The route position when the worker last left a station: a worker that must turn back again without
    /// having passed a single waypoint since cannot reach the next one on a full charge, and skips it, so
    /// that every charge makes progress.
    next_at_departure: Option<usize>,
    /// Waypoints skipped that way.
    pub(crate) skipped: u32,
    /// The waypoint whose stretch (from the one before it) was last checked for ground left to cover.
    stretch_checked: Option<usize>,
    /// Mopping up: where the worker was when it last made [`MOP_UP_WAY`] of way, and at which step.
    mop_up_at: Vec2,
    mop_up_since: u32,
    /// The station (body index) at the end of the shortest path, as last measured, kept while its path is
    /// not clearly longer than the shortest ([`RETURN_SWITCH_FACTOR`], [`RETURN_SWITCH_SLACK`]).
    trip_station: Option<usize>,
    /// Stations never move (static-MSTC*): a returning worker heads for [`WorkerRoute::trip_station`]. The
    /// nearest station by straight-line distance can flip between two as the worker moves (a wall between),
    /// and two workers that followed the flips turned back and forth at a door until their batteries died.
    /// With mobile stations a returning worker heads for the straight-line nearest, which is the one the
    /// station rule ([`station_actions`]: each station takes the nearest needy worker) sends to it: heading
    /// for another, measured by path, left workers and stations apart (the robustness suite lost runs).
    stations_stay: bool,
}

impl WorkerRoute {
    /// A fresh route along `waypoints`.
    pub(crate) fn along(waypoints: Vec<Vec2>) -> WorkerRoute {
        WorkerRoute {
            waypoints,
            ..WorkerRoute::default()
        }
    }

    /// The same route, for a team whose stations never move.
    pub(crate) fn with_static_stations(self) -> WorkerRoute {
        WorkerRoute {
            stations_stay: true,
            ..self
        }
    }

    pub(crate) fn done(&self) -> bool {
        self.next >= self.waypoints.len()
    }
}

/// The remaining waypoints of every worker's route.
pub(crate) fn remaining(routes: &[WorkerRoute]) -> Vec<(usize, Vec<Vec2>)> {
    routes
        .iter()
        .enumerate()
        .filter(|(_, r)| !r.done())
        .map(|(w, r)| (w, r.waypoints[r.next..].to_vec()))
        .collect()
}

/// Worker behaviour shared by the baselines: ride when docked, return to a station in time, follow the
/// route, then mop up.
pub(crate) fn worker_action(
    world: &World,
    w: usize,
    route: &mut WorkerRoute,
    mover: &mut Mover,
    mop_up: &[MopUpAdvice],
) -> Action {
    if world.docked_on(w).is_some() {
        route.returning = false;
        route.trip_station = None;
        route.next_at_departure = Some(route.next);
        return [0.0, 0.0];
    }
    let p = world.position(w);
    // A returning worker of a team whose stations move needs no trip: it heads for the nearest station by
    // straight line and no longer asks whether to turn back. Measured anyway, its searches to far stations
    // (each busy with another worker) were most of mobile-BCD's time on a 400 x 300 m field.
    let trip_needed = !route.returning || route.stations_stay;
    if trip_needed
        && route
            .trip_checked_at
            .is_none_or(|at| world.steps() >= at + route.trip_wait)
    {
        let m = world.worker_count();
        let lengths: Vec<(usize, f32)> = (m..m + world.station_count())
            .filter_map(|st| Some((st, mover.path_length(p, world.position(st))?)))
            .collect();
        let shortest = lengths.iter().copied().min_by(|a, b| a.1.total_cmp(&b.1));
        route.trip = shortest.map_or(f32::INFINITY, |(_, length)| length);
        let kept = route.trip_station.filter(|&kept| {
            lengths.iter().any(|&(st, length)| {
                st == kept && RETURN_SWITCH_FACTOR * length - RETURN_SWITCH_SLACK <= route.trip
            })
        });
        route.trip_station = kept.or(shortest.map(|(st, _)| st));
        route.trip_checked_at = Some(world.steps());
        route.trip_wait = steps_before_return_possible(world, w, route.trip);
    }
    if route.returning || must_return(world, w, route.trip) {
        if !route.returning && !route.done() && route.next_at_departure == Some(route.next) {
            route.next += 1;
            route.skipped += 1;
        }
        route.returning = true;
        let chosen = route.trip_station.filter(|_| route.stations_stay);
        let Some(station) = chosen.or_else(|| nearest_station(world, w)) else {
            return [0.0, 0.0];
        };
        // Beside a station that moves, a worker that is not yet exhausted works on: it still counts as
        // returning, so the station keeps coming to it, and it docks once exhausted (only exhausted workers
        // dock). Waiting idle beside it wasted the rest of the charge: with one station for two workers in
        // different lanes, a worker turned back after a third of its lane and each charge added almost
        // nothing (gen-lanes-small-4: 37% covered when time ran out).
        if !route.stations_stay
            && !world.is_exhausted(w)
            && world.position(station).distance(p) < WORK_NEAR_STATION
        {
            return route_action(world, w, route, mover, mop_up);
        }
        return mover.drive(
            world,
            w,
            world.position(station),
            dock_approach(world),
            &[station],
        );
    }
    route_action(world, w, route, mover, mop_up)
}

/// The action that follows the route (or the mop-up once it is done).
fn route_action(
    world: &World,
    w: usize,
    route: &mut WorkerRoute,
    mover: &mut Mover,
    mop_up: &[MopUpAdvice],
) -> Action {
    let p = world.position(w);
    // A waypoint is passed when reached, or when close and occupied by a robot that is not moving away
    // (a parked station): its cell is covered from nearby anyway.
    let occupied = |q: Vec2| {
        (0..world.agent_count()).any(|o| {
            o != w
                && world.position(o).distance(q) < world.body_radius(o) + world.body_radius(w) + 0.3
        })
    };
    while !route.done() {
        let q = route.waypoints[route.next];
        let d = p.distance(q);
        if d < REACHED || (d < world.scenario().workers.cover_radius.max(2.5) && occupied(q)) {
            route.next += 1;
            continue;
        }
        // A stretch of the route already covered (by another worker, or by this one's neighbouring
        // passes) is passed without driving it, once, when it comes next.
        if route.stretch_checked != Some(route.next) {
            route.stretch_checked = Some(route.next);
            let from = route.waypoints[route.next.saturating_sub(1)];
            if stretch_covered(world, from, q) {
                route.next += 1;
                continue;
            }
        }
        break;
    }
    if route.done() {
        let Some(&MopUpAdvice { action, goal }) = mop_up.get(w) else {
            return [0.0, 0.0];
        };
        // Greedy's steering turns on the spot for good beside a body that never moves (a static-MSTC*
        // station parked on its way, gen-ring-small-0): a worker that has made no way for a while drives to
        // greedy's goal with the mover for a spell, which plans round parked bodies.
        if p.distance(route.mop_up_at) > MOP_UP_WAY {
            route.mop_up_at = p;
            route.mop_up_since = world.steps();
        }
        let stuck_for = world.steps().saturating_sub(route.mop_up_since);
        if let Some(goal) = goal
            && stuck_for >= MOP_UP_STUCK_STEPS
        {
            if stuck_for >= MOP_UP_STUCK_STEPS + MOP_UP_MOVER_STEPS {
                route.mop_up_since = world.steps();
            }
            return mover.drive(world, w, goal, 0.0, &[]);
        }
        return action;
    }
    mover.drive(world, w, route.waypoints[route.next], 0.0, &[])
}

/// A mopping-up worker that has not moved this far (metres)...
const MOP_UP_WAY: f32 = 0.5;
/// ... in this many steps drives with the mover...
const MOP_UP_STUCK_STEPS: u32 = 100;
/// ... for this many steps.
const MOP_UP_MOVER_STEPS: u32 = 100;

/// What greedy would have a worker do to mop up: its action, and the goal it heads for.
#[derive(Clone, Copy)]
pub(crate) struct MopUpAdvice {
    action: Action,
    goal: Option<Vec2>,
}

/// Whether every coverable point within the cover radius of the segment from `a` to `b` is covered
/// already: driving it would cover nothing. Exact (every raster point of the band's bounding box is
/// measured against the segment): a check by discs along the segment missed the band's edges between
/// them, and skipping left slivers there that the mop-up fetched from far away. In a generated hall
/// (gen-lanes-small-4) mobile-BCD's workers drove 45-m lanes the other worker had swept, 300 s with no new
/// ground.
fn stretch_covered(world: &World, a: Vec2, b: Vec2) -> bool {
    let map = world.map();
    let raster = &map.raster;
    let covered = &world.covered().words;
    let radius = world.scenario().workers.cover_radius;
    let (low, high) = (
        a.min(b) - Vec2::splat(radius),
        a.max(b) + Vec2::splat(radius),
    );
    let cell = |v: f32, origin: f32, count: usize| {
        ((v - origin) / raster.resolution)
            .floor()
            .clamp(0.0, count as f32 - 1.0) as usize
    };
    let (c0, c1) = (
        cell(low.x, raster.origin[0], raster.cols),
        cell(high.x, raster.origin[0], raster.cols),
    );
    let (r0, r1) = (
        cell(low.y, raster.origin[1], raster.rows),
        cell(high.y, raster.origin[1], raster.rows),
    );
    let wpr = map.coverable.words_per_row;
    (r0..=r1).all(|row| {
        (c0 / 64..=c1 / 64).all(|word| {
            let i = row * wpr + word;
            let mut left = map.coverable.words[i] & !covered[i];
            while left != 0 {
                let col = word * 64 + left.trailing_zeros() as usize;
                left &= left - 1;
                if (c0..=c1).contains(&col)
                    && segment_distance(raster.centre(col, row), a, b) <= radius
                {
                    return false;
                }
            }
            true
        })
    })
}

/// Whether worker `w` needs a station to come to it: not docked, and returning or exhausted.
pub(crate) fn needs_station(world: &World, w: usize, route: &WorkerRoute) -> bool {
    world.docked_on(w).is_none() && (route.returning || world.is_exhausted(w))
}

/// Which worker each station shadows, kept from step to step ([`station_actions`]).
#[derive(Default, Clone)]
pub(crate) struct Shadows {
    worker: Vec<Option<usize>>,
}

/// A shadowing station changes worker only for one with this fraction of a battery less to spare: the
/// workers' spare energy changes with their trips as they drive, and a station that followed every change
/// drove back and forth between two workers (star, mobile-BCD, seeds 6 and 7: 166-174 s against 123-138).
const SHADOW_SWITCH_MARGIN: f32 = 0.05;

/// How little worker `w` has to spare before it must turn back for a station ([`return_slack`] over its
/// trip as last measured): the shadowing stations' order of need. A worker far from every station (the far
/// end of a long lane) is the one that turns back early without one; the lowest charge alone sent every
/// station after the same worker while the others turned back at three quarters of a charge (a stall of the
/// robustness suite, gen-lanes-medium-5).
fn shadow_need(world: &World, routes: &[WorkerRoute], w: usize) -> f32 {
    return_slack(world, w, routes[w].trip)
}

/// Station target: the nearest worker that needs it (exhausted or returning, not docked), else the released
/// worker with the least energy to spare before it must turn back ([`shadow_need`]), shadowed at a
/// distance. Each station, in order, takes a different one.
pub(crate) fn station_actions(
    world: &World,
    routes: &[WorkerRoute],
    mover: &mut Mover,
    shadows: &mut Shadows,
    actions: &mut [Action],
) {
    let m = world.worker_count();
    let capacity = world.scenario().workers.energy_capacity;
    shadows.worker.resize(world.station_count(), None);
    let mut taken = vec![false; m];
    for s in 0..world.station_count() {
        let body = m + s;
        let sp = world.position(body);
        let needy = (0..m)
            .filter(|&w| !taken[w] && needs_station(world, w, &routes[w]))
            .min_by(|&a, &b| {
                world
                    .position(a)
                    .distance(sp)
                    .total_cmp(&world.position(b).distance(sp))
            });
        actions[body] = if let Some(w) = needy {
            taken[w] = true;
            mover.drive(world, body, world.position(w), dock_approach(world), &[w])
        } else if let Some(w) = {
            let free = |w: usize| !taken[w] && world.docked_on(w).is_none();
            let neediest = (0..m).filter(|&w| free(w)).min_by(|&a, &b| {
                shadow_need(world, routes, a).total_cmp(&shadow_need(world, routes, b))
            });
            // Keep the worker shadowed unless another is clearly needier.
            let kept = shadows.worker[s].filter(|&k| {
                free(k)
                    && neediest.is_none_or(|n| {
                        shadow_need(world, routes, k)
                            <= shadow_need(world, routes, n) + SHADOW_SWITCH_MARGIN * capacity
                    })
            });
            kept.or(neediest)
        } {
            taken[w] = true;
            shadows.worker[s] = Some(w);
            // Shadowing: keep near the worker, but never parked in front of it (in a door or a lane one
            // body wide, the worker would wait behind the station for good).
            match make_way(world, body, w) {
                Some(aside) => mover.drive(world, body, aside, REACHED, &[]),
                None => mover.drive(world, body, world.position(w), SHADOW_DISTANCE, &[]),
            }
        } else {
            [0.0, 0.0]
        };
    }
}

/// Workers that follow routes, as static-MSTC* and mobile-BCD run them: their routes, the mover of worker
/// bodies, and the greedy planner that mops up once a route is done.
#[derive(Default)]
pub(crate) struct Followers {
    pub(crate) routes: Vec<WorkerRoute>,
    mover: Option<Mover>,
    greedy: GreedyPlanner,
    mop_up: Vec<MopUpAdvice>,
    mop_up_scratch: Vec<Action>,
}

impl Followers {
    /// Starts an episode along `routes`, driving worker bodies with `mover`.
    pub(crate) fn reset(&mut self, world: &World, routes: Vec<WorkerRoute>, mover: Mover) {
        self.routes = routes;
        self.mover = Some(mover);
        self.greedy.reset(world);
        // The mop-up drives workers only (the stations keep their own rules): skip greedy's station paths.
        self.greedy.plan_only(Role::Worker);
    }

    /// Every worker's action: ride when docked, return in time, follow the route, then mop up.
    pub(crate) fn act(&mut self, world: &World, actions: &mut [Action]) {
        let mover = self.mover.as_mut().expect("reset first");
        mop_up_actions(
            world,
            &self.routes,
            &mut self.greedy,
            &mut self.mop_up_scratch,
            &mut self.mop_up,
            true,
        );
        for (w, route) in self.routes.iter_mut().enumerate() {
            actions[w] = worker_action(world, w, route, mover, &self.mop_up);
        }
    }

    /// Mops up only within `allowed` (what the planner can serve; everything for `None`).
    pub(crate) fn restrict_mop_up(&mut self, allowed: Option<crate::greedy::Allowed>) {
        self.greedy.restrict_targets(allowed);
    }

    /// Wait events of the workers so far.
    pub(crate) fn waits(&self) -> u32 {
        self.mover.as_ref().map_or(0, |m| m.waits)
    }

    /// The remaining waypoints of every worker's route.
    pub(crate) fn remaining(&self) -> Vec<(usize, Vec<Vec2>)> {
        remaining(&self.routes)
    }
}

/// Runs the greedy planner for mop-up when some worker has finished its route (into `actions`, scratch),
/// and gives each worker's action and goal; with `wide_claims`, the workers that mop up search with the
/// mop-up's wider claims ([`GreedyPlanner::spread_claims`]).
pub(crate) fn mop_up_actions(
    world: &World,
    routes: &[WorkerRoute],
    greedy: &mut GreedyPlanner,
    actions: &mut Vec<Action>,
    out: &mut Vec<MopUpAdvice>,
    wide_claims: bool,
) {
    out.clear();
    actions.clear();
    actions.resize(world.agent_count(), [0.0, 0.0]);
    if routes.iter().any(WorkerRoute::done) {
        let mopping: Vec<bool> = routes.iter().map(|r| wide_claims && r.done()).collect();
        greedy.spread_claims(&mopping);
        greedy.act(world, actions);
    }
    out.extend((0..world.worker_count()).map(|w| MopUpAdvice {
        action: actions[w],
        goal: greedy.worker_goal(w),
    }));
}
