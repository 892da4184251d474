//! The world-to-grid adapter of the grid baselines (static- and mobile-MSTC*): the fine cells of a world,
//! their free mask and centres, the cell side chosen per map, and the free 2x2 blocks STC plans over.
//! The algorithms are described in `docs/algorithms.md` §5.1.

use glam::Vec2;

use tender_world::World;

use crate::grid::{FineGrid, WALL_EAST, WALL_SOUTH};

/// Fine cell sides tried, over the cover radius, largest first: sqrt(2) is the largest side a worker at the
/// centre covers whole; smaller ones fit narrow maps (star's arms) with more overlap.
const CELL_SIDES_PER_RADIUS: [f32; 3] = [
    std::f32::consts::SQRT_2,
    1.0,
    std::f32::consts::FRAC_1_SQRT_2,
];
/// A grid is used when its 2x2 blocks reachable from the first worker span this share of the coverable area.
const GRID_AREA_SHARE: f32 = 0.6;

/// The fine grid of a world, row 0 at the top (largest y), and the world position of each cell centre.
pub struct WorldGrid {
    pub grid: FineGrid,
    pub side: f32,
    origin: Vec2,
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
        let map = world.map();
        let radius = world.scenario().workers.body_radius + crate::route::WALL_MARGIN;
        let centre = |r: usize, c: usize| {
            Vec2::new(
                origin[0] + (c as f32 + 0.5) * side,
                top - (r as f32 + 0.5) * side,
            )
        };
        let mut free = vec![false; rows * cols];
        for r in 0..rows {
            for c in 0..cols {
                free[r * cols + c] = map.disc_is_free(centre(r, c), radius);
            }
        }
        // A side between two free cells is closed when a body cannot drive straight from one centre to the
        // other: checked at steps of half the body's clearance radius along the segment.
        let steps = (side / (0.5 * radius)).ceil().max(1.0) as usize;
        let clear = |a: Vec2, b: Vec2| {
            (1..steps).all(|i| map.disc_is_free(a.lerp(b, i as f32 / steps as f32), radius))
        };
        let mut walls = vec![0u8; rows * cols];
        for r in 0..rows {
            for c in 0..cols {
                if !free[r * cols + c] {
                    continue;
                }
                if c + 1 < cols && free[r * cols + c + 1] && !clear(centre(r, c), centre(r, c + 1))
                {
                    walls[r * cols + c] |= WALL_EAST;
                }
                if r + 1 < rows
                    && free[(r + 1) * cols + c]
                    && !clear(centre(r, c), centre(r + 1, c))
                {
                    walls[r * cols + c] |= WALL_SOUTH;
                }
            }
        }
        WorldGrid {
            grid: FineGrid {
                rows,
                cols,
                free,
                walls,
            },
            side,
            origin,
            top,
        }
    }

    /// The same cell geometry over other free cells (a sub-region's mask).
    pub fn with_cells(&self, grid: FineGrid) -> WorldGrid {
        WorldGrid {
            grid,
            side: self.side,
            origin: self.origin,
            top: self.top,
        }
    }

    pub fn centre(&self, cell: usize) -> Vec2 {
        let (r, c) = self.grid.row_col(cell);
        Vec2::new(
            self.origin[0] + (c as f32 + 0.5) * self.side,
            self.top - (r as f32 + 0.5) * self.side,
        )
    }

    /// The top-left cell of the free 2x2 block nearest to `p` (among `allowed` cells, if given), skipping
    /// blocks in `taken`.
    pub fn nearest_block(
        &self,
        p: Vec2,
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
            let centre = Vec2::new(c[0] + 0.5 * self.side, c[1] - 0.5 * self.side);
            let d = centre.distance(p);
            if best.is_none_or(|(_, bd)| d < bd) {
                best = Some((cell, d));
            }
        }
        best.map(|(c, _)| c)
    }
}
