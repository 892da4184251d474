//! static-MSTC* (Sec. V-B of Tang, Gao, Lam 2022; `docs/algorithms.md` §5.5): stations stay where
//! they start; each worker runs its Balanced-MSTC* piece of one spanning-tree tour over the whole area.

use glam::Vec2;

use tender_world::{Action, World};

use crate::Planner;
use crate::follow::{Followers, WorkerRoute};
use crate::greedy::Allowed;
use crate::grid::FineGrid;
use crate::mstc::{self, Split};
use crate::reach::StaticReach;
use crate::route::Mover;
use crate::world_grid::WorldGrid;

/// Stations at most this many battery radii apart along the grid are one cluster ([`cluster_routes`]).
/// A worker driving from one to the other turns back (the return rule, `route::must_return`) unless the
/// way is shorter than about 2.35 radii: half of it at its full cost, plus the other half's way back
/// with the return rule's margin, is the charge the radius is planned on (with its safety factor).
const HOP_RADII: f32 = 2.0;

/// Balanced-MSTC* pieces for the workers, as routes of cell centres, over the cells in `allowed` (all if
/// `None`), worker `i` starting from the free block nearest to `depot_near[i]`.
///
/// Walls can split the grid's blocks into parts no spanning tree joins (a room behind a door narrower than
/// a block). The workers are shared out over the parts in proportion to their blocks (D'Hondt: each next
/// worker goes to the part with the most blocks per worker already there), each to the nearest part that
/// still wants one, and each part's workers split its tour (Balanced-MSTC*). A part too small to get a
/// worker is toured, after its route, by the worker whose route is shortest. One plan for the part holding
/// the first worker, with the rest left to the mop-up, had a worker alone on 90% of a generated house
/// while the other toured one room (gen-rooms-small-6: 88% covered when time ran out).
pub(crate) fn mstc_routes(
    grid: &WorldGrid,
    allowed: Option<&[bool]>,
    depot_near: &[Vec2],
) -> Vec<Vec<Vec2>> {
    let masked;
    let fine = match allowed {
        Some(mask) => {
            masked = FineGrid {
                rows: grid.grid.rows,
                cols: grid.grid.cols,
                walls: grid.grid.walls.clone(),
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
    let restricted = grid.with_cells(fine.clone());
    let parts = block_parts(fine);
    let mut routes = vec![Vec::new(); depot_near.len()];
    if parts.is_empty() {
        return routes;
    }
    let sizes: Vec<usize> = parts.iter().map(|p| p.blocks).collect();
    let wanted = dhondt(&sizes, depot_near.len());
    // Largest parts first, each with its nearest unassigned workers.
    let mut free_workers: Vec<usize> = (0..depot_near.len()).collect();
    for (part, cells) in parts.iter().enumerate() {
        let mut crew = Vec::new();
        for _ in 0..wanted[part] {
            let distance = |w: usize| {
                restricted
                    .nearest_block(depot_near[w], Some(&cells.mask), &[])
                    .map_or(f32::INFINITY, |b| {
                        restricted.centre(b).distance(depot_near[w])
                    })
            };
            let (at, _) = free_workers
                .iter()
                .enumerate()
                .min_by(|a, b| distance(*a.1).total_cmp(&distance(*b.1)))
                .expect("as many workers as wanted");
            crew.push(free_workers.remove(at));
        }
        if crew.is_empty() {
            // Too small for a worker of its own.
            tour_after_shortest(grid, &cells.mask, &mut routes, depot_near);
            continue;
        }
        crew.sort_unstable();
        let mut depots = Vec::new();
        for &w in &crew {
            match restricted.nearest_block(depot_near[w], Some(&cells.mask), &depots) {
                Some(d) => depots.push(d),
                None => break,
            }
        }
        // A part with fewer blocks than workers gives the rest nothing here.
        let crew = &crew[..depots.len()];
        if let Ok(plan) = mstc::plan(fine, &depots, Split::Balanced) {
            for (r, &w) in plan.robots.iter().zip(crew) {
                routes[w].extend(
                    (0..r.piece_len).map(|i| {
                        restricted.centre(plan.tour[(r.piece_start + i) % plan.tour.len()])
                    }),
                );
            }
        }
    }
    routes
}

/// Seats for parties of `sizes` by D'Hondt's rule: each next seat goes to the party with the most size per
/// seat it would then hold (ties: the first).
fn dhondt(sizes: &[usize], seats: usize) -> Vec<usize> {
    let mut held = vec![0usize; sizes.len()];
    for _ in 0..seats {
        let Some(next) = (0..sizes.len()).max_by(|&a, &b| {
            let quota = |p: usize| sizes[p] as f64 / (held[p] + 1) as f64;
            quota(a).total_cmp(&quota(b)).then(b.cmp(&a))
        }) else {
            break;
        };
        held[next] += 1;
    }
    held
}

/// Routes for a team whose stations never move. Two stations whose way between them is at most
/// [`HOP_RADII`] battery radii ([`StaticReach::radius`]) are in one *cluster*: a worker can drive from one
/// to the other on a charge without turning back. When every station is in one cluster, the workers split
/// one tour of the whole area ([`mstc_routes`] from their starts), as the paper's static-MSTC* does.
/// Otherwise each cluster's area (the cells nearest, along the grid, to one of its stations) is toured by
/// the workers that start in it, split the same way; a cluster no worker starts in is toured, after its
/// route, by the worker whose route is shortest.
///
/// One tour over a hall with a station at each end gave a worker based at one end the far end's lanes: it
/// turned back half-way every charge and skipped one waypoint a time (gen-lanes-medium-8: 47% covered when
/// time ran out).
fn cluster_routes(
    grid: &WorldGrid,
    reach: &StaticReach,
    mover: &mut Mover,
    world: &World,
) -> Vec<Vec<Vec2>> {
    let m = world.worker_count();
    let n = world.station_count();
    let starts: Vec<Vec2> = (0..m).map(|w| world.position(w)).collect();
    let stations: Vec<Vec2> = (0..n).map(|st| world.position(m + st)).collect();
    // Clusters: connected components of the stations under "a hop apart".
    let mut cluster: Vec<usize> = (0..n).collect();
    for a in 0..n {
        for b in a + 1..n {
            let hop = mover.path_length(stations[a], stations[b]);
            if hop.is_some_and(|d| d <= HOP_RADII * reach.radius) {
                let (from, to) = (cluster[b], cluster[a]);
                for c in &mut cluster {
                    if *c == from {
                        *c = to;
                    }
                }
            }
        }
    }
    if cluster.iter().all(|&c| c == cluster[0]) {
        return mstc_routes(grid, None, &starts);
    }
    let cluster_at = |p: Vec2| reach.nearest_station(p).map(|st| cluster[st]);
    let cell_cluster: Vec<Option<usize>> = (0..grid.grid.free.len())
        .map(|c| {
            grid.grid.free[c]
                .then(|| cluster_at(grid.centre(c)))
                .flatten()
        })
        .collect();
    let home: Vec<Option<usize>> = starts.iter().map(|&p| cluster_at(p)).collect();
    let mut routes = vec![Vec::new(); m];
    let mut unmanned = Vec::new();
    let mut ids: Vec<usize> = cluster.clone();
    ids.sort_unstable();
    ids.dedup();
    for id in ids {
        let mask: Vec<bool> = cell_cluster.iter().map(|&c| c == Some(id)).collect();
        let crew: Vec<usize> = (0..m).filter(|&w| home[w] == Some(id)).collect();
        if crew.is_empty() {
            unmanned.push(mask);
            continue;
        }
        let crew_starts: Vec<Vec2> = crew.iter().map(|&w| starts[w]).collect();
        for (w, route) in crew
            .into_iter()
            .zip(mstc_routes(grid, Some(&mask), &crew_starts))
        {
            routes[w] = route;
        }
    }
    for mask in unmanned {
        tour_after_shortest(grid, &mask, &mut routes, &starts);
    }
    routes
}

/// Appends a tour of the cells in `mask` to the shortest of `routes`, from where it ends (or, if empty,
/// from the worker's start in `starts`).
fn tour_after_shortest(grid: &WorldGrid, mask: &[bool], routes: &mut [Vec<Vec2>], starts: &[Vec2]) {
    let Some(w) = (0..routes.len()).min_by_key(|&w| routes[w].len()) else {
        return;
    };
    let from = routes[w].last().copied().unwrap_or(starts[w]);
    if let Some(route) = mstc_routes(grid, Some(mask), &[from]).pop() {
        routes[w].extend(route);
    }
}

/// A part of the grid's blocks joined by the spanning tree's moves.
struct BlockPart {
    blocks: usize,
    /// The fine cells of the part's blocks.
    mask: Vec<bool>,
}

/// The joined parts of `fine`'s free 2x2 blocks, largest first (ties: the part of the lowest block first).
fn block_parts(fine: &FineGrid) -> Vec<BlockPart> {
    let coarse = fine.coarse();
    let mut seen = vec![false; coarse.present.len()];
    let mut parts = Vec::new();
    for b in 0..coarse.present.len() {
        if !coarse.present[b] || seen[b] {
            continue;
        }
        let component = coarse.component(b);
        let mut mask = vec![false; fine.free.len()];
        let mut blocks = 0;
        for (block, _) in component
            .iter()
            .enumerate()
            .filter(|(_, in_part)| **in_part)
        {
            seen[block] = true;
            blocks += 1;
            let (r, c) = (2 * (block / coarse.cols), 2 * (block % coarse.cols));
            for (dr, dc) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                mask[fine.index(r + dr, c + dc)] = true;
            }
        }
        parts.push(BlockPart { blocks, mask });
    }
    parts.sort_by_key(|p| std::cmp::Reverse(p.blocks));
    parts
}

/// static-MSTC*: stations stay at their start; each worker runs its Balanced-MSTC* piece of one STC tour over
/// the whole area and returns to the nearest station to recharge.
#[derive(Default)]
pub struct StaticMstc {
    workers: Followers,
    /// What the batteries reach from the stations' starts.
    reach: Option<StaticReach>,
}

impl StaticMstc {
    pub fn waits(&self) -> u32 {
        self.workers.waits()
    }
}

impl Planner for StaticMstc {
    fn name(&self) -> &'static str {
        "static-mstc"
    }

    fn reset(&mut self, world: &World) {
        let grid = WorldGrid::choose(world);
        let reach = StaticReach::new(world);
        let mut mover = Mover::new(world, world.scenario().workers.body_radius);
        // Waypoints out of reach are left out: a worker driving towards one would turn back before it got
        // there, every charge, for good.
        let routes = cluster_routes(&grid, &reach, &mut mover, world);
        let routes = routes
            .into_iter()
            .map(|route| {
                WorkerRoute::along(
                    route
                        .into_iter()
                        .filter(|&p| reach.out_of_reach == 0.0 || reach.servable_at(p))
                        .collect(),
                )
                .with_static_stations()
            })
            .collect();
        self.workers.reset(world, routes, mover);
        self.workers
            .restrict_mop_up((reach.out_of_reach > 0.0).then(|| Allowed {
                points: reach.servable.clone(),
                cells: reach.cell_servable.clone(),
            }));
        self.reach = Some(reach);
    }

    fn act(&mut self, world: &World, actions: &mut [Action]) {
        self.workers.act(world, actions);
        for a in &mut actions[world.worker_count()..] {
            *a = [0.0, 0.0];
        }
    }

    fn waits(&self) -> u32 {
        StaticMstc::waits(self)
    }

    fn planned_paths(&self) -> Vec<(usize, Vec<Vec2>)> {
        self.workers.remaining()
    }

    fn give_up(&self, world: &World) -> Option<String> {
        let reach = self.reach.as_ref()?;
        let reason = reach.reason()?;
        reach.all_served(world).then_some(reason)
    }
}
