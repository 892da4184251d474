//! The grid core shared by the graph baselines (`docs/algorithms.md` §5.1): a fine grid of free and
//! blocked cells (row 0 at the top, as in MovingAI maps), its 2x2 coarse blocks, and 8-connected shortest
//! transfers (a 4-neighbour step costs 1, a diagonal step sqrt(2), no corner cutting).

use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// Why a grid map or a depot list was rejected.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum GridError {
    #[error("{file}: line {line}: unknown map character `{ch}` (only `.` free and `@` blocked)")]
    UnknownCharacter { file: String, line: usize, ch: char },
    #[error("{file}: line {line}: row has {got} cells, expected {expected}")]
    RaggedRow {
        file: String,
        line: usize,
        got: usize,
        expected: usize,
    },
    #[error("{file}: the map has no rows")]
    Empty { file: String },
    #[error("{file}: header `{key}` = {value}: {reason}")]
    Header {
        file: String,
        key: String,
        value: String,
        reason: String,
    },
    #[error("--depots `{0}`: expected `r,c;r,c;...` with whole numbers")]
    DepotSyntax(String),
    #[error("depot {index} [{row}, {col}]: {reason}")]
    BadDepot {
        index: usize,
        row: usize,
        col: usize,
        reason: String,
    },
}

/// A fine grid: `free[row * cols + col]`, row 0 at the top.
#[derive(Debug, Clone, PartialEq)]
pub struct FineGrid {
    pub rows: usize,
    pub cols: usize,
    pub free: Vec<bool>,
    /// Closed sides between free neighbours, per cell: [`WALL_EAST`] (to the cell of the next column) and
    /// [`WALL_SOUTH`] (to the cell of the next row). Empty: none. A world's grid closes the side between
    /// two free cells a body cannot drive straight across: a thin wall (a hall's lanes) lies between
    /// cells whose centres are both clear of it.
    pub walls: Vec<u8>,
}

/// [`FineGrid::walls`]: the side to the east neighbour is closed.
pub const WALL_EAST: u8 = 1;
/// [`FineGrid::walls`]: the side to the south neighbour is closed.
pub const WALL_SOUTH: u8 = 2;

impl FineGrid {
    /// Parses a MovingAI `.map` (an optional `type/height/width/map` header, then rows of `.` and `@`).
    pub fn parse_map(text: &str, file: &str) -> Result<FineGrid, GridError> {
        let mut lines = text.lines().enumerate().peekable();
        let mut header_size: Option<(usize, usize)> = None;
        if lines
            .peek()
            .is_some_and(|(_, l)| l.trim_start().starts_with("type"))
        {
            let (mut height, mut width) = (None, None);
            for (_, line) in lines.by_ref() {
                let line = line.trim();
                if line == "map" {
                    break;
                }
                let mut parts = line.split_whitespace();
                let (key, value) = (parts.next().unwrap_or(""), parts.next().unwrap_or(""));
                let parse = |v: &str| {
                    v.parse::<usize>().map_err(|_| GridError::Header {
                        file: file.into(),
                        key: key.into(),
                        value: v.into(),
                        reason: "not a whole number".into(),
                    })
                };
                match key {
                    "height" => height = Some(parse(value)?),
                    "width" => width = Some(parse(value)?),
                    _ => {}
                }
            }
            if let (Some(h), Some(w)) = (height, width) {
                header_size = Some((h, w));
            }
        }
        let mut free = Vec::new();
        let mut cols = None;
        let mut rows = 0;
        for (index, line) in lines {
            let line = line.trim_end_matches('\r');
            if line.is_empty() {
                continue;
            }
            let mut count = 0;
            for ch in line.chars() {
                match ch {
                    '.' => free.push(true),
                    '@' => free.push(false),
                    other => {
                        return Err(GridError::UnknownCharacter {
                            file: file.into(),
                            line: index + 1,
                            ch: other,
                        });
                    }
                }
                count += 1;
            }
            match cols {
                None => cols = Some(count),
                Some(expected) if expected != count => {
                    return Err(GridError::RaggedRow {
                        file: file.into(),
                        line: index + 1,
                        got: count,
                        expected,
                    });
                }
                _ => {}
            }
            rows += 1;
        }
        let Some(cols) = cols else {
            return Err(GridError::Empty { file: file.into() });
        };
        if let Some((h, w)) = header_size
            && (h != rows || w != cols)
        {
            return Err(GridError::Header {
                file: file.into(),
                key: "height/width".into(),
                value: format!("{h}/{w}"),
                reason: format!("the map has {rows} rows of {cols} cells"),
            });
        }
        Ok(FineGrid {
            rows,
            cols,
            free,
            walls: Vec::new(),
        })
    }

    /// Free cells without walls between them.
    pub fn open(rows: usize, cols: usize, free: Vec<bool>) -> FineGrid {
        FineGrid {
            rows,
            cols,
            free,
            walls: Vec::new(),
        }
    }

    /// Whether a body can step between 4-neighbours `a` and `b`: both free and no wall between them.
    pub fn passable(&self, a: usize, b: usize) -> bool {
        if !self.free[a] || !self.free[b] {
            return false;
        }
        let (low, high) = (a.min(b), a.max(b));
        let wall = if high == low + 1 {
            WALL_EAST
        } else {
            WALL_SOUTH
        };
        self.walls.get(low).is_none_or(|w| w & wall == 0)
    }

    /// Whether a body can step diagonally between `a` and `b` (rows and columns one apart): both ways round
    /// the corner passable, so no corner is cut.
    fn diagonal_passable(&self, a: usize, b: usize) -> bool {
        let ((ra, ca), (rb, cb)) = (self.row_col(a), self.row_col(b));
        let (side_1, side_2) = (self.index(ra, cb), self.index(rb, ca));
        self.passable(a, side_1)
            && self.passable(side_1, b)
            && self.passable(a, side_2)
            && self.passable(side_2, b)
    }

    pub fn index(&self, row: usize, col: usize) -> usize {
        row * self.cols + col
    }

    pub fn row_col(&self, index: usize) -> (usize, usize) {
        (index / self.cols, index % self.cols)
    }

    pub fn is_free(&self, row: usize, col: usize) -> bool {
        row < self.rows && col < self.cols && self.free[row * self.cols + col]
    }

    /// Coarse blocks: `(rows/2) x (cols/2)`; a block exists when all four of its fine cells are free and no
    /// wall runs between them; two blocks side by side are joined when both fine sides across are open.
    pub fn coarse(&self) -> CoarseGrid {
        let (rows, cols) = (self.rows / 2, self.cols / 2);
        let mut present = vec![false; rows * cols];
        let mut joined_east = vec![false; rows * cols];
        let mut joined_south = vec![false; rows * cols];
        let cell = |r: usize, c: usize| r * self.cols + c;
        for r in 0..rows {
            for c in 0..cols {
                let (tl, tr) = (cell(2 * r, 2 * c), cell(2 * r, 2 * c + 1));
                let (bl, br) = (cell(2 * r + 1, 2 * c), cell(2 * r + 1, 2 * c + 1));
                present[r * cols + c] = self.passable(tl, tr)
                    && self.passable(bl, br)
                    && self.passable(tl, bl)
                    && self.passable(tr, br);
                joined_east[r * cols + c] =
                    2 * c + 2 < self.cols && self.passable(tr, tr + 1) && self.passable(br, br + 1);
                joined_south[r * cols + c] = 2 * r + 2 < self.rows
                    && self.passable(bl, bl + self.cols)
                    && self.passable(br, br + self.cols);
            }
        }
        CoarseGrid {
            rows,
            cols,
            present,
            joined_east,
            joined_south,
        }
    }

    /// Parses `--depots "r,c;r,c"` and checks each depot: inside, even row and column (the top-left fine
    /// cell of its 2x2 block), the block free, no duplicates.
    pub fn parse_depots(&self, text: &str) -> Result<Vec<usize>, GridError> {
        let coarse = self.coarse();
        let mut depots = Vec::new();
        for (index, part) in text
            .split(';')
            .map(str::trim)
            .filter(|p| !p.is_empty())
            .enumerate()
        {
            let mut it = part.split(',').map(|v| v.trim().parse::<usize>());
            let (Some(Ok(row)), Some(Ok(col)), None) = (it.next(), it.next(), it.next()) else {
                return Err(GridError::DepotSyntax(text.into()));
            };
            let bad = |reason: &str| GridError::BadDepot {
                index,
                row,
                col,
                reason: reason.into(),
            };
            if row >= self.rows || col >= self.cols {
                return Err(bad(&format!("outside the {}x{} map", self.rows, self.cols)));
            }
            if row % 2 != 0 || col % 2 != 0 {
                return Err(bad(
                    "must be the top-left fine cell of a 2x2 block: even row and even column",
                ));
            }
            if row / 2 >= coarse.rows
                || col / 2 >= coarse.cols
                || !coarse.present[(row / 2) * coarse.cols + col / 2]
            {
                return Err(bad("its 2x2 block is not entirely free"));
            }
            let cell = self.index(row, col);
            if depots.contains(&cell) {
                return Err(bad("duplicate depot"));
            }
            depots.push(cell);
        }
        if depots.is_empty() {
            return Err(GridError::DepotSyntax(text.into()));
        }
        Ok(depots)
    }
}

/// 2x2 blocks of a fine grid.
#[derive(Debug, Clone)]
pub struct CoarseGrid {
    pub rows: usize,
    pub cols: usize,
    pub present: Vec<bool>,
    /// Block `b` and block `b + 1` (the next column) are joined: both fine sides across are open.
    pub joined_east: Vec<bool>,
    /// Block `b` and block `b + cols` (the next row) are joined.
    pub joined_south: Vec<bool>,
}

impl CoarseGrid {
    /// Whether blocks `a` and `b`, 4-neighbours, are both present and joined.
    pub fn joined(&self, a: usize, b: usize) -> bool {
        let (low, high) = (a.min(b), a.max(b));
        self.present[low]
            && self.present[high]
            && if high == low + 1 {
                self.joined_east[low]
            } else {
                self.joined_south[low]
            }
    }

    /// The 4-connected component of present blocks containing `start` (block index), as a mask.
    pub fn component(&self, start: usize) -> Vec<bool> {
        let mut seen = vec![false; self.present.len()];
        if !self.present[start] {
            return seen;
        }
        let mut stack = vec![start];
        seen[start] = true;
        while let Some(b) = stack.pop() {
            let (r, c) = (b / self.cols, b % self.cols);
            let mut visit = |nr: usize, nc: usize| {
                let n = nr * self.cols + nc;
                if self.joined(b, n) && !seen[n] {
                    seen[n] = true;
                    stack.push(n);
                }
            };
            if r > 0 {
                visit(r - 1, c);
            }
            if r + 1 < self.rows {
                visit(r + 1, c);
            }
            if c > 0 {
                visit(r, c - 1);
            }
            if c + 1 < self.cols {
                visit(r, c + 1);
            }
        }
        seen
    }
}

/// Shortest transfer distances from one source over free fine cells, with parents to rebuild paths.
pub struct DistanceField {
    pub dist: Vec<f64>,
    parent: Vec<u32>,
}

const NO_PARENT: u32 = u32::MAX;
/// The owner of a cell no source reaches (blocked, or in another connected part of the grid).
pub const NO_SOURCE: u32 = u32::MAX;

#[derive(PartialEq)]
struct Entry(f64, u32);
impl Eq for Entry {}
impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Entry {
    fn cmp(&self, other: &Self) -> Ordering {
        // Min-heap on distance, then on cell index for deterministic ties.
        other
            .0
            .total_cmp(&self.0)
            .then_with(|| other.1.cmp(&self.1))
    }
}

impl DistanceField {
    /// Dijkstra from `source` (8-connected; a diagonal needs both side cells free).
    pub fn from(grid: &FineGrid, source: usize) -> DistanceField {
        DistanceField::from_sources(grid, &[source]).0
    }

    /// Dijkstra from the nearest of `sources`, and for each cell the index into `sources` of its nearest
    /// source ([`NO_SOURCE`] where none reaches): a geodesic Voronoi partition of the free cells.
    pub fn from_sources(grid: &FineGrid, sources: &[usize]) -> (DistanceField, Vec<u32>) {
        let n = grid.rows * grid.cols;
        let mut dist = vec![f64::INFINITY; n];
        let mut parent = vec![NO_PARENT; n];
        let mut owner = vec![NO_SOURCE; n];
        let mut heap = BinaryHeap::new();
        for (i, &source) in sources.iter().enumerate() {
            if dist[source] > 0.0 {
                dist[source] = 0.0;
                owner[source] = i as u32;
                heap.push(Entry(0.0, source as u32));
            }
        }
        let (rows, cols) = (grid.rows as i64, grid.cols as i64);
        while let Some(Entry(d, cell)) = heap.pop() {
            let cell = cell as usize;
            if d > dist[cell] {
                continue;
            }
            let (r, c) = ((cell / grid.cols) as i64, (cell % grid.cols) as i64);
            for (dr, dc) in [
                (0, 1),
                (0, -1),
                (1, 0),
                (-1, 0),
                (1, 1),
                (1, -1),
                (-1, 1),
                (-1, -1),
            ] {
                let (nr, nc) = (r + dr, c + dc);
                if nr < 0 || nc < 0 || nr >= rows || nc >= cols {
                    continue;
                }
                let next = (nr * cols + nc) as usize;
                let step = if dr != 0 && dc != 0 {
                    if !grid.diagonal_passable(cell, next) {
                        continue;
                    }
                    std::f64::consts::SQRT_2
                } else {
                    if !grid.passable(cell, next) {
                        continue;
                    }
                    1.0
                };
                let nd = d + step;
                if nd < dist[next] {
                    dist[next] = nd;
                    parent[next] = cell as u32;
                    owner[next] = owner[cell];
                    heap.push(Entry(nd, next as u32));
                }
            }
        }
        (DistanceField { dist, parent }, owner)
    }

    /// The cells from the source to `target`, both included (empty if unreachable).
    pub fn path_to(&self, target: usize) -> Vec<usize> {
        if !self.dist[target].is_finite() {
            return Vec::new();
        }
        let mut path = vec![target];
        let mut c = target;
        while self.parent[c] != NO_PARENT {
            c = self.parent[c] as usize;
            path.push(c);
        }
        path.reverse();
        path
    }
}

/// Cost of a walk: 1 per 4-neighbour step, sqrt(2) per diagonal step; `None` if a step is not a move to a
/// neighbour, visits a blocked cell or crosses a wall.
pub fn walk_cost(grid: &FineGrid, path: &[usize]) -> Option<f64> {
    let mut cost = 0.0;
    for pair in path.windows(2) {
        let (a, b) = (grid.row_col(pair[0]), grid.row_col(pair[1]));
        let dr = a.0.abs_diff(b.0);
        let dc = a.1.abs_diff(b.1);
        cost += match (dr, dc) {
            (0, 1) | (1, 0) if grid.passable(pair[0], pair[1]) => 1.0,
            (1, 1) if grid.diagonal_passable(pair[0], pair[1]) => std::f64::consts::SQRT_2,
            _ => return None,
        };
    }
    Some(cost)
}

/// Lloyd iterations of [`geodesic_clusters`] (it stops earlier once no centre moves).
const CLUSTER_ITERATIONS: usize = 30;

/// k-means of the free cells under the grid's own transfer distance, not the straight line: farthest-point
/// initialisation from `first` (cells no centre reaches count as farthest, so each connected part of the grid
/// gets a centre while there are centres to give), then Lloyd iterations that assign every cell to its
/// geodesically nearest centre and move each centre to its member nearest the members' mean. Deterministic.
///
/// Why not the straight line: in a hall split by thin walls into lanes, straight-line clusters take cells
/// from three or four lanes at once, and a cluster's pieces are then joined only round the lanes' far ends
/// (a route over the cluster drives 50 m between pieces). Clusters under the transfer distance are connected
/// wherever the grid is.
pub fn geodesic_clusters(grid: &FineGrid, k: usize, first: usize) -> Clusters {
    let free_count = grid.free.iter().filter(|&&f| f).count();
    let k = k.clamp(1, free_count.max(1));
    let mut centres = vec![first];
    while centres.len() < k {
        let (field, _) = DistanceField::from_sources(grid, &centres);
        let far = (0..grid.free.len())
            .filter(|&c| grid.free[c])
            .max_by(|&a, &b| field.dist[a].total_cmp(&field.dist[b]).then(b.cmp(&a)));
        match far {
            Some(c) if field.dist[c] > 0.0 => centres.push(c),
            _ => break,
        }
    }
    let label_of = |centres: &[usize]| {
        let (field, owner) = DistanceField::from_sources(grid, centres);
        let label = owner
            .iter()
            .map(|&o| {
                if o == NO_SOURCE {
                    usize::MAX
                } else {
                    o as usize
                }
            })
            .collect::<Vec<usize>>();
        let radius = field
            .dist
            .iter()
            .copied()
            .filter(|d| d.is_finite())
            .fold(0.0, f64::max);
        (label, radius)
    };
    let (mut label, mut radius) = label_of(&centres);
    for _ in 0..CLUSTER_ITERATIONS {
        let mut sums = vec![[0.0f64; 3]; centres.len()];
        for (cell, &l) in label.iter().enumerate() {
            if l != usize::MAX {
                let (r, c) = grid.row_col(cell);
                sums[l][0] += r as f64;
                sums[l][1] += c as f64;
                sums[l][2] += 1.0;
            }
        }
        let mut best = vec![(f64::INFINITY, usize::MAX); centres.len()];
        for (cell, &l) in label.iter().enumerate() {
            if l != usize::MAX {
                let (r, c) = grid.row_col(cell);
                let mean = (sums[l][0] / sums[l][2], sums[l][1] / sums[l][2]);
                let d = (r as f64 - mean.0).powi(2) + (c as f64 - mean.1).powi(2);
                if d < best[l].0 {
                    best[l] = (d, cell);
                }
            }
        }
        let moved: Vec<usize> = best
            .iter()
            .zip(&centres)
            .map(|(&(_, cell), &old)| if cell == usize::MAX { old } else { cell })
            .collect();
        if moved == centres {
            break;
        }
        centres = moved;
        (label, radius) = label_of(&centres);
    }
    Clusters {
        centres,
        label,
        radius,
    }
}

/// The result of [`geodesic_clusters`].
pub struct Clusters {
    /// The centre cell of each cluster (a free cell of its own cluster).
    pub centres: Vec<usize>,
    /// Each cell's cluster: `usize::MAX` for blocked cells and, when `k` is smaller than the grid's
    /// connected parts, for cells of parts without a centre.
    pub label: Vec<usize>,
    /// The longest transfer from a clustered cell to its cluster's centre, in cells.
    pub radius: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 4x4 open grid with a wall along the middle, open only between the last column's cells.
    fn walled_across() -> FineGrid {
        let mut g = FineGrid::open(4, 4, vec![true; 16]);
        g.walls = vec![0; 16];
        for c in 0..3 {
            let cell = g.index(1, c);
            g.walls[cell] |= WALL_SOUTH;
        }
        g
    }

    #[test]
    fn a_wall_between_free_cells_is_driven_round() {
        let g = walled_across();
        assert!(!g.passable(g.index(1, 0), g.index(2, 0)));
        assert!(g.passable(g.index(1, 3), g.index(2, 3)));
        assert!(g.passable(g.index(1, 0), g.index(1, 1)));
        // From (1,0) to (2,0), one row apart: round the wall's end in column 3 and back, 7 steps (no
        // diagonal there cuts past the wall's end).
        let field = DistanceField::from(&g, g.index(1, 0));
        let d = field.dist[g.index(2, 0)];
        assert_eq!(d, 7.0);
        let path = field.path_to(g.index(2, 0));
        assert_eq!(walk_cost(&g, &path), Some(d));
        assert_eq!(walk_cost(&g, &[g.index(1, 0), g.index(2, 0)]), None);
        // No diagonal cuts the wall's end: (1,2) to (2,3) would pass the closed side below (1,2).
        assert_eq!(walk_cost(&g, &[g.index(1, 2), g.index(2, 3)]), None);
    }

    #[test]
    fn coarse_blocks_are_not_joined_across_a_wall() {
        // Blocks are rows 0-1 and 2-3, the wall between them: under block column 0 entirely, under
        // column 1 one of its two fine sides, so neither pair is joined; no block is cut inside.
        let g = walled_across();
        let coarse = g.coarse();
        assert!(coarse.present.iter().all(|&p| p));
        assert!(!coarse.joined(0, 2) && !coarse.joined(1, 3));
        assert!(coarse.joined(0, 1) && coarse.joined(2, 3));
        let component = coarse.component(0);
        assert_eq!(component, vec![true, true, false, false]);
        // A wall inside a block removes the block.
        let mut inside = FineGrid::open(2, 2, vec![true; 4]);
        inside.walls = vec![WALL_SOUTH, 0, 0, 0];
        assert!(!inside.coarse().present[0]);
    }

    #[test]
    fn parses_maps_with_and_without_header() {
        let g = FineGrid::parse_map("type octile\nheight 2\nwidth 3\nmap\n.@.\n...\n", "m.map")
            .unwrap();
        assert_eq!((g.rows, g.cols), (2, 3));
        assert!(!g.is_free(0, 1) && g.is_free(1, 1));
        let g2 = FineGrid::parse_map(".@.\n...\n", "m.map").unwrap();
        assert_eq!(g, g2);
        assert!(matches!(
            FineGrid::parse_map("..\n.x\n", "m.map"),
            Err(GridError::UnknownCharacter {
                line: 2,
                ch: 'x',
                ..
            })
        ));
        assert!(matches!(
            FineGrid::parse_map("...\n..\n", "m.map"),
            Err(GridError::RaggedRow { .. })
        ));
        assert!(matches!(
            FineGrid::parse_map("type octile\nheight 3\nwidth 3\nmap\n...\n", "m.map"),
            Err(GridError::Header { .. })
        ));
    }

    #[test]
    fn depots_are_checked() {
        let g = FineGrid::parse_map("....\n....\n..@.\n....\n", "m.map").unwrap();
        assert_eq!(g.parse_depots("0,0;0,2").unwrap(), vec![0, 2]);
        assert!(matches!(
            g.parse_depots("0,1"),
            Err(GridError::BadDepot { .. })
        ));
        assert!(matches!(
            g.parse_depots("2,2"),
            Err(GridError::BadDepot { .. })
        ));
        assert!(matches!(
            g.parse_depots("0,0;0,0"),
            Err(GridError::BadDepot { .. })
        ));
        assert!(matches!(
            g.parse_depots("8,0"),
            Err(GridError::BadDepot { .. })
        ));
        assert!(matches!(
            g.parse_depots("a,b"),
            Err(GridError::DepotSyntax(_))
        ));
    }

    #[test]
    fn clusters_follow_the_walls_not_the_straight_line() {
        // Two 12-cell lanes joined only at the right end: straight-line k-means with k = 2 would split
        // left from right, each half in both lanes; the transfer distance keeps each lane whole.
        let g = FineGrid::parse_map(
            "............\n............\n@@@@@@@@@@@.\n............\n............\n",
            "m.map",
        )
        .unwrap();
        let Clusters {
            centres,
            label,
            radius,
        } = geodesic_clusters(&g, 2, g.index(0, 0));
        assert_eq!(centres.len(), 2);
        // Each lane's centre is near its middle: no cell is more than about half a lane away.
        assert!(radius <= 8.0, "radius {radius}");
        for cell in 0..g.free.len() {
            let (r, c) = g.row_col(cell);
            if !g.free[cell] {
                assert_eq!(label[cell], usize::MAX);
            } else if c < 10 {
                // Left of the joint, each lane is its own cluster.
                assert_eq!(label[cell], label[g.index(if r < 2 { 0 } else { 4 }, 0)]);
            }
        }
        assert_ne!(label[g.index(0, 0)], label[g.index(4, 0)]);
        for &c in &centres {
            assert!(g.free[c]);
        }
        // Each cluster is one connected piece.
        for cluster in 0..2 {
            let members: Vec<usize> = (0..g.free.len()).filter(|&c| label[c] == cluster).collect();
            let mut seen = vec![false; g.free.len()];
            let mut stack = vec![members[0]];
            seen[members[0]] = true;
            let mut reached = 0;
            while let Some(x) = stack.pop() {
                reached += 1;
                let (r, c) = g.row_col(x);
                for (nr, nc) in [
                    (r.wrapping_sub(1), c),
                    (r + 1, c),
                    (r, c.wrapping_sub(1)),
                    (r, c + 1),
                ] {
                    if nr < g.rows && nc < g.cols {
                        let y = g.index(nr, nc);
                        if label[y] == cluster && !seen[y] {
                            seen[y] = true;
                            stack.push(y);
                        }
                    }
                }
            }
            assert_eq!(reached, members.len(), "cluster {cluster} is in pieces");
        }
    }

    #[test]
    fn every_connected_part_gets_a_centre() {
        let g = FineGrid::parse_map("...@...\n...@...\n", "m.map").unwrap();
        let Clusters { centres, label, .. } = geodesic_clusters(&g, 2, 0);
        assert_eq!(centres.len(), 2);
        assert_ne!(label[g.index(0, 0)], label[g.index(0, 6)]);
        assert!(
            label
                .iter()
                .enumerate()
                .all(|(c, &l)| g.free[c] == (l != usize::MAX))
        );
    }

    #[test]
    fn transfers_take_diagonals_but_do_not_cut_corners() {
        let g = FineGrid::parse_map("...\n.@.\n...\n", "m.map").unwrap();
        let field = DistanceField::from(&g, g.index(0, 0));
        // Around the blocked centre: (0,0) -> (2,2) cannot cut through, so 1 + sqrt2 + 1 is impossible too;
        // the best is 4 straight steps.
        assert!((field.dist[g.index(2, 2)] - 4.0).abs() < 1e-9);
        let path = field.path_to(g.index(2, 2));
        assert_eq!(walk_cost(&g, &path), Some(4.0));
        let open = FineGrid::parse_map("...\n...\n...\n", "m.map").unwrap();
        let f2 = DistanceField::from(&open, 0);
        assert!((f2.dist[open.index(2, 2)] - 2.0 * std::f64::consts::SQRT_2).abs() < 1e-9);
    }
}
