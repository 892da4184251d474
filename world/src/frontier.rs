//! Geodesic distance from a worker to the nearest uncovered point: how far, driving around walls, the next
//! piece of work is. The trainer's frontier shaping (`frontier_shaping`, `docs/training-config.md`) uses the
//! workers' sum of it as a potential.
//!
//! The distance is measured on a graph of square cells of [`FRONTIER_CELL`] metres laid over the coverage
//! raster. A cell is *free* when a worker's centre can reach one of its raster centres (`Map::reachable`);
//! two side-by-side free cells are joined when two reachable raster centres touch across their shared side,
//! so a wall between them cuts the edge even where the cells are adjacent; diagonal neighbours are joined
//! when one of the two side paths between them is. Edges weigh 5 (side) and 7 (diagonal) units of a fifth
//! of a cell (7/5 = 1.4 for sqrt 2), which lets Dial's bucket queue run Dijkstra's algorithm in time linear
//! in the cells it visits (Dial, "Algorithm 360: shortest-path forest with topological ordering", CACM
//! 1969). A search starts at every cell holding an uncovered coverable raster point and stops as soon as the
//! cells around every worker are settled, so it visits only the area within the farthest worker's distance.
//!
//! Approximations (all of them cell-sized): a cell is one node even when a thin wall splits it; a worker's
//! distance is the best over its own cell and the cells joined to it of the cell's distance plus the
//! straight line from the worker to that cell's centre.

use std::sync::Arc;

use glam::Vec2;

use crate::map::{Grid, Map, RowBits};
use crate::world::World;

/// Side of a frontier cell, in metres: about a body's width (0.7-1.0 m in the test cases), so that a door
/// a body fits through is a free cell and the search stays small (campus: 180 x 60 cells).
pub const FRONTIER_CELL: f32 = 1.0;

/// Edge weights in fifths of a cell: side and diagonal neighbours.
const SIDE: u32 = 5;
const DIAGONAL: u32 = 7;
/// Neighbour offsets (column, row), sides first; bit `k` of a cell's edge mask is `NEIGHBOURS[k]`.
const NEIGHBOURS: [(i64, i64); 8] = crate::map::NEIGHBOURS_8;
const UNREACHED: u32 = u32::MAX;

/// The static part: cells, which are free, and which are joined. Built once per map and shared.
#[derive(Debug, Clone)]
pub struct FrontierGraph {
    grid: Grid,
    /// Raster cells per frontier cell side.
    block: usize,
    free: Vec<bool>,
    /// Per cell: bit `k` set when the cell is joined to its neighbour `NEIGHBOURS[k]`.
    edges: Vec<u8>,
}

impl FrontierGraph {
    pub fn build(map: &Map) -> FrontierGraph {
        let raster = map.raster;
        let block = ((FRONTIER_CELL / raster.resolution).round() as usize).max(1);
        let grid = Grid {
            origin: raster.origin,
            resolution: block as f32 * raster.resolution,
            cols: raster.cols.div_ceil(block),
            rows: raster.rows.div_ceil(block),
        };
        let reachable = |col: usize, row: usize| {
            col < raster.cols && row < raster.rows && map.reachable.get(col, row)
        };
        let mut free = vec![false; grid.len()];
        for row in 0..raster.rows {
            for col in 0..raster.cols {
                if map.reachable.get(col, row) {
                    free[(row / block) * grid.cols + col / block] = true;
                }
            }
        }
        // Side edges: reachable raster centres touching across the shared side.
        let mut east = vec![false; grid.len()];
        let mut north = vec![false; grid.len()];
        for r in 0..grid.rows {
            for c in 0..grid.cols {
                let cell = r * grid.cols + c;
                if !free[cell] {
                    continue;
                }
                let rows = r * block..((r + 1) * block).min(raster.rows);
                let cols = c * block..((c + 1) * block).min(raster.cols);
                let (edge_col, edge_row) = ((c + 1) * block - 1, (r + 1) * block - 1);
                east[cell] = c + 1 < grid.cols
                    && rows
                        .clone()
                        .any(|y| reachable(edge_col, y) && reachable(edge_col + 1, y));
                north[cell] = r + 1 < grid.rows
                    && cols
                        .clone()
                        .any(|x| reachable(x, edge_row) && reachable(x, edge_row + 1));
            }
        }
        let at = |c: usize, r: usize| r * grid.cols + c;
        let mut edges = vec![0u8; grid.len()];
        for r in 0..grid.rows {
            for c in 0..grid.cols {
                let cell = at(c, r);
                if east[cell] {
                    edges[cell] |= 1 << 0;
                    edges[at(c + 1, r)] |= 1 << 1;
                }
                if north[cell] {
                    edges[cell] |= 1 << 2;
                    edges[at(c, r + 1)] |= 1 << 3;
                }
                if c + 1 < grid.cols && r + 1 < grid.rows {
                    // (c, r) to (c + 1, r + 1): through (c + 1, r) or through (c, r + 1).
                    if (east[cell] && north[at(c + 1, r)]) || (north[cell] && east[at(c, r + 1)]) {
                        edges[cell] |= 1 << 4;
                        edges[at(c + 1, r + 1)] |= 1 << 7;
                    }
                }
                if c + 1 < grid.cols && r >= 1 {
                    // (c, r) to (c + 1, r - 1): through (c + 1, r) or through (c, r - 1).
                    let below = at(c, r - 1);
                    if (east[cell] && north[at(c + 1, r - 1)]) || (north[below] && east[below]) {
                        edges[cell] |= 1 << 5;
                        edges[at(c + 1, r - 1)] |= 1 << 6;
                    }
                }
            }
        }
        FrontierGraph {
            grid,
            block,
            free,
            edges,
        }
    }

    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    fn neighbour(&self, cell: usize, k: usize) -> Option<usize> {
        let (c, r) = (
            (cell % self.grid.cols) as i64,
            (cell / self.grid.cols) as i64,
        );
        let (dc, dr) = NEIGHBOURS[k];
        let (nc, nr) = (c + dc, r + dr);
        (nc >= 0 && nr >= 0 && (nc as usize) < self.grid.cols && (nr as usize) < self.grid.rows)
            .then(|| nr as usize * self.grid.cols + nc as usize)
    }
}

/// The per-world part: the search's buffers, reused between calls.
#[derive(Debug, Clone)]
pub struct Frontier {
    graph: Arc<FrontierGraph>,
    distance: Vec<u32>,
    source: Vec<bool>,
    /// Cells whose distance some point needs.
    wanted: Vec<bool>,
    /// Per point: the cells its distance is read from.
    candidates: Vec<[Option<usize>; 9]>,
    positions: Vec<Vec2>,
    buckets: Vec<Vec<u32>>,
}

impl Frontier {
    pub fn new(graph: Arc<FrontierGraph>) -> Frontier {
        let cells = graph.grid.len();
        Frontier {
            graph,
            distance: vec![UNREACHED; cells],
            source: vec![false; cells],
            wanted: vec![false; cells],
            candidates: Vec::new(),
            positions: Vec::new(),
            buckets: vec![Vec::new(); DIAGONAL as usize + 1],
        }
    }

    pub fn graph(&self) -> &Arc<FrontierGraph> {
        &self.graph
    }

    /// Geodesic distance in metres from each worker of `world` to the nearest cell holding an uncovered
    /// coverable point, written into `out` (one per worker); see [`Frontier::distances`].
    pub fn worker_distances(&mut self, world: &World, out: &mut Vec<f32>) {
        let mut positions = std::mem::take(&mut self.positions);
        positions.clear();
        positions.extend((0..world.worker_count()).map(|i| world.position(i)));
        self.distances(world.map(), world.covered(), &positions, out);
        self.positions = positions;
    }

    /// Σ of [`Frontier::worker_distances`] over the workers, a worker cut off from every uncovered cell
    /// counted as 0 (driving cannot change its distance).
    pub fn distance_sum(&mut self, world: &World, scratch: &mut Vec<f32>) -> f32 {
        self.worker_distances(world, scratch);
        scratch.iter().filter(|d| d.is_finite()).sum()
    }

    /// Geodesic distance in metres from each point of `from` to the nearest cell of this map holding a
    /// coverable point that `covered` does not hold, written into `out`. 0 for every point once everything
    /// is covered; a point cut off from every uncovered cell (or outside the grid) gets `f32::INFINITY`.
    pub fn distances(&mut self, map: &Map, covered: &RowBits, from: &[Vec2], out: &mut Vec<f32>) {
        let graph = Arc::clone(&self.graph);
        let cols = graph.grid.cols;
        out.clear();
        if !self.mark_sources(map, covered) {
            out.resize(from.len(), 0.0);
            return;
        }
        // The cells each point's distance is read from: its own and those joined to it (every free
        // neighbour when its own cell is not free, e.g. a body pressed against a wall).
        self.candidates.clear();
        let mut wanted = 0usize;
        for &p in from {
            let mut cells = [None; 9];
            if let Some((c, r)) = graph.grid.cell_of(p) {
                let own = r * cols + c;
                cells[0] = Some(own);
                for (k, slot) in cells[1..].iter_mut().enumerate() {
                    *slot = graph.neighbour(own, k).filter(|&n| {
                        if graph.free[own] {
                            graph.edges[own] & (1 << k) != 0
                        } else {
                            graph.free[n]
                        }
                    });
                }
                for &cell in cells.iter().flatten() {
                    if !self.wanted[cell] {
                        self.wanted[cell] = true;
                        wanted += 1;
                    }
                }
            }
            self.candidates.push(cells);
        }
        self.search(&mut wanted);
        let unit_metres = graph.grid.resolution / SIDE as f32;
        for (cells, &p) in self.candidates.iter().zip(from) {
            let best = cells
                .iter()
                .flatten()
                .filter(|&&cell| self.distance[cell] != UNREACHED)
                .map(|&cell| {
                    let (c, r) = (cell % cols, cell / cols);
                    self.distance[cell] as f32 * unit_metres + p.distance(graph.grid.centre(c, r))
                })
                .fold(f32::INFINITY, f32::min);
            out.push(best);
        }
        for cells in &self.candidates {
            for &cell in cells.iter().flatten() {
                self.wanted[cell] = false;
            }
        }
    }

    /// Marks every cell holding a coverable point that is not covered yet; false when there is none.
    fn mark_sources(&mut self, map: &Map, covered: &RowBits) -> bool {
        let graph = &self.graph;
        let (block, cols) = (graph.block, graph.grid.cols);
        self.source.fill(false);
        let mut any = false;
        let wpr = covered.words_per_row;
        for row in 0..map.raster.rows {
            let base = (row / block) * cols;
            for word in 0..wpr {
                let idx = row * wpr + word;
                let mut left = map.coverable.words[idx] & !covered.words[idx];
                while left != 0 {
                    let col = word * 64 + left.trailing_zeros() as usize;
                    let cell_col = col / block;
                    self.source[base + cell_col] = true;
                    any = true;
                    // Skip the rest of this cell's columns in the word.
                    let next = (cell_col + 1) * block;
                    left = if next >= (word + 1) * 64 {
                        0
                    } else {
                        left & !((1u64 << (next - word * 64)) - 1)
                    };
                }
            }
        }
        any
    }

    /// Dijkstra's algorithm from every source with a bucket queue, until the `wanted` cells are settled.
    fn search(&mut self, wanted: &mut usize) {
        let graph = Arc::clone(&self.graph);
        self.distance.fill(UNREACHED);
        for b in &mut self.buckets {
            b.clear();
        }
        let mut queued = 0usize;
        for (cell, &s) in self.source.iter().enumerate() {
            if s {
                self.distance[cell] = 0;
                self.buckets[0].push(cell as u32);
                queued += 1;
            }
        }
        let ring = self.buckets.len() as u32;
        let mut d = 0u32;
        while queued > 0 && *wanted > 0 {
            let slot = (d % ring) as usize;
            while let Some(cell) = self.buckets[slot].pop() {
                queued -= 1;
                let cell = cell as usize;
                if self.distance[cell] != d {
                    continue; // a stale entry: settled earlier at a smaller distance
                }
                if self.wanted[cell] {
                    *wanted -= 1;
                }
                for k in 0..NEIGHBOURS.len() {
                    let joined = if graph.free[cell] {
                        graph.edges[cell] & (1 << k) != 0
                    } else {
                        true // an uncovered cell no worker stands in reaches its free neighbours
                    };
                    if !joined {
                        continue;
                    }
                    let Some(next) = graph.neighbour(cell, k) else {
                        continue;
                    };
                    if !graph.free[next] {
                        continue;
                    }
                    let nd = d + if k < 4 { SIDE } else { DIAGONAL };
                    if nd < self.distance[next] {
                        self.distance[next] = nd;
                        self.buckets[(nd % ring) as usize].push(next as u32);
                        queued += 1;
                    }
                }
            }
            d += 1;
        }
    }
}
