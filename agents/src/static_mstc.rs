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

/// Balanced-MSTC* pieces for the workers, as routes of cell centres, over the cells in `allowed` (all if
/// `None`), with each worker's depot the free block nearest to `depot_near[i]`.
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
        let starts: Vec<Vec2> = (0..world.worker_count())
            .map(|w| world.position(w))
            .collect();
        let reach = StaticReach::new(world);
        // Waypoints out of reach are left out: a worker driving towards one would turn back before it got
        // there, every charge, for good.
        let routes = mstc_routes(&grid, None, &starts)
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
        let mover = Mover::new(world, world.scenario().workers.body_radius);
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
