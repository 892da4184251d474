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

/// Fine cell sides tried, over the cover radius, largest first: sqrt(2) is the largest side a worker at the
/// centre covers whole; smaller ones fit narrow maps (star's arms) with more overlap.
const CELL_SIDES_PER_RADIUS: [f32; 3] = [
    std::f32::consts::SQRT_2,
    1.0,
    std::f32::consts::FRAC_1_SQRT_2,
];
/// A grid is used when its 2x2 blocks reachable from the first worker span this share of the coverable area.
const GRID_AREA_SHARE: f32 = 0.6;
/// Steps between refreshes of each worker's trip length to the nearest station.
const TRIP_REFRESH_STEPS: u32 = 10;
/// A station shadowing a worker keeps this distance, metres.
const SHADOW_DISTANCE: f32 = 3.0;

/// Lower bounds on T_finish in seconds: sweeping alone, and sweeping plus the docked time the energy
/// budget forces.
#[derive(Debug, Clone, Copy)]
pub struct LowerBound {
    pub sweep: f64,
    pub with_recharge: f64,
}

/// Coverable area / (workers x cover width x max speed); then the energy that sweep needs beyond the full
/// batteries must be charged while docked (not covering) at `charge_rate`, which adds to the time.
pub fn lower_bound(scenario: &tender_world::Scenario, map: &tender_world::Map) -> LowerBound {
    let w = &scenario.workers;
    let area = map.coverable_count as f64 * map.point_area as f64;
    let workers = w.count as f64;
    let worker_seconds = area / (2.0 * w.cover_radius as f64 * w.max_linear_speed as f64);
    let sweep = worker_seconds / workers;
    let deficit =
        (worker_seconds * w.discharge_rate as f64 - workers * w.energy_capacity as f64).max(0.0);
    let with_recharge = (worker_seconds + deficit / w.charge_rate as f64) / workers;
    LowerBound {
        sweep,
        with_recharge,
    }
}

/// The fine grid of a world, row 0 at the top (largest y), and the world position of each cell centre.
pub struct WorldGrid {
    pub grid: FineGrid,
    pub side: f32,
    origin: [f32; 2],
    top: f32,
}

impl WorldGrid {
    /// The largest cell side of [`CELL_SIDES_PER_RADIUS`] whose blocks, reachable from worker 0's nearest
    /// block, span [`GRID_AREA_SHARE`] of the coverable area (else the side whose blocks span the most).
    pub fn choose(world: &World) -> WorldGrid {
        let map = world.map();
        let area = map.coverable_count as f32 * map.point_area;
        let mut best: Option<(f32, WorldGrid)> = None;
        for factor in CELL_SIDES_PER_RADIUS {
            let grid = WorldGrid::new(world, world.scenario().workers.cover_radius * factor);
            let spanned = grid
                .nearest_block(world.position(0), None, &[])
                .map_or(0.0, |cell| {
                    let coarse = grid.grid.coarse();
                    let (r, c) = grid.grid.row_col(cell);
                    let blocks = coarse
                        .component((r / 2) * coarse.cols + c / 2)
                        .iter()
                        .filter(|&&b| b)
                        .count();
                    blocks as f32 * 4.0 * grid.side * grid.side
                });
            if spanned >= GRID_AREA_SHARE * area {
                return grid;
            }
            if best.as_ref().is_none_or(|(b, _)| spanned > *b) {
                best = Some((spanned, grid));
            }
        }
        best.expect("at least one side").1
    }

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

/// The remaining waypoints of every worker's route.
fn remaining(routes: &[WorkerRoute]) -> Vec<(usize, Vec<[f32; 2]>)> {
    routes
        .iter()
        .enumerate()
        .filter(|(_, r)| !r.done())
        .map(|(w, r)| (w, r.waypoints[r.next..].to_vec()))
        .collect()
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
    // A waypoint is passed when reached, or when close and occupied by a robot that is not moving away
    // (a parked station): its cell is covered from nearby anyway.
    let occupied = |q: [f32; 2]| {
        (0..world.agent_count()).any(|o| {
            o != w && dist(world.position(o), q) < world.body_radius(o) + world.body_radius(w) + 0.3
        })
    };
    while !route.done() {
        let q = route.waypoints[route.next];
        let d = dist(p, q);
        if d < REACHED || (d < world.scenario().workers.cover_radius.max(2.5) && occupied(q)) {
            route.next += 1;
        } else {
            break;
        }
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

/// Actions of every worker following its route (greedy mop-up once the route is done).
fn route_workers(
    world: &World,
    routes: &mut [WorkerRoute],
    mover: &mut Mover,
    greedy: &mut GreedyPlanner,
    mop_up: &mut Vec<Action>,
    actions: &mut [Action],
) {
    mop_up_actions(world, routes, greedy, mop_up);
    for (w, route) in routes.iter_mut().enumerate() {
        actions[w] = worker_action(world, w, route, mover, mop_up);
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
        let grid = WorldGrid::choose(world);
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
        let mover = self.worker_mover.as_mut().expect("reset first");
        route_workers(
            world,
            &mut self.routes,
            mover,
            &mut self.greedy,
            &mut self.mop_up,
            actions,
        );
        for a in &mut actions[world.worker_count()..] {
            *a = [0.0, 0.0];
        }
    }

    fn waits(&self) -> u32 {
        StaticMstc::waits(self)
    }

    fn planned_paths(&self) -> Vec<(usize, Vec<[f32; 2]>)> {
        remaining(&self.routes)
    }
}

/// Lanes reach this fraction of the cover radius: a little overlap absorbs path-following wobble.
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
    /// The lanes (start, end) in visiting order over the free cells of `nav` reachable from worker 0.
    pub fn lanes(&mut self, world: &World, nav: &crate::nav::NavGrid) -> Vec<[[f32; 2]; 2]> {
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
        let reach = cover * LANE_OVERLAP / nav.grid.resolution;
        let mut lanes = Vec::new();
        let mut last_point = world.position(0);
        for id in crate::bcd::dfs_order(&decomposition, start) {
            let cell = &decomposition.cells[id];
            for col in crate::bcd::lane_columns(cell, reach) {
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
        let mover = self.worker_mover.as_mut().expect("reset first");
        route_workers(
            world,
            &mut self.routes,
            mover,
            &mut self.greedy,
            &mut self.mop_up,
            actions,
        );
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

    fn planned_paths(&self) -> Vec<(usize, Vec<[f32; 2]>)> {
        remaining(&self.routes)
    }
}

/// Lloyd iterations of the k-means clustering.
const KMEANS_ITERATIONS: usize = 30;
/// mobile-MSTC* sizes sub-regions so one worker-charge covers this fraction of a worker's share (the rest
/// goes to travel and overlap).
const REGION_WORK_FRACTION: f32 = 0.5;
/// A station is at its sub-region's centre within this distance, metres.
const ARRIVED: f32 = 1.5;

/// k-means of `points` with farthest-point initialisation from `seed_point` (deterministic).
pub fn kmeans(points: &[[f32; 2]], k: usize, seed_point: [f32; 2]) -> (Vec<[f32; 2]>, Vec<usize>) {
    let k = k.clamp(1, points.len().max(1));
    let mut centres: Vec<[f32; 2]> = Vec::with_capacity(k);
    let first = points
        .iter()
        .copied()
        .min_by(|a, b| dist(*a, seed_point).total_cmp(&dist(*b, seed_point)))
        .unwrap_or(seed_point);
    centres.push(first);
    while centres.len() < k {
        let far = points
            .iter()
            .copied()
            .max_by(|a, b| {
                let da = centres
                    .iter()
                    .map(|c| dist(*a, *c))
                    .fold(f32::INFINITY, f32::min);
                let db = centres
                    .iter()
                    .map(|c| dist(*b, *c))
                    .fold(f32::INFINITY, f32::min);
                da.total_cmp(&db)
            })
            .expect("points");
        centres.push(far);
    }
    let mut assignment = vec![0; points.len()];
    for _ in 0..KMEANS_ITERATIONS {
        for (p, a) in points.iter().zip(assignment.iter_mut()) {
            *a = (0..k)
                .min_by(|&i, &j| dist(*p, centres[i]).total_cmp(&dist(*p, centres[j])))
                .unwrap();
        }
        let mut sums = vec![[0.0f64; 3]; k];
        for (p, &a) in points.iter().zip(&assignment) {
            sums[a][0] += p[0] as f64;
            sums[a][1] += p[1] as f64;
            sums[a][2] += 1.0;
        }
        for (c, s) in centres.iter_mut().zip(&sums) {
            if s[2] > 0.0 {
                *c = [(s[0] / s[2]) as f32, (s[1] / s[2]) as f32];
            }
        }
    }
    (centres, assignment)
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// The station drives to the centre of sub-region `0`-based index into the group's order.
    Relocating(usize),
    Covering(usize),
    /// Every sub-region done: mop-up.
    Done,
}

/// A sub-region's station target and one route per group worker.
struct RegionPlan {
    target: [f32; 2],
    routes: Vec<Vec<[f32; 2]>>,
}

struct Group {
    station: usize,
    workers: Vec<usize>,
    /// The sub-regions in visiting order.
    regions: Vec<RegionPlan>,
    phase: Phase,
}

/// mobile-MSTC*: the area's fine cells are clustered into k sub-regions by k-means (k from the energy
/// capacity); each station (with the workers nearest its start) visits its sub-regions in depth-first order
/// over their adjacency, parks at each one's centre, and its workers cover it by static-MSTC* around it.
#[derive(Default)]
pub struct MobileMstc {
    groups: Vec<Group>,
    routes: Vec<WorkerRoute>,
    worker_mover: Option<Mover>,
    station_mover: Option<Mover>,
    greedy: GreedyPlanner,
    mop_up: Vec<Action>,
    /// Number of sub-regions, for reports.
    pub regions: usize,
}

impl MobileMstc {
    fn build_groups(&mut self, world: &World) {
        let s = world.scenario();
        let (m, n) = (world.worker_count(), world.station_count());
        let grid = WorldGrid::choose(world);
        let cells: Vec<usize> = (0..grid.grid.free.len())
            .filter(|&c| grid.grid.free[c])
            .collect();
        let points: Vec<[f32; 2]> = cells.iter().map(|&c| grid.centre(c)).collect();
        let map = world.map();
        let area = map.coverable_count as f32 * map.point_area;
        let per_charge = s.workers.max_linear_speed
            * 2.0
            * s.workers.cover_radius
            * (s.workers.energy_capacity * (1.0 - s.workers.exhausted_threshold)
                / s.workers.discharge_rate.max(1e-6));
        let k = ((area / (m as f32 * per_charge * REGION_WORK_FRACTION)).ceil() as usize)
            .max(n)
            .max(1);
        let (centres, assignment) =
            kmeans(&points, k, world.position(m.min(world.agent_count() - 1)));
        let k = centres.len();
        self.regions = k;
        let mut label = vec![usize::MAX; grid.grid.free.len()];
        for (&c, &a) in cells.iter().zip(&assignment) {
            label[c] = a;
        }
        // Sub-region adjacency through 4-neighbouring fine cells.
        let mut adjacent = vec![vec![false; k]; k];
        for &c in &cells {
            let (r, col) = grid.grid.row_col(c);
            for (nr, nc) in [(r + 1, col), (r, col + 1)] {
                if nr < grid.grid.rows && nc < grid.grid.cols {
                    let o = label[grid.grid.index(nr, nc)];
                    if o != usize::MAX && o != label[c] {
                        adjacent[label[c]][o] = true;
                        adjacent[o][label[c]] = true;
                    }
                }
            }
        }
        let station_mover = self.station_mover.as_ref().expect("movers first");
        let mut owner = vec![0usize; k];
        for (region, centre) in centres.iter().enumerate() {
            owner[region] = (0..n)
                .min_by(|&a, &b| {
                    dist(world.position(m + a), *centre)
                        .total_cmp(&dist(world.position(m + b), *centre))
                })
                .unwrap_or(0);
        }
        let mut groups: Vec<Group> = (0..n.max(1))
            .map(|g| Group {
                station: m + g,
                workers: Vec::new(),
                regions: Vec::new(),
                phase: Phase::Relocating(0),
            })
            .collect();
        for w in 0..m {
            let g = (0..n.max(1))
                .min_by(|&a, &b| {
                    dist(
                        world.position(w),
                        world.position((m + a).min(world.body_count() - 1)),
                    )
                    .total_cmp(&dist(
                        world.position(w),
                        world.position((m + b).min(world.body_count() - 1)),
                    ))
                })
                .unwrap_or(0);
            groups[g].workers.push(w);
        }
        for (g, group) in groups.iter_mut().enumerate() {
            let mine: Vec<usize> = (0..k).filter(|&r| owner[r] == g).collect();
            if mine.is_empty() || group.workers.is_empty() {
                group.phase = Phase::Done;
                continue;
            }
            // Depth-first over adjacency, nearest centre first, from the sub-region nearest the station.
            let here = world.position(group.station.min(world.body_count() - 1));
            let first = *mine
                .iter()
                .min_by(|&&a, &&b| dist(centres[a], here).total_cmp(&dist(centres[b], here)))
                .expect("non-empty");
            let mut order = Vec::new();
            let mut seen = vec![false; k];
            let mut stack = vec![first];
            seen[first] = true;
            order.push(first);
            while let Some(&top) = stack.last() {
                let next = mine
                    .iter()
                    .copied()
                    .filter(|&r| !seen[r] && adjacent[top][r])
                    .min_by(|&a, &b| {
                        dist(centres[a], centres[top]).total_cmp(&dist(centres[b], centres[top]))
                    });
                match next {
                    Some(r) => {
                        seen[r] = true;
                        order.push(r);
                        stack.push(r);
                    }
                    None => {
                        stack.pop();
                    }
                }
            }
            // Sub-regions not adjacent to the rest (separated by walls) come last, nearest first.
            for &r in &mine {
                if !seen[r] {
                    order.push(r);
                }
            }
            for region in order {
                let target = station_mover
                    .nav
                    .nearest_free(centres[region])
                    .map_or(centres[region], |c| station_mover.nav.centre_of(c));
                let mask: Vec<bool> = label.iter().map(|&l| l == region).collect();
                let depots = vec![target; group.workers.len()];
                let routes = mstc_routes(&grid, Some(&mask), &depots);
                group.regions.push(RegionPlan { target, routes });
            }
        }
        self.groups = groups;
    }
}

impl Planner for MobileMstc {
    fn name(&self) -> &'static str {
        "mobile-mstc"
    }

    fn reset(&mut self, world: &World) {
        let s = world.scenario();
        self.worker_mover = Some(Mover::new(world, s.workers.body_radius));
        self.station_mover = Some(Mover::new(world, s.stations.body_radius));
        self.build_groups(world);
        self.routes = vec![WorkerRoute::default(); world.worker_count()];
        self.greedy.reset(world);
    }

    fn act(&mut self, world: &World, actions: &mut [Action]) {
        let eps = world.scenario().workers.rendezvous_radius;
        // Phase changes.
        for group in &mut self.groups {
            match group.phase {
                Phase::Relocating(i)
                    if dist(world.position(group.station), group.regions[i].target) < ARRIVED =>
                {
                    for (slot, &w) in group.workers.iter().enumerate() {
                        let route = &mut self.routes[w];
                        route.waypoints = group.regions[i].routes[slot].clone();
                        route.next = 0;
                    }
                    group.phase = Phase::Covering(i);
                }
                Phase::Covering(i) if group.workers.iter().all(|&w| self.routes[w].done()) => {
                    group.phase = if i + 1 < group.regions.len() {
                        Phase::Relocating(i + 1)
                    } else {
                        Phase::Done
                    };
                }
                _ => {}
            }
        }
        let relocating: Vec<Option<[f32; 2]>> = (0..world.worker_count())
            .map(|w| {
                self.groups
                    .iter()
                    .find(|g| g.workers.contains(&w))
                    .and_then(|g| match g.phase {
                        Phase::Relocating(i) => Some(g.regions[i].target),
                        _ => None,
                    })
            })
            .collect();
        // Mop-up actions are needed by finished workers, but not while their group relocates.
        let finished: Vec<WorkerRoute> = self
            .routes
            .iter()
            .zip(&relocating)
            .map(|(r, moving)| {
                if moving.is_some() {
                    WorkerRoute {
                        waypoints: vec![[0.0; 2]],
                        ..WorkerRoute::default()
                    }
                } else {
                    r.clone()
                }
            })
            .collect();
        mop_up_actions(world, &finished, &mut self.greedy, &mut self.mop_up);
        let mover = self.worker_mover.as_mut().expect("reset first");
        for w in 0..world.worker_count() {
            actions[w] = match relocating[w] {
                Some(target)
                    if world.docked_on(w).is_none()
                        && !self.routes[w].returning
                        && !world.is_exhausted(w) =>
                {
                    // Follow the station to the next sub-region.
                    mover.drive(world, w, target, 3.0, &[])
                }
                _ => worker_action(world, w, &mut self.routes[w], mover, &self.mop_up),
            };
        }
        let station_mover = self.station_mover.as_mut().expect("reset first");
        let mut free_stations = Vec::new();
        for group in &self.groups {
            let body = group.station;
            if body >= world.agent_count() {
                continue;
            }
            actions[body] = match group.phase {
                Phase::Relocating(i) => {
                    // Pick up a worker that needs charge on the way.
                    let needy = group
                        .workers
                        .iter()
                        .copied()
                        .filter(|&w| {
                            world.docked_on(w).is_none()
                                && (self.routes[w].returning || world.is_exhausted(w))
                        })
                        .min_by(|&a, &b| {
                            dist(world.position(a), world.position(body))
                                .total_cmp(&dist(world.position(b), world.position(body)))
                        });
                    match needy {
                        Some(w) => {
                            station_mover.drive(world, body, world.position(w), eps * 0.8, &[w])
                        }
                        None => station_mover.drive(world, body, group.regions[i].target, 0.5, &[]),
                    }
                }
                Phase::Covering(_) => [0.0, 0.0],
                Phase::Done => {
                    free_stations.push(body);
                    [0.0, 0.0]
                }
            };
        }
        if !free_stations.is_empty() && self.groups.iter().all(|g| g.phase == Phase::Done) {
            station_actions(world, &self.routes, station_mover, actions);
        }
    }

    fn waits(&self) -> u32 {
        self.worker_mover.as_ref().map_or(0, |m| m.waits)
            + self.station_mover.as_ref().map_or(0, |m| m.waits)
    }

    fn planned_paths(&self) -> Vec<(usize, Vec<[f32; 2]>)> {
        remaining(&self.routes)
    }
}
