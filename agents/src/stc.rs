//! Spanning Tree Coverage (`docs/algorithms.md` §5.2): a spanning tree of the coarse blocks (Kruskal, deterministic
//! ties), and the closed fine-cell tour around it built without recursion: for every block side, two fine
//! edges across it if the tree has that edge, otherwise one fine edge along it. Every fine cell gets degree 2
//! and, the tree being connected and acyclic, the edges form one Hamiltonian cycle of 4n cells.

use crate::grid::{CoarseGrid, FineGrid};

fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        parent[x as usize] = parent[parent[x as usize] as usize];
        x = parent[x as usize];
    }
    x
}

/// Kruskal over the blocks of `component` with unit weights, edges taken in (min id, max id) order.
pub fn spanning_tree(coarse: &CoarseGrid, component: &[bool]) -> Vec<(usize, usize)> {
    let mut parent: Vec<u32> = (0..coarse.present.len() as u32).collect();
    let mut tree = Vec::new();
    for b in 0..coarse.present.len() {
        if !component[b] {
            continue;
        }
        let (r, c) = (b / coarse.cols, b % coarse.cols);
        let mut neighbours = [None, None];
        if c + 1 < coarse.cols && component[b + 1] && coarse.joined(b, b + 1) {
            neighbours[0] = Some(b + 1);
        }
        if r + 1 < coarse.rows && component[b + coarse.cols] && coarse.joined(b, b + coarse.cols) {
            neighbours[1] = Some(b + coarse.cols);
        }
        for n in neighbours.into_iter().flatten() {
            let (ra, rb) = (find(&mut parent, b as u32), find(&mut parent, n as u32));
            if ra != rb {
                parent[ra as usize] = rb;
                tree.push((b, n));
            }
        }
    }
    tree
}

const NONE: u32 = u32::MAX;

fn link(adjacent: &mut [[u32; 2]], a: usize, b: usize) {
    for (x, y) in [(a, b), (b, a)] {
        let slot = &mut adjacent[x];
        if slot[0] == NONE {
            slot[0] = y as u32;
        } else {
            assert_eq!(slot[1], NONE, "fine cell {x} would get degree 3");
            slot[1] = y as u32;
        }
    }
}

/// The STC tour around `tree` over the blocks of `component`, starting at fine cell `start` (which must lie in
/// one of them). Returns the fine cells in walk order; the walk is closed (the last cell neighbours the first).
pub fn tour(
    grid: &FineGrid,
    coarse: &CoarseGrid,
    component: &[bool],
    tree: &[(usize, usize)],
    start: usize,
) -> Vec<usize> {
    let mut east = vec![false; coarse.present.len()];
    let mut south = vec![false; coarse.present.len()];
    for &(a, b) in tree {
        if b == a + 1 {
            east[a] = true;
        } else {
            south[a] = true;
        }
    }
    let cols = grid.cols;
    let fine = |r: usize, c: usize| r * cols + c;
    let mut adjacent = vec![[NONE; 2]; grid.rows * grid.cols];
    let mut blocks = 0;
    for b in 0..coarse.present.len() {
        if !component[b] {
            continue;
        }
        blocks += 1;
        let (r, c) = (b / coarse.cols, b % coarse.cols);
        let (tl, tr, bl, br) = (
            fine(2 * r, 2 * c),
            fine(2 * r, 2 * c + 1),
            fine(2 * r + 1, 2 * c),
            fine(2 * r + 1, 2 * c + 1),
        );
        let north = r > 0 && south[b - coarse.cols];
        let west = c > 0 && east[b - 1];
        // North and west crossings are added by the neighbour (as its south and east).
        if !north {
            link(&mut adjacent, tl, tr);
        }
        if !west {
            link(&mut adjacent, tl, bl);
        }
        if east[b] {
            link(&mut adjacent, tr, fine(2 * r, 2 * c + 2));
            link(&mut adjacent, br, fine(2 * r + 1, 2 * c + 2));
        } else {
            link(&mut adjacent, tr, br);
        }
        if south[b] {
            link(&mut adjacent, bl, fine(2 * r + 2, 2 * c));
            link(&mut adjacent, br, fine(2 * r + 2, 2 * c + 1));
        } else {
            link(&mut adjacent, bl, br);
        }
    }
    let mut walk = Vec::with_capacity(4 * blocks);
    let (mut prev, mut cur) = (NONE, start as u32);
    loop {
        walk.push(cur as usize);
        let [a, b] = adjacent[cur as usize];
        let next = if a != prev { a } else { b };
        if next == start as u32 || next == NONE || walk.len() > 4 * blocks {
            break;
        }
        prev = cur;
        cur = next;
    }
    walk
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tour_of(map: &str, start: (usize, usize)) -> (FineGrid, Vec<usize>, usize) {
        let grid = FineGrid::parse_map(map, "t.map").unwrap();
        let coarse = grid.coarse();
        let comp = coarse.component((start.0 / 2) * coarse.cols + start.1 / 2);
        let tree = spanning_tree(&coarse, &comp);
        let blocks = comp.iter().filter(|&&x| x).count();
        let t = tour(&grid, &coarse, &comp, &tree, grid.index(start.0, start.1));
        (grid, t, blocks)
    }

    fn assert_closed_unit_tour(grid: &FineGrid, t: &[usize], blocks: usize) {
        assert_eq!(t.len(), 4 * blocks, "tour of 4n cells");
        let mut seen = std::collections::HashSet::new();
        for (i, &cell) in t.iter().enumerate() {
            assert!(grid.free[cell]);
            assert!(seen.insert(cell), "cell visited twice");
            let next = t[(i + 1) % t.len()];
            let (a, b) = (grid.row_col(cell), grid.row_col(next));
            assert_eq!(
                a.0.abs_diff(b.0) + a.1.abs_diff(b.1),
                1,
                "unit 4-neighbour step"
            );
        }
    }

    #[test]
    fn single_block_is_a_square() {
        let (g, t, n) = tour_of("..\n..\n", (0, 0));
        assert_eq!(n, 1);
        assert_closed_unit_tour(&g, &t, 1);
    }

    #[test]
    fn full_rectangle_and_corridor() {
        let (g, t, n) = tour_of(&"..........\n".repeat(6), (0, 0));
        assert_eq!(n, 15);
        assert_closed_unit_tour(&g, &t, n);
        let (g, t, n) = tour_of("..................\n..................\n", (0, 4));
        assert_eq!(n, 9);
        assert_closed_unit_tour(&g, &t, n);
    }

    #[test]
    fn obstacles_and_dropped_blocks() {
        let map = "........\n........\n..@@....\n..@@....\n........\n.......@\n";
        let (g, t, n) = tour_of(map, (0, 0));
        // 12 blocks, minus the obstacle block and the partly blocked bottom-right one.
        assert_eq!(n, 10);
        assert_closed_unit_tour(&g, &t, n);
    }

    #[test]
    fn random_maps_always_give_one_cycle() {
        // A small deterministic generator: no external randomness in tests.
        let mut state = 12345u64;
        for _ in 0..200 {
            let mut map = String::new();
            for _ in 0..12 {
                for _ in 0..14 {
                    state = state
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    map.push(if (state >> 33).is_multiple_of(7) {
                        '@'
                    } else {
                        '.'
                    });
                }
                map.push('\n');
            }
            let grid = FineGrid::parse_map(&map, "r.map").unwrap();
            let coarse = grid.coarse();
            let Some(first) = coarse.present.iter().position(|&p| p) else {
                continue;
            };
            let comp = coarse.component(first);
            let tree = spanning_tree(&coarse, &comp);
            let n = comp.iter().filter(|&&x| x).count();
            assert_eq!(tree.len(), n - 1);
            let start = grid.index(2 * (first / coarse.cols), 2 * (first % coarse.cols));
            let t = tour(&grid, &coarse, &comp, &tree, start);
            assert_closed_unit_tour(&grid, &t, n);
        }
    }
}
