//! Shared execution machinery of the baselines: driving a body to a target (straight when the line is clear,
//! otherwise along a breadth-first path), wait-and-move around other bodies, and the energy rule that sends a
//! worker back to a station early enough to get there.

use glam::Vec2;

use tender_world::{Action, World};

use crate::control::steer_to;
use crate::nav::NavGrid;

/// Navigation cell side, metres.
pub const NAV_RESOLUTION: f32 = 0.5;
/// Clearance kept from walls beyond the body radius, metres.
pub const WALL_MARGIN: f32 = 0.05;
/// Another body closer than this gap (metres), roughly ahead, blocks the way: wait.
const WAIT_GAP: f32 = 0.6;
/// Steps a robot waits before it tries to edge around (deadlock breaker).
const MAX_WAIT_STEPS: u32 = 30;
/// How far (metres) and for how many steps a long-blocked robot steps aside.
const DODGE: f32 = 1.2;
const DODGE_STEPS: u32 = 25;
/// Robots that wait for each other in a cycle (two head-on in a door, or three round a corner) do not all
/// step aside: that is symmetric, and they meet again when they resume (seen in generated rooms: two
/// workers swapped sides of a door for 100 s until both batteries died). The member with the lowest body
/// index keeps its way and waits up to this many times [`MAX_WAIT_STEPS`] before it dodges too; the others
/// yield: each steps to the free point (of [`YIELD_DIRECTIONS`] directions at [`DODGE`] and twice that)
/// farthest from the keeper's way and stays there [`YIELD_STEPS`] steps, so that the keeper passes.
const KEEPER_PATIENCE: u32 = 4;
const YIELD_DIRECTIONS: usize = 8;
const YIELD_STEPS: u32 = 40;
/// A cached path to an unchanged goal is kept while the robot stays within this distance (metres) of it...
const OFF_PATH: f32 = 1.0;
/// ... and for at most this many steps (the grid is static, so a path stays valid; this bounds how long a
/// robot follows a path that detours and waits made poor).
const REPLAN_STEPS: u32 = 200;
/// Steps before a search that found no path to a goal is tried again (meanwhile the robot heads straight
/// for the target).
const NO_PATH_RETRY_STEPS: u32 = 20;
/// Cells ahead of the robot's progress along its path searched for the nearest one.
const PATH_WINDOW: usize = 40;
/// A blocker that has moved less than this (metres) over a whole wait is parked: the waiting robot plans
/// a path around it ([`Mover::detour`]) instead of stepping aside and meeting it again. A static-MSTC*
/// station parked on a worker's tour held the worker behind it for 60-130 s at a time, dodge after dodge
/// (gen-rooms-small-6: 88% covered when time ran out).
const PARKED_TOLERANCE: f32 = 0.1;
/// Clearance, metres, kept between a robot's body and a parked body it plans around.
const DETOUR_GAP: f32 = 0.15;
/// A way around a parked body is taken only if it is at most this many times the way through it, plus
/// [`DETOUR_SLACK`] metres; a longer one (the body parked in a lane one body wide, the way round by the
/// next lane) is not, and the robot waits and edges past as before: in a generated hall the long way round
/// emptied batteries (gen-lanes-small-4, mobile-BCD: 99.97% covered when time ran out).
const DETOUR_STRETCH: f32 = 1.5;
const DETOUR_SLACK: f32 = 6.0;
/// A waypoint counts as reached within this distance, metres.
pub const REACHED: f32 = 0.4;
/// A robot shadowing another (a station a released worker, a worker its relocating station) keeps this
/// distance, metres.
pub const SHADOW_DISTANCE: f32 = 3.0;
/// A worker heads back when its charge above p_e is this many times the energy of the trip to the station
/// (paths are longer than planned: detours, waits)...
pub const RETURN_TRIP_FACTOR: f32 = 1.3;
/// ... plus this fraction of the capacity.
pub const RETURN_MARGIN: f32 = 0.02;
/// Planners count on covering a point from this much (metres) inside the cover radius: a worker stops near,
/// not exactly on, the spot it drove to.
pub const COVER_MARGIN: f32 = 0.15;
/// A shadowing robot this close (centre to centre, metres) in front of the robot it shadows makes way.
pub const YIELD_DISTANCE: f32 = 2.0;
/// Clearance, metres, between a body that makes way and the leader's body passing it.
const PASSING_GAP: f32 = 0.3;
/// A robot heading for a rendezvous stops at this fraction of the rendezvous radius eps: inside it, with a
/// margin for the last step's overshoot.
const DOCK_APPROACH_FRACTION: f32 = 0.8;

/// The distance, metres, at which a station serving a worker (or a worker heading for a station) stops.
pub fn dock_approach(world: &World) -> f32 {
    world.scenario().workers.rendezvous_radius * DOCK_APPROACH_FRACTION
}

/// Where a robot shadowing (or parked for) `leader` must step to make way, if it must: when it stands within
/// [`YIELD_DISTANCE`] in front of the leader (parked there, it would block the leader's way for good, and
/// a leader steering around bodies cannot pass a body that stays put head-on), a point [`SHADOW_DISTANCE`]
/// to the side of the leader's heading (or less, down to just clear of the leader, where a passage is
/// narrower), on the side the robot already is; where there is no room beside the leader, a point
/// [`SHADOW_DISTANCE`] on ahead.
pub fn make_way(world: &World, body: usize, leader: usize) -> Option<Vec2> {
    let (p, l) = (world.position(body), world.position(leader));
    let facing = Vec2::from_angle(world.heading(leader));
    let offset = p - l;
    if offset.length() >= YIELD_DISTANCE || offset.dot(facing) <= 0.0 {
        return None;
    }
    let side = facing.perp();
    let sign = if offset.dot(side) < 0.0 { -1.0 } else { 1.0 };
    let radius = world.body_radius(body) + WALL_MARGIN;
    // The widest step aside that fits, down to just clear of the leader's body: in a lane a few metres wide
    // there is no room 3 m aside, but the leader can still pass a body 1.5 m off its line.
    let closest = world.body_radius(body) + world.body_radius(leader) + PASSING_GAP;
    for lateral in [SHADOW_DISTANCE, 2.0, 1.5, closest] {
        let aside = l + facing * 0.5 + side * sign * lateral.max(closest);
        if world.map().disc_is_free(aside, radius) && straight_line_clear(world, p, aside, radius) {
            return Some(aside);
        }
    }
    // No room beside the leader (a passage one body wide): go on ahead of it instead.
    Some(p + facing * SHADOW_DISTANCE)
}

#[derive(Clone, Copy)]
struct Dodge {
    aside: Vec2,
    until: u32,
    /// Stay at `aside` until `until` (a robot yielding in a waiting cycle), rather than resume on arrival.
    hold: bool,
}

struct CachedPath {
    goal: usize,
    cells: Vec<usize>,
    made_at: u32,
    /// Index of the cell nearest the robot at its last drive: the search for the nearest cell starts here.
    progress: usize,
    /// A path planned around a parked body ([`Mover::detour`]): the body, where it was parked, and the
    /// distance (centre to centre) the robot keeps from it. The path holds while the body stays there.
    around: Option<(usize, Vec2, f32)>,
}

/// Drives bodies of one radius over one navigation grid.
pub struct Mover {
    pub nav: NavGrid,
    paths: Vec<Option<CachedPath>>,
    waiting: Vec<u32>,
    /// A sideways point a long-blocked robot steps to, and until which step.
    dodge: Vec<Option<Dodge>>,
    /// The body that blocked each robot's way at its last drive, if any (to find waiting cycles).
    blocked_by: Vec<Option<usize>>,
    /// Where the blocker of each robot's current wait stood when the wait began.
    blocker_at: Vec<Vec2>,
    /// Wait events: a robot stopped because another body blocked its way.
    pub waits: u32,
}

/// Whether a disc of `radius` can move straight from `a` to `b` without touching a wall (sampled every 0.1 m).
pub fn straight_line_clear(world: &World, a: Vec2, b: Vec2, radius: f32) -> bool {
    let map = world.map();
    let d = a.distance(b);
    let samples = (d / 0.1).ceil().max(1.0) as usize;
    let spacing = d / samples as f32;
    let mut i = 1;
    while i <= samples {
        let q = a + (b - a) * (i as f32 / samples as f32);
        // The raster's clearance bound at `q` holds for every point of its cell, and a point `k`
        // samples on is at most `k x spacing` nearer a wall: those samples are free too, without asking.
        // The same answer as asking every sample, with far fewer questions on open ground.
        let bound = map.raster.cell_of(q).map_or(-1.0, |(col, row)| {
            map.clearance_lower_bound[row * map.raster.cols + col]
        });
        if bound >= radius {
            let free_ahead = if spacing > 0.0 {
                ((bound - radius) / spacing) as usize
            } else {
                samples
            };
            i += 1 + free_ahead;
            continue;
        }
        if !map.disc_is_free(q, radius) {
            return false;
        }
        i += 1;
    }
    true
}

impl Mover {
    pub fn new(world: &World, radius: f32) -> Mover {
        Mover {
            nav: NavGrid::new(world.map(), NAV_RESOLUTION, radius, WALL_MARGIN),
            paths: (0..world.body_count()).map(|_| None).collect(),
            waiting: vec![0; world.body_count()],
            dodge: vec![None; world.body_count()],
            blocked_by: vec![None; world.body_count()],
            blocker_at: vec![Vec2::ZERO; world.body_count()],
            waits: 0,
        }
    }

    /// Length (metres) of the navigation path from `from` to `to`, if one exists.
    pub fn path_length(&mut self, from: Vec2, to: Vec2) -> Option<f32> {
        let (start, goal) = (self.nav.nearest_free(from)?, self.nav.nearest_free(to)?);
        let cells = self.nav.path_to(start, goal)?;
        let length = from.distance(self.nav.centre_of(cells[0])) + self.cells_length(&cells);
        Some(length + self.nav.centre_of(*cells.last()?).distance(to))
    }

    /// Length (metres) of a path of navigation cells, centre to centre.
    fn cells_length(&self, cells: &[usize]) -> f32 {
        cells
            .windows(2)
            .map(|pair| {
                self.nav
                    .centre_of(pair[0])
                    .distance(self.nav.centre_of(pair[1]))
            })
            .sum()
    }

    /// Of `cells[from..]`'s first [`PATH_WINDOW`], the index of the one nearest `p` and its distance.
    fn nearest_in_window(&self, cells: &[usize], from: usize, p: Vec2) -> Option<(usize, f32)> {
        (from..(from + PATH_WINDOW).min(cells.len()))
            .map(|i| (i, self.nav.centre_of(cells[i]).distance(p)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// The point to head for now on the way from `body`'s position to `target`.
    fn next_point(&mut self, world: &World, body: usize, target: Vec2) -> Vec2 {
        let p = world.position(body);
        let radius = world.body_radius(body) + WALL_MARGIN;
        let Some(goal) = self.nav.nearest_free(target) else {
            return target;
        };
        // A path around a parked body holds until the robot has a clear way past it.
        let around = self.detour_around(world, body, target);
        let clear = |q: Vec2| {
            straight_line_clear(world, p, q, radius)
                && around.is_none_or(|(_, at, keep)| segment_distance(at, p, q) >= keep)
        };
        if clear(target) {
            return target;
        }
        // A goal that had no path: head straight for the target until the search is tried again.
        if let Some(c) = &self.paths[body]
            && c.goal == goal
            && c.cells.is_empty()
            && world.steps() < c.made_at + NO_PATH_RETRY_STEPS
        {
            return target;
        }
        // The cached path, if it is to this goal, young enough, and passes near the robot within a window
        // from its progress along it; otherwise a new one.
        let kept = self.paths[body].as_ref().and_then(|c| {
            if c.goal != goal || c.cells.is_empty() || world.steps() >= c.made_at + REPLAN_STEPS {
                return None;
            }
            if c.around.is_some() && around.is_none() {
                return None; // the parked body has moved: the way may be open again
            }
            let (index, distance) = self.nearest_in_window(&c.cells, c.progress, p)?;
            (distance <= OFF_PATH).then_some(index)
        });
        let nearest = match kept {
            Some(index) => index,
            None => {
                let cells = self
                    .nav
                    .nearest_free(p)
                    .and_then(|start| self.nav.path_to(start, goal))
                    .unwrap_or_default();
                let nearest = self.nearest_in_window(&cells, 0, p).map_or(0, |(i, _)| i);
                self.paths[body] = Some(CachedPath {
                    goal,
                    cells,
                    made_at: world.steps(),
                    progress: nearest,
                    around: None,
                });
                nearest
            }
        };
        let path = self.paths[body].as_mut().expect("just made");
        path.progress = nearest;
        let cells = &path.cells;
        if cells.is_empty() {
            return target;
        }
        let last = (nearest + 8).min(cells.len() - 1);
        for k in (nearest + 1..=last).rev() {
            let q = self.nav.centre_of(cells[k]);
            if clear(q) {
                return q;
            }
        }
        self.nav
            .centre_of(cells[(nearest + 1).min(cells.len() - 1)])
    }

    /// The parked body that `body`'s path to `target` goes round ([`Mover::detour`]), where it was parked
    /// and the distance kept from it, while that path holds: to the same goal, young enough, and the body
    /// still where it was.
    fn detour_around(
        &self,
        world: &World,
        body: usize,
        target: Vec2,
    ) -> Option<(usize, Vec2, f32)> {
        let goal = self.nav.nearest_free(target)?;
        self.paths[body]
            .as_ref()
            .filter(|c| c.goal == goal && world.steps() < c.made_at + REPLAN_STEPS)
            .and_then(|c| c.around)
            .filter(|&(o, at, _)| world.position(o).distance(at) <= PARKED_TOLERANCE)
    }

    /// Plans `body`'s way to `target` around the parked body `parked`: the navigation cells where `body`
    /// would come within [`DETOUR_GAP`] of it are closed for one search. Kept as the robot's path
    /// ([`CachedPath::around`]) while `parked` stays put; false when there is no such way (the target
    /// lies beside the parked body, or it closes a passage), and nothing changes.
    fn detour(&mut self, world: &World, body: usize, target: Vec2, parked: usize) -> bool {
        let p = world.position(body);
        let at = world.position(parked);
        let keep = world.body_radius(body) + world.body_radius(parked) + DETOUR_GAP;
        let (Some(start), Some(goal)) = (self.nav.nearest_free(p), self.nav.nearest_free(target))
        else {
            return false;
        };
        let g = &self.nav.grid;
        let span = (keep / g.resolution).ceil() as i64 + 1;
        let col = ((at.x - g.origin[0]) / g.resolution).floor() as i64;
        let row = ((at.y - g.origin[1]) / g.resolution).floor() as i64;
        let mut closed = Vec::new();
        for r in (row - span).max(0)..=(row + span).min(g.rows as i64 - 1) {
            for c in (col - span).max(0)..=(col + span).min(g.cols as i64 - 1) {
                let cell = r as usize * g.cols + c as usize;
                if cell != start
                    && self.nav.is_free(cell)
                    && self.nav.centre_of(cell).distance(at) < keep
                {
                    closed.push(cell);
                }
            }
        }
        if closed.contains(&goal) {
            return false;
        }
        let Some(direct) = self.nav.path_to(start, goal) else {
            return false;
        };
        for &cell in &closed {
            self.nav.set_free(cell, false);
        }
        let cells = self.nav.path_to(start, goal);
        for &cell in &closed {
            self.nav.set_free(cell, true);
        }
        let Some(cells) = cells else {
            return false;
        };

        if self.cells_length(&cells) > DETOUR_STRETCH * self.cells_length(&direct) + DETOUR_SLACK {
            return false;
        }
        self.paths[body] = Some(CachedPath {
            goal,
            cells,
            made_at: world.steps(),
            progress: 0,
            around: Some((parked, at, keep)),
        });
        true
    }

    /// Action driving `body` towards `target` (stopping within `stop`), with wait-and-move: while another
    /// body (not in `ignore`) blocks the way ahead, the robot stops and only turns; after a long wait it
    /// edges around with local avoidance.
    pub fn drive(
        &mut self,
        world: &World,
        body: usize,
        target: Vec2,
        stop: f32,
        ignore: &[usize],
    ) -> Action {
        let p = world.position(body);
        if p.distance(target) <= stop {
            self.waiting[body] = 0;
            self.blocked_by[body] = None;
            return [0.0, 0.0];
        }
        if let Some(d) = self.dodge[body] {
            if world.steps() < d.until {
                if p.distance(d.aside) > 0.2 {
                    return steer_to(world, body, d.aside, 0.0, ignore);
                }
                if d.hold {
                    return [0.0, 0.0];
                }
            }
            self.dodge[body] = None;
        }
        let point = self.next_point(world, body, target);
        // A path around a parked body keeps clear of it already: it blocks no more.
        let around = self.detour_around(world, body, target).map(|(o, _, _)| o);
        let to = [point[0] - p[0], point[1] - p[1]];
        let len = (to[0] * to[0] + to[1] * to[1]).sqrt().max(1e-6);
        let station = body
            .checked_sub(world.worker_count())
            .filter(|&s| s < world.station_count());
        let blocker = (0..world.body_count()).find(|&o| {
            if o == body || ignore.contains(&o) || around == Some(o) {
                return false;
            }
            if o < world.worker_count() && station.is_some() && world.docked_on(o) == station {
                return false;
            }
            let q = world.position(o);
            let rel = [q[0] - p[0], q[1] - p[1]];
            let d = (rel[0] * rel[0] + rel[1] * rel[1]).sqrt().max(1e-6);
            let gap = d - world.body_radius(body) - world.body_radius(o);
            gap < WAIT_GAP && (rel[0] * to[0] + rel[1] * to[1]) / (d * len) > 0.5
        });
        self.blocked_by[body] = blocker;
        let Some(blocker) = blocker else {
            self.waiting[body] = 0;
            return steer_to(world, body, point, 0.0, ignore);
        };
        let cycle = self.waiting_cycle(body);
        let keeper = cycle.as_ref().and_then(|c| c.iter().min().copied());
        let patience = if keeper == Some(body) {
            MAX_WAIT_STEPS * KEEPER_PATIENCE
        } else {
            MAX_WAIT_STEPS
        };
        if self.waiting[body] < patience {
            if self.waiting[body] == 0 {
                self.waits += 1;
                self.blocker_at[body] = world.position(blocker);
            }
            self.waiting[body] += 1;
            let [_, turn] = steer_to(world, body, point, 0.0, ignore);
            return [0.0, turn];
        }
        self.waiting[body] = 0;
        let parked = world.position(blocker).distance(self.blocker_at[body]) <= PARKED_TOLERANCE;
        if cycle.is_none() && parked && self.detour(world, body, target, blocker) {
            let point = self.next_point(world, body, target);
            return steer_to(world, body, point, 0.0, ignore);
        }
        if let Some(keeper) = keeper.filter(|&k| k != body)
            && let Some(aside) = self.yield_point(world, body, keeper)
        {
            self.dodge[body] = Some(Dodge {
                aside,
                until: world.steps() + YIELD_STEPS,
                hold: true,
            });
            return steer_to(world, body, aside, 0.0, ignore);
        }
        // Waited long enough (blocked by a body that does not move, or a keeper that found no way): step
        // aside, away from the blocker, to whichever side is free, then resume.
        let q = world.position(blocker);
        let away = [p[0] - q[0], p[1] - q[1]];
        let norm = (away[0] * away[0] + away[1] * away[1]).sqrt().max(1e-6);
        let side = [-to[1] / len, to[0] / len];
        let radius = world.body_radius(body) + WALL_MARGIN;
        let candidates = [
            Vec2::new(p[0] + side[0] * DODGE, p[1] + side[1] * DODGE),
            Vec2::new(p[0] - side[0] * DODGE, p[1] - side[1] * DODGE),
            Vec2::new(p[0] + away[0] / norm * DODGE, p[1] + away[1] / norm * DODGE),
        ];
        let best = candidates
            .iter()
            .filter(|c| straight_line_clear(world, p, **c, radius))
            .max_by(|a, b| (**a).distance(q).total_cmp(&(**b).distance(q)));
        if let Some(&aside) = best {
            self.dodge[body] = Some(Dodge {
                aside,
                until: world.steps() + DODGE_STEPS,
                hold: false,
            });
            return steer_to(world, body, aside, 0.0, ignore);
        }
        steer_to(world, body, point, 0.0, ignore)
    }

    /// The bodies of a waiting cycle through `body` (each blocked by the next, the last by `body`), if the
    /// chain of blockers from `body` comes back to it.
    fn waiting_cycle(&self, body: usize) -> Option<Vec<usize>> {
        let mut cycle = vec![body];
        let mut at = self.blocked_by[body]?;
        while at != body {
            if cycle.contains(&at) || cycle.len() > self.blocked_by.len() {
                return None; // a chain into a cycle that does not hold `body`
            }
            cycle.push(at);
            at = self.blocked_by[at]?;
        }
        Some(cycle)
    }

    /// Where `body` steps to let `keeper` pass: of the free points around it (reachable in a straight
    /// line), the one farthest from the keeper's way (the segment from the keeper to where it heads).
    fn yield_point(&mut self, world: &World, body: usize, keeper: usize) -> Option<Vec2> {
        let p = world.position(body);
        let k = world.position(keeper);
        // Where the keeper heads: its cached path's next cells when this mover drives it, else through us.
        let ahead = self.paths[keeper]
            .as_ref()
            .and_then(|c| {
                let near = c.progress
                    + c.cells[c.progress..]
                        .iter()
                        .position(|&cell| self.nav.centre_of(cell).distance(k) < 1.0)?;
                c.cells.get(near + 6).or(c.cells.last()).copied()
            })
            .map_or(p + (p - k), |cell| self.nav.centre_of(cell));
        let radius = world.body_radius(body) + WALL_MARGIN;
        let clearance = |q: Vec2| segment_distance(q, k, ahead);
        (0..YIELD_DIRECTIONS)
            .flat_map(|i| {
                let dir =
                    Vec2::from_angle(i as f32 * std::f32::consts::TAU / YIELD_DIRECTIONS as f32);
                [p + dir * DODGE, p + dir * 2.0 * DODGE]
            })
            .filter(|&q| straight_line_clear(world, p, q, radius))
            .max_by(|&a, &b| clearance(a).total_cmp(&clearance(b)))
            .filter(|&q| clearance(q) > clearance(p))
    }
}

/// Distance from `c` to the segment from `a` to `b`.
pub fn segment_distance(c: Vec2, a: Vec2, b: Vec2) -> f32 {
    let ab = b - a;
    let t = ((c - a).dot(ab) / ab.length_squared().max(1e-9)).clamp(0.0, 1.0);
    c.distance(a + ab * t)
}

/// Whether worker `w` must head for a station now: exhausted, or its charge less what a trip of `trip`
/// metres costs (with slack for turns and waits) would fall to the exhaustion threshold.
pub fn must_return(world: &World, w: usize, trip: f32) -> bool {
    if world.is_exhausted(w) {
        return true;
    }
    if world.station_count() == 0 || !trip.is_finite() {
        return false;
    }
    return_slack(world, w, trip) <= 0.0
}

/// Energy worker `w` has to spare before it must head for a station `trip` metres away: its energy less
/// the exhaustion threshold, the trip's energy (with [`RETURN_TRIP_FACTOR`]) and [`RETURN_MARGIN`]. An
/// unknown trip (no path) counts as none.
pub fn return_slack(world: &World, w: usize, trip: f32) -> f32 {
    let workers = &world.scenario().workers;
    let trip_energy = if trip.is_finite() {
        trip / workers.max_linear_speed * workers.discharge_rate * RETURN_TRIP_FACTOR
    } else {
        0.0
    };
    world.energy(w)
        - workers.exhausted_threshold * workers.energy_capacity
        - trip_energy
        - RETURN_MARGIN * workers.energy_capacity
}

/// The station nearest to a worker (body index).
pub fn nearest_station(world: &World, w: usize) -> Option<usize> {
    let m = world.worker_count();
    (m..m + world.station_count()).min_by(|&a, &b| {
        world
            .position(a)
            .distance(world.position(w))
            .total_cmp(&world.position(b).distance(world.position(w)))
    })
}
