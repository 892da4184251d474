//! The compiled, immutable part of a scenario: the coverage raster (sample points as a bitset), wall
//! clearances for fast collision checks, the coverable points, and coarse cells for the communication image.
//!
//! Built once per scenario and shared (`Arc`) by every world of a batch.

use glam::Vec2;

use crate::geometry::Walls;
use crate::scenario::Scenario;

/// A row-major grid of square cells over the area's bounding box; cell `(col, row)` has its centre at
/// `origin + ((col + 0.5) * resolution, (row + 0.5) * resolution)`. Row 0 is the bottom (smallest y).
#[derive(Debug, Clone, Copy)]
pub struct Grid {
    pub origin: Vec2,
    pub resolution: f32,
    pub cols: usize,
    pub rows: usize,
}

impl Grid {
    pub fn covering(min: Vec2, max: Vec2, resolution: f32) -> Grid {
        let cols = (((max[0] - min[0]) / resolution).ceil() as usize).max(1);
        let rows = (((max[1] - min[1]) / resolution).ceil() as usize).max(1);
        Grid {
            origin: min,
            resolution,
            cols,
            rows,
        }
    }

    pub fn len(&self) -> usize {
        self.cols * self.rows
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn centre(&self, col: usize, row: usize) -> Vec2 {
        Vec2::new(
            self.origin[0] + (col as f32 + 0.5) * self.resolution,
            self.origin[1] + (row as f32 + 0.5) * self.resolution,
        )
    }

    /// The cell containing `p`, if inside the grid.
    #[inline]
    pub fn cell_of(&self, p: Vec2) -> Option<(usize, usize)> {
        let c = ((p[0] - self.origin[0]) / self.resolution).floor();
        let r = ((p[1] - self.origin[1]) / self.resolution).floor();
        if c >= 0.0 && r >= 0.0 && (c as usize) < self.cols && (r as usize) < self.rows {
            Some((c as usize, r as usize))
        } else {
            None
        }
    }
}

/// The 8 neighbour offsets of a grid cell as (column, row), the 4 sides first, then the diagonals. Every
/// 8-connected grid search of the world and the planners walks them in this order.
pub const NEIGHBOURS_8: [(i64, i64); 8] = [
    (1, 0),
    (-1, 0),
    (0, 1),
    (0, -1),
    (1, 1),
    (1, -1),
    (-1, 1),
    (-1, -1),
];

/// A bitset laid out in rows of whole 64-bit words, so that a row span is a few word operations.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RowBits {
    pub words_per_row: usize,
    pub words: Vec<u64>,
}

impl RowBits {
    pub fn new(grid: &Grid) -> RowBits {
        let words_per_row = grid.cols.div_ceil(64);
        RowBits {
            words_per_row,
            words: vec![0; words_per_row * grid.rows],
        }
    }

    #[inline]
    pub fn get(&self, col: usize, row: usize) -> bool {
        let w = self.words[row * self.words_per_row + col / 64];
        (w >> (col % 64)) & 1 == 1
    }

    #[inline]
    pub fn set(&mut self, col: usize, row: usize) {
        self.words[row * self.words_per_row + col / 64] |= 1 << (col % 64);
    }

    pub fn count(&self) -> u64 {
        self.words.iter().map(|w| w.count_ones() as u64).sum()
    }

    pub fn clear(&mut self) {
        self.words.fill(0);
    }
}

/// Mask of bits `lo..=hi` within one word (`lo <= hi < 64`).
#[inline]
pub fn span_mask(lo: usize, hi: usize) -> u64 {
    let upper = if hi == 63 {
        u64::MAX
    } else {
        (1u64 << (hi + 1)) - 1
    };
    upper & !((1u64 << lo) - 1)
}

/// The columns `lo..=hi` of `row` whose centres lie within `radius` of `centre`, or `None` for an empty row.
#[inline]
pub fn disc_row_span(grid: &Grid, centre: Vec2, radius: f32, row: usize) -> Option<(usize, usize)> {
    let y = grid.origin[1] + (row as f32 + 0.5) * grid.resolution;
    let dy = y - centre[1];
    let h2 = radius * radius - dy * dy;
    if h2 < 0.0 {
        return None;
    }
    let half = h2.sqrt();
    let lo = ((centre[0] - half - grid.origin[0]) / grid.resolution - 0.5).ceil();
    let hi = ((centre[0] + half - grid.origin[0]) / grid.resolution - 0.5).floor();
    if hi < 0.0 || lo > (grid.cols - 1) as f32 || lo > hi {
        return None;
    }
    Some((lo.max(0.0) as usize, (hi as usize).min(grid.cols - 1)))
}

/// Rows whose spans [`for_each_disc_span`] finds together.
const DISC_ROW_CHUNK: usize = 16;

/// Calls `span(row, lo, hi)` for every row of the disc of `radius` around `centre` with columns `lo..=hi`
/// inside it, in row order: the same spans as [`disc_row_span`] row by row, bit for bit (the same
/// operations on each row), found a chunk of rows at a time without a branch between them, so the
/// compiler does the square roots and divisions of four rows per instruction. Covering discs row by row
/// was 16-18% of a team agent's time on star (16 worlds, each snapshot restored by covering the workers'
/// discs: 32 rows each), 10-11% in chunks (perf, two runs each).
#[inline]
pub fn for_each_disc_span(
    grid: &Grid,
    centre: Vec2,
    radius: f32,
    mut span: impl FnMut(usize, usize, usize),
) {
    let rows = disc_rows(grid, centre, radius);
    let last_col = (grid.cols - 1) as f32;
    let mut start = rows.start;
    while start < rows.end {
        let (mut h2, mut lo, mut hi) = (
            [0f32; DISC_ROW_CHUNK],
            [0f32; DISC_ROW_CHUNK],
            [0f32; DISC_ROW_CHUNK],
        );
        for k in 0..DISC_ROW_CHUNK {
            // A row index is below 2^24 (the raster is of bounded size), where `as i32 as f32` and
            // `as f32` are the same number; the first converts four at a time.
            let y = grid.origin[1] + (((start + k) as i32) as f32 + 0.5) * grid.resolution;
            let dy = y - centre[1];
            h2[k] = radius * radius - dy * dy;
            let half = h2[k].sqrt();
            lo[k] = ((centre[0] - half - grid.origin[0]) / grid.resolution - 0.5).ceil();
            hi[k] = ((centre[0] + half - grid.origin[0]) / grid.resolution - 0.5).floor();
        }
        let n = (rows.end - start).min(DISC_ROW_CHUNK);
        for k in 0..n {
            if h2[k] < 0.0 || hi[k] < 0.0 || lo[k] > last_col || lo[k] > hi[k] {
                continue;
            }
            span(
                start + k,
                lo[k].max(0.0) as usize,
                (hi[k] as usize).min(grid.cols - 1),
            );
        }
        start += n;
    }
}

/// The rows whose centres may lie within `radius` of `centre`.
#[inline]
pub fn disc_rows(grid: &Grid, centre: Vec2, radius: f32) -> std::ops::Range<usize> {
    let lo = ((centre[1] - radius - grid.origin[1]) / grid.resolution - 0.5)
        .ceil()
        .max(0.0) as usize;
    let hi = ((centre[1] + radius - grid.origin[1]) / grid.resolution - 0.5).floor();
    if hi < 0.0 {
        return 0..0;
    }
    // Saturating: a centre far outside the grid (a damaged snapshot) must give an empty range, not overflow.
    lo..(hi as usize).saturating_add(1).min(grid.rows)
}

/// Sets every bit of `bits` whose cell centre is within `radius` of `centre`.
pub fn stamp_disc(grid: &Grid, bits: &mut RowBits, centre: Vec2, radius: f32) {
    for_each_disc_span(grid, centre, radius, |row, lo, hi| {
        let base = row * bits.words_per_row;
        for word in lo / 64..=hi / 64 {
            let a = if word == lo / 64 { lo % 64 } else { 0 };
            let b = if word == hi / 64 { hi % 64 } else { 63 };
            bits.words[base + word] |= span_mask(a, b);
        }
    });
}

/// Everything about a scenario that does not change during an episode.
pub struct Map {
    pub walls: Walls,
    /// The coverage raster: one sample point per cell centre.
    pub raster: Grid,
    /// Sample points inside the area (outside every obstacle).
    pub inside: RowBits,
    /// Raster centres a worker's centre reaches collision-free from a start (4-connected over the raster).
    pub reachable: RowBits,
    /// Sample points some reachable, collision-free worker position can cover.
    pub coverable: RowBits,
    pub coverable_count: u64,
    /// Points inside the area that no reachable, collision-free worker position can cover.
    pub dropped_count: u64,
    /// Per raster cell: a lower bound on the wall distance of any point in the cell (negative outside).
    pub clearance_lower_bound: Vec<f32>,
    /// Coarse cells at the communication image's resolution.
    pub comm: Grid,
    /// Coverable points per coarse cell.
    pub comm_coverable: Vec<u32>,
    /// For each raster column, its coarse column; for each raster row, its coarse row.
    pub comm_col_of: Vec<u32>,
    pub comm_row_of: Vec<u32>,
    /// Area of one sample point, in square metres.
    pub point_area: f32,
}

impl Map {
    pub fn build(scenario: &Scenario) -> Map {
        let walls = Walls::new(&scenario.area.outer, &scenario.area.obstacles);
        let (min, max) = crate::geometry::bounds(&scenario.area.outer);
        let res = scenario.sim.raster_resolution;
        let raster = Grid::covering(min, max, res);
        let mut inside = RowBits::new(&raster);
        let mut clearance_lower_bound = vec![-1.0; raster.len()];
        let half_diagonal = res * std::f32::consts::FRAC_1_SQRT_2;
        let mut clearance_at_centre = vec![-1.0f32; raster.len()];
        for row in 0..raster.rows {
            for col in 0..raster.cols {
                let p = raster.centre(col, row);
                if walls.inside(p) {
                    inside.set(col, row);
                    let d = walls.distance(p);
                    clearance_at_centre[row * raster.cols + col] = d;
                    clearance_lower_bound[row * raster.cols + col] = d - half_diagonal;
                }
            }
        }

        // Reachable, collision-free worker positions: flood fill over raster centres from each worker's start.
        let radius = scenario.workers.body_radius;
        let free = |col: usize, row: usize| clearance_at_centre[row * raster.cols + col] >= radius;
        let mut reached = vec![false; raster.len()];
        let mut stack = Vec::new();
        for start in &scenario.workers.start {
            if let Some(seed) = nearest_free_cell(&raster, Vec2::new(start[0], start[1]), &free)
                && !reached[seed.1 * raster.cols + seed.0]
            {
                reached[seed.1 * raster.cols + seed.0] = true;
                stack.push(seed);
            }
        }
        let mut coverable = RowBits::new(&raster);
        let cover_radius = scenario.workers.cover_radius;
        while let Some((col, row)) = stack.pop() {
            stamp_disc(
                &raster,
                &mut coverable,
                raster.centre(col, row),
                cover_radius,
            );
            let neighbours = [
                (col.wrapping_sub(1), row),
                (col + 1, row),
                (col, row.wrapping_sub(1)),
                (col, row + 1),
            ];
            for (c, r) in neighbours {
                if c < raster.cols && r < raster.rows && !reached[r * raster.cols + c] && free(c, r)
                {
                    reached[r * raster.cols + c] = true;
                    stack.push((c, r));
                }
            }
        }
        let mut reachable = RowBits::new(&raster);
        for row in 0..raster.rows {
            for col in 0..raster.cols {
                if reached[row * raster.cols + col] {
                    reachable.set(col, row);
                }
            }
        }
        for (cov, ins) in coverable.words.iter_mut().zip(&inside.words) {
            *cov &= *ins;
        }
        let coverable_count = coverable.count();
        let dropped_count = inside.count() - coverable_count;

        let comm_res = scenario.observation.communication_resolution;
        let comm = Grid::covering(min, max, comm_res);
        let comm_col_of: Vec<u32> = (0..raster.cols)
            .map(|c| {
                (((raster.centre(c, 0)[0] - min[0]) / comm_res) as usize).min(comm.cols - 1) as u32
            })
            .collect();
        let comm_row_of: Vec<u32> = (0..raster.rows)
            .map(|r| {
                (((raster.centre(0, r)[1] - min[1]) / comm_res) as usize).min(comm.rows - 1) as u32
            })
            .collect();
        let mut comm_coverable = vec![0u32; comm.len()];
        for row in 0..raster.rows {
            for col in 0..raster.cols {
                if coverable.get(col, row) {
                    comm_coverable
                        [comm_row_of[row] as usize * comm.cols + comm_col_of[col] as usize] += 1;
                }
            }
        }

        Map {
            walls,
            raster,
            inside,
            reachable,
            coverable,
            coverable_count,
            dropped_count,
            clearance_lower_bound,
            comm,
            comm_coverable,
            comm_col_of,
            comm_row_of,
            point_area: res * res,
        }
    }

    /// Whether a disc of `radius` at `p` is clear of every wall and inside the area.
    ///
    /// The raster's clearance bound answers most queries; near walls, parry2d's exact distance decides.
    #[inline]
    pub fn disc_is_free(&self, p: Vec2, radius: f32) -> bool {
        let Some((col, row)) = self.raster.cell_of(p) else {
            return false;
        };
        let idx = row * self.raster.cols + col;
        if self.clearance_lower_bound[idx] >= radius {
            return true;
        }
        if self.walls.distance(p) < radius {
            return false;
        }
        // At least `radius` from every wall: when the cell centre is nearer than that, the centre lies on the
        // same side of every wall as `p`, so the raster's inside bit answers; otherwise ask the polygons.
        if radius > self.raster.resolution * std::f32::consts::FRAC_1_SQRT_2 {
            self.inside.get(col, row)
        } else {
            self.walls.inside(p)
        }
    }
}

fn nearest_free_cell(
    grid: &Grid,
    p: Vec2,
    free: &impl Fn(usize, usize) -> bool,
) -> Option<(usize, usize)> {
    let (c0, r0) = grid.cell_of(p)?;
    let mut best: Option<((usize, usize), f32)> = None;
    for r in r0.saturating_sub(3)..(r0 + 4).min(grid.rows) {
        for c in c0.saturating_sub(3)..(c0 + 4).min(grid.cols) {
            if free(c, r) {
                let q = grid.centre(c, r);
                let d = q.distance_squared(p);
                if best.is_none_or(|(_, bd)| d < bd) {
                    best = Some(((c, r), d));
                }
            }
        }
    }
    best.map(|(cell, _)| cell)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn span_masks() {
        assert_eq!(span_mask(0, 63), u64::MAX);
        assert_eq!(span_mask(0, 0), 1);
        assert_eq!(span_mask(3, 5), 0b111000);
        assert_eq!(span_mask(63, 63), 1 << 63);
    }

    #[test]
    fn stamped_disc_matches_brute_force() {
        let grid = Grid::covering(Vec2::ZERO, Vec2::new(40.0, 20.0), 0.25);
        let mut bits = RowBits::new(&grid);
        let centre = Vec2::new(17.3, 9.1);
        stamp_disc(&grid, &mut bits, centre, 4.0);
        for row in 0..grid.rows {
            for col in 0..grid.cols {
                let q = grid.centre(col, row);
                let d2 = q.distance_squared(centre);
                // Points exactly on the rim may go either way in f32.
                if (d2 - 16.0).abs() > 1e-3 {
                    assert_eq!(bits.get(col, row), d2 < 16.0, "cell {col},{row}");
                }
            }
        }
    }

    #[test]
    fn chunked_disc_spans_are_the_row_by_row_spans() {
        use rand::{RngExt, SeedableRng};
        let grid = Grid::covering(Vec2::new(-3.0, 2.0), Vec2::new(37.0, 52.0), 0.25);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for case in 0..2000 {
            // Centres inside, near and beyond the edges; radii from under a cell to several chunks of rows.
            let centre = Vec2::new(rng.random_range(-10.0..45.0), rng.random_range(-5.0..60.0));
            let radius = rng.random_range(0.05..20.0);
            let mut chunked = Vec::new();
            for_each_disc_span(&grid, centre, radius, |row, lo, hi| {
                chunked.push((row, lo, hi))
            });
            let row_by_row: Vec<_> = disc_rows(&grid, centre, radius)
                .filter_map(|row| {
                    disc_row_span(&grid, centre, radius, row).map(|(lo, hi)| (row, lo, hi))
                })
                .collect();
            assert_eq!(
                chunked, row_by_row,
                "case {case}: centre {centre}, radius {radius}"
            );
        }
    }
}
