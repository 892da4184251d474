//! MSTC* (`docs/algorithms.md` §5.3): one STC tour cut into k contiguous pieces, one per robot; Naive (recursive
//! halving) and Balanced (binary-search cut rebalancing between the costliest and cheapest robots), plus
//! MSTC-NB (each robot from its own depot to the next). Costs: depot -> first piece cell and last cell ->
//! depot by shortest 8-connected transfers, 1 per step along the piece.

use crate::grid::{DistanceField, FineGrid};
use crate::stc;

/// How to cut the tour.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Split {
    /// MSTC-NB: robot i follows the tour from its own depot to the next robot's depot.
    NonBacktracking,
    /// Naive-MSTC*: (almost) equal cell counts by recursive halving.
    Naive,
    /// Balanced-MSTC*: Naive, then rebalanced by binary-search cuts.
    Balanced,
}

/// Why a plan could not be made.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PlanError {
    #[error("depot {0} is not inside a free 2x2 block")]
    DepotNotInBlock(usize),
    #[error(
        "depot {depot} cannot reach depot 0's region: every depot must lie in one connected region"
    )]
    Disconnected { depot: usize },
}

/// One robot's share.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotPlan {
    /// Depot fine cell.
    pub depot: usize,
    /// First tour index of the piece (into `MstcPlan::tour`), and its length in cells.
    pub piece_start: usize,
    pub piece_len: usize,
    /// Closed walk of fine cells from the depot, over the piece, back to the depot.
    pub path: Vec<usize>,
    pub cost: f64,
}

#[derive(Debug, Clone)]
pub struct MstcPlan {
    /// The STC tour (fine cells), starting at depot 0.
    pub tour: Vec<usize>,
    /// One plan per depot, in the order the depots were given.
    pub robots: Vec<RobotPlan>,
    /// Free fine cells left out of the tour (in partly blocked blocks or unreachable regions).
    pub dropped_cells: usize,
}

impl MstcPlan {
    pub fn max_cost(&self) -> f64 {
        self.robots.iter().map(|r| r.cost).fold(0.0, f64::max)
    }
    pub fn sum_cost(&self) -> f64 {
        self.robots.iter().map(|r| r.cost).sum()
    }
}

/// Sizes of `k` pieces of `n` cells by recursive halving (the MSP territory scheme).
pub fn halving_sizes(n: usize, k: usize, out: &mut Vec<usize>) {
    if k == 1 {
        out.push(n);
        return;
    }
    let left_k = k / 2;
    let left_n = ((n as f64) * left_k as f64 / k as f64).round() as usize;
    halving_sizes(left_n, left_k, out);
    halving_sizes(n - left_n, k - left_k, out);
}

struct Evaluator<'a> {
    tour: &'a [usize],
    fields: &'a [DistanceField],
}

impl Evaluator<'_> {
    /// W of robot `robot` serving `len` tour cells from tour index `start`.
    fn cost(&self, robot: usize, start: usize, len: usize) -> f64 {
        if len == 0 {
            return 0.0;
        }
        let n = self.tour.len();
        let first = self.tour[start % n];
        let last = self.tour[(start + len - 1) % n];
        let d = &self.fields[robot].dist;
        d[first] + (len - 1) as f64 + d[last]
    }
}

/// Plans k closed depot-to-depot walks covering every block of the depots' region.
pub fn plan(grid: &FineGrid, depots: &[usize], split: Split) -> Result<MstcPlan, PlanError> {
    let coarse = grid.coarse();
    let block_of = |cell: usize| {
        let (r, c) = grid.row_col(cell);
        let (br, bc) = (r / 2, c / 2);
        (br < coarse.rows && bc < coarse.cols && coarse.present[br * coarse.cols + bc])
            .then_some(br * coarse.cols + bc)
    };
    let first_block = block_of(depots[0]).ok_or(PlanError::DepotNotInBlock(0))?;
    let component = coarse.component(first_block);
    for (i, &d) in depots.iter().enumerate() {
        let b = block_of(d).ok_or(PlanError::DepotNotInBlock(i))?;
        if !component[b] {
            return Err(PlanError::Disconnected { depot: i });
        }
    }
    let tree = stc::spanning_tree(&coarse, &component);
    let tour = stc::tour(grid, &coarse, &component, &tree, depots[0]);
    let n = tour.len();
    let free_cells = grid.free.iter().filter(|&&f| f).count();
    let fields: Vec<DistanceField> = depots
        .iter()
        .map(|&d| DistanceField::from(grid, d))
        .collect();
    let mut position = vec![usize::MAX; grid.free.len()];
    for (i, &c) in tour.iter().enumerate() {
        position[c] = i;
    }
    // Robots in the order their depots appear along the tour (depot 0 first, at index 0).
    let mut order: Vec<usize> = (0..depots.len()).collect();
    order.sort_by_key(|&r| (position[depots[r]], r));
    let eval = Evaluator {
        tour: &tour,
        fields: &fields,
    };
    let k = depots.len();

    // Pieces in tour order: (start, len); piece j belongs to robot order[j].
    let mut pieces: Vec<(usize, usize)> = Vec::with_capacity(k);
    match split {
        Split::NonBacktracking => {
            for j in 0..k {
                let start = position[depots[order[j]]];
                let end = if j + 1 < k {
                    position[depots[order[j + 1]]]
                } else {
                    n
                };
                pieces.push((start, end - start));
            }
        }
        Split::Naive | Split::Balanced => {
            let mut sizes = Vec::new();
            halving_sizes(n, k, &mut sizes);
            let mut start = 0;
            for len in sizes {
                pieces.push((start, len));
                start += len;
            }
        }
    }
    if split == Split::Balanced {
        balance(&eval, &order, &mut pieces);
    }

    let mut robots: Vec<Option<RobotPlan>> = vec![None; k];
    for (j, &(start, len)) in pieces.iter().enumerate() {
        let robot = order[j];
        let depot = depots[robot];
        let mut path = vec![depot];
        if len > 0 {
            let first = tour[start % n];
            let last = tour[(start + len - 1) % n];
            path = fields[robot].path_to(first);
            path.extend((1..len).map(|i| tour[(start + i) % n]));
            let mut back = fields[robot].path_to(last);
            back.reverse();
            path.extend(back.into_iter().skip(1));
        }
        robots[robot] = Some(RobotPlan {
            depot,
            piece_start: start % n.max(1),
            piece_len: len,
            cost: eval.cost(robot, start, len),
            path,
        });
    }
    Ok(MstcPlan {
        tour,
        robots: robots
            .into_iter()
            .map(|r| r.expect("every robot has a piece"))
            .collect(),
        dropped_cells: free_cells - n,
    })
}

/// Balanced-MSTC* (`docs/algorithms.md` §5.3): repeatedly rebalance the chain of pieces between the costliest and the
/// cheapest robot by a binary-searched cut, while the largest cost keeps falling.
fn balance(eval: &Evaluator, order: &[usize], pieces: &mut [(usize, usize)]) {
    /// The reference code's iteration cap.
    const MAX_ITERATIONS: usize = 1000;
    let k = pieces.len();
    if k < 2 {
        return;
    }
    let costs = |pieces: &[(usize, usize)]| -> Vec<f64> {
        pieces
            .iter()
            .enumerate()
            .map(|(j, &(s, l))| eval.cost(order[j], s, l))
            .collect()
    };
    let key = |c: &[f64]| (c.iter().cloned().fold(0.0, f64::max), c.iter().sum::<f64>());
    let mut current = costs(pieces);
    for _ in 0..MAX_ITERATIONS {
        let (max_cost, _) = key(&current);
        let jmax = (0..k)
            .max_by(|&a, &b| current[a].total_cmp(&current[b]).then(b.cmp(&a)))
            .unwrap();
        let jmin = (0..k)
            .min_by(|&a, &b| current[a].total_cmp(&current[b]).then(a.cmp(&b)))
            .unwrap();
        if jmax == jmin {
            break;
        }
        // The chain in tour order, from its first piece to its last: the shorter way round.
        let up = (jmin + k - jmax) % k; // jmax, jmax+1, ..., jmin
        let down = (jmax + k - jmin) % k; // jmin, jmin+1, ..., jmax
        let (first, steps) = if up <= down { (jmax, up) } else { (jmin, down) };
        let chain: Vec<usize> = (0..=steps).map(|i| (first + i) % k).collect();
        let (a, b) = (chain[0], chain[steps]);
        let total = pieces[a].1 + pieces[b].1;
        let chain_start = pieces[a].0;
        let apply = |trial: &mut Vec<(usize, usize)>, c: usize| {
            let mut start = chain_start;
            for (i, &j) in chain.iter().enumerate() {
                let len = if i == 0 {
                    c
                } else if i == steps {
                    total - c
                } else {
                    pieces[j].1
                };
                trial[j] = (start, len);
                start += len;
            }
        };
        let mut best: Option<((f64, f64), usize)> = None;
        let (mut lo, mut hi) = (0i64, total as i64);
        let mut trial = pieces.to_vec();
        while lo <= hi {
            let mid = ((lo + hi) / 2) as usize;
            apply(&mut trial, mid);
            let c = costs(&trial);
            let candidate = key(&c);
            if best
                .is_none_or(|(b, _)| candidate.0 < b.0 || (candidate.0 == b.0 && candidate.1 < b.1))
            {
                best = Some((candidate, mid));
            }
            match c[a].total_cmp(&c[b]) {
                std::cmp::Ordering::Less => lo = mid as i64 + 1,
                std::cmp::Ordering::Greater => hi = mid as i64 - 1,
                std::cmp::Ordering::Equal => break,
            }
        }
        let Some(((new_max, _), cut)) = best else {
            break;
        };
        if new_max >= max_cost {
            break;
        }
        let mut next = pieces.to_vec();
        apply(&mut next, cut);
        pieces.copy_from_slice(&next);
        current = costs(pieces);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::walk_cost;

    fn open_map(rows: usize, cols: usize) -> FineGrid {
        FineGrid::parse_map(&format!("{}\n", ".".repeat(cols)).repeat(rows), "open.map").unwrap()
    }

    fn check_plan(grid: &FineGrid, plan: &MstcPlan) {
        // Pieces partition the tour.
        let n = plan.tour.len();
        let mut owner = vec![usize::MAX; n];
        for (r, robot) in plan.robots.iter().enumerate() {
            for i in 0..robot.piece_len {
                let idx = (robot.piece_start + i) % n;
                assert_eq!(owner[idx], usize::MAX, "tour cell {idx} in two pieces");
                owner[idx] = r;
            }
        }
        assert!(
            owner.iter().all(|&o| o != usize::MAX),
            "every tour cell in a piece"
        );
        for robot in &plan.robots {
            assert_eq!(robot.path.first(), Some(&robot.depot));
            assert_eq!(robot.path.last(), Some(&robot.depot));
            let cost = walk_cost(grid, &robot.path).expect("adjacent steps over free cells");
            assert!(
                (cost - robot.cost).abs() < 1e-9,
                "recomputed {cost} vs reported {}",
                robot.cost
            );
        }
    }

    #[test]
    fn halving_sizes_differ_by_at_most_one() {
        for n in [10, 97, 400] {
            for k in 1..9 {
                let mut s = Vec::new();
                halving_sizes(n, k, &mut s);
                assert_eq!(s.len(), k);
                assert_eq!(s.iter().sum::<usize>(), n);
                assert!(
                    s.iter().max().unwrap() - s.iter().min().unwrap() <= 1,
                    "{n} {k} {s:?}"
                );
            }
        }
    }

    #[test]
    fn one_robot_is_stc_plus_nothing() {
        let g = open_map(8, 8);
        let p = plan(&g, &[0], Split::Balanced).unwrap();
        assert_eq!(p.tour.len(), 64);
        assert_eq!(p.robots[0].piece_len, 64);
        assert!((p.robots[0].cost - 64.0).abs() < 1e-9);
        check_plan(&g, &p);
    }

    #[test]
    fn balanced_beats_naive_and_non_backtracking_with_clustered_depots() {
        let g = open_map(32, 32);
        let depots: Vec<usize> = [(0, 0), (0, 2), (2, 0), (2, 2)]
            .iter()
            .map(|&(r, c)| g.index(r, c))
            .collect();
        let nb = plan(&g, &depots, Split::NonBacktracking).unwrap();
        let naive = plan(&g, &depots, Split::Naive).unwrap();
        let balanced = plan(&g, &depots, Split::Balanced).unwrap();
        for p in [&nb, &naive, &balanced] {
            check_plan(&g, p);
        }
        assert!(balanced.max_cost() <= naive.max_cost());
        assert!(balanced.max_cost() < nb.max_cost());
        // Four robots on 1024 cells: no robot does much more than a quarter plus transfers.
        assert!(
            balanced.max_cost() < 1024.0 / 4.0 + 64.0,
            "{}",
            balanced.max_cost()
        );
    }

    #[test]
    fn plans_around_obstacles_and_reports_dropped_cells() {
        let map = "..........\n..........\n...@@.....\n...@@.....\n..........\n.........@\n";
        let g = FineGrid::parse_map(map, "o.map").unwrap();
        let p = plan(&g, &[g.index(0, 0), g.index(4, 6)], Split::Balanced).unwrap();
        check_plan(&g, &p);
        // 15 blocks less the two the obstacle touches and the partly blocked corner: 12 blocks, 48 cells of
        // the 55 free ones.
        assert_eq!(p.tour.len(), 48);
        assert_eq!(p.dropped_cells, 7);
        assert!(matches!(
            plan(&g, &[g.index(2, 2)], Split::Naive),
            Err(PlanError::DepotNotInBlock(0))
        ));
    }

    #[test]
    fn disconnected_depots_are_rejected() {
        let g = FineGrid::parse_map("..@..\n..@..\n", "d.map").unwrap();
        assert!(matches!(
            plan(&g, &[g.index(0, 0), g.index(0, 3)], Split::Naive),
            Err(PlanError::DepotNotInBlock(1)) | Err(PlanError::Disconnected { .. })
        ));
    }
}
