//! mobile-MSTC* (Sec. V-B of Tang, Gao, Lam 2022; `docs/algorithms.md` §5.5): the area split into
//! sub-regions by k-means (under the grid's transfer distance), each station carrying its workers from one
//! sub-region to the next, and the workers covering each one by static-MSTC* around the parked station.

use glam::Vec2;

use tender_world::{Action, Role, World};

use crate::follow::{
    MopUpAdvice, Shadows, WorkerRoute, mop_up_actions, needs_station, remaining, station_actions,
    worker_action,
};
use crate::grid::{DistanceField, geodesic_clusters};
use crate::route::{Mover, REACHED, SHADOW_DISTANCE, dock_approach, make_way};
use crate::static_mstc::mstc_routes;
use crate::world_grid::WorldGrid;
use crate::{GreedyPlanner, Planner};

/// mobile-MSTC* sizes sub-regions so one worker-charge covers this fraction of a worker's share (the rest
/// goes to travel and overlap).
const REGION_WORK_FRACTION: f32 = 0.5;
/// No cell of a sub-region is farther than this fraction of a charge's drive (full speed, full to p_e)
/// from its centre, along the grid: there and back costs 0.6 of a charge, the rest is for the route.
const REGION_RADIUS_FRACTION: f32 = 0.3;
/// The reach rule may raise the number of sub-regions up to this multiple of the area-sized number.
const MAX_REGION_SPLIT: usize = 4;
/// A station is at its sub-region's centre within this distance, metres.
const ARRIVED: f32 = 1.5;

/// A parked station is this close (metres) to its sub-region's own cells.
const PARKED_IN_REGION: f32 = 1.0;

/// Where a station parks to serve sub-region `region`: the station-free navigation cell nearest its
/// centre, when that cell lies in (or against) the sub-region. The centre of a non-convex sub-region can
/// lie inside an obstacle, or beside one in another sub-region (a ring-shaped yard's centre is inside its
/// building): then the free cell nearest the sub-region's own point nearest its centre.
fn parking_spot(
    station: &Mover,
    points: &[Vec2],
    assignment: &[usize],
    region: usize,
    centre: Vec2,
) -> Option<Vec2> {
    let nav = &station.nav;
    let own = || {
        points
            .iter()
            .zip(assignment)
            .filter(move |(_, a)| **a == region)
            .map(|(p, _)| *p)
    };
    let in_region = |q: Vec2| own().any(|p| p.distance(q) < PARKED_IN_REGION);
    if let Some(cell) = nav.nearest_free(centre) {
        let q = nav.centre_of(cell);
        if in_region(q) {
            return Some(q);
        }
    }
    let mut candidates: Vec<Vec2> = own().collect();
    candidates.sort_by(|a, b| a.distance(centre).total_cmp(&b.distance(centre)));
    candidates.into_iter().find_map(|p| {
        let q = nav.centre_of(nav.nearest_free(p)?);
        (q.distance(p) < PARKED_IN_REGION).then_some(q)
    })
}

/// The worker of `workers` nearest (straight line) to body `body` among those `wanted` picks.
fn nearest_worker(
    world: &World,
    body: usize,
    workers: &[usize],
    wanted: impl Fn(usize) -> bool,
) -> Option<usize> {
    let here = world.position(body);
    workers
        .iter()
        .copied()
        .filter(|&w| wanted(w))
        .min_by(|&a, &b| {
            world
                .position(a)
                .distance(here)
                .total_cmp(&world.position(b).distance(here))
        })
}

/// Station `body` drives to worker `w` to let it dock.
fn serve(mover: &mut Mover, world: &World, body: usize, w: usize) -> Action {
    mover.drive(world, body, world.position(w), dock_approach(world), &[w])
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
    target: Vec2,
    routes: Vec<Vec<Vec2>>,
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
    /// What the workers' grid can serve, computed at the first give-up check of an episode.
    grid_reach: std::sync::OnceLock<crate::reach::GridReach>,
    groups: Vec<Group>,
    routes: Vec<WorkerRoute>,
    worker_mover: Option<Mover>,
    station_mover: Option<Mover>,
    shadows: Shadows,
    greedy: GreedyPlanner,
    mop_up: Vec<MopUpAdvice>,
    mop_up_scratch: Vec<Action>,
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
        let points: Vec<Vec2> = cells.iter().map(|&c| grid.centre(c)).collect();
        let map = world.map();
        let area = map.coverable_count as f32 * map.point_area;
        // A charge's drive (full speed, full to p_e), metres, and the area it sweeps.
        let reach = s.workers.max_linear_speed
            * (s.workers.energy_capacity * (1.0 - s.workers.exhausted_threshold)
                / s.workers.discharge_rate.max(1e-6));
        let per_charge = 2.0 * s.workers.cover_radius * reach;
        let mut k = ((area / (m as f32 * per_charge * REGION_WORK_FRACTION)).ceil() as usize)
            .max(n)
            .max(1);
        // Sub-regions by k-means under the grid's transfer distance (`grid::geodesic_clusters`), from the
        // free cell nearest the first station; cells of a part of the grid no centre reaches join the
        // straight-line nearest centre (the depth-first order puts such sub-regions last).
        let start = world.position(m.min(world.agent_count() - 1));
        let first = cells
            .iter()
            .copied()
            .min_by(|&a, &b| {
                grid.centre(a)
                    .distance(start)
                    .total_cmp(&grid.centre(b).distance(start))
            })
            .unwrap_or(0);
        // A sub-region's far end must be within reach of its parked station: more sub-regions until no
        // cell is more than REGION_RADIUS_FRACTION of a charge's drive from its centre (in a serpentine
        // hall an area-sized sub-region spans a whole lane, and its workers went one waypoint further per
        // charge).
        let most = (k * MAX_REGION_SPLIT).min(cells.len().max(1));
        let clusters = loop {
            let clusters = geodesic_clusters(&grid.grid, k, first);
            if clusters.radius as f32 * grid.side <= REGION_RADIUS_FRACTION * reach || k >= most {
                break clusters;
            }
            k = (k + k.div_ceil(4)).min(most);
        };
        let (centre_cells, mut label) = (clusters.centres, clusters.label);
        let centres: Vec<Vec2> = centre_cells.iter().map(|&c| grid.centre(c)).collect();
        for &c in &cells {
            if label[c] == usize::MAX {
                label[c] = (0..centres.len())
                    .min_by(|&a, &b| {
                        centres[a]
                            .distance(grid.centre(c))
                            .total_cmp(&centres[b].distance(grid.centre(c)))
                    })
                    .unwrap_or(0);
            }
        }
        let assignment: Vec<usize> = cells.iter().map(|&c| label[c]).collect();
        let k = centres.len();
        self.regions = k;
        // Sub-region adjacency through 4-neighbouring fine cells with no wall between them.
        let mut adjacent = vec![vec![false; k]; k];
        for &c in &cells {
            let (r, col) = grid.grid.row_col(c);
            for (nr, nc) in [(r + 1, col), (r, col + 1)] {
                if nr < grid.grid.rows
                    && nc < grid.grid.cols
                    && grid.grid.passable(c, grid.grid.index(nr, nc))
                {
                    let o = label[grid.grid.index(nr, nc)];
                    if o != usize::MAX && o != label[c] {
                        adjacent[label[c]][o] = true;
                        adjacent[o][label[c]] = true;
                    }
                }
            }
        }
        let station_mover = self.station_mover.as_ref().expect("movers first");
        // Each sub-region belongs to the station nearest its centre along the grid: in a serpentine hall
        // the straight line gave a station the sub-regions on both sides of a wall, a lane's length apart.
        let nearest_cell = |p: Vec2| {
            cells.iter().copied().min_by(|&a, &b| {
                grid.centre(a)
                    .distance(p)
                    .total_cmp(&grid.centre(b).distance(p))
            })
        };
        let station_fields: Vec<Option<DistanceField>> = (0..n)
            .map(|g| {
                nearest_cell(world.position(m + g)).map(|c| DistanceField::from(&grid.grid, c))
            })
            .collect();
        // How far sub-region `region` is from station `g`: along the grid, then (unreached, or a tie) along
        // the straight line; `nearer` orders two such distances.
        let distance = |g: usize, region: usize| {
            let along = station_fields[g]
                .as_ref()
                .map_or(f64::INFINITY, |f| f.dist[centre_cells[region]]);
            (along, world.position(m + g).distance(centres[region]))
        };
        let nearer = |x: (f64, f32), y: (f64, f32)| x.0.total_cmp(&y.0).then(x.1.total_cmp(&y.1));
        let mut owner = vec![0usize; k];
        for (region, slot) in owner.iter_mut().enumerate() {
            *slot = (0..n)
                .min_by(|&a, &b| nearer(distance(a, region), distance(b, region)))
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
                    let to = |g: usize| {
                        world
                            .position(w)
                            .distance(world.position((m + g).min(world.body_count() - 1)))
                    };
                    to(a).total_cmp(&to(b))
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
            // Depth-first over adjacency, nearest centre first, from the sub-region nearest the station
            // along the grid.
            let first = *mine
                .iter()
                .min_by(|&&a, &&b| nearer(distance(g, a), distance(g, b)))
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
                        centres[a]
                            .distance(centres[top])
                            .total_cmp(&centres[b].distance(centres[top]))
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
                let target =
                    parking_spot(station_mover, &points, &assignment, region, centres[region])
                        .unwrap_or(centres[region]);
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
        self.grid_reach = std::sync::OnceLock::new();
        let s = world.scenario();
        self.worker_mover = Some(Mover::new(world, s.workers.body_radius));
        self.station_mover = Some(Mover::new(world, s.stations.body_radius));
        self.shadows = Shadows::default();
        self.build_groups(world);
        self.routes = vec![WorkerRoute::default(); world.worker_count()];
        self.greedy.reset(world);
        // The mop-up drives workers only (the stations keep their own rules): skip greedy's station paths.
        self.greedy.plan_only(Role::Worker);
        // Greedy's own claims, not the mop-up's wider ones: the team mops up as a convoy behind its station
        // (`GreedyPlanner::spread_claims`).
    }

    fn act(&mut self, world: &World, actions: &mut [Action]) {
        // Phase changes.
        for group in &mut self.groups {
            match group.phase {
                // Near enough to start the workers: they wait within SHADOW_DISTANCE of the spot and can
                // stand in the station's way there for good (gen-field-small-0); the station parks on
                // while they set out (the covering phase takes it back to its spot).
                Phase::Relocating(i)
                    if world
                        .position(group.station)
                        .distance(group.regions[i].target)
                        < SHADOW_DISTANCE + ARRIVED =>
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
        let relocating: Vec<Option<Vec2>> = (0..world.worker_count())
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
                    WorkerRoute::along(vec![Vec2::ZERO])
                } else {
                    r.clone()
                }
            })
            .collect();
        mop_up_actions(
            world,
            &finished,
            &mut self.greedy,
            &mut self.mop_up_scratch,
            &mut self.mop_up,
            false,
        );
        let mover = self.worker_mover.as_mut().expect("reset first");
        for w in 0..world.worker_count() {
            actions[w] = match relocating[w] {
                Some(target)
                    if world.docked_on(w).is_none()
                        && !self.routes[w].returning
                        && !world.is_exhausted(w) =>
                {
                    // Follow the station to the next sub-region.
                    mover.drive(world, w, target, SHADOW_DISTANCE, &[])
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
                    let needy = nearest_worker(world, body, &group.workers, |w| {
                        needs_station(world, w, &self.routes[w])
                    });
                    match needy {
                        Some(w) => serve(station_mover, world, body, w),
                        None => station_mover.drive(world, body, group.regions[i].target, 0.5, &[]),
                    }
                }
                // Parked, but never in a worker's way: in a narrow yard a parked station blocks the route
                // of its own worker for good. Out of the way, it goes back to its parking spot: in a lane
                // with no room beside a worker it makes way ahead of it, again and again, and left there it
                // ended at the lane's far end, half a charge from the route it serves.
                Phase::Covering(i) => {
                    // A worker on its way back needs the station at its spot: no making way meanwhile (in
                    // a lane the station went on ahead of another worker, and the returning one, chasing
                    // it, ran out of charge).
                    let awaited = group
                        .workers
                        .iter()
                        .any(|&w| needs_station(world, w, &self.routes[w]));
                    let aside = || {
                        group.workers.iter().filter(|_| !awaited).find_map(|&w| {
                            (world.docked_on(w).is_none()
                                && !needs_station(world, w, &self.routes[w]))
                            .then(|| make_way(world, body, w))
                            .flatten()
                        })
                    };
                    // An exhausted worker that has not reached it is met where it is: one that ran
                    // dry a few metres away (held up by the others at the station) can never dock
                    // otherwise (gen-lanes-small-7: all four workers, 2-6 m from their stations).
                    let exhausted = nearest_worker(world, body, &group.workers, |w| {
                        world.docked_on(w).is_none() && world.is_exhausted(w)
                    });
                    let target = group.regions[i].target;
                    if let Some(w) = exhausted {
                        serve(station_mover, world, body, w)
                    } else if let Some(aside) = aside() {
                        station_mover.drive(world, body, aside, REACHED, &[])
                    } else if world.position(body).distance(target) > ARRIVED {
                        station_mover.drive(world, body, target, 0.5, &[])
                    } else {
                        [0.0, 0.0]
                    }
                }
                Phase::Done => {
                    free_stations.push(body);
                    [0.0, 0.0]
                }
            };
        }
        if !free_stations.is_empty() && self.groups.iter().all(|g| g.phase == Phase::Done) {
            station_actions(
                world,
                &self.routes,
                station_mover,
                &mut self.shadows,
                actions,
            );
        }
    }

    fn give_up(&self, world: &World) -> Option<String> {
        self.grid_reach
            .get_or_init(|| crate::reach::GridReach::new(world))
            .give_up(world)
    }

    fn waits(&self) -> u32 {
        self.worker_mover.as_ref().map_or(0, |m| m.waits)
            + self.station_mover.as_ref().map_or(0, |m| m.waits)
    }

    fn planned_paths(&self) -> Vec<(usize, Vec<Vec2>)> {
        remaining(&self.routes)
    }
}
