//! The two-minute soak with training (`tender soak --training`): besides the star cluster of `soak.rs`, a
//! learner and two rollout workers train on a second cluster while agents and rollout workers are SIGKILLed
//! and restarted, and every fifth kill is the learner's (restarted from its checkpoint). Training goes on,
//! no chunk is ever rejected (a killed worker leaves no partial chunk), and no process's memory grows after
//! warm-up. (A test binary of its own: the shared-memory files are counted for the whole machine.)

use std::time::Duration;

mod common;
use common::{finish, json, spawn};

#[test]
fn a_two_minute_soak_with_training_and_random_kills_passes() {
    let out = common::temp_dir("soak-training");
    let child = spawn(&[
        "soak",
        "--training",
        "--minutes",
        "2",
        "--kill-every",
        "8",
        "--worlds",
        "2",
        "--sample-every",
        "2",
        "--out",
        out.to_str().expect("a UTF-8 path"),
        "--json",
    ]);
    let (ok, stdout, stderr) = finish(child, Duration::from_secs(240));
    assert!(ok, "{stdout}{stderr}");
    let summary = json(&stdout);
    assert_eq!(summary["failures"], serde_json::json!([]), "{stdout}");
    let training = &summary["training"];
    assert!(training["learner_kills"].as_u64().unwrap() >= 1, "{stdout}");
    assert!(
        training["decisions_trained"].as_u64().unwrap() > 0,
        "{stdout}"
    );
    assert!(
        training["chunks_accepted"].as_u64().unwrap() > 0,
        "{stdout}"
    );
    assert_eq!(training["chunks_rejected"].as_u64(), Some(0), "{stdout}");
    let memory = summary["memory"].as_array().unwrap();
    let restarts = |prefix: &str| -> u64 {
        memory
            .iter()
            .filter(|m| m["process"].as_str().unwrap().starts_with(prefix))
            .map(|m| m["restarts"].as_u64().unwrap())
            .sum()
    };
    // Every kill restarted the process it hit: an agent, a rollout worker or the learner.
    assert_eq!(
        restarts("worker-agent")
            + restarts("station-agent")
            + restarts("rollout-")
            + restarts("learner"),
        summary["kills"].as_u64().unwrap(),
        "{stdout}"
    );
    assert!(
        summary["episodes_finished"].as_u64().unwrap() > 0,
        "{stdout}"
    );
    let shm = &summary["shm_files"];
    assert!(shm["end"].as_u64() <= shm["start"].as_u64(), "{stdout}");
}
