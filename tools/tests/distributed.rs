//! Distributed training as real processes (`tender train --rollout-workers`, `tender learner`, `tender
//! rollout`): a learner with two rollout workers improves on the tiny square; a rollout worker killed with
//! SIGKILL is replaced and training goes on with no partial chunk; a killed learner resumes from its
//! checkpoint and the workers follow; damaged chunks are refused and counted; `tender cluster status`
//! lists the learner and its workers; a rollout worker attached to a world-server feeds the learner; a
//! learner refuses an imitation expert (in-process only).

use std::path::Path;
use std::process::Command;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use tender_runtime::training::{RolloutPorts, SendOutcome};
use tender_tools::distributed::{RunDescription, chunk_header, write_chunk};
use tender_trainer::checkpoint::Checkpoint;
use tender_trainer::planner::{Acting, evaluate_actors};
use tender_trainer::poca::{Chunk, Networks, Rollout, Team, collect_chunk};
use tender_world::Scenario;

mod common;
use common::{finish, json, spawn, temp_dir, tender};

/// These tests each keep both cores busy; one at a time keeps their timing honest.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

const TINY: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../trainer/tests/data/tiny-square.toml"
);

fn cluster(name: &str) -> String {
    format!("test-dist-{name}-{}", std::process::id())
}

/// Training flags for the tiny square: the learning test's settings (`trainer/tests/learning.rs`).
fn tiny_flags<'a>(out: &'a str, steps: &'a str) -> Vec<&'a str> {
    vec![
        "--scenario",
        TINY,
        "--stage",
        "2",
        "--out",
        out,
        "--steps",
        steps,
        "--envs",
        "8",
        "--time-horizon",
        "32",
        "--buffer-size",
        "1000",
        "--batch-size",
        "256",
        "--learning-rate",
        "0.001",
        "--no-curiosity",
        "--eval-every",
        "4",
        "--eval-seeds",
        "2",
        "--seed",
        "3",
    ]
}

fn chunk_counts(out: &Path) -> serde_json::Value {
    let path = out.join("chunks.json");
    json(&std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display())))
}

fn mean_coverage(actors: &[tender_trainer::nets::Actor; 2], scenario: &Scenario) -> f64 {
    let hyper = tender_trainer::poca::Hyperparameters::default();
    let seeds: Vec<u64> = (0..4).collect();
    let outcomes = evaluate_actors(actors, Acting::of(&hyper), scenario, &seeds);
    outcomes.iter().map(|o| o.coverage).sum::<f64>() / outcomes.len() as f64
}

/// Waits until `done` holds (or panics after `limit`, naming `what`).
fn wait_until(limit: Duration, what: &str, mut done: impl FnMut() -> bool) {
    let start = Instant::now();
    while !done() {
        assert!(start.elapsed() < limit, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The pid of the process whose command line (arguments joined by spaces) starts with `prefix`'s words
/// after the program name, e.g. `rollout --cluster NAME --id 1`.
fn pid_of(prefix: &str) -> Option<u32> {
    for entry in std::fs::read_dir("/proc").ok()?.flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(cmdline) = std::fs::read(entry.path().join("cmdline")) else {
            continue;
        };
        let args: Vec<String> = cmdline
            .split(|&b| b == 0)
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        let line = args.get(1..).unwrap_or_default().join(" ");
        if line.starts_with(&format!("{prefix} ")) || line == prefix {
            return Some(pid);
        }
    }
    None
}

#[test]
fn a_learner_with_two_rollout_workers_improves_on_the_tiny_square() {
    let _serial = serial();
    let dir = temp_dir("dist-learn");
    let out = dir.join("run");
    let out_s = out.display().to_string();
    let name = cluster("learn");
    let mut args = vec!["train", "--rollout-workers", "2", "--cluster", &name];
    args.extend(tiny_flags(&out_s, "24000"));
    let (ok, stdout, stderr) = tender(&args);
    assert!(ok, "{stdout}{stderr}");
    assert!(stdout.contains("starting 2 rollout worker(s)"), "{stdout}");

    let counts = chunk_counts(&out);
    assert_eq!(counts["rejected"], 0, "{counts}");
    assert_eq!(counts["foreign"], 0, "{counts}");
    for id in ["0", "1"] {
        let accepted = counts["per_rollout"][id]["accepted"].as_u64().unwrap_or(0);
        assert!(
            accepted > 5,
            "worker {id} contributed {accepted} chunks: {counts}"
        );
    }
    // Both workers are served in turn, so their shares are close.
    let (a, b) = (
        counts["per_rollout"]["0"]["accepted"].as_f64().unwrap(),
        counts["per_rollout"]["1"]["accepted"].as_f64().unwrap(),
    );
    assert!((a - b).abs() <= 0.2 * a.max(b), "unbalanced: {counts}");

    // The trained actors cover clearly more than the same networks did at the start.
    let scenario = Scenario::load(TINY).unwrap();
    let before = mean_coverage(&Networks::new(3).actors, &scenario);
    let mut nets = Networks::new(0);
    Checkpoint::read(&out.join("policy.tck"))
        .unwrap()
        .load_networks(&mut nets)
        .unwrap();
    let after = mean_coverage(&nets.actors, &scenario);
    println!("coverage before {before:.3}, after {after:.3}");
    // (A looser bar than the in-process test's: chunks arrive in a different order on every run, so the
    // result varies: measured 0.023 -> 0.067 and 0.023 -> 0.128 on two runs.)
    assert!(
        after > before + 0.03 && after > 2.0 * before,
        "no learning: coverage {before:.3} -> {after:.3}"
    );

    // The cluster status lists the learner and both workers (stopped now, with their counts).
    let (ok, status, stderr) = tender(&["cluster", "status", "--name", &name, "--json"]);
    assert!(ok, "{status}{stderr}");
    let status = json(&status);
    assert_eq!(status["state"], "stopped", "{status}");
    let roles: Vec<&str> = status["processes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["role"].as_str().unwrap())
        .collect();
    assert_eq!(roles, ["learner", "rollout-0", "rollout-1"], "{status}");
    assert!(status["processes"][1]["chunks"].as_u64().unwrap() > 0);
    // The workers exited on the learner's shutdown: none is left.
    assert_eq!(pid_of(&format!("rollout --cluster {name}")), None);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_killed_rollout_worker_is_replaced_and_training_goes_on() {
    let _serial = serial();
    let dir = temp_dir("dist-kill-worker");
    let out = dir.join("run");
    let out_s = out.display().to_string();
    let name = cluster("kill-worker");
    let mut args = vec!["train", "--rollout-workers", "2", "--cluster", &name];
    args.extend(tiny_flags(&out_s, "24000"));
    let learner = spawn(&args);
    // Kill worker 1 once training is under way (an update has happened), mid-chunk or mid-send.
    wait_until(Duration::from_secs(120), "the first update", || {
        out.join("chunks.json").exists()
    });
    let victim = pid_of(&format!("rollout --cluster {name} --id 1")).expect("worker 1 runs");
    Command::new("kill")
        .args(["-9", &victim.to_string()])
        .status()
        .unwrap();
    let (ok, stdout, stderr) = finish(learner, Duration::from_secs(300));
    assert!(ok, "{stdout}{stderr}");
    assert!(
        stderr.contains("rollout worker 1 exited")
            && stdout.contains("rollout workers restarted: 1"),
        "{stdout}{stderr}"
    );
    let counts = chunk_counts(&out);
    // Nothing partial reached the update: every chunk the learner saw was whole and well formed.
    assert_eq!(counts["rejected"], 0, "{counts}");
    assert!(counts["accepted"].as_u64().unwrap() > 10, "{counts}");
    // The replacement (a new process) contributed after the kill.
    let pid = counts["per_rollout"]["1"]["pid"].as_u64().unwrap();
    assert_ne!(pid, victim as u64, "{counts}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_killed_learner_resumes_from_its_checkpoint_and_the_workers_follow() {
    let _serial = serial();
    let dir = temp_dir("dist-kill-learner");
    let out = dir.join("run");
    let out_s = out.display().to_string();
    let name = cluster("kill-learner");
    let worker = spawn(&[
        "rollout",
        "--cluster",
        &name,
        "--id",
        "0",
        "--idle-exit",
        "60",
    ]);
    let mut args = vec!["learner", "--cluster", &name];
    args.extend(tiny_flags(&out_s, "30000"));
    let learner = spawn(&args);
    wait_until(Duration::from_secs(120), "a checkpoint", || {
        out.join("checkpoint.tck").exists()
    });
    let mut learner = learner;
    learner.kill().unwrap();
    learner.wait().unwrap();
    let saved = Checkpoint::read(&out.join("checkpoint.tck")).unwrap();
    assert!(saved.header.updates >= 4, "{:?}", saved.header.updates);

    // The same command with --from the checkpoint: it resumes, the waiting worker joins its new run.
    let checkpoint = out.join("checkpoint.tck").display().to_string();
    let mut args = vec!["learner", "--cluster", &name, "--from", &checkpoint];
    args.extend(tiny_flags(&out_s, "30000"));
    let (ok, stdout, stderr) = tender(&args);
    assert!(ok, "{stdout}{stderr}");
    assert!(stdout.contains("resuming"), "{stdout}");
    let (ok, stdout, stderr) = finish(worker, Duration::from_secs(30));
    assert!(
        ok,
        "the worker ends on the learner's shutdown: {stdout}{stderr}"
    );
    assert!(stdout.contains("in 2 learner runs"), "{stdout}");
    // The metrics continue from the checkpoint's update, every update once.
    let metrics = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    let updates: Vec<u64> = metrics
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    let expected: Vec<u64> = (1..=updates.len() as u64).collect();
    assert_eq!(updates, expected, "{metrics}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn damaged_chunks_are_refused_and_counted() {
    let _serial = serial();
    let dir = temp_dir("dist-bad");
    let out = dir.join("run");
    let out_s = out.display().to_string();
    let name = cluster("bad");
    let mut args = vec!["learner", "--cluster", &name];
    args.extend(tiny_flags(&out_s, "6000"));
    let learner = spawn(&args);

    // A hand-made worker (id 5): four damaged copies of a real chunk of the learner's run.
    let ports = RolloutPorts::open(&name, 5).unwrap();
    let mut run = None;
    wait_until(Duration::from_secs(30), "the learner's run", || {
        run = run.take().or(ports.newest_run().unwrap());
        run.is_some()
    });
    let run = run.unwrap();
    let description = RunDescription::from_json(&run.description).unwrap();
    let scenario = description.scenario().unwrap();
    let team = Team::of(&scenario);
    let mut hyper = description.hyperparameters.clone();
    hyper.envs = 2;
    let mut rollout = Rollout::new(&scenario, &hyper, 77);
    let mut chunk = Chunk::default();
    collect_chunk(&mut rollout, &Networks::new(9).actors, &hyper, &mut chunk);
    let header = chunk_header(&chunk, team, run.learner_run, 0, 5, 0);
    let mut payload = vec![0.0; header.payload_len().unwrap()];
    write_chunk(&chunk, header.split_mut(&mut payload).unwrap());
    let send = |header, payload: &[f32]| {
        wait_until(Duration::from_secs(30), "room at the learner", || {
            ports.send_unchecked(header, payload).unwrap() == SendOutcome::Delivered
        });
    };
    let mut nan = payload.clone();
    nan[3] = f32::NAN;
    send(header, &nan);
    let mut old = header;
    old.protocol_version = tender_runtime::PROTOCOL_VERSION + 1;
    send(old, &payload);
    send(header, &payload[..payload.len() - 1]);
    let mut other_team = header;
    other_team.workers += 1;
    let other_len = other_team.payload_len().unwrap();
    send(other_team, &vec![0.0; other_len]);
    // A chunk of another learner run is dropped as foreign, not trained on.
    let mut foreign = header;
    foreign.learner_run ^= 1;
    send(foreign, &payload);
    drop(ports);

    // A real worker lets the learner finish.
    let worker = spawn(&[
        "rollout",
        "--cluster",
        &name,
        "--id",
        "0",
        "--idle-exit",
        "60",
    ]);
    let (ok, stdout, stderr) = finish(learner, Duration::from_secs(300));
    assert!(ok, "{stdout}{stderr}");
    let _ = finish(worker, Duration::from_secs(30));
    let counts = chunk_counts(&out);
    assert_eq!(counts["rejected"], 4, "{counts}");
    assert_eq!(counts["foreign"], 1, "{counts}");
    assert!(
        counts["per_rollout"]["5"].is_null(),
        "nothing of worker 5 was accepted: {counts}"
    );
    assert!(stderr.contains("rejected a chunk"), "{stderr}");
    assert!(stdout.contains("4 rejected"), "{stdout}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_rollout_worker_attached_to_a_world_server_feeds_the_learner() {
    let _serial = serial();
    let dir = temp_dir("dist-attach");
    let out = dir.join("run");
    let out_s = out.display().to_string();
    let (name, server_name) = (cluster("attach"), cluster("attach-server"));
    let mut args = vec!["learner", "--cluster", &name];
    args.extend(tiny_flags(&out_s, "3000"));
    let learner = spawn(&args);
    // The world-server's own episodes (4 worlds, soft energy as in training) are the training data.
    let server = spawn(&[
        "world-server",
        "--cluster",
        &server_name,
        "--scenario",
        TINY,
        "--worlds",
        "4",
        "--energy",
        "soft",
        "--episodes",
        "1000000",
        "--action-timeout",
        "5000",
        "--no-observations",
        "--json",
    ]);
    let rollout = spawn(&[
        "rollout",
        "--cluster",
        &name,
        "--attach",
        &server_name,
        "--id",
        "0",
    ]);
    let (ok, stdout, stderr) = finish(learner, Duration::from_secs(600));
    assert!(ok, "{stdout}{stderr}");
    // The learner's last weights stop the attached worker.
    let (rollout_ok, rollout_out, rollout_err) = finish(rollout, Duration::from_secs(30));
    assert!(rollout_ok, "{rollout_out}{rollout_err}");
    // (The world-server runs on without agents; dropping it kills it.)
    drop(server);

    let counts = chunk_counts(&out);
    assert_eq!(counts["rejected"], 0, "{counts}");
    let accepted = counts["per_rollout"]["0"]["accepted"].as_u64().unwrap_or(0);
    // 3,000 agent decisions in chunks of 32 decisions x 4 worlds x 2 agents.
    assert!(accepted >= 3000 / (32 * 4 * 2), "{counts}");
    // It drove the server's team alone: no row was cut for someone else's actions, and every state
    // followed the one before (the server waited for its answers).
    assert!(
        rollout_out.contains(
            "0 rows cut for another process's actions, 0 for a state that could not be re-stepped"
        ),
        "{rollout_out}"
    );
    // Episodes of the server ended inside recorded rows (150 steps each on the tiny square).
    let ended: u64 = rollout_out
        .split(" episodes ended")
        .next()
        .and_then(|head| head.rsplit(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    assert!(ended >= 4, "{rollout_out}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_learner_refuses_an_imitation_expert() {
    // The expert's labels are computed by an in-process rollout only; rollout workers do not send them.
    let dir = temp_dir("dist-imitation");
    let out = dir.join("run");
    let name = cluster("imitation");
    let (ok, stdout, stderr) = tender(&[
        "learner",
        "--cluster",
        &name,
        "--scenario",
        TINY,
        "--set",
        "imitation_expert=greedy",
        "--steps",
        "100",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!ok, "{stdout}");
    assert!(
        stderr.contains("imitation_expert") && stderr.contains("in-process"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}
