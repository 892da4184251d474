//! mobile-BCD (Sec. V-B of Tang, Gao, Lam 2022; `docs/algorithms.md` §5.5): boustrophedon lanes over
//! the free space, one contiguous run of them per worker, and stations that always serve the needy worker.

use glam::Vec2;

use tender_world::{Action, World};

use crate::Planner;
use crate::follow::{Followers, Shadows, WorkerRoute, station_actions};
use crate::route::Mover;

/// Lanes reach this fraction of the cover radius: a little overlap absorbs path-following wobble.
const LANE_OVERLAP: f32 = 0.9;

/// How much shorter (a fraction of the column sweep's route) the row sweep's route must be to be taken
/// instead of the paper's column sweep. The route's length leaves the stations' trips out: on the campus
/// the row route is 7% shorter, and measured 2.7% slower on cuhksz-1 and 2% faster on cuhksz-2 (40 seeds
/// each), so a difference that small says nothing; in a hall of lanes it is about half as long
/// (`docs/algorithms.md` §5.4). Ours.
const SWEEP_SWITCH: f32 = 0.2;

/// Free navigation cells reachable from `start`, as a mask.
fn reachable(nav: &crate::nav::NavGrid, start: Vec2) -> Vec<bool> {
    let mut seen = vec![false; nav.free_cells().len()];
    let Some(s) = nav.nearest_free(start) else {
        return seen;
    };
    let (cols, rows) = (nav.grid.cols, nav.grid.rows);
    let mut stack = vec![s];
    seen[s] = true;
    while let Some(c) = stack.pop() {
        let (col, row) = (c % cols, c / cols);
        let mut push = |n: usize| {
            if nav.is_free(n) && !seen[n] {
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

/// mobile-BCD: boustrophedon cells over the workers' free space (swept along the grid's columns, or its
/// rows where that route is much shorter), lanes spaced by the cover width in depth-first cell order,
/// split evenly (by length) into one contiguous run per worker; stations always move to the nearest worker
/// that needs a recharge.
#[derive(Default)]
pub struct MobileBcd {
    /// What the workers' grid can serve, computed at the first give-up check of an episode.
    grid_reach: std::sync::OnceLock<crate::reach::GridReach>,
    workers: Followers,
    station_mover: Option<Mover>,
    shadows: Shadows,
    /// Number of boustrophedon cells, for reports.
    pub cells: usize,
    /// The sweep direction [`MobileBcd::lanes`] chose, for reports.
    pub sweep: Sweep,
    /// Route metres of the column and the row sweep ([`route_length`]), for reports.
    pub sweep_metres: [f32; 2],
    /// A sweep direction given instead of the chosen one ([`MobileBcd::with_sweep`]).
    fixed_sweep: Option<Sweep>,
}

/// Which way the boustrophedon sweep runs: its lanes along the navigation grid's columns (the paper's
/// column sweep, lanes parallel to y) or along its rows (lanes parallel to x).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Sweep {
    #[default]
    Columns,
    Rows,
}

/// The lanes (start, end) in visiting order of a sweep in `direction` over the `free` cells of `nav`,
/// starting in the boustrophedon cell of `start`, and the number of cells. A row sweep is the column sweep
/// of the transposed grid.
fn sweep_lanes(
    nav: &crate::nav::NavGrid,
    free: &[bool],
    direction: Sweep,
    start: Vec2,
    reach: f32,
) -> (Vec<[Vec2; 2]>, usize) {
    let (rows, cols) = (nav.grid.rows, nav.grid.cols);
    // Sweep-frame (column, row) to a navigation cell.
    let to_nav = |c: usize, r: usize| match direction {
        Sweep::Columns => nav.index(c, r),
        Sweep::Rows => nav.index(r, c),
    };
    let (sweep_rows, sweep_cols, mask) = match direction {
        Sweep::Columns => (rows, cols, free.to_vec()),
        Sweep::Rows => {
            let mut t = vec![false; free.len()];
            for r in 0..rows {
                for c in 0..cols {
                    t[c * rows + r] = free[r * cols + c];
                }
            }
            (cols, rows, t)
        }
    };
    let decomposition = crate::bcd::decompose(&mask, sweep_rows, sweep_cols);
    if decomposition.cells.is_empty() {
        return (Vec::new(), 0);
    }
    let first = nav.nearest_free(start).map_or(0, |cell| {
        let (col, row) = (cell % cols, cell / cols);
        let (c, r) = match direction {
            Sweep::Columns => (col, row),
            Sweep::Rows => (row, col),
        };
        decomposition.label[r * sweep_cols + c] as usize
    });
    let mut lanes = Vec::new();
    let mut last_point = start;
    for id in crate::bcd::dfs_order(&decomposition, first) {
        let cell = &decomposition.cells[id];
        for col in crate::bcd::lane_columns(cell, reach) {
            let (lo, hi) = cell.intervals[col - cell.first_col];
            let a = nav.centre_of(to_nav(col, lo));
            let b = nav.centre_of(to_nav(col, hi));
            let lane = if last_point.distance(a) <= last_point.distance(b) {
                [a, b]
            } else {
                [b, a]
            };
            last_point = lane[1];
            lanes.push(lane);
        }
    }
    (lanes, decomposition.cells.len())
}

/// Metres a route of `lanes` drives from `start`: the lanes, the straight moves between them, and a half
/// turn at the end of each lane counted as the distance the body could have driven while turning.
fn route_length(lanes: &[[Vec2; 2]], start: Vec2, turn_metres: f32) -> f32 {
    let mut at = start;
    let mut total = 0.0;
    for lane in lanes {
        total += at.distance(lane[0]) + lane[0].distance(lane[1]) + turn_metres;
        at = lane[1];
    }
    total
}

impl MobileBcd {
    /// mobile-BCD that always sweeps in `direction`.
    pub fn with_sweep(direction: Sweep) -> MobileBcd {
        MobileBcd {
            fixed_sweep: Some(direction),
            ..MobileBcd::default()
        }
    }

    /// The lanes (start, end) in visiting order over the free cells of `nav` reachable from worker 0: the
    /// paper's column sweep, or the row sweep where its route is at least [`SWEEP_SWITCH`] shorter
    /// ([`route_length`]). A sweep across long narrow cells turns every few metres; choosing the
    /// direction that minimises the turns is Huang, "Optimal line-sweep-based decompositions for coverage
    /// algorithms", ICRA 2001 (here over the two axes of the grid).
    pub fn lanes(&mut self, world: &World, nav: &crate::nav::NavGrid) -> Vec<[Vec2; 2]> {
        let start = world.position(0);
        let free = reachable(nav, start);
        let s = world.scenario();
        let reach = s.workers.cover_radius * LANE_OVERLAP / nav.grid.resolution;
        let turn_metres =
            std::f32::consts::PI * s.workers.max_linear_speed / s.workers.max_angular_speed;
        let (columns, column_cells) = sweep_lanes(nav, &free, Sweep::Columns, start, reach);
        let (rows, row_cells) = sweep_lanes(nav, &free, Sweep::Rows, start, reach);
        let row_metres = route_length(&rows, start, turn_metres);
        let column_metres = route_length(&columns, start, turn_metres);
        self.sweep_metres = [column_metres, row_metres];
        let take_rows = match self.fixed_sweep {
            Some(direction) => direction == Sweep::Rows,
            None => !rows.is_empty() && row_metres < (1.0 - SWEEP_SWITCH) * column_metres,
        };
        if take_rows {
            self.sweep = Sweep::Rows;
            self.cells = row_cells;
            rows
        } else {
            self.sweep = Sweep::Columns;
            self.cells = column_cells;
            columns
        }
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
