//! A* on the navigation grid (`NavGrid::path_to`): on the campus map, for many pairs of cells, its path is
//! a valid walk (free cells, 8-connected, no corner cutting: every step has a `NavGrid::step_cost`) whose
//! cost equals the optimum that a plain Dijkstra search over the same step costs finds, and it finds a
//! path exactly when breadth-first search does.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use tender_agents::nav::{NavGrid, Reached};
use tender_agents::route::{NAV_RESOLUTION, WALL_MARGIN};
use tender_world::{EnergyMode, Scenario, World};

/// The navigation grid of the campus map (cuhksz-2) for a body of 0.35 m.
fn campus_nav() -> NavGrid {
    let mut world = World::new(Scenario::load("cuhksz-2").unwrap(), EnergyMode::Hard);
    world.reset(0);
    NavGrid::new(world.map(), NAV_RESOLUTION, 0.35, WALL_MARGIN)
}

fn free_cells(nav: &NavGrid) -> Vec<usize> {
    (0..nav.grid.len()).filter(|&c| nav.is_free(c)).collect()
}

/// Reference: Dijkstra from `start`, the least cost to `goal`.
fn dijkstra(nav: &NavGrid, start: usize, goal: usize) -> Option<u32> {
    let (cols, rows) = (nav.grid.cols as i64, nav.grid.rows as i64);
    let mut best = vec![u32::MAX; nav.grid.len()];
    let mut open = BinaryHeap::new();
    best[start] = 0;
    open.push(Reverse((0u32, start)));
    while let Some(Reverse((cost, cell))) = open.pop() {
        if cell == goal {
            return Some(cost);
        }
        if cost > best[cell] {
            continue;
        }
        let (c, r) = (cell as i64 % cols, cell as i64 / cols);
        for dr in -1..=1 {
            for dc in -1..=1 {
                let (nc, nr) = (c + dc, r + dr);
                if nc < 0 || nr < 0 || nc >= cols || nr >= rows {
                    continue;
                }
                let next = (nr * cols + nc) as usize;
                if let Some(step) = nav.step_cost(cell, next)
                    && cost + step < best[next]
                {
                    best[next] = cost + step;
                    open.push(Reverse((cost + step, next)));
                }
            }
        }
    }
    None
}

#[test]
fn astar_paths_are_valid_and_as_short_as_dijkstra_on_the_campus() {
    let mut nav = campus_nav();
    let free = free_cells(&nav);
    assert!(free.len() > 1000, "the campus grid has free cells");
    // A fixed spread of pairs (a multiplicative hash of the pair number), some far apart, some close.
    let mut checked = 0;
    for k in 0..60u64 {
        let a = free[(k.wrapping_mul(2_654_435_761) % free.len() as u64) as usize];
        let b = free[((k + 7).wrapping_mul(40_503) % free.len() as u64) as usize];
        let expected = dijkstra(&nav, a, b);
        let bfs = nav.search(a, |c| c == b, usize::MAX);
        let path = nav.path_to(a, b);
        assert_eq!(
            path.is_some(),
            bfs.is_some(),
            "pair {k}: A* and BFS agree on reachability"
        );
        assert_eq!(path.is_some(), expected.is_some(), "pair {k}: reachability");
        let Some(path) = path else { continue };
        assert_eq!((path[0], *path.last().unwrap()), (a, b), "pair {k}: ends");
        let cols = nav.grid.cols as i64;
        for w in path.windows(2) {
            let (c0, r0, c1, r1) = (
                w[0] as i64 % cols,
                w[0] as i64 / cols,
                w[1] as i64 % cols,
                w[1] as i64 / cols,
            );
            assert!(
                (c1 - c0).abs() <= 1 && (r1 - r0).abs() <= 1 && w[0] != w[1],
                "pair {k}: {w:?} are neighbours"
            );
            assert!(nav.is_free(w[1]), "pair {k}: {} is free", w[1]);
            if c1 != c0 && r1 != r0 {
                let corners = [(r0 * cols + c1) as usize, (r1 * cols + c0) as usize];
                assert!(
                    corners.iter().all(|&c| nav.is_free(c)),
                    "pair {k}: {w:?} cuts a corner"
                );
            }
        }
        let cost: u32 = path
            .windows(2)
            .map(|w| {
                nav.step_cost(w[0], w[1])
                    .unwrap_or_else(|| panic!("pair {k}: bad step {w:?}"))
            })
            .sum();
        assert_eq!(Some(cost), expected, "pair {k}: A* cost is the optimum");
        checked += 1;
    }
    assert!(checked > 40, "most pairs are connected ({checked})");
}

/// Reference: A* as it was written with a plain binary heap, a key pushed per improvement and the stale
/// ones skipped when taken (the same octile estimate, in the same thousandths as `NavGrid::step_cost`, and
/// the same ties: the lesser `estimate << 32 | cell` first); its path, start to goal.
fn lazy_astar(nav: &NavGrid, start: usize, goal: usize) -> Option<Vec<usize>> {
    let (cols, rows) = (nav.grid.cols as i64, nav.grid.rows as i64);
    let (goal_col, goal_row) = (goal as i64 % cols, goal as i64 / cols);
    let estimate = |cell: usize| {
        let (dc, dr) = (
            (cell as i64 % cols - goal_col).unsigned_abs(),
            (cell as i64 / cols - goal_row).unsigned_abs(),
        );
        (1000 * (dc.max(dr) - dc.min(dr)) + 1414 * dc.min(dr)) as u32
    };
    let mut best = vec![u32::MAX; nav.grid.len()];
    let mut parent = vec![usize::MAX; nav.grid.len()];
    let mut open = BinaryHeap::new();
    best[start] = 0;
    open.push(Reverse((u64::from(estimate(start)) << 32) | start as u64));
    while let Some(Reverse(key)) = open.pop() {
        let cell = (key & u64::from(u32::MAX)) as usize;
        if key >> 32 != u64::from(best[cell] + estimate(cell)) {
            continue;
        }
        if cell == goal {
            let mut path = vec![goal];
            while let Some(&last) = path.last()
                && parent[last] != usize::MAX
            {
                path.push(parent[last]);
            }
            path.reverse();
            return Some(path);
        }
        let (c, r) = (cell as i64 % cols, cell as i64 / cols);
        for (dc, dr) in tender_world::map::NEIGHBOURS_8 {
            let (nc, nr) = (c + dc, r + dr);
            if nc < 0 || nr < 0 || nc >= cols || nr >= rows {
                continue;
            }
            let next = (nr * cols + nc) as usize;
            if let Some(step) = nav.step_cost(cell, next)
                && best[cell] + step < best[next]
            {
                best[next] = best[cell] + step;
                parent[next] = cell;
                open.push(Reverse(
                    (u64::from(best[next] + estimate(next)) << 32) | next as u64,
                ));
            }
        }
    }
    None
}

/// The open set that lowers keys in place takes cells in the order the heap with stale keys takes its live
/// ones, so the paths are that heap's, cell for cell: on the campus's station grid (where 40% of that
/// heap's keys were stale), for pairs near and far, and again after cells close.
#[test]
fn astar_paths_are_the_paths_of_a_heap_with_stale_keys() {
    let mut world = World::new(Scenario::load("cuhksz-2").unwrap(), EnergyMode::Hard);
    world.reset(0);
    let radius = world.scenario().stations.body_radius;
    let mut nav = NavGrid::new(world.map(), NAV_RESOLUTION, radius, WALL_MARGIN);
    let free = free_cells(&nav);
    let pairs = |k: u64| {
        let a = free[(k.wrapping_mul(2_654_435_761) % free.len() as u64) as usize];
        // Every third pair close by: a few cells along the free list.
        let b = if k.is_multiple_of(3) {
            free[(free.iter().position(|&c| c == a).unwrap() + 40) % free.len()]
        } else {
            free[((k + 7).wrapping_mul(40_503) % free.len() as u64) as usize]
        };
        (a, b)
    };
    let mut long = 0;
    for k in 0..150 {
        let (a, b) = pairs(k);
        let path = nav.path_to(a, b);
        assert_eq!(path, lazy_astar(&nav, a, b), "pair {k}: {a} -> {b}");
        long += usize::from(path.is_some_and(|p| p.len() > 100));
    }
    assert!(long > 30, "many paths cross the campus ({long})");
    // Close a band of cells across the middle rows: the paths go round it.
    let (cols, rows) = (nav.grid.cols, nav.grid.rows);
    for col in cols / 4..cols * 3 / 4 {
        nav.set_free((rows / 2) * cols + col, false);
    }
    for k in 150..200 {
        let (a, b) = pairs(k);
        if nav.is_free(a) && nav.is_free(b) {
            assert_eq!(
                nav.path_to(a, b),
                lazy_astar(&nav, a, b),
                "closed band, pair {k}"
            );
        }
    }
}

/// Reference: the moves out of `cell` from the free cells alone (8-connected, a diagonal only past two
/// free sides), in `NEIGHBOURS_8`'s order.
fn reference_moves(nav: &NavGrid, cell: usize) -> Vec<usize> {
    let (cols, rows) = (nav.grid.cols as i64, nav.grid.rows as i64);
    let (c, r) = (cell as i64 % cols, cell as i64 / cols);
    let free = |c: i64, r: i64| nav.is_free((r * cols + c) as usize);
    tender_world::map::NEIGHBOURS_8
        .iter()
        .filter(|&&(dc, dr)| {
            let (nc, nr) = (c + dc, r + dr);
            nc >= 0
                && nr >= 0
                && nc < cols
                && nr < rows
                && free(nc, nr)
                && (dc == 0 || dr == 0 || (free(nc, r) && free(c, nr)))
        })
        .map(|&(dc, dr)| ((r + dr) * cols + c + dc) as usize)
        .collect()
}

/// Reference: breadth-first search over [`reference_moves`], the path to the first cell popped with `goal`.
fn reference_bfs(nav: &NavGrid, start: usize, goal: usize) -> Option<Vec<usize>> {
    reference_bfs_to(nav, start, |c| c == goal)
}

/// [`reference_bfs`] to the first cell popped that satisfies `goal`.
fn reference_bfs_to(
    nav: &NavGrid,
    start: usize,
    goal: impl Fn(usize) -> bool,
) -> Option<Vec<usize>> {
    let mut parent = vec![usize::MAX; nav.grid.len()];
    let mut queue = std::collections::VecDeque::from([start]);
    parent[start] = start;
    while let Some(cell) = queue.pop_front() {
        if goal(cell) {
            let mut path = vec![cell];
            let mut c = cell;
            while parent[c] != c {
                c = parent[c];
                path.push(c);
            }
            path.reverse();
            return Some(path);
        }
        for next in reference_moves(nav, cell) {
            if parent[next] == usize::MAX {
                parent[next] = cell;
                queue.push_back(next);
            }
        }
    }
    None
}

#[test]
fn the_searches_moves_follow_the_free_cells_as_cells_close_and_open() {
    let mut nav = campus_nav();
    let moves_of = |nav: &NavGrid, cell: usize| {
        let bits = nav.move_bits(cell);
        (0..8)
            .filter(|k| bits & (1 << k) != 0)
            .map(|k| nav.moved(cell, k))
            .collect::<Vec<_>>()
    };
    let check = |nav: &NavGrid| {
        for cell in 0..nav.grid.len() {
            assert_eq!(
                moves_of(nav, cell),
                reference_moves(nav, cell),
                "cell {cell}"
            );
        }
    };
    check(&nav);
    let free = free_cells(&nav);
    // Close every seventh free cell (walls of a maze through the campus), search, then open them again.
    let closed: Vec<usize> = free.iter().copied().step_by(7).collect();
    for &cell in &closed {
        nav.set_free(cell, false);
    }
    check(&nav);
    let open: Vec<usize> = (0..nav.grid.len()).filter(|&c| nav.is_free(c)).collect();
    let mut found = 0;
    for k in 0..40u64 {
        let a = open[(k.wrapping_mul(2_654_435_761) % open.len() as u64) as usize];
        let b = open[((k + 3).wrapping_mul(40_503) % open.len() as u64) as usize];
        let path = nav.search(a, |c| c == b, usize::MAX);
        assert_eq!(path, reference_bfs(&nav, a, b), "pair {k}: {a} -> {b}");
        found += usize::from(path.is_some());
    }
    assert!(found > 10, "only {found} of 40 pairs connected");
    for &cell in &closed {
        nav.set_free(cell, true);
    }
    check(&nav);
}

/// `NavGrid::search_or` finds the path the reference search finds to the nearest goal, and without a goal
/// within reach the path a second reference search to the nearest fallback cell finds; searches one after
/// another start clean (the cells found are cleared), whatever the one before found.
#[test]
fn search_or_finds_the_goal_or_the_fallback_a_second_search_would() {
    let mut nav = campus_nav();
    let free = free_cells(&nav);
    let (mut goals, mut fallbacks) = (0, 0);
    for k in 0..40u64 {
        let start = free[(k.wrapping_mul(2_654_435_761) % free.len() as u64) as usize];
        // Sparse goals (some searches find one near, some far), none at all every third search, and
        // fallbacks denser than goals.
        let modulus = [977, 4093, usize::MAX][k as usize % 3];
        let goal = |c: usize| c % modulus == 11;
        let fallback = |c: usize| c % 613 == 7;
        let found = nav.search_or(start, goal, fallback, usize::MAX);
        let expected = match reference_bfs_to(&nav, start, goal) {
            Some(path) => Some((path, Reached::Goal)),
            None => reference_bfs_to(&nav, start, fallback).map(|path| (path, Reached::Fallback)),
        };
        assert_eq!(found, expected, "search {k} from {start}");
        match found {
            Some((_, Reached::Goal)) => goals += 1,
            Some((_, Reached::Fallback)) => fallbacks += 1,
            None => {}
        }
        assert_eq!(
            nav.search(start, goal, usize::MAX),
            reference_bfs_to(&nav, start, goal)
        );
    }
    assert!(
        goals > 10 && fallbacks > 5,
        "{goals} goals, {fallbacks} fallbacks of 40 searches"
    );
    // A bound on the cells expanded: a goal beyond it is not found.
    let start = free[free.len() / 2];
    let far = reference_bfs_to(&nav, start, |c| c % 4093 == 11).expect("a goal within reach");
    assert!(
        far.len() > 5,
        "the nearest goal is {} cells away",
        far.len()
    );
    assert_eq!(nav.search(start, |c| c % 4093 == 11, far.len() / 2), None);
    assert_eq!(nav.search(start, |c| c % 4093 == 11, usize::MAX), Some(far));
}
