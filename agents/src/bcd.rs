//! Boustrophedon cellular decomposition on a grid (`docs/algorithms.md` §5.4): a column sweep whose cells change where
//! the free intervals of a column split or merge, the cells' adjacency (Reeb graph), and lawnmower lanes
//! along the sweep spaced by the cover width.

/// One cell: from `first_col`, the free interval `(low_row, high_row)` of each successive column.
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    pub first_col: usize,
    pub intervals: Vec<(usize, usize)>,
}

impl Cell {
    pub fn last_col(&self) -> usize {
        self.first_col + self.intervals.len() - 1
    }
    pub fn area(&self) -> usize {
        self.intervals.iter().map(|(lo, hi)| hi - lo + 1).sum()
    }
}

/// Cells partitioning the free grid cells, their adjacency, and each grid cell's label.
#[derive(Debug, Clone)]
pub struct Decomposition {
    pub cells: Vec<Cell>,
    pub adjacent: Vec<Vec<usize>>,
    /// Cell id per grid cell (`row * cols + col`), `u32::MAX` where blocked.
    pub label: Vec<u32>,
}

/// Decomposes `free` (row-major, `rows x cols`) by sweeping columns left to right.
pub fn decompose(free: &[bool], rows: usize, cols: usize) -> Decomposition {
    let mut cells: Vec<Cell> = Vec::new();
    let mut adjacent: Vec<Vec<usize>> = Vec::new();
    let mut label = vec![u32::MAX; rows * cols];
    // Intervals of the previous column, each with its cell.
    let mut previous: Vec<(usize, usize, usize)> = Vec::new();
    for col in 0..cols {
        let mut current: Vec<(usize, usize)> = Vec::new();
        let mut row = 0;
        while row < rows {
            if free[row * cols + col] {
                let lo = row;
                while row < rows && free[row * cols + col] {
                    row += 1;
                }
                current.push((lo, row - 1));
            } else {
                row += 1;
            }
        }
        let overlaps = |a: (usize, usize), b: (usize, usize)| a.0 <= b.1 && b.0 <= a.1;
        let prev_count: Vec<usize> = previous
            .iter()
            .map(|&(lo, hi, _)| current.iter().filter(|&&c| overlaps((lo, hi), c)).count())
            .collect();
        let mut next = Vec::with_capacity(current.len());
        for &interval in &current {
            let touching: Vec<usize> = (0..previous.len())
                .filter(|&i| overlaps((previous[i].0, previous[i].1), interval))
                .collect();
            let id = if touching.len() == 1 && prev_count[touching[0]] == 1 {
                let id = previous[touching[0]].2;
                cells[id].intervals.push(interval);
                id
            } else {
                let id = cells.len();
                cells.push(Cell {
                    first_col: col,
                    intervals: vec![interval],
                });
                adjacent.push(Vec::new());
                for &i in &touching {
                    let other = previous[i].2;
                    adjacent[id].push(other);
                    adjacent[other].push(id);
                }
                id
            };
            for r in interval.0..=interval.1 {
                label[r * cols + col] = id as u32;
            }
            next.push((interval.0, interval.1, id));
        }
        previous = next;
    }
    for a in &mut adjacent {
        a.sort_unstable();
        a.dedup();
    }
    Decomposition {
        cells,
        adjacent,
        label,
    }
}

/// Depth-first order of the cells reachable from `start` (neighbours by increasing id).
pub fn dfs_order(decomposition: &Decomposition, start: usize) -> Vec<usize> {
    let mut seen = vec![false; decomposition.cells.len()];
    let mut order = Vec::new();
    let mut stack = vec![start];
    while let Some(c) = stack.pop() {
        if seen[c] {
            continue;
        }
        seen[c] = true;
        order.push(c);
        for &n in decomposition.adjacent[c].iter().rev() {
            if !seen[n] {
                stack.push(n);
            }
        }
    }
    order
}

/// Lane columns of a cell such that every grid cell of the cell lies within `reach` (in grid cells) of the
/// lane through its nearest lane columns. Lanes are placed left to right, each as far from the previous one as
/// still leaves every column between them reached by one of the two (the cell's intervals vary from column to
/// column, so a fixed spacing would leave pockets at the ends of lanes).
pub fn lane_columns(cell: &Cell, reach: f32) -> Vec<usize> {
    let (first, last) = (cell.first_col, cell.last_col());
    let interval = |c: usize| cell.intervals[c - first];
    // The rows lane `lane` reaches in column `col`, as a closed interval (None if out of reach).
    let reached = |lane: usize, col: usize| -> Option<(f32, f32)> {
        let dx = lane.abs_diff(col) as f32;
        if dx > reach {
            return None;
        }
        let h = (reach * reach - dx * dx).sqrt();
        let (lo, hi) = interval(lane);
        Some((lo as f32 - h, hi as f32 + h))
    };
    let covered_by = |lanes: &[usize], col: usize| -> bool {
        let (lo, hi) = interval(col);
        let mut spans: Vec<(f32, f32)> = lanes.iter().filter_map(|&l| reached(l, col)).collect();
        spans.sort_by(|a, b| a.0.total_cmp(&b.0));
        // Rows are whole numbers: a span covers rows ceil(a)..=floor(b).
        let mut need = lo as f32;
        for (a, b) in spans {
            if a.ceil() > need {
                break;
            }
            need = need.max(b.floor() + 1.0);
        }
        need > hi as f32
    };
    let mut lanes = Vec::new();
    // First lane: as far right as still reaches every column left of it.
    let mut lane = first;
    for c in first..=last {
        if (first..c).all(|j| covered_by(&[c], j)) {
            lane = c;
        } else {
            break;
        }
    }
    lanes.push(lane);
    while !(lane + 1..=last).all(|j| covered_by(&[lane], j)) {
        let mut next = lane + 1;
        for c in lane + 1..=last {
            if (lane + 1..c).all(|j| covered_by(&[lane, c], j)) {
                next = c;
            } else {
                break;
            }
        }
        lanes.push(next);
        lane = next;
    }
    lanes
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(map: &str) -> (Vec<bool>, usize, usize) {
        // Text rows top to bottom; grid row 0 is the bottom line.
        let lines: Vec<&str> = map.lines().collect();
        let rows = lines.len();
        let cols = lines[0].len();
        let mut free = vec![false; rows * cols];
        for (i, line) in lines.iter().enumerate() {
            for (c, ch) in line.chars().enumerate() {
                free[(rows - 1 - i) * cols + c] = ch == '.';
            }
        }
        (free, rows, cols)
    }

    fn assert_partition(free: &[bool], d: &Decomposition, rows: usize, cols: usize) {
        for r in 0..rows {
            for c in 0..cols {
                assert_eq!(free[r * cols + c], d.label[r * cols + c] != u32::MAX);
            }
        }
        let total: usize = d.cells.iter().map(Cell::area).sum();
        assert_eq!(
            total,
            free.iter().filter(|&&f| f).count(),
            "cells are disjoint and cover everything"
        );
    }

    #[test]
    fn empty_rectangle_is_one_cell() {
        let (free, rows, cols) = grid("........\n........\n........\n");
        let d = decompose(&free, rows, cols);
        assert_eq!(d.cells.len(), 1);
        assert_partition(&free, &d, rows, cols);
    }

    #[test]
    fn square_obstacle_gives_four_cells() {
        let (free, rows, cols) =
            grid("..........\n..........\n...@@@....\n...@@@....\n..........\n");
        let d = decompose(&free, rows, cols);
        assert_eq!(d.cells.len(), 4, "left, bottom, top, right");
        assert_partition(&free, &d, rows, cols);
        // Each cell meets every column in one interval (monotone) and the Reeb graph is connected.
        assert_eq!(dfs_order(&d, 0).len(), 4);
        assert_eq!(d.adjacent[0].len(), 2);
    }

    #[test]
    fn lanes_reach_every_grid_cell_of_a_cell() {
        // A cell whose intervals grow and shrink: every grid cell within reach of some lane.
        let intervals: Vec<(usize, usize)> = (0..40).map(|c| (c % 7, 10 + (c * 3) % 11)).collect();
        let cell = Cell {
            first_col: 2,
            intervals,
        };
        for reach in [1.5f32, 3.0, 7.6] {
            let lanes = lane_columns(&cell, reach);
            assert!(lanes.windows(2).all(|w| w[1] > w[0]));
            for col in cell.first_col..=cell.last_col() {
                let (lo, hi) = cell.intervals[col - cell.first_col];
                for row in lo..=hi {
                    let ok = lanes.iter().any(|&l| {
                        let (llo, lhi) = cell.intervals[l - cell.first_col];
                        let dy = llo.saturating_sub(row).max(row.saturating_sub(lhi));
                        let dx = l.abs_diff(col);
                        ((dx * dx + dy * dy) as f32).sqrt() <= reach
                    });
                    assert!(ok, "reach {reach}: ({col}, {row}) unreached by {lanes:?}");
                }
            }
        }
        // A plain rectangle needs lanes about 2 x reach apart.
        let rect = Cell {
            first_col: 0,
            intervals: vec![(0, 20); 50],
        };
        let lanes = lane_columns(&rect, 4.0);
        assert!(lanes.len() <= 50 / 8 + 2, "{lanes:?}");
    }
}
