//! What a battery can reach: the part of the area a worker can cover and still get back to a station, for
//! stations that stay where they start. A planner that cannot serve the whole area says so, covers what it
//! can, and ends (`docs/algorithms.md` §5.5).

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use glam::Vec2;
use tender_world::World;
use tender_world::map::{Grid, RowBits, stamp_disc};

use crate::nav::NavGrid;
use crate::route::{COVER_MARGIN, NAV_RESOLUTION, RETURN_MARGIN, RETURN_TRIP_FACTOR, WALL_MARGIN};

/// Only this fraction of the round trip's energy is planned on: paths bend around bodies and corners, and a
/// worker at the very edge of its reach would turn back before it got there.
const REACH_SAFETY: f32 = 0.85;

/// The coverable points a worker can serve from the stations' start positions on one battery.
pub struct StaticReach {
    /// Per worker navigation cell: whether a worker can drive there, work, and return in time.
    pub cell_servable: Vec<bool>,
    /// Coverable raster points within the cover radius (less [`COVER_MARGIN`]) of a servable cell.
    pub servable: RowBits,
    /// Coverable points no worker can serve: a fraction of the coverable area (the two parts below).
    pub out_of_reach: f64,
    /// Coverable points a worker could reach but not return from on one battery.
    pub beyond_battery: f64,
    /// Coverable points covered from no cell of the navigation grid that connects to a station (behind
    /// passages the grid's cells do not fit through).
    pub off_grid: f64,
    /// The longest one-way path (metres) a worker can drive from a station and still return.
    pub radius: f32,
    /// Per navigation cell: the station (0-based, among the stations) nearest along the grid, or
    /// [`NO_STATION`] where none connects.
    nearest_station: Vec<u32>,
    /// The navigation grid the cells index.
    grid: Grid,
}

/// The coverable points within the cover radius (less [`COVER_MARGIN`]) of a navigation cell that passes
/// `standing`.
fn covered_from(world: &World, nav: &NavGrid, standing: impl Fn(usize) -> bool) -> RowBits {
    let map = world.map();
    let radius = (world.scenario().workers.cover_radius - COVER_MARGIN).max(0.0);
    let mut bits = RowBits::new(&map.raster);
    for cell in (0..nav.grid.len()).filter(|&cell| standing(cell)) {
        stamp_disc(&map.raster, &mut bits, nav.centre_of(cell), radius);
    }
    for (b, coverable) in bits.words.iter_mut().zip(&map.coverable.words) {
        *b &= *coverable;
    }
    bits
}

/// [`StaticReach`]'s label of a cell no station connects to.
const NO_STATION: u32 = u32::MAX;

#[derive(PartialEq)]
struct Entry(f32, usize);
impl Eq for Entry {}
impl Ord for Entry {
    fn cmp(&self, other: &Self) -> Ordering {
        other.0.total_cmp(&self.0)
    }
}
impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl StaticReach {
    /// Path lengths from every station's start over the worker navigation grid (Dijkstra, 8-connected, no
    /// corner cutting); a cell is servable when the trip out plus the return (weighted by the return rule's
    /// margin, [`RETURN_TRIP_FACTOR`]) fits in the energy above the exhausted threshold.
    pub fn new(world: &World) -> StaticReach {
        let s = world.scenario();
        let map = world.map();
        let nav = NavGrid::new(map, NAV_RESOLUTION, s.workers.body_radius, WALL_MARGIN);
        let w = &s.workers;
        let usable = (w.energy_capacity * (1.0 - w.exhausted_threshold - RETURN_MARGIN)).max(0.0);
        let seconds = usable / w.discharge_rate.max(1e-9);
        let radius = REACH_SAFETY * seconds * w.max_linear_speed / (1.0 + RETURN_TRIP_FACTOR);
        let g = nav.grid;
        let mut distance = vec![f32::INFINITY; g.len()];
        let mut nearest_station = vec![NO_STATION; g.len()];
        let mut heap = BinaryHeap::new();
        let m = world.worker_count();
        for st in 0..world.station_count() {
            if let Some(c) = nav.nearest_free(world.position(m + st))
                && distance[c] > 0.0
            {
                distance[c] = 0.0;
                nearest_station[c] = st as u32;
                heap.push(Entry(0.0, c));
            }
        }
        while let Some(Entry(d, cell)) = heap.pop() {
            if d > distance[cell] {
                continue;
            }
            // The moves of `NavGrid::search` (8-connected, no corner cutting), one byte per cell.
            let mut moves = nav.move_bits(cell);
            while moves != 0 {
                let k = moves.trailing_zeros() as usize;
                moves &= moves - 1;
                let next = nav.moved(cell, k);
                let step = if crate::nav::DIAGONAL_MOVES & (1 << k) != 0 {
                    g.resolution * std::f32::consts::SQRT_2
                } else {
                    g.resolution
                };
                if d + step < distance[next] {
                    distance[next] = d + step;
                    nearest_station[next] = nearest_station[cell];
                    heap.push(Entry(d + step, next));
                }
            }
        }
        let cell_servable: Vec<bool> = distance.iter().map(|&d| d <= radius).collect();
        let stamp = |within: f32| covered_from(world, &nav, |cell| distance[cell] <= within);
        let servable = stamp(radius);
        let fraction = |bits: &RowBits| bits.count() as f64 / map.coverable_count.max(1) as f64;
        let out_of_reach = 1.0 - fraction(&servable);
        // Only when something is out of reach: which part is battery and which is the grid.
        let off_grid = if out_of_reach > 0.0 {
            1.0 - fraction(&stamp(f32::MAX))
        } else {
            0.0
        };
        StaticReach {
            cell_servable,
            servable,
            out_of_reach,
            beyond_battery: out_of_reach - off_grid,
            off_grid,
            radius,
            nearest_station,
            grid: g,
        }
    }

    /// The navigation cells at `p` and around it (its 3 x 3 neighbourhood, the cell itself first), those
    /// inside the grid.
    fn cells_around(&self, p: Vec2) -> impl Iterator<Item = usize> + '_ {
        let g = &self.grid;
        let col = ((p.x - g.origin[0]) / g.resolution).floor() as i64;
        let row = ((p.y - g.origin[1]) / g.resolution).floor() as i64;
        [
            (0, 0),
            (-1, -1),
            (-1, 0),
            (-1, 1),
            (0, -1),
            (0, 1),
            (1, -1),
            (1, 0),
            (1, 1),
        ]
        .into_iter()
        .map(move |(dr, dc)| (col + dc, row + dr))
        .filter(|&(c, r)| c >= 0 && r >= 0 && (c as usize) < g.cols && (r as usize) < g.rows)
        .map(|(c, r)| r as usize * g.cols + c as usize)
    }

    /// The station (0-based) nearest along the navigation grid to `p` (or a cell next to it), if one
    /// connects.
    pub fn nearest_station(&self, p: Vec2) -> Option<usize> {
        self.cells_around(p)
            .map(|cell| self.nearest_station[cell])
            .find(|&st| st != NO_STATION)
            .map(|st| st as usize)
    }

    /// Whether a worker at `p` (or a navigation cell next to it) can still get back to a station.
    pub fn servable_at(&self, p: Vec2) -> bool {
        self.cells_around(p).any(|cell| self.cell_servable[cell])
    }

    /// Whether every servable point is covered (nothing left this planner can do).
    pub fn all_served(&self, world: &World) -> bool {
        self.servable
            .words
            .iter()
            .zip(&world.covered().words)
            .all(|(s, c)| s & !c == 0)
    }

    /// The reason to state when part of the area is out of reach, else `None`.
    pub fn reason(&self) -> Option<String> {
        let mut parts = Vec::new();
        if self.beyond_battery > 0.0 {
            parts.push(format!(
                "stations that stay at their starts cannot serve {:.1}% of the area with this battery (a worker can go {:.0} m from a station and return)",
                self.beyond_battery * 100.0,
                self.radius
            ));
        }
        if self.off_grid > 0.0 {
            parts.push(off_grid_reason(self.off_grid));
        }
        (!parts.is_empty()).then(|| parts.join("; "))
    }
}

fn off_grid_reason(fraction: f64) -> String {
    let share = if fraction < 0.5e-4 {
        "less than 0.01%".to_string()
    } else {
        format!("{:.2}%", fraction * 100.0)
    };
    format!(
        "{share} of the area is covered only from places the {NAV_RESOLUTION} m navigation grid does not reach (passages too narrow for its cells)"
    )
}

/// What any planner that drives on the workers' navigation grid can cover, whatever its stations do: the
/// coverable points within the cover radius (less [`COVER_MARGIN`]) of a cell connected to a worker's start.
/// The mobile planners and greedy state the rest as out of reach once they have covered all of this.
pub struct GridReach {
    servable: RowBits,
    /// Coverable points covered from no connected cell, as a fraction of the coverable area.
    pub off_grid: f64,
}

impl GridReach {
    pub fn new(world: &World) -> GridReach {
        let s = world.scenario();
        let map = world.map();
        let nav = NavGrid::new(map, NAV_RESOLUTION, s.workers.body_radius, WALL_MARGIN);
        let starts: Vec<usize> = (0..world.worker_count())
            .filter_map(|i| nav.nearest_free(world.position(i)))
            .collect();
        let mut servable = RowBits::new(&map.raster);
        for (cell, _) in nav
            .connected_to(&starts)
            .iter()
            .enumerate()
            .filter(|(_, c)| **c)
        {
            stamp_disc(
                &map.raster,
                &mut servable,
                nav.centre_of(cell),
                (s.workers.cover_radius - COVER_MARGIN).max(0.0),
            );
        }
        for (b, coverable) in servable.words.iter_mut().zip(&map.coverable.words) {
            *b &= *coverable;
        }
        let off_grid = 1.0 - servable.count() as f64 / map.coverable_count.max(1) as f64;
        GridReach { servable, off_grid }
    }

    /// The reason to end with, once every point the grid serves is covered and some are out of its reach.
    pub fn give_up(&self, world: &World) -> Option<String> {
        let done = self
            .servable
            .words
            .iter()
            .zip(&world.covered().words)
            .all(|(s, c)| s & !c == 0);
        (self.off_grid > 0.0 && done && world.coverage() < 1.0)
            .then(|| off_grid_reason(self.off_grid))
    }
}
