//! The two-minute soak: a star cluster (a world-server with two worlds, one agent per role, a recorder)
//! runs while an agent process is SIGKILLed and restarted every few seconds. Episodes keep ending, no
//! process's memory grows after warm-up, and the shared-memory files are back to their count once the
//! dead processes are cleaned up. (Alone in its test binary: the shared-memory files are counted for the
//! whole machine, and the tests of one binary run in parallel.)

use std::time::Duration;

mod common;
use common::{finish, json, spawn};

#[test]
fn a_two_minute_soak_with_random_kills_passes() {
    let out = common::temp_dir("soak");
    let child = spawn(&[
        "soak",
        "--minutes",
        "2",
        "--kill-every",
        "6",
        "--worlds",
        "2",
        "--sample-every",
        "2",
        "--out",
        out.to_str().expect("a UTF-8 path"),
        "--json",
    ]);
    let (ok, stdout, stderr) = finish(child, Duration::from_secs(200));
    assert!(ok, "{stdout}{stderr}");
    let summary = json(&stdout);
    assert_eq!(summary["failures"], serde_json::json!([]), "{stdout}");
    assert!(summary["kills"].as_u64().unwrap() >= 10, "{stdout}");
    assert!(
        summary["episodes_finished"].as_u64().unwrap() > 0,
        "{stdout}"
    );
    assert!(summary["recordings"].as_u64().unwrap() > 0, "{stdout}");
    let shm = &summary["shm_files"];
    assert!(shm["end"].as_u64() <= shm["start"].as_u64(), "{stdout}");
    let restarts: u64 = summary["memory"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| m["process"].as_str().unwrap().ends_with("-agent"))
        .map(|m| m["restarts"].as_u64().unwrap())
        .sum();
    assert_eq!(restarts, summary["kills"].as_u64().unwrap(), "{stdout}");
    let samples = std::fs::read_to_string(out.join("soak-samples.csv")).unwrap();
    let mut lines = samples.lines();
    assert_eq!(
        lines.next(),
        Some("seconds,process,pid,rss_kib,anon_kib,file_kib,shmem_kib,shm_files")
    );
    // Every sample's parts add up to its resident total (the kernel's own accounting of VmRSS).
    let mut rows = 0;
    for line in lines {
        let f: Vec<u64> = line
            .split(',')
            .skip(3)
            .map(|v| v.parse().unwrap())
            .collect();
        assert_eq!(f[0], f[1] + f[2] + f[3], "{line}");
        rows += 1;
    }
    assert!(rows > 10, "{samples}");
}
