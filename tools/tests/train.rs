//! `tender train` end to end on a tiny scenario: outputs, resuming, the learned planner, bad checkpoints.

mod common;
use common::{temp_dir, tender};

const TINY: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../trainer/tests/data/tiny-square.toml"
);

fn small_run(out: &str, steps: &str, from: Option<&str>) -> (bool, String, String) {
    match from {
        Some(f) => small_run_with(out, steps, &["--from", f]),
        None => small_run_with(out, steps, &[]),
    }
}

/// A stage-1 run on the tiny square, small enough for a test, with `extra` flags.
fn small_run_with(out: &str, steps: &str, extra: &[&str]) -> (bool, String, String) {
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
    args.extend_from_slice(extra);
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
fn sigterm_stops_training_with_a_checkpoint_that_resumes() {
    let dir = temp_dir("train-sigterm");
    let out = dir.join("run");
    let out_s = out.to_str().unwrap();
    // A run far longer than the test, evaluated only at update 1000: any checkpoint comes from the stop.
    let mut args = vec![
        "train",
        "--scenario",
        TINY,
        "--stage",
        "1",
        "--steps",
        "10000000",
        "--envs",
        "2",
        "--time-horizon",
        "16",
        "--buffer-size",
        "400",
        "--batch-size",
        "128",
        "--eval-every",
        "1000",
        "--eval-seeds",
        "1",
        "--out",
        out_s,
    ];
    let log = std::fs::File::create(dir.join("train.log")).unwrap();
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_tender"))
        .args(&args)
        .stdout(log.try_clone().unwrap())
        .stderr(log)
        .spawn()
        .unwrap();
    let csv = out.join("metrics.csv");
    let start = std::time::Instant::now();
    while std::fs::read_to_string(&csv).map_or(0, |t| t.lines().count()) < 3 {
        assert!(start.elapsed().as_secs() < 120, "no two updates in 120 s");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    assert!(
        !out.join("checkpoint.tck").exists(),
        "no checkpoint before the stop"
    );
    let status = std::process::Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let code = child.wait().unwrap().code();
    let log = std::fs::read_to_string(dir.join("train.log")).unwrap();
    assert_eq!(code, Some(130), "{log}");
    assert!(log.contains("stopped by a signal at"), "{log}");
    let saved = tender_trainer::Checkpoint::read(&out.join("checkpoint.tck")).unwrap();
    assert!(
        !out.join("best.tck").exists(),
        "an unevaluated state is not the best"
    );
    // The checkpoint is the state after the last update in metrics.csv.
    let text = std::fs::read_to_string(&csv).unwrap();
    let last = text.lines().last().unwrap().to_string();
    let cells: Vec<&str> = last.split(',').collect();
    assert_eq!(cells[0], saved.header.updates.to_string(), "{text}");
    assert_eq!(cells[1], saved.header.agent_steps.to_string(), "{text}");
    // The same command (with a budget two updates further) resumes there.
    let further = (saved.header.agent_steps + 2 * 448).to_string();
    args[6] = &further;
    let checkpoint = out.join("checkpoint.tck");
    args.extend(["--from", checkpoint.to_str().unwrap()]);
    let (ok, stdout, stderr) = tender(&args);
    assert!(ok, "{stdout}\n{stderr}");
    assert!(
        stdout.contains(&format!("at {} agent decisions", saved.header.agent_steps)),
        "{stdout}"
    );
    let rows = std::fs::read_to_string(&csv).unwrap().lines().count() - 1;
    assert_eq!(rows as u64, saved.header.updates + 2, "every update once");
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
    // A scenario without a shipped policy (every built-in test case has one).
    let (ok, _, stderr) = tender(&[
        "run",
        "--scenario",
        TINY,
        "--planner",
        "learned",
        "--max-steps",
        "10",
    ]);
    assert!(
        !ok && stderr.contains("no shipped policy for scenario `tiny-square`"),
        "{stderr}"
    );
}

/// A two-stage config on the tiny square, small enough for a test.
fn tiny_config(dir: &std::path::Path, extra_hyper: &str, extra_top: &str) -> std::path::PathBuf {
    let path = dir.join("tiny.toml");
    let text = format!(
        r#"scenario = "{TINY}"
seed = 3
eval_every = 1
eval_seeds = 1
{extra_top}
[hyperparameters]
envs = 2
time_horizon = 16
buffer_size = 400
batch_size = 128
decision_period = 3
stall_decisions = 20
{extra_hyper}
[reward]
time = -0.002

[[stages]]
name = "first"
team = "single"
steps = 500

[[stages]]
name = "second"
team = "full"
steps = 500
[stages.hyperparameters]
gamma = 0.998
mark_uncovered = true
[stages.workers]
energy_capacity = 42.0
"#
    );
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn a_config_runs_every_stage_in_turn_records_its_settings_and_resumes() {
    let dir = temp_dir("config");
    let config = tiny_config(&dir, "", "");
    let out = dir.join("run");
    let args = [
        "train",
        "--config",
        config.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    let (ok, stdout, stderr) = tender(&args);
    assert!(ok, "{stdout}\n{stderr}");
    assert!(out.join("config.toml").exists());
    for stage in ["first", "second"] {
        for file in ["metrics.csv", "best.tck", "checkpoint.tck", "config.toml"] {
            assert!(
                out.join(stage).join(file).exists(),
                "{stage}/{file} missing"
            );
        }
    }
    assert!(
        stdout.contains("from") && stdout.contains("first/best-training.tck"),
        "stage two starts from stage one's best policy: {stdout}"
    );
    // The resolved copy holds the file's values, the stage's own and the reward override.
    let second = std::fs::read_to_string(out.join("second/config.toml")).unwrap();
    for line in [
        "gamma = 0.998",
        "decision_period = 3",
        "stall_decisions = 20",
        "time = -0.002",
        "seed = 3",
        "team = \"full\"",
        "energy_capacity = 42.0",
        "mark_uncovered = true",
    ] {
        assert!(second.contains(line), "`{line}` missing from:\n{second}");
    }
    let first = std::fs::read_to_string(out.join("first/config.toml")).unwrap();
    assert!(first.contains("gamma = 0.99\n"), "{first}");
    assert!(!first.contains("energy_capacity"), "{first}");
    // Checkpoints record the decision period, so the learned planner acts with it.
    let header = tender_trainer::Checkpoint::read(&out.join("second/best.tck"))
        .unwrap()
        .header;
    assert_eq!(header.stage, 2);
    assert_eq!(header.acting().decision_period, 3);
    // ... and the observation it was trained with (stage two's own setting, not stage one's).
    assert!(header.acting().observation.mark_uncovered);
    let first_header = tender_trainer::Checkpoint::read(&out.join("first/best.tck"))
        .unwrap()
        .header;
    assert!(!first_header.acting().observation.mark_uncovered);
    // The same command again: both stages are done and skipped.
    let (ok, stdout, stderr) = tender(&args);
    assert!(ok, "{stdout}\n{stderr}");
    assert_eq!(stdout.matches("nothing to do").count(), 2, "{stdout}");
    // More steps for stage 2 only: it resumes from its own checkpoint.
    let mut more = args.to_vec();
    more.extend(["--stage", "2", "--steps", "1400"]);
    let (ok, stdout, stderr) = tender(&more);
    assert!(ok, "{stdout}\n{stderr}");
    assert!(
        stdout.contains("resuming") && !stdout.contains("`first`"),
        "{stdout}"
    );
}

#[test]
fn bad_configs_name_the_file_the_key_and_the_value() {
    let dir = temp_dir("badconfig");
    let out = dir.join("run");
    let out = out.to_str().unwrap();
    let cases: [(&str, &str, &[&str]); 7] = [
        (
            "gama = 0.9",
            "",
            &["tiny.toml", "hyperparameters.gama", "0.9", "known:"],
        ),
        (
            "gamma = 1.5",
            "",
            &["tiny.toml", "hyperparameters.gamma", "1.5", "(0, 1]"],
        ),
        (
            "num_epoch = \"five\"",
            "",
            &["tiny.toml", "hyperparameters.num_epoch", "five"],
        ),
        (
            "coverage_goals = [0.97, 0.9]",
            "",
            &["tiny.toml", "coverage_goals", "0.97", "rising"],
        ),
        (
            "",
            "evaluate_often = true",
            &["tiny.toml", "evaluate_often"],
        ),
        ("max_steps = 5", "", &["tiny.toml", "max_steps", "steps"]),
        (
            "imitation_expert = \"gredy\"",
            "",
            &["tiny.toml", "imitation_expert", "gredy", "greedy"],
        ),
    ];
    for (hyper, top, expected) in cases {
        let config = tiny_config(&dir, hyper, top);
        let (ok, stdout, stderr) =
            tender(&["train", "--config", config.to_str().unwrap(), "--out", out]);
        assert!(!ok, "{hyper}{top} was accepted: {stdout}");
        assert!(!stderr.contains("panicked"), "{stderr}");
        for needle in expected {
            assert!(
                stderr.contains(needle),
                "`{needle}` missing for {hyper}{top}: {stderr}"
            );
        }
    }
    let config = tiny_config(&dir, "", "");
    let config = config.to_str().unwrap();
    let flag_cases: [(&[&str], &[&str]); 4] = [
        (&["--set", "reward.tme=-1"], &["tme", "tiny.toml"]),
        (&["--set", "gamma"], &["key=value"]),
        (
            &["--set", "action_mapping=tanh"],
            &["action_mapping", "tanh"],
        ),
        (&["--stage", "3"], &["--stage 3", "2 stages"]),
    ];
    for (flags, expected) in flag_cases {
        let mut args = vec!["train", "--config", config, "--out", out];
        args.extend_from_slice(flags);
        let (ok, _, stderr) = tender(&args);
        assert!(!ok, "{flags:?} was accepted");
        for needle in expected {
            assert!(
                stderr.contains(needle),
                "`{needle}` missing for {flags:?}: {stderr}"
            );
        }
    }
    // A stage's [workers] overrides: validated as the scenario would be; the team is not one of them.
    let base = std::fs::read_to_string(tiny_config(&dir, "", "")).unwrap();
    for (over, expected) in [
        (
            "energy_capacity = -1.0",
            &["workers.energy_capacity", "-1"][..],
        ),
        ("count = 3", &["workers.count", "team"][..]),
        ("battery = 3.0", &["battery"][..]),
    ] {
        let text = base.replace("energy_capacity = 42.0", over);
        let path = dir.join("workers.toml");
        std::fs::write(&path, text).unwrap();
        let (ok, _, stderr) = tender(&["train", "--config", path.to_str().unwrap(), "--out", out]);
        assert!(!ok, "{over} was accepted");
        assert!(!stderr.contains("panicked"), "{stderr}");
        for needle in expected {
            assert!(
                stderr.contains(needle),
                "`{needle}` missing for {over}: {stderr}"
            );
        }
    }
    let missing = dir.join("nope.toml");
    let (ok, _, stderr) = tender(&["train", "--config", missing.to_str().unwrap(), "--out", out]);
    assert!(!ok && stderr.contains("nope.toml"), "{stderr}");
}

#[test]
fn every_config_key_is_documented_and_the_shipped_configs_load() {
    let doc = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../docs/training-config.md"
    ))
    .unwrap();
    let defaults = tender_trainer::Hyperparameters::default();
    let table = serde_json::to_value(&defaults).unwrap();
    for key in table.as_object().unwrap().keys() {
        if key == "max_steps" {
            continue;
        }
        assert!(
            doc.contains(&format!("| `{key}` |")),
            "hyperparameter `{key}` is not documented"
        );
    }
    for key in [
        "scenario",
        "seed",
        "eval_every",
        "eval_seeds",
        "name",
        "team",
        "steps",
        "centralized",
        "start_from",
        "cover_per_m2",
        "cover_form",
        "cover_floor",
        "finish",
        "collision",
        "time",
        "energy",
        "energy_form",
        "dock",
        "rendezvous",
        "[stages.workers]",
    ] {
        assert!(
            doc.contains(&format!("| `{key}` |")),
            "key `{key}` is not documented"
        );
    }
    // The shipped configs, and the experiment configs that docs/learning.md's runs used.
    let root = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."));
    let dir = temp_dir("shippedconfigs");
    let files: Vec<std::path::PathBuf> = ["configs", "tools/experiments"]
        .iter()
        .flat_map(|folder| std::fs::read_dir(root.join(folder)).unwrap())
        .map(|entry| entry.unwrap().path())
        .filter(|path| path.extension().is_some_and(|e| e == "toml"))
        .collect();
    assert!(files.len() >= 5, "{files:?}");
    for path in files {
        // --stage 99 fails after the whole file has been read and checked, before anything trains.
        let (ok, _, stderr) = tender(&[
            "train",
            "--config",
            path.to_str().unwrap(),
            "--out",
            dir.to_str().unwrap(),
            "--stage",
            "99",
        ]);
        assert!(
            !ok && stderr.contains("--stage 99"),
            "{}: {stderr}",
            path.display()
        );
    }
}

/// `--keep-policies` keeps one policy per evaluation; `tender select` ranks them on episodes of its own,
/// copies the best, writes one CSV row per policy, and names a bad file or an empty folder.
#[test]
fn kept_policies_are_ranked_by_select_and_the_best_is_copied() {
    let dir = temp_dir("select");
    let out = dir.join("run");
    let out_s = out.to_str().unwrap();
    let (ok, stdout, stderr) = small_run_with(out_s, "1200", &["--keep-policies"]);
    assert!(ok, "{stdout}{stderr}");
    let metrics = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    let evaluations = metrics.lines().skip(1).count();
    let mut kept: Vec<_> = std::fs::read_dir(out.join("policies"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    kept.sort();
    assert_eq!(
        kept.len(),
        evaluations,
        "one policy per evaluation: {kept:?}"
    );
    assert!(evaluations >= 2, "{metrics}");
    // The names are the decisions trained, zero-padded: name order is training order.
    let steps: Vec<u64> = kept
        .iter()
        .map(|p| p.file_stem().unwrap().to_str().unwrap().parse().unwrap())
        .collect();
    assert!(steps.windows(2).all(|w| w[0] < w[1]), "{steps:?}");
    let last = std::fs::read(kept.last().unwrap()).unwrap();
    assert_eq!(
        last,
        std::fs::read(out.join("policy.tck")).unwrap(),
        "the last kept is the last policy"
    );

    let best = dir.join("selected.tck");
    let csv = dir.join("select.csv");
    let kept_dir = out.join("policies");
    let select_kept = |extra: &[&str]| {
        let mut args = vec![
            "select",
            kept_dir.to_str().unwrap(),
            "--scenario",
            TINY,
            "--seeds",
            "2",
        ];
        args.extend_from_slice(extra);
        tender(&args)
    };
    let (ok, stdout, stderr) = select_kept(&[
        "--out",
        best.to_str().unwrap(),
        "--csv",
        csv.to_str().unwrap(),
    ]);
    assert!(ok, "{stdout}{stderr}");
    assert!(stdout.contains("world seeds 2000..2001"), "{stdout}");
    let rows = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(rows.lines().count(), kept.len() + 1, "{rows}");
    let picked = std::fs::read(&best).unwrap();
    assert!(
        kept.iter().any(|p| std::fs::read(p).unwrap() == picked),
        "the copy is one of the kept policies"
    );
    // The winner has the lowest score: its row is the table's first.
    let first_row = stdout.lines().find(|l| l.starts_with("| 1 |")).unwrap();
    let winner = stdout.lines().find(|l| l.starts_with("best: ")).unwrap();
    let winner_path = winner["best: ".len()..].split(" -> ").next().unwrap();
    assert!(first_row.contains(winner_path), "{stdout}");

    // The same policies with the mop-up after them: every policy still ranked, the rule in the header.
    let (ok, stdout, stderr) = select_kept(&["--planner", "learned+mop-up:30:5"]);
    assert!(ok, "{stdout}{stderr}");
    assert!(stdout.contains("as `learned+mop-up:30:5`"), "{stdout}");
    assert_eq!(
        stdout.lines().filter(|l| l.starts_with("| ")).count(),
        kept.len() + 1,
        "a header and one row per policy: {stdout}"
    );
    let (ok, _, stderr) = tender(&["select", kept[0].to_str().unwrap(), "--planner", "greedy"]);
    assert!(
        !ok && stderr.contains("--planner") && stderr.contains("greedy"),
        "{stderr}"
    );

    // Bad input: a file that is no checkpoint, an empty folder.
    let junk = dir.join("junk.tck");
    std::fs::write(&junk, b"not a checkpoint").unwrap();
    let (ok, _, stderr) = tender(&["select", junk.to_str().unwrap(), "--seeds", "1"]);
    assert!(!ok && stderr.contains("junk.tck"), "{stderr}");
    // A policy of a scenario that is not a test case, without --scenario: named, with the way out.
    let (ok, _, stderr) = tender(&["select", kept[0].to_str().unwrap()]);
    assert!(
        !ok && stderr.contains("tiny-square") && stderr.contains("--scenario"),
        "{stderr}"
    );
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let (ok, _, stderr) = tender(&["select", empty.to_str().unwrap()]);
    assert!(!ok && stderr.contains("no .tck policy files"), "{stderr}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_stage_adds_the_middle_scale_to_a_policy_trained_without_it_and_never_drops_it() {
    let dir = temp_dir("middle-scale");
    // Stage one with the paper's observation.
    let paper = tiny_config(&dir, "", "");
    let out = dir.join("paper");
    let (ok, stdout, stderr) = tender(&[
        "train",
        "--config",
        paper.to_str().unwrap(),
        "--stage",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{stdout}\n{stderr}");
    let first = out.join("first/best.tck");
    // Stage two with the middle scale, from it: widened, and recorded in the new checkpoints.
    let wide_dir = dir.join("wide");
    std::fs::create_dir_all(&wide_dir).unwrap();
    let wide = tiny_config(&wide_dir, "middle_scale = true", "");
    let wide_out = dir.join("wide-run");
    let (ok, stdout, stderr) = tender(&[
        "train",
        "--config",
        wide.to_str().unwrap(),
        "--stage",
        "2",
        "--from",
        first.to_str().unwrap(),
        "--out",
        wide_out.to_str().unwrap(),
    ]);
    assert!(ok, "{stdout}\n{stderr}");
    assert!(stdout.contains("zero weights"), "{stdout}");
    let checkpoint = tender_trainer::Checkpoint::read(&wide_out.join("second/best.tck")).unwrap();
    assert!(checkpoint.header.acting().observation.middle_scale);
    tender_trainer::LearnedPlanner::from_loaded(&checkpoint).expect("the planner loads it");
    // Back to the paper's observation from it: refused, naming the file and the setting.
    let (ok, stdout, stderr) = tender(&[
        "train",
        "--config",
        paper.to_str().unwrap(),
        "--stage",
        "2",
        "--from",
        wide_out.join("second/best.tck").to_str().unwrap(),
        "--out",
        dir.join("back").to_str().unwrap(),
    ]);
    assert!(!ok, "{stdout}");
    assert!(
        stderr.contains("best.tck") && stderr.contains("middle_scale = true"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}
