//! `tender train` end to end on a tiny scenario: outputs, resuming, the learned planner, bad checkpoints.

mod common;
use common::{temp_dir, tender};

const TINY: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../trainer/tests/data/tiny-square.toml"
);

fn small_run(out: &str, steps: &str, from: Option<&str>) -> (bool, String, String) {
    let mut args = vec![
        "train",
        "--scenario",
        TINY,
        "--stage",
        "1",
        "--steps",
        steps,
        "--envs",
        "2",
        "--time-horizon",
        "16",
        "--buffer-size",
        "400",
        "--batch-size",
        "128",
        "--eval-every",
        "1",
        "--eval-seeds",
        "1",
        "--out",
        out,
    ];
    if let Some(f) = from {
        args.extend(["--from", f]);
    }
    tender(&args)
}

#[test]
fn train_writes_metrics_curves_and_checkpoints_and_resumes() {
    let dir = temp_dir("train");
    let out = dir.join("run");
    let out_s = out.to_str().unwrap();
    let (ok, stdout, stderr) = small_run(out_s, "1000", None);
    assert!(ok, "train failed: {stdout}\n{stderr}");
    assert!(stdout.contains("agent-steps/s end to end"), "{stdout}");
    for file in [
        "metrics.csv",
        "curves.png",
        "checkpoint.tck",
        "policy.tck",
        "best.tck",
    ] {
        assert!(out.join(file).exists(), "{file} missing");
    }
    let png = std::fs::read(out.join("curves.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let csv = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().collect();
    assert!(rows[0].starts_with("update,agent_steps,"));
    // Chunks of 16 steps x 2 envs x 2 agents = 64 agent steps; an update once more than 400: 448 each.
    assert_eq!(
        rows.len(),
        4,
        "three updates of 448 agent steps reach 1000: {csv}"
    );
    assert!(
        rows[1].starts_with("1,448,") && rows[3].starts_with("3,1344,"),
        "{csv}"
    );

    // Resume the same stage: the step counter and the earlier rows carry on.
    let checkpoint = out.join("checkpoint.tck");
    let (ok, stdout, stderr) = small_run(out_s, "2200", Some(checkpoint.to_str().unwrap()));
    assert!(ok, "resume failed: {stdout}\n{stderr}");
    assert!(stdout.contains("resuming"), "{stdout}");
    let csv = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    let updates: Vec<u64> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(
        updates,
        (1..=updates.len() as u64).collect::<Vec<_>>(),
        "rows continue: {csv}"
    );
    assert_eq!(updates.len(), 5, "{csv}");

    // The trained policy drives `tender run` and `tender eval`.
    let policy = out.join("policy.tck");
    let png = dir.join("learned.png");
    let (ok, stdout, stderr) = tender(&[
        "run",
        "--scenario",
        TINY,
        "--planner",
        "learned",
        "--checkpoint",
        policy.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(ok, "{stdout}\n{stderr}");
    assert!(stdout.contains("planner learned"), "{stdout}");
    assert!(png.exists());
    let (ok, stdout, stderr) = tender(&[
        "eval",
        "--scenarios",
        TINY,
        "--planners",
        "learned,greedy",
        "--seeds",
        "2",
        "--checkpoint",
        policy.to_str().unwrap(),
    ]);
    assert!(ok, "{stdout}\n{stderr}");
    assert!(
        stdout.contains("| learned |") && stdout.contains("| greedy |"),
        "{stdout}"
    );
}

#[test]
fn bad_checkpoints_fail_with_the_file_named() {
    let dir = temp_dir("badckpt");
    let bad = dir.join("bad.tck");
    std::fs::write(
        &bad,
        b"TENDERCK\x01\x00\x00\x00garbage that is not a checkpoint",
    )
    .unwrap();
    let png = dir.join("x.png");
    let (ok, _, stderr) = tender(&[
        "run",
        "--scenario",
        "star",
        "--planner",
        "learned",
        "--checkpoint",
        bad.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(!ok);
    assert!(
        stderr.contains("bad.tck") && stderr.contains("checksum"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    let (ok, _, stderr) = tender(&[
        "run",
        "--planner",
        "greedy",
        "--checkpoint",
        bad.to_str().unwrap(),
    ]);
    assert!(
        !ok && stderr.contains("only for `--planner learned`"),
        "{stderr}"
    );
    let (ok, _, stderr) = tender(&[
        "train",
        "--out",
        dir.join("r").to_str().unwrap(),
        "--from",
        bad.to_str().unwrap(),
        "--steps",
        "10",
    ]);
    assert!(!ok && stderr.contains("bad.tck"), "{stderr}");
    let (ok, _, stderr) = tender(&[
        "train",
        "--out",
        dir.join("r").to_str().unwrap(),
        "--stage",
        "3",
    ]);
    assert!(!ok && stderr.contains("--stage"), "{stderr}");
}

#[test]
fn curves_draws_several_runs_and_names_a_missing_one() {
    let dir = temp_dir("curves");
    let run = dir.join("a");
    std::fs::create_dir_all(&run).unwrap();
    std::fs::write(
        run.join("metrics.csv"),
        "update,agent_steps,eval_t_finish,eval_coverage,mean_return,mean_coverage\n1,100,50,0.5,-1,0.2\n2,200,40,0.7,-0.5,0.4\n",
    )
    .unwrap();
    let out = dir.join("c.png");
    let spec_a = format!("poca={}", run.display());
    let spec_b = format!("again={}", run.display());
    let (ok, stdout, stderr) =
        tender(&["curves", &spec_a, &spec_b, "--out", out.to_str().unwrap()]);
    assert!(ok, "{stdout}{stderr}");
    assert!(std::fs::read(&out).unwrap().starts_with(b"\x89PNG"));
    let (ok, _, stderr) = tender(&["curves", &format!("x={}", dir.join("nope").display())]);
    assert!(!ok && stderr.contains("nope"), "{stderr}");
}

#[test]
fn shipped_star_policy_runs_out_of_the_box_and_a_missing_one_is_named() {
    let dir = temp_dir("shipped");
    let png = dir.join("star.png");
    let (ok, stdout, stderr) = tender(&[
        "run",
        "--scenario",
        "star",
        "--planner",
        "learned",
        "--max-steps",
        "300",
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(ok, "{stdout}\n{stderr}");
    assert!(stdout.contains("planner learned"), "{stdout}");
    let coverage: f64 = stdout
        .split("coverage ")
        .nth(1)
        .and_then(|rest| rest.split('%').next())
        .and_then(|v| v.trim().parse().ok())
        .expect("coverage figure");
    assert!(
        coverage > 10.0,
        "the shipped policy covers something in 30 s: {stdout}"
    );
    let (ok, _, stderr) = tender(&[
        "run",
        "--scenario",
        "cuhksz-1",
        "--planner",
        "learned",
        "--max-steps",
        "10",
    ]);
    assert!(
        !ok && stderr.contains("no shipped policy for scenario `cuhksz-1`"),
        "{stderr}"
    );
}
