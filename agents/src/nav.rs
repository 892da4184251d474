//! A navigation grid over the area for one body radius, with breadth-first search (8-connected, no corner
//! cutting) to the nearest cell that satisfies a goal test, and A* to one goal cell.
//!
//! A cell is free when a body fits at its centre. Where a passage a body fits through is narrower than the
//! grid can see (a 1.2 m door leaves a band of 0.4 m for a 0.35 m body's centre, which the centres of 0.5 m
//! cells can all miss), the grid adds *bridge* cells: cells whose centre is blocked but which hold a point
//! where the body fits (an *anchor*, one of the coverage raster's centres), chosen as the shortest chain of
//! such cells between two parts of the grid that are otherwise not connected. A bridge cell's position is
//! its anchor. Nothing else changes, so a map whose free cells are all connected gets no bridge cells.

use glam::Vec2;

use std::collections::VecDeque;

use tender_world::map::{Grid, Map};

/// Free cells for a body of a given radius.
pub struct NavGrid {
    pub grid: Grid,
    /// Whether a body stands in each cell ([`NavGrid::is_free`]); changed only by [`NavGrid::set_free`],
    /// which keeps `moves` in step.
    free: Vec<bool>,
    /// The searches' moves out of each cell, bit `k` the one towards `EIGHT[k]`: into a free cell inside
    /// the grid, a diagonal only past two free sides. One byte read per cell expanded instead of up to 16
    /// bounds checks and loads of `free`; the bits in `EIGHT`'s order keep the order cells are visited in.
    moves: Vec<u8>,
    /// `EIGHT` as offsets of cell indices.
    offsets: [isize; 8],
    /// Where a body stands in each bridge cell (its centre is blocked); other cells use their centre.
    anchors: std::collections::HashMap<usize, Vec2>,
    /// Per cell, where a body stands in it: its centre, or its anchor. Read by [`NavGrid::centre_of`],
    /// which the planners call for many cells per step: hashing every cell index in `anchors` was 13% of
    /// a team agent's time on star (16 worlds, a map without a single bridge cell), and finding a cell's
    /// row and column by division 4% after that.
    centres: Vec<Vec2>,
    /// Per cell, the cell a search reached it from (breadth-first and A*; [`NONE`] at the start).
    parent: Vec<u32>,
    /// A* scratch: the cells whose `cost` is this search's (`stamp == epoch`).
    stamp: Vec<u32>,
    epoch: u32,
    /// Breadth-first scratch: the cells found, in the order found (a queue that never wraps: each cell
    /// enters once), each with its bit in `seen` ...
    found: Vec<(u32, u32)>,
    /// ... the cells found as bits, all clear between searches: rows of `seen_stride` words with a blank
    /// border (cell `col, row` is bit `(row + 1) * 64 * seen_stride + col + 1`), so that the 3 x 3 cells
    /// around one are three reads of 3 bits each.
    seen: Vec<u64>,
    seen_stride: usize,
    /// `EIGHT` as offsets of `seen` bits.
    seen_offsets: [isize; 8],
    /// Free cells within [`WALL_INFLATION`] of the nearest place a body cannot be (a wall less its
    /// clearance): A* pays [`NEAR_WALL_COST`] to enter one.
    near_wall: Vec<bool>,
    // A* scratch: the cost so far of each cell stamped this epoch, and the open set: estimate and cell
    // packed in one `u64` (`estimate << 32 | cell`), ordered as the pair is.
    cost: Vec<u32>,
    open: OpenSet,
}

/// A* step costs: a side step and a diagonal one (1 and sqrt 2, in thousandths).
const SIDE_COST: u32 = 1000;
const DIAGONAL_COST: u32 = 1414;
/// A cell whose centre is within this distance (metres) of the nearest place a body cannot stand is
/// near a wall...
pub const WALL_INFLATION: f32 = 0.5;
/// ... and costs this much more to enter: shortest paths on a grid hug walls and cut corners as close as
/// the clearance allows, where a unicycle following them scrapes and slows; the extra cost keeps them a
/// little off walls where there is room, as a navigation costmap's inflation layer does (ROS
/// `costmap_2d`, `InflationLayer`).
const NEAR_WALL_COST: u32 = 400;

const NONE: u32 = u32::MAX;
const EIGHT: [(i64, i64); 8] = tender_world::map::NEIGHBOURS_8;
/// The bits of [`NavGrid::move_bits`] that are diagonal moves.
pub const DIAGONAL_MOVES: u8 = {
    let mut bits = 0;
    let mut k = 0;
    while k < 8 {
        if EIGHT[k].0 != 0 && EIGHT[k].1 != 0 {
            bits |= 1 << k;
        }
        k += 1;
    }
    bits
};

/// A 3 x 3 block of cells as 9 bits: bit `3 * (dr + 1) + dc + 1` the cell at `dc, dr` from the middle.
const fn block_bit(k: usize) -> u16 {
    let (dc, dr) = EIGHT[k];
    1 << (3 * (dr + 1) + dc + 1)
}

/// Per 3 x 3 block ([`block_bit`]): the moves (bit `k` towards `EIGHT[k]`) into its cells that are set.
const SEEN_MOVES: [u8; 512] = {
    let mut table = [0; 512];
    let mut block = 0;
    while block < 512 {
        let mut k = 0;
        while k < 8 {
            if block as u16 & block_bit(k) != 0 {
                table[block] |= 1 << k;
            }
            k += 1;
        }
        block += 1;
    }
    table
};

/// Per set of moves: the block of the cells they lead to.
const MOVES_BLOCK: [u16; 256] = {
    let mut table = [0; 256];
    let mut moves = 0;
    while moves < 256 {
        let mut k = 0;
        while k < 8 {
            if moves & (1 << k) != 0 {
                table[moves] |= block_bit(k);
            }
            k += 1;
        }
        moves += 1;
    }
    table
};

/// What a [`NavGrid::search_or`] reached.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reached {
    /// The nearest cell with the goal.
    Goal,
    /// No cell with the goal within reach: the nearest cell with the fallback.
    Fallback,
}

/// Connected parts of a grid's free cells.
struct Parts {
    label: Vec<u32>,
    count: u32,
}

/// For each blocked-centre cell of `grid` that holds a coverage raster centre with `clearance` (inside the
/// area), the one nearest its centre. The raster's clearances are exact at its centres
/// (`Map::clearance_lower_bound` plus the half diagonal).
fn raster_anchors(
    map: &Map,
    grid: &Grid,
    free: &[bool],
    clearance: f32,
) -> std::collections::HashMap<usize, Vec2> {
    let raster = &map.raster;
    let half_diagonal = raster.resolution * std::f32::consts::FRAC_1_SQRT_2;
    let mut anchors: std::collections::HashMap<usize, (Vec2, f32)> =
        std::collections::HashMap::new();
    for row in 0..raster.rows {
        for col in 0..raster.cols {
            let lower = map.clearance_lower_bound[row * raster.cols + col];
            if lower + half_diagonal < clearance || !map.inside.get(col, row) {
                continue;
            }
            let p = raster.centre(col, row);
            let Some((c, r)) = grid.cell_of(p) else {
                continue;
            };
            let cell = r * grid.cols + c;
            if free[cell] {
                continue;
            }
            let d = p.distance_squared(grid.centre(c, r));
            let entry = anchors.entry(cell).or_insert((p, d));
            if d < entry.1 {
                *entry = (p, d);
            }
        }
    }
    anchors
        .into_iter()
        .map(|(cell, (p, _))| (cell, p))
        .collect()
}

impl NavGrid {
    /// Cells of `resolution` metres whose centre has at least `radius + margin` clearance from every wall,
    /// plus the bridge cells that join parts of them a body can pass between (module doc).
    pub fn new(map: &Map, resolution: f32, radius: f32, margin: f32) -> NavGrid {
        let raster = &map.raster;
        let max = Vec2::new(
            raster.origin[0] + raster.cols as f32 * raster.resolution,
            raster.origin[1] + raster.rows as f32 * raster.resolution,
        );
        let grid = Grid::covering(raster.origin, max, resolution);
        let mut free = vec![false; grid.len()];
        let mut near_wall = vec![false; grid.len()];
        for row in 0..grid.rows {
            for col in 0..grid.cols {
                let p = grid.centre(col, row);
                if map.walls.inside(p) {
                    let distance = map.walls.distance(p);
                    free[row * grid.cols + col] = distance >= radius + margin;
                    near_wall[row * grid.cols + col] = distance < radius + margin + WALL_INFLATION;
                }
            }
        }
        let len = grid.len();
        let cols = grid.cols as isize;
        let seen_stride = (grid.cols + 2).div_ceil(64);
        let centres = (0..len)
            .map(|cell| grid.centre(cell % grid.cols, cell / grid.cols))
            .collect();
        let mut nav = NavGrid {
            offsets: EIGHT.map(|(dc, dr)| dr as isize * cols + dc as isize),
            grid,
            free,
            moves: vec![0; len],
            anchors: std::collections::HashMap::new(),
            centres,
            parent: vec![NONE; len],
            stamp: vec![0; len],
            epoch: 0,
            found: Vec::with_capacity(len),
            // One word more than the rows: a read of the 3 bits from a row's last word reads the word
            // after it too.
            seen: vec![0; (grid.rows + 2) * seen_stride + 1],
            seen_stride,
            seen_offsets: EIGHT
                .map(|(dc, dr)| dr as isize * seen_stride as isize * 64 + dc as isize),
            near_wall,
            cost: vec![0; len],
            open: OpenSet::with_cells(len),
        };
        nav.moves = (0..len).map(|cell| nav.moves_of(cell)).collect();
        nav.add_bridges(map, radius + margin);
        // A bridge cell's anchor is as near a wall as a body gets.
        for &cell in nav.anchors.keys() {
            nav.near_wall[cell] = true;
        }
        nav
    }

    /// Bridge cells: for each group of connected blocked-centre cells that hold an anchor and touch two or
    /// more parts of the grid that are not connected, the shortest chain of its cells from one part to each
    /// other, in side steps (the segments between consecutive positions clear for a disc of `clearance`).
    fn add_bridges(&mut self, map: &Map, clearance: f32) {
        let anchors = raster_anchors(map, &self.grid, &self.free, clearance);
        if anchors.is_empty() {
            return;
        }
        let parts = self.parts();
        let mut joined: Vec<u32> = (0..parts.count).collect();
        fn root(joined: &mut [u32], mut a: u32) -> u32 {
            while joined[a as usize] != a {
                joined[a as usize] = joined[joined[a as usize] as usize];
                a = joined[a as usize];
            }
            a
        }
        let clear = |a: Vec2, b: Vec2| {
            let samples = (a.distance(b) / 0.05).ceil().max(1.0) as usize;
            (0..=samples)
                .all(|i| map.disc_is_free(a + (b - a) * (i as f32 / samples as f32), clearance))
        };
        let mut seen = std::collections::HashSet::new();
        let mut keys: Vec<usize> = anchors.keys().copied().collect();
        keys.sort_unstable();
        for &start in &keys {
            if !seen.insert(start) {
                continue;
            }
            // The group of anchored cells connected to `start`.
            let mut group = vec![start];
            let mut k = 0;
            while k < group.len() {
                for n in self.neighbours(group[k]) {
                    if anchors.contains_key(&n) && seen.insert(n) {
                        group.push(n);
                    }
                }
                k += 1;
            }
            // The parts it touches, with the group cells touching each (and clear to step onto).
            let mut touching: Vec<(u32, usize)> = Vec::new();
            for &cell in &group {
                for n in self.side_neighbours(cell) {
                    if self.free[n] && clear(self.centre_of(n), anchors[&cell]) {
                        touching.push((parts.label[n], cell));
                    }
                }
            }
            let mut labels: Vec<u32> = touching.iter().map(|&(l, _)| l).collect();
            labels.sort_unstable();
            labels.dedup();
            if labels.len() < 2 {
                continue;
            }
            let in_group: std::collections::HashSet<usize> = group.iter().copied().collect();
            for &other in &labels[1..] {
                let first = labels[0];
                if root(&mut joined, first) == root(&mut joined, other) {
                    continue;
                }
                // Breadth-first over the group from the cells touching `first` to one touching `other`.
                let sources: Vec<usize> = touching
                    .iter()
                    .filter(|&&(l, _)| l == first)
                    .map(|&(_, c)| c)
                    .collect();
                let targets: std::collections::HashSet<usize> = touching
                    .iter()
                    .filter(|&&(l, _)| l == other)
                    .map(|&(_, c)| c)
                    .collect();
                let mut parent: std::collections::HashMap<usize, usize> =
                    sources.iter().map(|&c| (c, c)).collect();
                let mut queue: VecDeque<usize> = sources.into_iter().collect();
                let mut end = None;
                while let Some(cell) = queue.pop_front() {
                    if targets.contains(&cell) {
                        end = Some(cell);
                        break;
                    }
                    for n in self.side_neighbours(cell) {
                        if in_group.contains(&n)
                            && !parent.contains_key(&n)
                            && clear(anchors[&cell], anchors[&n])
                        {
                            parent.insert(n, cell);
                            queue.push_back(n);
                        }
                    }
                }
                let Some(mut cell) = end else {
                    continue;
                };
                loop {
                    self.set_free(cell, true);
                    self.anchors.insert(cell, anchors[&cell]);
                    self.centres[cell] = anchors[&cell];
                    let up = parent[&cell];
                    if up == cell {
                        break;
                    }
                    cell = up;
                }
                let (a, b) = (root(&mut joined, first), root(&mut joined, other));
                joined[b as usize] = a;
            }
        }
    }

    /// Connected parts of the free cells (the search's moves: 8-connected, no corner cutting).
    fn parts(&self) -> Parts {
        let mut label = vec![u32::MAX; self.free.len()];
        let mut count = 0;
        let mut stack = Vec::new();
        for start in 0..self.free.len() {
            if !self.free[start] || label[start] != u32::MAX {
                continue;
            }
            label[start] = count;
            stack.push(start);
            while let Some(cell) = stack.pop() {
                for n in self.moves(cell) {
                    if label[n] == u32::MAX {
                        label[n] = count;
                        stack.push(n);
                    }
                }
            }
            count += 1;
        }
        Parts { label, count }
    }

    /// The free cells the search reaches from any of `starts` (its moves: 8-connected, no corner cutting).
    pub fn connected_to(&self, starts: &[usize]) -> Vec<bool> {
        let mut seen = vec![false; self.free.len()];
        let mut stack: Vec<usize> = starts.iter().copied().filter(|&s| self.free[s]).collect();
        for &s in &stack {
            seen[s] = true;
        }
        while let Some(cell) = stack.pop() {
            for n in self.moves(cell) {
                if !seen[n] {
                    seen[n] = true;
                    stack.push(n);
                }
            }
        }
        seen
    }

    /// The 8 neighbours of `cell` inside the grid.
    fn neighbours(&self, cell: usize) -> impl Iterator<Item = usize> + '_ {
        let (cols, rows) = (self.grid.cols as i64, self.grid.rows as i64);
        let (col, row) = ((cell as i64) % cols, (cell as i64) / cols);
        EIGHT.iter().filter_map(move |&(dc, dr)| {
            let (nc, nr) = (col + dc, row + dr);
            (nc >= 0 && nr >= 0 && nc < cols && nr < rows).then_some((nr * cols + nc) as usize)
        })
    }

    /// The 4 side neighbours of `cell` inside the grid: bridges are chains of side steps, so that a
    /// 4-connected flood (mobile-BCD's) passes them as well as the 8-connected search.
    fn side_neighbours(&self, cell: usize) -> impl Iterator<Item = usize> + '_ {
        self.neighbours(cell).filter(move |&n| {
            n % self.grid.cols == cell % self.grid.cols
                || n / self.grid.cols == cell / self.grid.cols
        })
    }

    /// The free cells the search moves to from `cell`: 8-connected, a diagonal only past two free sides.
    fn moves(&self, cell: usize) -> impl Iterator<Item = usize> + '_ {
        let mut moves = self.moves[cell];
        std::iter::from_fn(move || {
            (moves != 0).then(|| {
                let k = moves.trailing_zeros() as usize;
                moves &= moves - 1;
                self.moved(cell, k)
            })
        })
    }

    /// `moves[cell]` from `free` (its definition).
    fn moves_of(&self, cell: usize) -> u8 {
        let (cols, rows) = (self.grid.cols as i64, self.grid.rows as i64);
        let (col, row) = ((cell as i64) % cols, (cell as i64) / cols);
        let free = |c: i64, r: i64| self.free[(r * cols + c) as usize];
        let mut moves = 0;
        for (k, (dc, dr)) in EIGHT.into_iter().enumerate() {
            let (nc, nr) = (col + dc, row + dr);
            if nc < 0 || nr < 0 || nc >= cols || nr >= rows || !free(nc, nr) {
                continue;
            }
            if dc != 0 && dr != 0 && !(free(nc, row) && free(col, nr)) {
                continue;
            }
            moves |= 1 << k;
        }
        moves
    }

    /// The moves out of `cell`: bit `k` set when the search may step towards `tender_world::map::
    /// NEIGHBOURS_8[k]` ([`NavGrid::moved`]), a diagonal one of [`DIAGONAL_MOVES`].
    #[inline]
    pub fn move_bits(&self, cell: usize) -> u8 {
        self.moves[cell]
    }

    /// The cell move `k` out of `cell` leads to (a move [`NavGrid::move_bits`] allows).
    #[inline]
    pub fn moved(&self, cell: usize, k: usize) -> usize {
        cell.wrapping_add_signed(self.offsets[k])
    }

    /// Whether a body stands in `cell`.
    pub fn is_free(&self, cell: usize) -> bool {
        self.free[cell]
    }

    /// Every cell's [`NavGrid::is_free`].
    pub fn free_cells(&self) -> &[bool] {
        &self.free
    }

    /// Opens or closes `cell` (a route closing cells to find another way), and updates the moves of the
    /// cells around it.
    pub fn set_free(&mut self, cell: usize, free: bool) {
        if self.free[cell] == free {
            return;
        }
        self.free[cell] = free;
        let (cols, rows) = (self.grid.cols, self.grid.rows);
        let (col, row) = (cell % cols, cell / cols);
        for r in row.saturating_sub(1)..=(row + 1).min(rows - 1) {
            for c in col.saturating_sub(1)..=(col + 1).min(cols - 1) {
                let around = r * cols + c;
                self.moves[around] = self.moves_of(around);
            }
        }
    }

    pub fn index(&self, col: usize, row: usize) -> usize {
        row * self.grid.cols + col
    }

    /// Where a body stands in cell `index`: its centre, or a bridge cell's anchor.
    pub fn centre_of(&self, index: usize) -> Vec2 {
        self.centres[index]
    }

    /// Cells added as bridges (module doc).
    pub fn bridge_count(&self) -> usize {
        self.anchors.len()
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
        self.search_or(start, goal, |_| false, max_expanded)
            .map(|(path, _)| path)
    }

    /// [`NavGrid::search`] for `goal`, and when it finds none, the path to the nearest cell with
    /// `fallback(cell)` instead ([`Reached::Fallback`]): the path a second search for `fallback` would give
    /// (breadth-first parents do not depend on the goal, and the first search passed that cell), without
    /// searching again. A search that finds no goal expands everything within reach, the dearest search
    /// there is.
    pub fn search_or(
        &mut self,
        start: usize,
        goal: impl Fn(usize) -> bool,
        fallback: impl Fn(usize) -> bool,
        max_expanded: usize,
    ) -> Option<(Vec<usize>, Reached)> {
        debug_assert!(self.seen.iter().all(|&word| word == 0));
        let row_bits = 64 * self.seen_stride;
        let start_bit = (start / self.grid.cols + 1) * row_bits + start % self.grid.cols + 1;
        self.set_seen(start_bit - 1 - row_bits, 1 << 4);
        self.parent[start] = NONE;
        self.found.clear();
        self.found.push((start as u32, start_bit as u32));
        let (mut head, mut expanded) = (0, 0);
        let mut reached = None;
        let mut first_fallback = None;
        while let Some(&(cell, bit)) = self.found.get(head) {
            head += 1;
            let (cell, bit) = (cell as usize, bit as usize);
            if goal(cell) {
                reached = Some((cell, Reached::Goal));
                break;
            }
            if first_fallback.is_none() && fallback(cell) {
                first_fallback = Some(cell);
            }
            expanded += 1;
            if expanded > max_expanded {
                break;
            }
            // The moves into cells not seen yet, from the 3 x 3 block of `seen` around the cell, with
            // no branch on each neighbour (seen or not is a coin toss at the frontier): on cuhksz-2's
            // greedy episode (seed 0) a branch per neighbour mispredicted 13.8 million times, this 1.1
            // million (callgrind's branch simulation, docs/data/planners/bfs-seen-blocks.md).
            let corner = bit - 1 - row_bits;
            let fresh = self.moves[cell] & !SEEN_MOVES[self.seen_block(corner)];
            self.set_seen(corner, MOVES_BLOCK[fresh as usize]);
            let mut moves = fresh;
            while moves != 0 {
                let k = moves.trailing_zeros() as usize;
                moves &= moves - 1;
                let next = self.moved(cell, k);
                self.parent[next] = cell as u32;
                let next_bit = bit.wrapping_add_signed(self.seen_offsets[k]);
                self.found.push((next as u32, next_bit as u32));
            }
        }
        // Clear what this search set, which costs what it found and not the grid.
        for &(_, bit) in &self.found {
            self.seen[bit as usize / 64] = 0;
        }
        let reached = reached.or(first_fallback.map(|cell| (cell, Reached::Fallback)));
        reached.map(|(cell, how)| (self.path_back_from(cell), how))
    }

    /// The 3 x 3 bits of `seen` whose top-left (lowest) bit is `corner`, as a block ([`SEEN_MOVES`]).
    #[inline(always)]
    fn seen_block(&self, corner: usize) -> usize {
        // Rows are whole words apart, so the three rows' bits sit at one shift in their words. The bits
        // from `shift` on, and those of the next word after them (shifted in two steps: a shift by 64 is
        // not one).
        let (word, shift) = (corner / 64, corner % 64);
        let three = |w: usize| {
            ((self.seen[w] >> shift | (self.seen[w + 1] << 1) << (63 - shift)) & 0b111) as usize
        };
        let stride = self.seen_stride;
        three(word) | three(word + stride) << 3 | three(word + 2 * stride) << 6
    }

    /// Sets the bits of `block` in the 3 x 3 bits of `seen` whose top-left bit is `corner`.
    #[inline(always)]
    fn set_seen(&mut self, corner: usize, block: u16) {
        let (word, shift) = (corner / 64, corner % 64);
        let stride = self.seen_stride;
        for (r, w) in [word, word + stride, word + 2 * stride]
            .into_iter()
            .enumerate()
        {
            let bits = u64::from((block >> (3 * r)) & 0b111);
            self.seen[w] |= bits << shift;
            self.seen[w + 1] |= (bits >> 1) >> (63 - shift);
        }
    }

    /// The cells from the search's start to `end`, following the parents the last search set.
    fn path_back_from(&self, end: usize) -> Vec<usize> {
        let mut path = vec![end];
        let mut c = end;
        while self.parent[c] != NONE {
            c = self.parent[c] as usize;
            path.push(c);
        }
        path.reverse();
        path
    }

    /// What [`NavGrid::path_to`] pays to step from `from` to its neighbour `to` (side 1, diagonal sqrt 2,
    /// in thousandths, plus [`NEAR_WALL_COST`] into a cell near a wall); `None` when the step is not
    /// allowed (a blocked cell, not a neighbour, or a diagonal that cuts a blocked corner).
    pub fn step_cost(&self, from: usize, to: usize) -> Option<u32> {
        let cols = self.grid.cols as i64;
        let (c0, r0) = (from as i64 % cols, from as i64 / cols);
        let (c1, r1) = (to as i64 % cols, to as i64 / cols);
        let (dc, dr) = (c1 - c0, r1 - r0);
        if dc.abs() > 1 || dr.abs() > 1 || from == to || !self.free[from] || !self.free[to] {
            return None;
        }
        let base = if dc != 0 && dr != 0 {
            if !self.free[(r0 * cols + c1) as usize] || !self.free[(r1 * cols + c0) as usize] {
                return None;
            }
            DIAGONAL_COST
        } else {
            SIDE_COST
        };
        Some(base + self.entry_cost(to))
    }

    /// The extra cost of entering `cell`: [`NEAR_WALL_COST`] near a wall, else nothing.
    fn entry_cost(&self, cell: usize) -> u32 {
        if self.near_wall[cell] {
            NEAR_WALL_COST
        } else {
            0
        }
    }

    /// The least-cost path ([`NavGrid::step_cost`]: side steps 1, diagonal ones sqrt 2, more near walls,
    /// no corner cutting) from `start` to `goal`, as cell indices from start to goal; A* with the octile
    /// distance, a lower bound of every step's cost, so the search expands only cells near the way. Ties
    /// are broken by cell index (deterministic).
    ///
    /// A cell reached more cheaply has its open key lowered in place ([`OpenSet::decrease`]). The octile
    /// distance is consistent (no step costs less than its octile length), so a cell taken from the open
    /// set has its least cost and is never reached more cheaply after. Keys are unique (a cell holds one),
    /// so the cells are taken in the order a heap with a stale key per improvement takes its live ones, and
    /// the paths are that heap's, cell for cell (`tests/tests/nav_astar.rs`).
    pub fn path_to(&mut self, start: usize, goal: usize) -> Option<Vec<usize>> {
        if !self.free[start] || !self.free[goal] {
            return None;
        }
        self.epoch = self.epoch.wrapping_add(1);
        if self.epoch == 0 {
            self.stamp.fill(0);
            self.epoch = 1;
        }
        let cols = self.grid.cols;
        let (goal_col, goal_row) = ((goal % cols) as i64, (goal / cols) as i64);
        // Of the cell at `col`, `row`: computed from the coordinates, not the index, to spare divisions.
        let heuristic = |col: i64, row: i64| {
            let (dc, dr) = (
                (col - goal_col).unsigned_abs() as u32,
                (row - goal_row).unsigned_abs() as u32,
            );
            let (small, large) = (dc.min(dr), dc.max(dr));
            SIDE_COST * (large - small) + DIAGONAL_COST * small
        };
        let entry = |estimate: u32, cell: usize| (u64::from(estimate) << 32) | cell as u64;
        self.open.clear();
        self.stamp[start] = self.epoch;
        self.parent[start] = NONE;
        self.cost[start] = 0;
        let (start_col, start_row) = ((start % cols) as i64, (start / cols) as i64);
        self.open
            .push(entry(heuristic(start_col, start_row), start));
        while let Some(packed) = self.open.pop() {
            let cell = OpenSet::cell_of(packed);
            let (col, row) = ((cell % cols) as i64, (cell / cols) as i64);
            debug_assert_eq!(
                packed >> 32,
                u64::from(self.cost[cell] + heuristic(col, row))
            );
            if cell == goal {
                return Some(self.path_back_from(cell));
            }
            let mut moves = self.moves[cell];
            while moves != 0 {
                let k = moves.trailing_zeros() as usize;
                moves &= moves - 1;
                let next = self.moved(cell, k);
                let step = if DIAGONAL_MOVES & (1 << k) != 0 {
                    DIAGONAL_COST
                } else {
                    SIDE_COST
                } + self.entry_cost(next);
                let cost = self.cost[cell] + step;
                let seen = self.stamp[next] == self.epoch;
                if seen && self.cost[next] <= cost {
                    continue;
                }
                self.stamp[next] = self.epoch;
                self.cost[next] = cost;
                self.parent[next] = cell as u32;
                let (dc, dr) = EIGHT[k];
                let key = entry(cost + heuristic(col + dc, row + dr), next);
                if seen {
                    self.open.decrease(next, key);
                } else {
                    self.open.push(key);
                }
            }
        }
        None
    }
}

/// A* open set: a binary min-heap of packed `estimate << 32 | cell` keys that knows where each open cell's
/// key sits, so that a cell reached more cheaply has its key lowered in place (decrease-key) instead of a
/// second key pushed and the stale one taken and skipped later. With stale keys, about 40% of the keys
/// taken for a long station path on the campus were stale, and 3,000 campus station paths took 1.47x the
/// time (docs/data/planners/astar-decrease-key.md).
#[derive(Default)]
struct OpenSet {
    keys: Vec<u64>,
    /// Per cell, its key's index in `keys` while it is open this search.
    at: Vec<u32>,
}

impl OpenSet {
    fn with_cells(len: usize) -> OpenSet {
        OpenSet {
            keys: Vec::new(),
            at: vec![0; len],
        }
    }

    fn clear(&mut self) {
        self.keys.clear();
    }

    #[inline]
    fn cell_of(key: u64) -> usize {
        (key & u64::from(u32::MAX)) as usize
    }

    /// Moves `key`, written at index `i`, up past every larger parent.
    #[inline]
    fn sift_up(&mut self, mut i: usize, key: u64) {
        while i > 0 {
            let parent = (i - 1) / 2;
            let above = self.keys[parent];
            if above <= key {
                break;
            }
            self.keys[i] = above;
            self.at[Self::cell_of(above)] = i as u32;
            i = parent;
        }
        self.keys[i] = key;
        self.at[Self::cell_of(key)] = i as u32;
    }

    #[inline]
    fn push(&mut self, key: u64) {
        self.keys.push(key);
        self.sift_up(self.keys.len() - 1, key);
    }

    /// Lowers the key of `cell` to `key` where it is open. A cell not open (taken already, and reached
    /// more cheaply after: never under a consistent estimate, but then A* must expand it again) is opened
    /// again with `key`. `at` of a cell not open may point anywhere: the key there names another cell.
    #[inline]
    fn decrease(&mut self, cell: usize, key: u64) {
        let i = self.at[cell] as usize;
        match self.keys.get(i) {
            Some(&open) if Self::cell_of(open) == cell => {
                debug_assert!(key < open);
                self.sift_up(i, key);
            }
            _ => self.push(key),
        }
    }

    /// Takes the least key.
    #[inline]
    fn pop(&mut self) -> Option<u64> {
        let last = self.keys.pop()?;
        let len = self.keys.len();
        if len == 0 {
            return Some(last);
        }
        let top = self.keys[0];
        // Floyd's bottom-up sift: the hole at the root goes down along the smaller children to a leaf,
        // then `last` goes up from there (it usually belongs near the bottom).
        let mut hole = 0;
        let mut child = 1;
        while child + 1 < len {
            let smaller = child + usize::from(self.keys[child + 1] < self.keys[child]);
            let key = self.keys[smaller];
            self.keys[hole] = key;
            self.at[Self::cell_of(key)] = hole as u32;
            hole = smaller;
            child = 2 * hole + 1;
        }
        if child < len {
            let key = self.keys[child];
            self.keys[hole] = key;
            self.at[Self::cell_of(key)] = hole as u32;
            hole = child;
        }
        self.sift_up(hole, last);
        Some(top)
    }
}

#[cfg(test)]
mod tests {
    use super::OpenSet;
    use std::collections::BTreeSet;

    /// Keys pushed, lowered and taken in a random order come out least first, as from an ordered set of
    /// the same keys, and each cell's recorded place stays where its key is.
    #[test]
    fn the_open_set_takes_the_least_key_through_pushes_and_decreases() {
        const CELLS: usize = 500;
        let mut open = OpenSet::with_cells(CELLS);
        let mut reference = BTreeSet::new();
        // Per cell, its key while open.
        let mut keys: Vec<Option<u64>> = vec![None; CELLS];
        let mut state = 0x9e37_79b9_7f4a_7c15_u64;
        let mut random = move |below: u64| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state % below
        };
        let mut taken = 0;
        for _ in 0..20_000 {
            let cell = random(CELLS as u64) as usize;
            match (random(3), keys[cell]) {
                (0, _) => {
                    let least = open.pop();
                    assert_eq!(least, reference.pop_first());
                    if let Some(key) = least {
                        keys[OpenSet::cell_of(key)] = None;
                        taken += 1;
                    }
                }
                (k, None) => {
                    let key = (random(1 << 20) << 32) | cell as u64;
                    // A cell not open, lowered, is opened again.
                    if k == 1 {
                        open.decrease(cell, key);
                    } else {
                        open.push(key);
                    }
                    reference.insert(key);
                    keys[cell] = Some(key);
                }
                (_, Some(key)) if key >> 32 > 0 => {
                    let lower = (random(key >> 32) << 32) | cell as u64;
                    open.decrease(cell, lower);
                    reference.remove(&key);
                    reference.insert(lower);
                    keys[cell] = Some(lower);
                }
                _ => {}
            }
            for (cell, key) in keys.iter().enumerate() {
                if let Some(key) = key {
                    assert_eq!(
                        open.keys[open.at[cell] as usize], *key,
                        "cell {cell}'s place"
                    );
                }
            }
        }
        assert!(taken > 3000, "many keys taken ({taken})");
        while let Some(key) = open.pop() {
            assert_eq!(Some(key), reference.pop_first());
        }
        assert!(reference.is_empty());
    }
}
