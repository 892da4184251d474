//! The built-in greedy heuristic: workers head for the nearest uncovered area and, when exhausted, for the
//! nearest station; stations head for the nearest exhausted worker (and otherwise shadow the worker with the
//! lowest charge). Paths come from breadth-first search on navigation grids, re-planned every few steps.

use glam::Vec2;

use tender_world::map::RowBits;
use tender_world::{Action, Role, World};

use crate::Planner;
use crate::control::steer_to;
use crate::nav::{NavGrid, Reached};
use crate::route::{
    COVER_MARGIN, NAV_RESOLUTION, SHADOW_DISTANCE, WALL_MARGIN, dock_approach, make_way,
    return_slack, straight_line_clear,
};

/// Steps between re-plans.
const REPLAN_INTERVAL: u32 = 10;
/// A navigation cell is a coverage target when uncovered points lie within this fraction of the cover radius.
const TARGET_REACH: f32 = 0.7;
/// The mop-up's wider claims ([`GreedyPlanner::spread_claims`]) reach this many cover radii from a goal:
/// what lies farther is another patch (and the sight test stays short; unbounded, it halved static-MSTC*'s
/// steps per second on the large field).
const WIDE_CLAIM_RADII: f32 = 10.0;
/// ... and a worker whose nearest target they take looks for another at most this many times as far.
const WIDE_SEARCH_FARTHER: usize = 2;
/// A claimed goal sees a target when a disc of this radius (metres) moves straight between them.
const CLAIM_SIGHT_RADIUS: f32 = 0.1;
/// Path cells ahead of the nearest one that the controller aims at.
const LOOKAHEAD: usize = 8;

struct Track {
    path: Vec<usize>,
    goal: Option<usize>,
    /// The goal is a window target ([`GreedyPlanner::target`]) that no earlier worker had claimed when it
    /// was searched: such a track may be kept across re-plans ([`GreedyPlanner::keep_track`]).
    keepable: bool,
    /// The goal is kept only while the mop-up's wider claims leave it free: it was chosen by them. A goal
    /// they took, kept for want of another within reach, is kept by greedy's own claims (asked again
    /// every plan, a search that found nothing was most of mobile-BCD's time on a 400 x 300 m field).
    wide: bool,
}

impl Track {
    const NONE: Track = Track {
        path: Vec::new(),
        goal: None,
        keepable: false,
        wide: false,
    };
}

/// See the module documentation.
#[derive(Default)]
pub struct GreedyPlanner {
    /// What the workers' grid can serve, computed at the first give-up check of an episode.
    grid_reach: std::sync::OnceLock<crate::reach::GridReach>,
    worker_nav: Option<NavGrid>,
    station_nav: Option<NavGrid>,
    /// What the navigation grids were built for: the map (by identity: worlds of one process share it) and
    /// the two body radii, all they depend on. A reset for the same keeps them, which spares an agent
    /// with many worlds two grids per world per episode (13 ms for both on cuhksz-2); greedy never changes
    /// them, and its searches' scratch starts over each time.
    nav_built_for: Option<(std::sync::Arc<tender_world::Map>, f32, f32)>,
    tracks: Vec<Track>,
    /// Per navigation cell: uncovered coverable points inside it...
    uncovered: Vec<u32>,
    /// ... as of these covered words (empty: count again) ...
    counted_covered: Vec<u64>,
    /// ... and these uncovered points per coarse cell ([`World::comm_uncovered`]): only where one changed
    /// were points covered since. Reading (and then copying) the whole raster's covered words at every
    /// re-plan took 8-17 us a re-plan on cuhksz-2, most of a median one (docs/data/planners/
    /// greedy-replan-timed.md).
    counted_comm: Vec<u32>,
    /// Per coarse row, its raster rows; per coarse column, the words of raster row bits holding its points
    /// (a word on the border between two columns is in both).
    comm_rows: Vec<std::ops::Range<usize>>,
    comm_words: Vec<std::ops::Range<usize>>,
    /// Per navigation cell: points covered since the last count, while the count is brought up to date
    /// (zero between re-plans) ...
    newly_covered: Vec<u32>,
    /// ... and the cells with some, in the order first met.
    touched: Vec<u32>,
    /// Per navigation cell: uncovered points in the square window of cells around it.
    window: Vec<u32>,
    /// Per navigation cell: uncovered points within reach (a free, allowed cell with `window > 0`) ...
    target: Vec<bool>,
    /// ... and how many cells are targets.
    target_count: usize,
    last_plan_step: Option<u32>,
    /// Per navigation cell: an uncovered point lies within the cover radius (less a margin), for the points
    /// no window target reaches (beside a wall, covered from its other side); built on demand.
    near_target: Vec<bool>,
    near_target_fresh: bool,
    /// Only these targets (a planner that mops up with greedy within what it can serve).
    allowed: Option<Allowed>,
    /// Plan only this role ([`Planner::plan_only`]): workers' and stations' plans are independent (a station
    /// heads for the world's neediest worker, a worker for uncovered ground or a station's position).
    only: Option<Role>,
    /// Per worker: wider claims, for a mop-up ([`GreedyPlanner::spread_claims`]).
    spread: Vec<bool>,
}

/// What a restricted greedy planner may target: raster points to cover, and navigation cells (of the worker
/// navigation grid) to stand on while covering them.
#[derive(Clone)]
pub struct Allowed {
    pub points: RowBits,
    pub cells: Vec<bool>,
}

impl GreedyPlanner {
    /// Where worker `worker` is heading by the last plan (the centre of its goal cell on the workers'
    /// navigation grid): uncovered ground within reach of it, or a station when exhausted; `None` before
    /// the first plan, while docked, or with nothing reachable.
    pub fn worker_goal(&self, worker: usize) -> Option<Vec2> {
        let goal = self.tracks.get(worker)?.goal?;
        Some(self.worker_nav.as_ref()?.centre_of(goal))
    }

    /// The mop-up's wider claims for the workers marked in `which` (`[worker]`, from the next plan on: the
    /// workers that mop up): another worker's goal also claims the targets in sight of it, within
    /// `WIDE_CLAIM_RADII` (10 cover radii) of it, that are nearer it than the worker being planned, which then takes
    /// another target if one lies within `WIDE_SEARCH_FARTHER` (2) times the nearest's distance and a return
    /// to a station (`README.md`, "The mop-up's wider claims"). Made for a mop-up, where what is left is a
    /// few far patches: static-MSTC*'s and mobile-BCD's, and `+mop-up`'s. Not for greedy's own team, whose
    /// workers never head back on their own (with them two suite runs ran out of time, workers flat far
    /// from the stations), nor for mobile-MSTC*'s mop-up, a convoy behind its station (799.6 s on corridor
    /// against 775.7 s). Only the workers that mop up: one still on its route does not follow greedy's
    /// path, so its search could not be kept from one plan to the next.
    pub fn spread_claims(&mut self, which: &[bool]) {
        self.spread.clear();
        self.spread.extend_from_slice(which);
    }

    /// Targets only `allowed` (everything for `None`) from now on, across resets.
    pub fn restrict_targets(&mut self, allowed: Option<Allowed>) {
        self.allowed = allowed;
        self.counted_covered.clear();
    }

    fn refresh_targets(&mut self, world: &World) {
        let nav = self.worker_nav.as_ref().expect("reset first");
        let g = nav.grid;
        let map = world.map();
        let raster = &map.raster;
        // Counted once per episode (and after a change of `allowed`), then kept up to date from the points
        // covered since: a whole-raster count every re-plan was most of greedy's time on a 400 x 300 m field,
        // and so were the window sums over the whole grid, now updated around each newly covered point.
        let covered = &world.covered().words;
        let recount = self.counted_covered.len() != covered.len();
        if recount {
            self.uncovered.clear();
            self.uncovered.resize(g.len(), 0);
            self.newly_covered.clear();
            self.newly_covered.resize(g.len(), 0);
            self.counted_comm.clear();
            self.counted_comm.resize(map.comm.len(), 0);
            // The raster rows (and columns) of a coarse row (column) are consecutive.
            let spans = |coarse_of: &[u32], count: usize| {
                let mut spans = vec![0..0; count];
                for (fine, &coarse) in coarse_of.iter().enumerate() {
                    let span = &mut spans[coarse as usize];
                    // Unset until its first fine index (whose span ends after 0).
                    *span = if span.end == 0 {
                        fine..fine + 1
                    } else {
                        span.start..fine + 1
                    };
                }
                spans
            };
            self.comm_rows = spans(&map.comm_row_of, map.comm.rows);
            self.comm_words = spans(&map.comm_col_of, map.comm.cols)
                .into_iter()
                .map(|cols| cols.start / 64..cols.end.div_ceil(64))
                .collect();
        }
        // The window must lie inside the cover disc of a worker standing at the window's centre cell: a
        // window corner beyond the cover radius made cells whose uncovered points a worker standing there
        // never covers, and it stood there for good (a generated ring yard with cover radius 1.45 m,
        // `tender eval --generated`).
        let radius = world.scenario().workers.cover_radius;
        let inside_disc = (radius / (g.resolution * std::f32::consts::SQRT_2) - 0.5).floor();
        let reach = ((TARGET_REACH * radius / g.resolution) as usize)
            .max(1)
            .min(inside_disc.max(0.0) as usize);
        let (cols, rows) = (g.cols, g.rows);
        let wpr = map.coverable.words_per_row;
        let GreedyPlanner {
            uncovered,
            counted_covered,
            newly_covered,
            touched,
            allowed,
            ..
        } = self;
        // Counts the points of raster word `word` of row `row`: every uncovered one (`recount`), else the
        // ones covered since it was last counted.
        let mut count_word = |row: usize, nr: usize, word: usize| {
            let i = row * wpr + word;
            let mut bits = if recount {
                map.coverable.words[i] & !covered[i]
            } else {
                map.coverable.words[i] & covered[i] & !counted_covered[i]
            };
            if !recount {
                counted_covered[i] = covered[i];
            }
            if let Some(allowed) = allowed {
                bits &= allowed.points.words[i];
            }
            while bits != 0 {
                let col = word * 64 + bits.trailing_zeros() as usize;
                bits &= bits - 1;
                let x = raster.centre(col, row)[0];
                let nc = (((x - g.origin[0]) / g.resolution) as usize).min(cols - 1);
                let cell = nr * cols + nc;
                if recount {
                    uncovered[cell] += 1;
                    continue;
                }
                uncovered[cell] -= 1;
                if newly_covered[cell] == 0 {
                    touched.push(cell as u32);
                }
                newly_covered[cell] += 1;
            }
        };
        let nav_row = |row: usize| {
            let y = raster.centre(0, row)[1];
            (((y - g.origin[1]) / g.resolution) as usize).min(rows - 1)
        };
        let comm_uncovered = world.comm_uncovered();
        if recount {
            for row in 0..raster.rows {
                let nr = nav_row(row);
                for word in 0..wpr {
                    count_word(row, nr, word);
                }
            }
        } else {
            // Words are counted once: a word read again (on the border of two coarse cells) has no point
            // covered since.
            let comm_cols = map.comm.cols;
            for (cell, (&now, &then)) in comm_uncovered.iter().zip(&self.counted_comm).enumerate() {
                if now == then {
                    continue;
                }
                for row in self.comm_rows[cell / comm_cols].clone() {
                    let nr = nav_row(row);
                    for word in self.comm_words[cell % comm_cols].clone() {
                        count_word(row, nr, word);
                    }
                }
            }
        }
        self.counted_comm.clone_from_slice(comm_uncovered);

        // The points leave the window of every cell around their own, a cell's at once: the window's
        // cells one by one per point were most of a team agent's planning on star (an 11 x 11 window,
        // four raster points to a cell). Windows only shrink, so a cell whose window ends at 0 is one
        // whose window reached 0 on the way, whatever the order.
        for &cell in &self.touched {
            let cell = cell as usize;
            let count = std::mem::take(&mut self.newly_covered[cell]);
            let (nr, nc) = (cell / cols, cell % cols);
            for r in nr.saturating_sub(reach)..(nr + reach + 1).min(rows) {
                for c in nc.saturating_sub(reach)..(nc + reach + 1).min(cols) {
                    let around = r * cols + c;
                    self.window[around] -= count;
                    if self.window[around] == 0 && self.target[around] {
                        self.target[around] = false;
                        self.target_count -= 1;
                    }
                }
            }
        }
        self.touched.clear();
        self.near_target_fresh = false;
        if !recount {
            return;
        }
        self.counted_covered.clone_from(covered);
        // Window sums by a 2-D prefix sum.
        let mut prefix = vec![0u32; (cols + 1) * (rows + 1)];
        for r in 0..rows {
            for c in 0..cols {
                prefix[(r + 1) * (cols + 1) + c + 1] = self.uncovered[r * cols + c]
                    + prefix[r * (cols + 1) + c + 1]
                    + prefix[(r + 1) * (cols + 1) + c]
                    - prefix[r * (cols + 1) + c];
            }
        }
        self.window.clear();
        self.window.resize(g.len(), 0);
        self.target.clear();
        self.target.resize(g.len(), false);
        for r in 0..rows {
            for c in 0..cols {
                let (r0, r1) = (r.saturating_sub(reach), (r + reach + 1).min(rows));
                let (c0, c1) = (c.saturating_sub(reach), (c + reach + 1).min(cols));
                let sum = prefix[r1 * (cols + 1) + c1] + prefix[r0 * (cols + 1) + c0]
                    - prefix[r0 * (cols + 1) + c1]
                    - prefix[r1 * (cols + 1) + c0];
                self.window[r * cols + c] = sum;
                let standable = nav.is_free(r * cols + c)
                    && self.allowed.as_ref().is_none_or(|a| a.cells[r * cols + c]);
                self.target[r * cols + c] = standable && sum > 0;
            }
        }
        self.target_count = self.target.iter().filter(|&&t| t).count();
    }

    /// Marks the navigation cells within the cover radius (less [`COVER_MARGIN`]) of an uncovered point:
    /// exact discs, one per uncovered point, so only worth it when few points are left.
    fn mark_near_targets(
        world: &World,
        nav: &NavGrid,
        allowed: Option<&Allowed>,
        out: &mut Vec<bool>,
    ) {
        let g = nav.grid;
        out.clear();
        out.resize(g.len(), false);
        let map = world.map();
        let raster = &map.raster;
        let reach = (world.scenario().workers.cover_radius - COVER_MARGIN).max(0.0);
        let wpr = map.coverable.words_per_row;
        for row in 0..raster.rows {
            for word in 0..wpr {
                let i = row * wpr + word;
                let mut bits = map.coverable.words[i] & !world.covered().words[i];
                if let Some(allowed) = allowed {
                    bits &= allowed.points.words[i];
                }
                while bits != 0 {
                    let col = word * 64 + bits.trailing_zeros() as usize;
                    bits &= bits - 1;
                    let p = raster.centre(col, row);
                    let span = (reach / g.resolution).ceil() as i64 + 1;
                    let c0 = ((p.x - g.origin[0]) / g.resolution).floor() as i64;
                    let r0 = ((p.y - g.origin[1]) / g.resolution).floor() as i64;
                    for r in (r0 - span).max(0)..=(r0 + span).min(g.rows as i64 - 1) {
                        for c in (c0 - span).max(0)..=(c0 + span).min(g.cols as i64 - 1) {
                            let cell = r as usize * g.cols + c as usize;
                            let standable = allowed.is_none_or(|a| a.cells[cell]);
                            if nav.is_free(cell)
                                && standable
                                && nav.centre_of(cell).distance(p) <= reach
                            {
                                out[cell] = true;
                            }
                        }
                    }
                }
            }
        }
    }

    fn plan_worker(&mut self, world: &World, worker: usize, claimed: &[Vec2]) {
        let nav = self.worker_nav.as_mut().expect("reset first");
        let p = world.position(worker);
        let Some(start) = nav.nearest_free(p) else {
            self.tracks[worker] = Track::NONE;
            return;
        };
        let limit = nav.grid.len();
        let mut chosen_wide = false;
        let path = if world.is_exhausted(worker) {
            let stations: Vec<usize> = (0..world.station_count())
                .filter_map(|s| nav.nearest_free(world.position(world.worker_count() + s)))
                .collect();
            nav.search(start, |c| stations.contains(&c), limit)
                .map(|path| (path, false))
        } else {
            let spacing = world.scenario().workers.cover_radius * 1.5;
            let target = &self.target;
            let grid = nav.grid;
            let spread = self.spread.get(worker).copied().unwrap_or(false);
            let reach = world.scenario().workers.cover_radius * WIDE_CLAIM_RADII;
            // A target is another worker's when it lies within `spacing` of that worker's goal, or (wider
            // claims) nearer its goal than this worker, in sight of it and within `reach` of it: two
            // mopping workers of a corridor team drove together to the same far patch, their goals just
            // `spacing` apart, while another patch waited (static-MSTC*, corridor seed 0). In sight,
            // because in a hall of lanes the goal across a wall is near by straight line and far by path.
            let claim_free = |c: usize, wide: bool| {
                let q = grid.centre(c % grid.cols, c / grid.cols);
                let own = q.distance_squared(p);
                claimed.iter().all(|&o| {
                    let theirs = o.distance_squared(q);
                    theirs > spacing * spacing
                        && (!wide
                            || theirs >= own
                            || theirs > reach * reach
                            || !straight_line_clear(world, o, q, CLAIM_SIGHT_RADIUS))
                })
            };
            let unclaimed = |c: usize| claim_free(c, spread);
            // ... but not so far that the worker could not get back to a station from the goal: a worker
            // greedy drives has no return rule, and in a hall of lanes with 86-s batteries greedy's team
            // with the wider claims sent three of four workers past the others to far lanes, where they
            // ran flat out of their stations' reach (gen-lanes-small-7).
            let affordable = |path: &Vec<usize>| {
                let Some(&goal) = path.last() else {
                    return true;
                };
                let goal = grid.centre(goal % grid.cols, goal / grid.cols);
                let m = world.worker_count();
                let back = (m..m + world.station_count())
                    .map(|st| world.position(st).distance(goal))
                    .reduce(f32::min);
                back.is_none_or(|back| {
                    let there = path.len() as f32 * grid.resolution;
                    return_slack(world, worker, there + back) > 0.0
                })
            };
            // The last plan's goal while it is still the nearest: along a breadth-first path the cells
            // ahead get nearer by exactly the steps made and every other cell by at most that, and the
            // targets only go (points are never uncovered again), so a goal that is still an unclaimed
            // target is still a nearest one (up to ties) for a worker still on the path.
            let kept_wide = self.tracks[worker].wide;
            if Self::keep_track(&mut self.tracks[worker], start, |c| {
                target[c] && claim_free(c, spread && kept_wide)
            }) {
                return;
            }
            let any_target = self.target_count > 0;
            // The nearest target by greedy's own claims first; the wider claims search again only when
            // they take that one (a search that passes over many claimed targets is the dear part).
            // The nearest target whatever the claims, for when every target is claimed: from the same
            // search, which then passed over all of them.
            let mut any_nearest = None;
            let mut nearest = any_target
                .then(|| {
                    nav.search_or(
                        start,
                        |c| target[c] && claim_free(c, false),
                        |c| target[c],
                        limit,
                    )
                })
                .flatten()
                .and_then(|(path, reached)| match reached {
                    Reached::Goal => Some(path),
                    Reached::Fallback => {
                        any_nearest = Some(path);
                        None
                    }
                });
            chosen_wide = spread;
            let wide_claimed =
                |path: &Vec<usize>| path.last().is_some_and(|&goal| !unclaimed(goal));
            if let Some(near) = nearest.as_ref().filter(|p| spread && wide_claimed(p)) {
                chosen_wide = false;
                // A target at most WIDE_SEARCH_FARTHER times as far as the nearest: a breadth-first
                // search expands about the square of cells round the start out to a distance, and one
                // that finds nothing unclaimed searched the whole grid (most of static-MSTC*'s time on a
                // 400 x 300 m field).
                let side = 2 * WIDE_SEARCH_FARTHER * near.len() + 1;
                let farther = nav.search(start, |c| target[c] && unclaimed(c), side * side);
                if let Some(farther) = farther.filter(affordable) {
                    nearest = Some(farther);
                    chosen_wide = true;
                }
            }
            let mut path = nearest
                .map(|path| (path, true))
                .or(any_nearest.map(|path| (path, false)));
            // When no window target is reachable, a cell near an uncovered point counts: a point beside a
            // wall may be in no window on this side of it (and the far side out of reach).
            if path.is_none() {
                if !self.near_target_fresh {
                    Self::mark_near_targets(
                        world,
                        nav,
                        self.allowed.as_ref(),
                        &mut self.near_target,
                    );
                    self.near_target_fresh = true;
                }
                let near = &self.near_target;
                path = nav
                    .search_or(start, |c| near[c] && unclaimed(c), |c| near[c], limit)
                    .map(|(path, _)| (path, false));
            }
            path
        };
        let (path, keepable) = path.unwrap_or_default();
        self.tracks[worker] = Track {
            goal: path.last().copied(),
            path,
            keepable,
            wide: chosen_wide,
        };
    }

    /// Trims `track` to start at the worker's cell `start` and says `true`, when its goal may be kept
    /// ([`Track::keepable`] and still `goal_ok`) and the worker has moved on along the path since it was
    /// planned (`start` is one of the path's first cells, not the first): a worker that makes no way (a jam
    /// in a door) searches again, and the claims of the others may send it elsewhere (kept without progress,
    /// the tracks of a greedy team in a hall of lanes jammed it at one door, gen-lanes-medium-2).
    fn keep_track(track: &mut Track, start: usize, goal_ok: impl Fn(usize) -> bool) -> bool {
        if !track.keepable || !track.goal.is_some_and(&goal_ok) {
            return false;
        }
        let Some(at) = track
            .path
            .iter()
            .take(LOOKAHEAD * 4)
            .position(|&c| c == start)
            .filter(|&at| at > 0)
        else {
            return false;
        };
        track.path.drain(..at);
        true
    }

    fn plan_station(&mut self, world: &World, station: usize, target_worker: Option<usize>) {
        let body = world.worker_count() + station;
        let nav = self.station_nav.as_mut().expect("reset first");
        let track = &mut self.tracks[body];
        let (Some(start), Some(worker)) = (nav.nearest_free(world.position(body)), target_worker)
        else {
            *track = Track::NONE;
            return;
        };
        let Some(goal) = nav.nearest_free(world.position(worker)) else {
            *track = Track::NONE;
            return;
        };
        let path = nav.path_to(start, goal);
        *track = Track {
            goal: path.as_ref().map(|_| goal),
            path: path.unwrap_or_default(),
            keepable: false,
            wide: false,
        };
    }

    /// Next waypoint along a body's path: the farthest of the next few path cells that the body can reach
    /// in a straight line without touching a wall.
    fn waypoint(&self, world: &World, body: usize, nav: &NavGrid) -> Option<Vec2> {
        let path = &self.tracks[body].path;
        if path.is_empty() {
            return None;
        }
        let p = world.position(body);
        // The first of the nearest, as `min_by` picks, with each cell's distance found once (not once per
        // comparison: that was half of `centre_of`'s share of a team agent's time on star).
        let mut nearest = 0;
        let mut nearest_d2 = f32::INFINITY;
        for (i, &cell) in path.iter().enumerate().take(LOOKAHEAD * 4) {
            let d2 = nav.centre_of(cell).distance_squared(p);
            if i == 0 || nearest_d2.total_cmp(&d2) == std::cmp::Ordering::Greater {
                (nearest, nearest_d2) = (i, d2);
            }
        }
        let radius = world.body_radius(body) + WALL_MARGIN;
        let last = (nearest + LOOKAHEAD).min(path.len() - 1);
        for k in (nearest + 1..=last).rev() {
            let q = nav.centre_of(path[k]);
            if straight_line_clear(world, p, q, radius) {
                return Some(q);
            }
        }
        Some(nav.centre_of(path[(nearest + 1).min(path.len() - 1)]))
    }

    /// Station assignments: each station, in order, takes the nearest unserved exhausted worker; a station
    /// with none shadows the lowest-charge released worker.
    fn station_targets(world: &World) -> Vec<(Option<usize>, bool)> {
        let m = world.worker_count();
        let mut taken = vec![false; m];
        (0..world.station_count())
            .map(|s| {
                let sp = world.position(m + s);
                let exhausted = (0..m)
                    .filter(|&w| !taken[w] && world.is_exhausted(w) && world.docked_on(w).is_none())
                    .min_by(|&a, &b| {
                        world
                            .position(a)
                            .distance_squared(sp)
                            .total_cmp(&world.position(b).distance_squared(sp))
                    });
                if let Some(w) = exhausted {
                    taken[w] = true;
                    return (Some(w), true);
                }
                let neediest = (0..m)
                    .filter(|&w| world.docked_on(w).is_none())
                    .min_by(|&a, &b| world.charge(a).total_cmp(&world.charge(b)));
                (neediest, false)
            })
            .collect()
    }
}

impl Planner for GreedyPlanner {
    fn name(&self) -> &'static str {
        "greedy"
    }

    fn plan_only(&mut self, role: Role) {
        self.only = Some(role);
    }

    fn reset(&mut self, world: &World) {
        self.grid_reach = std::sync::OnceLock::new();
        let s = world.scenario();
        let (worker_radius, station_radius) = (s.workers.body_radius, s.stations.body_radius);
        let built = self.nav_built_for.as_ref().is_some_and(|(map, w, st)| {
            std::sync::Arc::ptr_eq(map, world.map_arc())
                && *w == worker_radius
                && *st == station_radius
        });
        if !built || self.worker_nav.is_none() || self.station_nav.is_none() {
            self.worker_nav = Some(NavGrid::new(
                world.map(),
                NAV_RESOLUTION,
                worker_radius,
                WALL_MARGIN,
            ));
            self.station_nav = Some(NavGrid::new(
                world.map(),
                NAV_RESOLUTION,
                station_radius,
                WALL_MARGIN,
            ));
            self.nav_built_for = Some((world.map_arc().clone(), worker_radius, station_radius));
        }
        self.tracks = (0..world.agent_count()).map(|_| Track::NONE).collect();
        self.last_plan_step = None;
        self.counted_covered.clear();
    }

    fn give_up(&self, world: &World) -> Option<String> {
        self.grid_reach
            .get_or_init(|| crate::reach::GridReach::new(world))
            .give_up(world)
    }

    fn act(&mut self, world: &World, actions: &mut [Action]) {
        let m = world.worker_count();
        let step = world.steps();
        let due = self
            .last_plan_step
            .is_none_or(|last| step >= last + REPLAN_INTERVAL);
        let assignments = GreedyPlanner::station_targets(world);
        let (workers, stations) = (
            self.only != Some(Role::Station),
            self.only != Some(Role::Worker),
        );
        if due {
            self.last_plan_step = Some(step);
            if workers {
                self.refresh_targets(world);
            }
            let mut claimed: Vec<Vec2> = Vec::new();
            for w in (0..m).filter(|_| workers) {
                if world.docked_on(w).is_some() {
                    continue;
                }
                self.plan_worker(world, w, &claimed);
                if let Some(goal) = self.tracks[w].goal
                    && !world.is_exhausted(w)
                {
                    claimed.push(self.worker_nav.as_ref().expect("reset").centre_of(goal));
                }
            }
            for (s, &(target, _)) in assignments.iter().enumerate().filter(|_| stations) {
                self.plan_station(world, s, target);
            }
        }
        let eps = world.scenario().workers.rendezvous_radius;
        for (w, action) in actions
            .iter_mut()
            .enumerate()
            .take(if workers { m } else { 0 })
        {
            *action = if world.docked_on(w).is_some() {
                [0.0, 0.0]
            } else {
                let nav = self.worker_nav.as_ref().expect("reset first");
                let stations: Vec<usize> = (m..m + world.station_count()).collect();
                let near_station = world.is_exhausted(w)
                    && stations.iter().any(|&s| {
                        world.position(s).distance_squared(world.position(w)) < (eps * 0.9).powi(2)
                    });
                match self.waypoint(world, w, nav) {
                    Some(_) if near_station => [0.0, 0.0],
                    Some(target) => {
                        // Heading for a station, the station itself is not something to avoid.
                        let ignore: &[usize] = if world.is_exhausted(w) {
                            &stations
                        } else {
                            &[]
                        };
                        steer_to(world, w, target, 0.0, ignore)
                    }
                    None => [0.0, 0.0],
                }
            };
        }
        for (s, &(target, serving)) in assignments.iter().enumerate().filter(|_| stations) {
            let body = m + s;
            let nav = self.station_nav.as_ref().expect("reset first");
            actions[body] = match (target, self.waypoint(world, body, nav)) {
                (Some(worker), Some(waypoint)) => {
                    let d2 = world
                        .position(worker)
                        .distance_squared(world.position(body));
                    let stop = if serving {
                        dock_approach(world)
                    } else {
                        SHADOW_DISTANCE
                    };
                    if !serving && let Some(aside) = make_way(world, body, worker) {
                        steer_to(world, body, aside, 0.0, &[])
                    } else if d2 < stop * stop {
                        [0.0, 0.0]
                    } else if serving && d2 < SHADOW_DISTANCE * SHADOW_DISTANCE {
                        // Close to the exhausted worker: drive straight at it, not along the grid.
                        steer_to(
                            world,
                            body,
                            world.position(worker),
                            dock_approach(world),
                            &[worker],
                        )
                    } else {
                        let ignore: &[usize] = if serving { &[worker] } else { &[] };
                        steer_to(world, body, waypoint, 0.0, ignore)
                    }
                }
                _ => [0.0, 0.0],
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tender_world::{EnergyMode, Scenario};

    /// The window sums and targets kept up to date from the points covered since the last re-plan are the
    /// ones a count from scratch gives.
    #[test]
    fn kept_window_sums_equal_a_fresh_count() {
        let scenario = Scenario::load("corridor").expect("built-in");
        let mut world = World::new(scenario, EnergyMode::Hard);
        world.reset(4);
        let mut live = GreedyPlanner::default();
        live.reset(&world);
        let mut actions = vec![[0.0; 2]; world.agent_count()];
        for step in 0..1500 {
            live.act(&world, &mut actions);
            world.step(&actions);
            if step % 500 == 499 {
                let mut fresh = GreedyPlanner::default();
                fresh.reset(&world);
                fresh.refresh_targets(&world);
                live.refresh_targets(&world);
                assert_eq!(live.uncovered, fresh.uncovered, "step {step}");
                assert_eq!(live.window, fresh.window, "step {step}");
                assert_eq!(live.target, fresh.target, "step {step}");
                assert_eq!(live.target_count, fresh.target_count, "step {step}");
                assert!(live.target_count > 0 && world.coverage() > 0.05);
            }
        }
    }
}
