//! `tender bench plan`: planning time of Naive and Balanced MSTC* on a 128x128 fine grid with 8 robots.

use std::time::Instant;

use anyhow::Result;

#[derive(clap::Args)]
pub struct PlanBenchArgs {
    /// Repetitions per planner (the median is printed).
    #[arg(long, default_value_t = 15)]
    repeats: usize,
}

/// A 128x128 fine grid with a few rectangular obstacles (deterministic), and 8 depots spread over it.
fn bench_grid() -> (tender_agents::grid::FineGrid, Vec<usize>) {
    let (rows, cols) = (128, 128);
    let mut free = vec![true; rows * cols];
    for &(r0, c0, h, w) in &[
        (20, 20, 10, 30),
        (60, 10, 24, 8),
        (50, 70, 8, 40),
        (90, 40, 20, 20),
        (10, 90, 30, 6),
    ] {
        for r in r0..r0 + h {
            for c in c0..c0 + w {
                free[r * cols + c] = false;
            }
        }
    }
    let grid = tender_agents::grid::FineGrid { rows, cols, free };
    let depots = [
        (0, 0),
        (0, 64),
        (0, 126),
        (40, 100),
        (80, 0),
        (126, 0),
        (126, 64),
        (126, 126),
    ]
    .iter()
    .map(|&(r, c)| grid.index(r, c))
    .collect();
    (grid, depots)
}

pub fn run(args: PlanBenchArgs) -> Result<()> {
    use tender_agents::mstc::{Split, plan};
    let (grid, depots) = bench_grid();
    println!(
        "tender bench plan: MSTC* on a 128x128 fine grid (64x64 coarse) with 5 obstacles and 8 robots; median of {} runs",
        args.repeats
    );
    println!();
    println!("| planner | median ms | min ms | max cost | sum cost |");
    println!("|---|---|---|---|---|");
    for (name, split) in [
        ("MSTC-NB", Split::NonBacktracking),
        ("Naive-MSTC*", Split::Naive),
        ("Balanced-MSTC*", Split::Balanced),
    ] {
        let mut times = Vec::new();
        let mut last = None;
        for _ in 0..args.repeats.max(1) {
            let t = Instant::now();
            let p = plan(&grid, &depots, split)?;
            times.push(t.elapsed().as_secs_f64() * 1e3);
            last = Some(p);
        }
        times.sort_by(f64::total_cmp);
        let p = last.expect("at least one run");
        println!(
            "| {name} | {:.2} | {:.2} | {:.1} | {:.1} |",
            times[times.len() / 2],
            times[0],
            p.max_cost(),
            p.sum_cost()
        );
    }
    Ok(())
}
