//! `tender plan mstc-star`: MSTC* straight on a MovingAI grid map, printed as JSON or as a summary.

use std::path::PathBuf;

use anyhow::{Context, Result};
use tender_agents::grid::FineGrid;
use tender_agents::mstc::{self, Split};

#[derive(clap::Args)]
pub struct MstcStarArgs {
    /// MovingAI `.map` file: rows of `.` (free) and `@` (blocked), one character per fine cell, row 0 on top.
    #[arg(long)]
    map: PathBuf,
    /// Depots `r,c;r,c;...`: the top-left fine cell (even row, even column) of each robot's 2x2 block.
    #[arg(long)]
    depots: String,
    /// Naive-MSTC* (equal cell counts) instead of Balanced-MSTC*.
    #[arg(long)]
    naive: bool,
    /// Print the plan as JSON.
    #[arg(long)]
    json: bool,
}

pub fn mstc_star(args: MstcStarArgs) -> Result<()> {
    let file = args.map.display().to_string();
    let text = std::fs::read_to_string(&args.map)
        .with_context(|| format!("{file}: cannot read the map"))?;
    let grid = FineGrid::parse_map(&text, &file)?;
    let depots = grid.parse_depots(&args.depots)?;
    let split = if args.naive {
        Split::Naive
    } else {
        Split::Balanced
    };
    let plan = mstc::plan(&grid, &depots, split).with_context(|| format!("{file}: no plan"))?;
    let cell = |c: usize| {
        let (r, col) = grid.row_col(c);
        serde_json::json!([r, col])
    };
    if args.json {
        let robots: Vec<serde_json::Value> = plan
            .robots
            .iter()
            .map(|r| {
                serde_json::json!({
                    "depot": cell(r.depot),
                    "path": r.path.iter().map(|&c| cell(c)).collect::<Vec<_>>(),
                    "cost": r.cost,
                })
            })
            .collect();
        let out = serde_json::json!({
            "robots": robots,
            "max_cost": plan.max_cost(),
            "sum_cost": plan.sum_cost(),
        });
        println!("{out}");
    } else {
        println!(
            "{} MSTC* on {file}: {}x{} fine cells, tour of {} cells, {} free cells dropped by the 2x2 rule",
            if args.naive { "Naive" } else { "Balanced" },
            grid.rows,
            grid.cols,
            plan.tour.len(),
            plan.dropped_cells
        );
        for (i, r) in plan.robots.iter().enumerate() {
            let (dr, dc) = grid.row_col(r.depot);
            println!(
                "robot {i}: depot [{dr}, {dc}], {} tour cells, cost {:.3}",
                r.piece_len, r.cost
            );
        }
        println!(
            "max_cost {:.3} | sum_cost {:.3}",
            plan.max_cost(),
            plan.sum_cost()
        );
    }
    Ok(())
}
