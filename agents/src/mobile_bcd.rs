//! mobile-BCD (Sec. V-B of Tang, Gao, Lam 2022; `docs/algorithms.md` §5.5): boustrophedon lanes over
//! the free space, one contiguous run of them per worker, and stations that always serve the needy worker.

use glam::Vec2;

use tender_world::{Action, World};

use crate::Planner;
use crate::follow::{Followers, Shadows, WorkerRoute, station_actions};
use crate::route::Mover;

/// Lanes reach this fraction of the cover radius: a little overlap absorbs path-following wobble.
const LANE_OVERLAP: f32 = 0.9;

/// Free navigation cells reachable from `start`, as a mask.
fn reachable(nav: &crate::nav::NavGrid, start: Vec2) -> Vec<bool> {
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
    /// What the workers' grid can serve, computed at the first give-up check of an episode.
    grid_reach: std::sync::OnceLock<crate::reach::GridReach>,
    workers: Followers,
    station_mover: Option<Mover>,
    shadows: Shadows,
    /// Number of boustrophedon cells, for reports.
    pub cells: usize,
}

impl MobileBcd {
    /// The lanes (start, end) in visiting order over the free cells of `nav` reachable from worker 0.
    pub fn lanes(&mut self, world: &World, nav: &crate::nav::NavGrid) -> Vec<[Vec2; 2]> {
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
                let a = nav.centre_of(nav.index(col, lo));
                let b = nav.centre_of(nav.index(col, hi));
                let lane = if last_point.distance(a) <= last_point.distance(b) {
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
        self.grid_reach = std::sync::OnceLock::new();
        let s = world.scenario();
        let mover = Mover::new(world, s.workers.body_radius);
        let lanes = self.lanes(world, &mover.nav);
        let total: f32 = lanes.iter().map(|l| l[0].distance(l[1])).sum();
        let m = world.worker_count();
        let mut routes = vec![WorkerRoute::default(); m];
        let mut done = 0.0;
        for lane in lanes {
            let length = lane[0].distance(lane[1]);
            // The worker whose share the middle of this lane falls in.
            let w = (((done + 0.5 * length) / total.max(1e-6)) * m as f32).floor() as usize;
            routes[w.min(m - 1)].waypoints.extend(lane);
            done += length;
        }
        self.workers.reset(world, routes, mover);
        self.station_mover = Some(Mover::new(world, s.stations.body_radius));
        self.shadows = Shadows::default();
    }

    fn act(&mut self, world: &World, actions: &mut [Action]) {
        self.workers.act(world, actions);
        station_actions(
            world,
            &self.workers.routes,
            self.station_mover.as_mut().expect("reset first"),
            &mut self.shadows,
            actions,
        );
    }

    fn give_up(&self, world: &World) -> Option<String> {
        self.grid_reach
            .get_or_init(|| crate::reach::GridReach::new(world))
            .give_up(world)
    }

    fn waits(&self) -> u32 {
        self.workers.waits() + self.station_mover.as_ref().map_or(0, |m| m.waits)
    }

    fn planned_paths(&self) -> Vec<(usize, Vec<Vec2>)> {
        self.workers.remaining()
    }
}
