//! The paper's baselines (Sec. V-B), executed in the same world through the same actions as every agent:
//! static-MSTC*, mobile-MSTC* and mobile-BCD, all with wait-and-move around other bodies.
//!
//! Shared choices (ours, where the paper is silent):
//! - Fine cells have side `cover_radius * sqrt(2)`, so a worker at a cell centre covers the whole cell; a cell
//!   is free when a worker body fits at its centre.
//! - Energy becomes travel time (Sec. V-B): a worker heads for the nearest station once its charge, less the
//!   energy of the trip there (path length / max speed x discharge rate x 1.3), reaches p_e; it waits there
//!   until exhausted, docks, recharges and resumes its route where it left it.
//! - Points the grid plan cannot reach (partly blocked blocks near walls) are mopped up at the end by the
//!   greedy planner's nearest-uncovered rule, so that every planner finishes with 100% coverage.

use tender_world::{Action, World};

use crate::grid::FineGrid;
use crate::mstc::{self, Split};
use crate::route::{Mover, REACHED, dist, must_return, nearest_station};
use crate::{GreedyPlanner, Planner};

/// Steps between refreshes of each worker's trip length to the nearest station.
const TRIP_REFRESH_STEPS: u32 = 10;
/// A station shadowing a worker keeps this distance, metres.
const SHADOW_DISTANCE: f32 = 3.0;

/// The fine grid of a world, row 0 at the top (largest y), and the world position of each cell centre.
pub struct WorldGrid {
    pub grid: FineGrid,
    pub side: f32,
    origin: [f32; 2],
    top: f32,
}

impl WorldGrid {
    pub fn new(world: &World, side: f32) -> WorldGrid {
        let raster = &world.map().raster;
        let width = raster.cols as f32 * raster.resolution;
        let height = raster.rows as f32 * raster.resolution;
        let cols = (width / side).ceil() as usize;
        let rows = (height / side).ceil() as usize;
        let origin = raster.origin;
        let top = origin[1] + height;
        let radius = world.scenario().workers.body_radius + crate::route::WALL_MARGIN;
        let mut free = vec![false; rows * cols];
        for r in 0..rows {
            for c in 0..cols {
                let p = [
                    origin[0] + (c as f32 + 0.5) * side,
                    top - (r as f32 + 0.5) * side,
                ];
                free[r * cols + c] = world.map().disc_is_free(p, radius);
            }
        }
        WorldGrid {
            grid: FineGrid { rows, cols, free },
            side,
            origin,
            top,
        }
    }

    pub fn centre(&self, cell: usize) -> [f32; 2] {
        let (r, c) = self.grid.row_col(cell);
        [
            self.origin[0] + (c as f32 + 0.5) * self.side,
            self.top - (r as f32 + 0.5) * self.side,
        ]
    }

    /// The top-left cell of the free 2x2 block nearest to `p` (among `allowed` cells, if given), skipping
    /// blocks in `taken`.
    pub fn nearest_block(
        &self,
        p: [f32; 2],
        allowed: Option<&[bool]>,
        taken: &[usize],
    ) -> Option<usize> {
        let coarse = self.grid.coarse();
        let mut best: Option<(usize, f32)> = None;
        for b in 0..coarse.present.len() {
            if !coarse.present[b] {
                continue;
            }
            let cell = self
                .grid
                .index(2 * (b / coarse.cols), 2 * (b % coarse.cols));
            if taken.contains(&cell) || allowed.is_some_and(|a| !a[cell]) {
                continue;
            }
            let c = self.centre(cell);
            let centre = [c[0] + 0.5 * self.side, c[1] - 0.5 * self.side];
            let d = dist(centre, p);
            if best.is_none_or(|(_, bd)| d < bd) {
                best = Some((cell, d));
            }
        }
        best.map(|(c, _)| c)
    }
}

/// One worker's progress along its route, and its energy state.
#[derive(Default, Clone)]
struct WorkerRoute {
    waypoints: Vec<[f32; 2]>,
    next: usize,
    returning: bool,
    trip_checked_at: Option<u32>,
    trip: f32,
}

impl WorkerRoute {
    fn done(&self) -> bool {
        self.next >= self.waypoints.len()
    }
}

/// Worker behaviour shared by the baselines: ride when docked, return to a station in time, follow the
/// route, then mop up.
fn worker_action(
    world: &World,
    w: usize,
    route: &mut WorkerRoute,
    mover: &mut Mover,
    mop_up: &[Action],
) -> Action {
    if world.docked_on(w).is_some() {
        route.returning = false;
        return [0.0, 0.0];
    }
    let p = world.position(w);
    if route
        .trip_checked_at
        .is_none_or(|at| world.steps() >= at + TRIP_REFRESH_STEPS)
    {
        let m = world.worker_count();
        route.trip = (m..m + world.station_count())
            .filter_map(|st| mover.path_length(p, world.position(st)))
            .fold(f32::INFINITY, f32::min);
        route.trip_checked_at = Some(world.steps());
    }
    if route.returning || must_return(world, w, route.trip) {
        route.returning = true;
        let Some(station) = nearest_station(world, w) else {
            return [0.0, 0.0];
        };
        let eps = world.scenario().workers.rendezvous_radius;
        return mover.drive(world, w, world.position(station), eps * 0.8, &[station]);
    }
    while !route.done() && dist(p, route.waypoints[route.next]) < REACHED {
        route.next += 1;
    }
    if route.done() {
        return mop_up[w];
    }
    mover.drive(world, w, route.waypoints[route.next], 0.0, &[])
}

/// Station target: the nearest worker that needs it (exhausted or returning, not docked), else the released
/// worker with the lowest charge, shadowed at a distance. Each station, in order, takes a different one.
fn station_actions(
    world: &World,
    routes: &[WorkerRoute],
    mover: &mut Mover,
    actions: &mut [Action],
) {
    let m = world.worker_count();
    let eps = world.scenario().workers.rendezvous_radius;
    let mut taken = vec![false; m];
    for s in 0..world.station_count() {
        let body = m + s;
        let sp = world.position(body);
        let needy = (0..m)
            .filter(|&w| {
                !taken[w]
                    && world.docked_on(w).is_none()
                    && (routes[w].returning || world.is_exhausted(w))
            })
            .min_by(|&a, &b| dist(world.position(a), sp).total_cmp(&dist(world.position(b), sp)));
        actions[body] = if let Some(w) = needy {
            taken[w] = true;
            mover.drive(world, body, world.position(w), eps * 0.8, &[w])
        } else if let Some(w) = (0..m)
            .filter(|&w| world.docked_on(w).is_none())
            .min_by(|&a, &b| world.charge(a).total_cmp(&world.charge(b)))
        {
            mover.drive(world, body, world.position(w), SHADOW_DISTANCE, &[])
        } else {
            [0.0, 0.0]
        };
    }
}

/// Runs the greedy planner for mop-up when some worker has finished its route.
fn mop_up_actions(
    world: &World,
    routes: &[WorkerRoute],
    greedy: &mut GreedyPlanner,
    out: &mut Vec<Action>,
) {
    out.resize(world.agent_count(), [0.0, 0.0]);
    if routes.iter().any(WorkerRoute::done) {
        greedy.act(world, out);
    }
}

/// Balanced-MSTC* pieces for the workers, as routes of cell centres, over the cells in `allowed` (all if
/// `None`), with each worker's depot the free block nearest to `depot_near[i]`.
fn mstc_routes(
    grid: &WorldGrid,
    allowed: Option<&[bool]>,
    depot_near: &[[f32; 2]],
) -> Vec<Vec<[f32; 2]>> {
    let masked;
    let fine = match allowed {
        Some(mask) => {
            masked = FineGrid {
                rows: grid.grid.rows,
                cols: grid.grid.cols,
                free: grid
                    .grid
                    .free
                    .iter()
                    .zip(mask)
                    .map(|(&f, &a)| f && a)
                    .collect(),
            };
            &masked
        }
        None => &grid.grid,
    };
    let restricted = WorldGrid {
        grid: fine.clone(),
        side: grid.side,
        origin: grid.origin,
        top: grid.top,
    };
    let mut depots = Vec::new();
    for &p in depot_near {
        match restricted.nearest_block(p, None, &depots) {
            Some(d) => depots.push(d),
            None => return vec![Vec::new(); depot_near.len()],
        }
    }
    match mstc::plan(fine, &depots, Split::Balanced) {
        Ok(plan) => plan
            .robots
            .iter()
            .map(|r| {
                (0..r.piece_len)
                    .map(|i| restricted.centre(plan.tour[(r.piece_start + i) % plan.tour.len()]))
                    .collect()
            })
            .collect(),
        // Depots in separate regions: fall back to one plan per depot on its own region.
        Err(_) => depots
            .iter()
            .map(|&d| match mstc::plan(fine, &[d], Split::Balanced) {
                Ok(plan) => plan.tour.iter().map(|&c| restricted.centre(c)).collect(),
                Err(_) => Vec::new(),
            })
            .collect(),
    }
}

/// static-MSTC*: stations stay at their start; each worker runs its Balanced-MSTC* piece of one STC tour over
/// the whole area and returns to the nearest station to recharge.
#[derive(Default)]
pub struct StaticMstc {
    routes: Vec<WorkerRoute>,
    worker_mover: Option<Mover>,
    greedy: GreedyPlanner,
    mop_up: Vec<Action>,
}

impl StaticMstc {
    pub fn waits(&self) -> u32 {
        self.worker_mover.as_ref().map_or(0, |m| m.waits)
    }
}

impl Planner for StaticMstc {
    fn name(&self) -> &'static str {
        "static-mstc"
    }

    fn reset(&mut self, world: &World) {
        let side = world.scenario().workers.cover_radius * std::f32::consts::SQRT_2;
        let grid = WorldGrid::new(world, side);
        let starts: Vec<[f32; 2]> = (0..world.worker_count())
            .map(|w| world.position(w))
            .collect();
        self.routes = mstc_routes(&grid, None, &starts)
            .into_iter()
            .map(|waypoints| WorkerRoute {
                waypoints,
                ..WorkerRoute::default()
            })
            .collect();
        self.worker_mover = Some(Mover::new(world, world.scenario().workers.body_radius));
        self.greedy.reset(world);
    }

    fn act(&mut self, world: &World, actions: &mut [Action]) {
        mop_up_actions(world, &self.routes, &mut self.greedy, &mut self.mop_up);
        let mover = self.worker_mover.as_mut().expect("reset first");
        for (w, route) in self.routes.iter_mut().enumerate() {
            actions[w] = worker_action(world, w, route, mover, &self.mop_up);
        }
        for a in &mut actions[world.worker_count()..] {
            *a = [0.0, 0.0];
        }
    }

    fn waits(&self) -> u32 {
        StaticMstc::waits(self)
    }
}

/// Lane width as a fraction of the cover diameter: a little overlap absorbs path-following wobble.
const LANE_OVERLAP: f32 = 0.9;

/// Free navigation cells reachable from `start`, as a mask.
fn reachable(nav: &crate::nav::NavGrid, start: [f32; 2]) -> Vec<bool> {
    let mut seen = vec![false; nav.free.len()];
    let Some(s) = nav.nearest_free(start) else {
        return seen;
    };
    let (cols, rows) = (nav.grid.cols, nav.grid.rows);
    let mut stack = vec![s];
    seen[s] = true;
    while let Some(c) = stack.pop() {
        let (col, row) = (c % cols, c / cols);
        let mut push = |n: usize| {
            if nav.free[n] && !seen[n] {
                seen[n] = true;
                stack.push(n);
            }
        };
        if col > 0 {
            push(c - 1);
        }
        if col + 1 < cols {
            push(c + 1);
        }
        if row > 0 {
            push(c - cols);
        }
        if row + 1 < rows {
            push(c + cols);
        }
    }
    seen
}

/// mobile-BCD: boustrophedon cells over the workers' free space, lanes spaced by the cover width in
/// depth-first cell order, split evenly (by length) into one contiguous run per worker; stations always move
/// to the nearest worker that needs a recharge.
#[derive(Default)]
pub struct MobileBcd {
    routes: Vec<WorkerRoute>,
    worker_mover: Option<Mover>,
    station_mover: Option<Mover>,
    greedy: GreedyPlanner,
    mop_up: Vec<Action>,
    /// Number of boustrophedon cells, for reports.
    pub cells: usize,
}

impl MobileBcd {
    fn lanes(&mut self, world: &World, nav: &crate::nav::NavGrid) -> Vec<[[f32; 2]; 2]> {
        let free = reachable(nav, world.position(0));
        let (rows, cols) = (nav.grid.rows, nav.grid.cols);
        let decomposition = crate::bcd::decompose(&free, rows, cols);
        self.cells = decomposition.cells.len();
        if decomposition.cells.is_empty() {
            return Vec::new();
        }
        let start = nav
            .nearest_free(world.position(0))
            .map_or(0, |c| decomposition.label[c] as usize);
        let cover = world.scenario().workers.cover_radius;
        let spacing = ((2.0 * cover * LANE_OVERLAP) / nav.grid.resolution).floor() as usize;
        let mut lanes = Vec::new();
        let mut last_point = world.position(0);
        for id in crate::bcd::dfs_order(&decomposition, start) {
            let cell = &decomposition.cells[id];
            for col in crate::bcd::lane_columns(cell, spacing) {
                let (lo, hi) = cell.intervals[col - cell.first_col];
                let a = nav.grid.centre(col, lo);
                let b = nav.grid.centre(col, hi);
                let lane = if dist(last_point, a) <= dist(last_point, b) {
                    [a, b]
                } else {
                    [b, a]
                };
                last_point = lane[1];
                lanes.push(lane);
            }
        }
        lanes
    }
}

impl Planner for MobileBcd {
    fn name(&self) -> &'static str {
        "mobile-bcd"
    }

    fn reset(&mut self, world: &World) {
        let s = world.scenario();
        let mover = Mover::new(world, s.workers.body_radius);
        let lanes = self.lanes(world, &mover.nav);
        let total: f32 = lanes.iter().map(|l| dist(l[0], l[1])).sum();
        let m = world.worker_count();
        self.routes = vec![WorkerRoute::default(); m];
        let mut done = 0.0;
        for lane in lanes {
            let length = dist(lane[0], lane[1]);
            // The worker whose share the middle of this lane falls in.
            let w = (((done + 0.5 * length) / total.max(1e-6)) * m as f32).floor() as usize;
            self.routes[w.min(m - 1)].waypoints.extend(lane);
            done += length;
        }
        self.worker_mover = Some(mover);
        self.station_mover = Some(Mover::new(world, s.stations.body_radius));
        self.greedy.reset(world);
    }

    fn act(&mut self, world: &World, actions: &mut [Action]) {
        mop_up_actions(world, &self.routes, &mut self.greedy, &mut self.mop_up);
        let mover = self.worker_mover.as_mut().expect("reset first");
        for (w, route) in self.routes.iter_mut().enumerate() {
            actions[w] = worker_action(world, w, route, mover, &self.mop_up);
        }
        station_actions(
            world,
            &self.routes,
            self.station_mover.as_mut().expect("reset first"),
            actions,
        );
    }

    fn waits(&self) -> u32 {
        self.worker_mover.as_ref().map_or(0, |m| m.waits)
            + self.station_mover.as_ref().map_or(0, |m| m.waits)
    }
}
