//! The `tender` binary as a user runs it: results, pictures, and clear errors with a non-zero exit.

mod common;
use common::{json, temp_dir, tender};

#[test]
fn run_star_prints_t_finish_and_writes_a_png() {
    let dir = temp_dir("run");
    let png = dir.join("star.png");
    let (ok, stdout, stderr) = tender(&[
        "run",
        "--scenario",
        "star",
        "--planner",
        "greedy",
        "--seed",
        "0",
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("coverage 100.00%"), "{stdout}");
    let t: f32 = stdout
        .split("T_finish ")
        .nth(1)
        .and_then(|rest| rest.split(' ').next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no T_finish in {stdout}"));
    assert!(t > 0.0);
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    // No temporary file is left beside it.
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .collect();
    assert_eq!(leftovers.len(), 1, "{leftovers:?}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn bad_scenario_file_is_named_with_key_and_value() {
    let dir = temp_dir("bad");
    let path = dir.join("bad.toml");
    let good = include_str!("../../scenarios/star.toml");
    std::fs::write(
        &path,
        good.replace("cover_radius = 4.0", "cover_radius = -1.0"),
    )
    .unwrap();
    let png = dir.join("x.png");
    let (ok, _, stderr) = tender(&[
        "run",
        "--scenario",
        path.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(!ok);
    assert!(
        stderr.contains("bad.toml")
            && stderr.contains("workers.cover_radius")
            && stderr.contains("-1"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!png.exists(), "no picture for a failed run");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn bad_flags_fail_clearly() {
    let (ok, _, stderr) = tender(&["run", "--planner", "nope"]);
    assert!(
        !ok && stderr.contains("nope") && stderr.contains("greedy"),
        "{stderr}"
    );
    let (ok, _, stderr) = tender(&["run", "--scenario", "nowhere"]);
    assert!(!ok && stderr.contains("nowhere"), "{stderr}");
    let (ok, _, stderr) = tender(&["run", "--seed", "minus-one"]);
    assert!(!ok && stderr.contains("--seed"), "{stderr}");
    let (ok, _, stderr) = tender(&["run", "--out", "picture.jpg"]);
    assert!(!ok && stderr.contains("picture.jpg"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn bench_world_prints_figures() {
    let (ok, stdout, stderr) = tender(&[
        "bench",
        "world",
        "--seconds",
        "0.05",
        "--worlds",
        "4",
        "--scenarios",
        "star",
        "--json",
    ]);
    assert!(ok, "{stderr}");
    let rows = json(&stdout)["tables"]["rates"]
        .as_array()
        .cloned()
        .unwrap();
    assert_eq!(rows.len(), 4, "{stdout}");
    for row in rows {
        assert_eq!(row["scenario"], "star", "{row}");
        assert!(
            row["agent_steps_per_second"].as_f64().unwrap() > 0.0,
            "{row}"
        );
    }
    // The recording table: a file was written and the recorder's calls were timed.
    let recording = &json(&stdout)["tables"]["recording"];
    assert_eq!(recording[0]["scenario"], "star", "{stdout}");
    assert!(
        recording[0]["bytes_per_step"].as_f64().unwrap() > 10.0,
        "{stdout}"
    );
    assert!(
        recording[0]["calling_thread_us_per_step"].as_f64().unwrap() > 0.0,
        "{stdout}"
    );
}

#[test]
fn plan_mstc_star_prints_json_with_consistent_costs() {
    let dir = temp_dir("plan");
    let map = dir.join("t.map");
    std::fs::write(
        &map,
        "........\n........\n..@@....\n..@@....\n........\n........\n",
    )
    .unwrap();
    let (ok, stdout, stderr) = tender(&[
        "plan",
        "mstc-star",
        "--map",
        map.to_str().unwrap(),
        "--depots",
        "0,0;4,6",
        "--json",
    ]);
    assert!(ok, "{stderr}");
    let json: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    let robots = json["robots"].as_array().unwrap();
    assert_eq!(robots.len(), 2);
    let mut max: f64 = 0.0;
    let mut visited = std::collections::HashSet::new();
    for (robot, depot) in robots.iter().zip([[0, 0], [4, 6]]) {
        assert_eq!(robot["depot"], serde_json::json!(depot));
        let path: Vec<(i64, i64)> = robot["path"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| (p[0].as_i64().unwrap(), p[1].as_i64().unwrap()))
            .collect();
        assert_eq!(path.first(), Some(&(depot[0], depot[1])));
        assert_eq!(path.last(), path.first());
        let mut cost = 0.0;
        for w in path.windows(2) {
            let (dr, dc) = ((w[0].0 - w[1].0).abs(), (w[0].1 - w[1].1).abs());
            cost += match (dr, dc) {
                (0, 1) | (1, 0) => 1.0,
                (1, 1) => std::f64::consts::SQRT_2,
                other => panic!("not a neighbour step: {other:?}"),
            };
        }
        visited.extend(path);
        assert!((cost - robot["cost"].as_f64().unwrap()).abs() < 1e-9);
        max = max.max(cost);
    }
    assert!((json["max_cost"].as_f64().unwrap() - max).abs() < 1e-9);
    // Every cell of every free 2x2 block (all but the obstacle's four blocks' cells) is visited.
    assert_eq!(visited.len(), 48 - 4);
    for (args, needle) in [
        (vec!["--depots", "0,1"], "even row"),
        (vec!["--depots", "2,2"], "not entirely free"),
        (vec!["--depots", "0,0;0,0"], "duplicate"),
    ] {
        let mut all = vec!["plan", "mstc-star", "--map", map.to_str().unwrap()];
        all.extend(args);
        let (ok, _, stderr) = tender(&all);
        assert!(!ok && stderr.contains(needle), "{stderr}");
    }
    std::fs::write(&map, "..x.\n").unwrap();
    let (ok, _, stderr) = tender(&[
        "plan",
        "mstc-star",
        "--map",
        map.to_str().unwrap(),
        "--depots",
        "0,0",
    ]);
    assert!(
        !ok && stderr.contains("t.map") && stderr.contains("`x`"),
        "{stderr}"
    );
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn eval_prints_a_table_and_writes_the_csv() {
    let dir = temp_dir("eval");
    let csv = dir.join("runs.csv");
    let eval = |extra: &[&str]| {
        let mut args = vec![
            "eval",
            "--scenarios",
            "star",
            "--planners",
            "greedy,static-mstc",
            "--seeds",
            "2",
        ];
        args.extend_from_slice(extra);
        tender(&args)
    };
    let (ok, stdout, stderr) = eval(&["--csv", csv.to_str().unwrap()]);
    assert!(ok, "{stderr}");
    let rows: Vec<&str> = stdout
        .lines()
        .filter(|l| l.starts_with("| star |"))
        .collect();
    assert_eq!(rows.len(), 2, "{stdout}");
    assert!(
        rows.iter()
            .all(|r| r.contains("2/2") && r.contains("100.00")),
        "{stdout}"
    );
    let text = std::fs::read_to_string(&csv).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(
        lines[0],
        "scenario,planner,seed,t_finish,coverage,collisions,waits,recharges,outcome,stranded"
    );
    assert_eq!(lines.len(), 5);
    for line in &lines[1..] {
        let fields: Vec<&str> = line.split(',').collect();
        assert_eq!(fields.len(), 10);
        assert!(fields[3].parse::<f64>().unwrap() > 0.0);
        assert_eq!(fields[8], "finished");
        fields[9].parse::<usize>().unwrap();
    }
    // The same evaluation as JSON: one row per planner, every run, and the same figures as the CSV.
    let (ok, stdout, stderr) = eval(&["--json"]);
    assert!(ok, "{stderr}");
    let value = json(&stdout);
    let rows = value["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2, "{stdout}");
    assert!(
        rows.iter()
            .all(|r| r["finished"] == 2 && r["episodes"] == 2 && r["coverage_percent"] == 100.0),
        "{stdout}"
    );
    let runs = value["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 4, "{stdout}");
    let csv_t_finish: Vec<String> = lines[1..]
        .iter()
        .map(|l| l.split(',').nth(3).unwrap().to_string())
        .collect();
    let json_t_finish: Vec<String> = runs
        .iter()
        .map(|r| format!("{:.1}", r["t_finish"].as_f64().unwrap()))
        .collect();
    assert_eq!(csv_t_finish, json_t_finish);
    let (ok, _, stderr) = tender(&["eval", "--planners", "nope"]);
    assert!(!ok && stderr.contains("nope"), "{stderr}");
    // Tuning seeds apart from the test seeds, and a mop-up rule after a planner.
    let (ok, _, stderr) = tender(&[
        "eval",
        "--scenarios",
        "star",
        "--planners",
        "greedy+mop-up:30:5",
        "--seeds",
        "2",
        "--first-seed",
        "2000",
        "--csv",
        csv.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    let text = std::fs::read_to_string(&csv).unwrap();
    let seeds: Vec<&str> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(2).unwrap())
        .collect();
    assert_eq!(seeds, ["2000", "2001"], "{text}");
    assert!(
        text.lines()
            .skip(1)
            .all(|l| l.contains("greedy+mop-up:30:5")),
        "{text}"
    );
    let (ok, _, stderr) = tender(&["eval", "--planners", "greedy+mop-up:0:5"]);
    assert!(!ok && stderr.contains("+mop-up:0:5"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn gen_writes_a_scenario_that_runs_and_names_bad_kinds() {
    let dir = temp_dir("gen");
    let file = dir.join("rooms.toml");
    let png = dir.join("rooms.png");
    let (ok, stdout, stderr) = tender(&[
        "gen",
        "--kind",
        "rooms",
        "--seed",
        "4",
        "--out",
        file.to_str().unwrap(),
        "--png",
        png.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("gen-rooms-small-4"), "{stdout}");
    let text = std::fs::read_to_string(&file).unwrap();
    assert!(text.starts_with("# Generated by `tender gen --kind rooms --size small --seed 4`"));
    assert!(std::fs::metadata(&png).unwrap().len() > 1000);
    // The same seed writes the same file.
    let again = dir.join("again.toml");
    let (ok, _, stderr) = tender(&[
        "gen",
        "--kind",
        "rooms",
        "--seed",
        "4",
        "--out",
        again.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    assert_eq!(std::fs::read_to_string(&again).unwrap(), text);
    // The file is a scenario like any other.
    let (ok, stdout, stderr) = tender(&[
        "run",
        "--scenario",
        file.to_str().unwrap(),
        "--json",
        "--max-steps",
        "200",
    ]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("\"scenario\""), "{stdout}");
    let (ok, _, stderr) = tender(&["gen", "--kind", "castle", "--out", again.to_str().unwrap()]);
    assert!(!ok);
    assert!(
        stderr.contains("castle") && stderr.contains("rooms, lanes, ring, field, random"),
        "{stderr}"
    );
}

#[test]
fn eval_generated_prints_the_suite_summary_and_marks_stalls() {
    let dir = temp_dir("eval-generated");
    let csv = dir.join("suite.csv");
    let (ok, stdout, stderr) = tender(&[
        "eval",
        "--generated",
        "2",
        "--seeds",
        "1",
        "--planners",
        "greedy",
        "--csv",
        csv.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    assert!(
        stdout.contains("| gen-rooms-small-0 | greedy |"),
        "{stdout}"
    );
    assert!(
        stdout.contains("| gen-lanes-small-0 | greedy |"),
        "{stdout}"
    );
    let summary = stdout
        .lines()
        .find(|l| l.starts_with("| greedy | 2 |"))
        .unwrap_or_else(|| panic!("no summary row: {stdout}"));
    // | planner | runs | finished | mean ratio | infeasible | stalled | out of time | ...: every run has
    // one of the four outcomes, and the CSV's outcome column agrees with the counts.
    let cells: Vec<&str> = summary.split('|').map(str::trim).collect();
    let count = |i: usize| -> usize { cells[i].parse().unwrap() };
    let (finished, infeasible, stalled, out_of_time) = (count(3), count(5), count(6), count(7));
    assert_eq!(
        finished + infeasible + stalled + out_of_time,
        2,
        "{summary}"
    );
    let text = std::fs::read_to_string(&csv).unwrap();
    let in_csv = |outcome: &str| {
        text.lines()
            .skip(1)
            .filter(|l| l.split(',').nth(8) == Some(outcome))
            .count()
    };
    assert_eq!(in_csv("finished"), finished, "{text}");
    assert_eq!(in_csv("infeasible"), infeasible, "{text}");
    assert_eq!(in_csv("stalled"), stalled, "{text}");
    assert_eq!(in_csv("out_of_time"), out_of_time, "{text}");
    // The stranded workers' column: "runs (workers)", the workers summed from the CSV's last column.
    let stranded: usize = text
        .lines()
        .skip(1)
        .map(|l| l.rsplit(',').next().unwrap().parse::<usize>().unwrap())
        .sum();
    assert!(cells[10].ends_with(&format!("({stranded})")), "{summary}");
    // Every run that ended as infeasible has its stated reason under the table.
    if infeasible > 0 {
        assert!(
            stdout.contains("Infeasible, as the planners stated:")
                && stdout.contains("- greedy on "),
            "{stdout}"
        );
    }
    // A generated suite and named scenarios do not mix.
    let (ok, _, stderr) = tender(&["eval", "--generated", "2", "--scenarios", "star"]);
    assert!(!ok);
    assert!(
        stderr.contains("--generated") || stderr.contains("--scenarios"),
        "{stderr}"
    );
}

#[test]
fn bench_planners_times_each_planner_on_generated_fields() {
    let (ok, stdout, stderr) = tender(&[
        "bench",
        "planners",
        "--seconds",
        "2",
        "--sizes",
        "small",
        "--planners",
        "greedy,static-mstc",
        "--json",
    ]);
    assert!(ok, "{stderr}");
    let value = json(&stdout);
    let rows = value["tables"]["planners"].as_array().unwrap();
    assert_eq!(rows.len(), 2, "{stdout}");
    for row in rows {
        assert_eq!(row["field"], "small");
        assert!(row["steps_per_second"].as_f64().unwrap() > 0.0, "{row}");
        assert!(row["reset_ms"].as_f64().unwrap() >= 0.0, "{row}");
        assert!(row["coverage_percent"].as_f64().unwrap() > 0.0, "{row}");
    }
    let (ok, _, stderr) = tender(&["bench", "planners", "--sizes", "huge"]);
    assert!(!ok);
    assert!(
        stderr.contains("huge") && stderr.contains("small, medium, large"),
        "{stderr}"
    );
}

/// `tender run` of star with greedy for `steps` steps, its picture at `out`, with `extra` flags; must succeed.
fn run_star_greedy(steps: u32, out: &std::path::Path, extra: &[&str]) {
    let steps = steps.to_string();
    let mut args = vec![
        "run",
        "--scenario",
        "star",
        "--planner",
        "greedy",
        "--max-steps",
        &steps,
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend(extra);
    let (ok, stdout, stderr) = tender(&args);
    assert!(ok, "{stdout}\n{stderr}");
}

#[test]
fn run_draws_what_an_agent_observes_with_the_middle_scale_as_a_fourth_panel() {
    let dir = temp_dir("observation");
    let draw = |extra: &[&str], name: &str| {
        let png = dir.join(name);
        let mut args = vec!["--observation", png.to_str().unwrap()];
        args.extend(extra);
        run_star_greedy(50, &dir.join("run.png"), &args);
        tiny_skia::Pixmap::load_png(&png).unwrap()
    };
    // Six pixels per observation pixel and 8-pixel gaps: three 30-pixel communication panels are the
    // widest row; the perception row (20 pixels) sits on top.
    let paper = draw(&[], "paper.png");
    assert_eq!(
        (paper.width(), paper.height()),
        (8 + 3 * 188, 8 + 128 + 188)
    );
    let middle = draw(&["--middle-scale"], "middle.png");
    assert_eq!(middle.width(), 8 + 4 * 188, "a fourth communication panel");
    // Most of star is uncovered after 5 s: the middle-scale panel is largely white.
    let (left, top) = (8 + 3 * 188, 8 + 128);
    let white = (0..180u32)
        .flat_map(|y| (0..180u32).map(move |x| (x, y)))
        .filter(|&(x, y)| {
            let p = middle.pixel(left + x, top + y).unwrap();
            p.red() == 255 && p.green() == 255
        })
        .count();
    assert!(white > 180 * 180 / 5, "{white} white pixels");
    // A station's observation has three perception and three communication channels.
    let station = draw(&["--observe-agent", "2"], "station.png");
    assert_eq!(station.width(), 8 + 3 * 188);
    // An agent the scenario does not have is named.
    let (ok, _, stderr) = tender(&[
        "run",
        "--scenario",
        "star",
        "--max-steps",
        "5",
        "--out",
        dir.join("x.png").to_str().unwrap(),
        "--observation",
        dir.join("y.png").to_str().unwrap(),
        "--observe-agent",
        "7",
    ]);
    assert!(!ok);
    assert!(
        stderr.contains("--observe-agent 7") && stderr.contains("3 agents"),
        "{stderr}"
    );
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn run_draws_only_the_trails_from_trails_from_on() {
    let dir = temp_dir("trails-from");
    // Pixels in the first worker's trail colour (`render::worker_colour(0)`).
    let trail_pixels = |extra: &[&str], name: &str| {
        let png = dir.join(name);
        run_star_greedy(400, &png, extra);
        let picture = tiny_skia::Pixmap::load_png(&png).unwrap();
        picture
            .pixels()
            .iter()
            .filter(|p| (p.red(), p.green(), p.blue()) == (31, 90, 200))
            .count()
    };
    // The worker's disc has the trail's colour too: a run whose trails start at its last step draws the
    // disc alone.
    let disc = trail_pixels(&["--trails-from", "40"], "disc.png");
    let whole = trail_pixels(&[], "whole.png") - disc;
    let late = trail_pixels(&["--trails-from", "30"], "late.png") - disc;
    assert!(whole > 100, "the worker's trail is drawn: {whole} pixels");
    assert!(
        late > 0 && late < whole / 2,
        "the last 10 s of 40 draw less trail: {late} of {whole} pixels"
    );
    // Trails from after the run's end: none either.
    assert_eq!(trail_pixels(&["--trails-from", "1000"], "after.png"), disc);
    let (ok, _, stderr) = tender(&[
        "run",
        "--max-steps",
        "5",
        "--trails-from=-3",
        "--out",
        dir.join("x.png").to_str().unwrap(),
    ]);
    assert!(!ok);
    assert!(stderr.contains("--trails-from -3"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn run_writes_a_trace_of_every_agent() {
    let dir = temp_dir("run-trace");
    let (png, csv) = (dir.join("star.png"), dir.join("trace.csv"));
    let (ok, _, stderr) = tender(&[
        "run",
        "--scenario",
        "star",
        "--planner",
        "static-mstc",
        "--out",
        png.to_str().unwrap(),
        "--trace",
        csv.to_str().unwrap(),
        "--trace-every",
        "20",
    ]);
    assert!(ok, "{stderr}");
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header[0], "step");
    assert!(header.contains(&"next_x") && header.contains(&"charge"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert!(rows.iter().all(|r| r.len() == header.len()));
    // Star: two workers and a station, a row each every 20 steps, from step 0.
    assert!(rows.len() >= 3 * 10, "{}", rows.len());
    assert_eq!(rows.len() % 3, 0);
    assert!(rows.iter().all(|r| r[0].parse::<u32>().unwrap() % 20 == 0));
    let coverage: Vec<f64> = rows.iter().map(|r| r[2].parse().unwrap()).collect();
    assert!(coverage.windows(2).all(|w| w[1] >= w[0]));
    // A worker following its route has a next point; the static station has none.
    assert!(rows.iter().any(|r| r[4] == "worker" && !r[13].is_empty()));
    assert!(rows.iter().all(|r| r[4] != "station" || r[13].is_empty()));
    let (ok, _, stderr) = tender(&[
        "run",
        "--trace",
        csv.to_str().unwrap(),
        "--trace-every",
        "0",
    ]);
    assert!(!ok && stderr.contains("--trace-every 0"), "{stderr}");
}
