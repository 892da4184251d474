//! A navigation grid over the area for one body radius, with breadth-first search (8-connected, no corner
//! cutting) to the nearest cell that satisfies a goal test.

use glam::Vec2;

use std::collections::VecDeque;

use tender_world::map::{Grid, Map};

/// Free cells for a body of a given radius.
pub struct NavGrid {
    pub grid: Grid,
    pub free: Vec<bool>,
    // BFS scratch, reused between searches.
    parent: Vec<u32>,
    stamp: Vec<u32>,
    epoch: u32,
    queue: VecDeque<u32>,
}

const NONE: u32 = u32::MAX;

impl NavGrid {
    /// Cells of `resolution` metres whose centre has at least `radius + margin` clearance from every wall.
    pub fn new(map: &Map, resolution: f32, radius: f32, margin: f32) -> NavGrid {
        let raster = &map.raster;
        let max = Vec2::new(
            raster.origin[0] + raster.cols as f32 * raster.resolution,
            raster.origin[1] + raster.rows as f32 * raster.resolution,
        );
        let grid = Grid::covering(raster.origin, max, resolution);
        let mut free = vec![false; grid.len()];
        for row in 0..grid.rows {
            for col in 0..grid.cols {
                let p = grid.centre(col, row);
                free[row * grid.cols + col] =
                    map.walls.inside(p) && map.walls.distance(p) >= radius + margin;
            }
        }
        let len = grid.len();
        NavGrid {
            grid,
            free,
            parent: vec![NONE; len],
            stamp: vec![0; len],
            epoch: 0,
            queue: VecDeque::new(),
        }
    }

    pub fn index(&self, col: usize, row: usize) -> usize {
        row * self.grid.cols + col
    }

    pub fn centre_of(&self, index: usize) -> Vec2 {
        self.grid
            .centre(index % self.grid.cols, index / self.grid.cols)
    }

    /// The free cell nearest to `p` (searching outward a few rings), if any.
    pub fn nearest_free(&self, p: Vec2) -> Option<usize> {
        let g = &self.grid;
        let col = (((p[0] - g.origin[0]) / g.resolution).floor().max(0.0) as usize).min(g.cols - 1);
        let row = (((p[1] - g.origin[1]) / g.resolution).floor().max(0.0) as usize).min(g.rows - 1);
        let mut best: Option<(usize, f32)> = None;
        for ring in 0..6usize {
            for r in row.saturating_sub(ring)..=(row + ring).min(g.rows - 1) {
                for c in col.saturating_sub(ring)..=(col + ring).min(g.cols - 1) {
                    let i = self.index(c, r);
                    if self.free[i] {
                        let q = self.centre_of(i);
                        let d = q.distance_squared(p);
                        if best.is_none_or(|(_, bd)| d < bd) {
                            best = Some((i, d));
                        }
                    }
                }
            }
            if best.is_some() {
                break;
            }
        }
        best.map(|(i, _)| i)
    }

    /// Breadth-first search from `start` to the nearest free cell with `goal(cell)`; returns the path of cell
    /// indices from start to goal. `max_expanded` bounds the work.
    pub fn search(
        &mut self,
        start: usize,
        goal: impl Fn(usize) -> bool,
        max_expanded: usize,
    ) -> Option<Vec<usize>> {
        self.epoch = self.epoch.wrapping_add(1);
        if self.epoch == 0 {
            self.stamp.fill(0);
            self.epoch = 1;
        }
        self.queue.clear();
        self.stamp[start] = self.epoch;
        self.parent[start] = NONE;
        self.queue.push_back(start as u32);
        let (cols, rows) = (self.grid.cols as i64, self.grid.rows as i64);
        let mut expanded = 0;
        while let Some(cell) = self.queue.pop_front() {
            let cell = cell as usize;
            if goal(cell) {
                let mut path = vec![cell];
                let mut c = cell;
                while self.parent[c] != NONE {
                    c = self.parent[c] as usize;
                    path.push(c);
                }
                path.reverse();
                return Some(path);
            }
            expanded += 1;
            if expanded > max_expanded {
                break;
            }
            let (col, row) = (
                (cell % self.grid.cols) as i64,
                (cell / self.grid.cols) as i64,
            );
            for (dc, dr) in [
                (1, 0),
                (-1, 0),
                (0, 1),
                (0, -1),
                (1, 1),
                (1, -1),
                (-1, 1),
                (-1, -1),
            ] {
                let (nc, nr) = (col + dc, row + dr);
                if nc < 0 || nr < 0 || nc >= cols || nr >= rows {
                    continue;
                }
                let next = (nr * cols + nc) as usize;
                if !self.free[next] || self.stamp[next] == self.epoch {
                    continue;
                }
                if dc != 0 && dr != 0 {
                    let side_a = (row * cols + nc) as usize;
                    let side_b = (nr * cols + col) as usize;
                    if !self.free[side_a] || !self.free[side_b] {
                        continue;
                    }
                }
                self.stamp[next] = self.epoch;
                self.parent[next] = cell as u32;
                self.queue.push_back(next as u32);
            }
        }
        None
    }
}
