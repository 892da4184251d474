//! `tender bench plan`: planning time of Naive and Balanced MSTC* on a 128x128 fine grid with 8 robots.

use std::time::Instant;

use anyhow::Result;
use serde_json::json;

use super::{Column, Report, column};

#[derive(clap::Args)]
pub struct PlanBenchArgs {
    /// Repetitions per planner (the median is printed).
    #[arg(long, default_value_t = 15)]
    repeats: usize,
    /// Print one JSON object (the tables as arrays of rows) instead of markdown.
    #[arg(long)]
    json: bool,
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
    let grid = tender_agents::grid::FineGrid::open(rows, cols, free);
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
    let mut report = Report::new(
        args.json,
        format!(
            "tender bench plan: MSTC* on a 128x128 fine grid (64x64 coarse) with 5 obstacles and 8 robots; median of {} runs",
            args.repeats
        ),
    );
    const COLUMNS: &[Column] = &[
        column("planner", "planner", 0),
        column("median_ms", "median ms", 2),
        column("min_ms", "min ms", 2),
        column("max_cost", "max cost", 1),
        column("sum_cost", "sum cost", 1),
    ];
    report.table("planning", None, COLUMNS);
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
        report.row(&[
            json!(name),
            json!(times[times.len() / 2]),
            json!(times[0]),
            json!(p.max_cost()),
            json!(p.sum_cost()),
        ]);
    }
    report.finish()
}
