//! The local cluster as real processes: a world-server with agent processes finishes star exactly like the
//! single-process run; an agent killed with SIGKILL mid-episode is replaced and the misses are counted; a
//! second cluster name sees nothing of the first; a killed world-server's leftovers do not stop a new one.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::tender;

fn spawn(args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_tender"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn tender")
}

fn finish(child: Child, limit: Duration) -> (bool, String, String) {
    let start = Instant::now();
    let mut child = child;
    loop {
        if let Some(_status) = child.try_wait().unwrap() {
            break;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn cluster(name: &str) -> String {
    format!("test-{name}-{}", std::process::id())
}

fn world_server(cluster: &str, scenario: &str, action_timeout_ms: &str) -> Child {
    spawn(&[
        "world-server",
        "--cluster",
        cluster,
        "--scenario",
        scenario,
        "--action-timeout",
        action_timeout_ms,
    ])
}

fn agents(cluster: &str, planner: &str) -> Vec<Child> {
    ["worker", "station"]
        .iter()
        .map(|role| {
            spawn(&[
                "agent",
                "--role",
                role,
                "--planner",
                planner,
                "--cluster",
                cluster,
                "--idle-exit",
                "20",
            ])
        })
        .collect()
}

fn t_finish(text: &str) -> String {
    let rest = &text[text
        .find("T_finish ")
        .unwrap_or_else(|| panic!("no T_finish in {text}"))
        + 9..];
    rest[..rest.find(" |").unwrap()].to_string()
}

#[test]
fn cross_process_episode_equals_the_single_process_run() {
    // `learned` without --checkpoint: the agents load star's shipped policy, as `tender run` does.
    for planner in ["greedy", "static-mstc", "learned"] {
        let name = cluster(&format!("same-{planner}"));
        let server = world_server(&name, "star", "5000");
        let agents = agents(&name, planner);
        let (ok, stdout, stderr) = finish(server, Duration::from_secs(120));
        for a in agents {
            let (agent_ok, _, agent_err) = finish(a, Duration::from_secs(30));
            assert!(agent_ok, "{agent_err}");
        }
        assert!(ok, "{stderr}");
        assert!(stdout.contains("misses per agent [0, 0, 0]"), "{stdout}");
        let (ok, single, stderr) = tender(&[
            "run",
            "--scenario",
            "star",
            "--planner",
            planner,
            "--seed",
            "0",
            "--out",
            std::env::temp_dir()
                .join(format!("{name}.png"))
                .to_str()
                .unwrap(),
        ]);
        assert!(ok, "{stderr}");
        assert_eq!(
            t_finish(&stdout),
            t_finish(&single),
            "{planner}: {stdout} vs {single}"
        );
    }
}

#[test]
fn sigkilled_agent_is_replaced_and_its_misses_are_counted() {
    let name = cluster("kill");
    let server = world_server(&name, "corridor", "20");
    let mut agents = agents(&name, "greedy");
    std::thread::sleep(Duration::from_millis(1500));
    // SIGKILL the worker agent: no chance to clean up.
    agents[0].kill().unwrap();
    agents[0].wait().unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let replacement = spawn(&[
        "agent",
        "--role",
        "worker",
        "--planner",
        "greedy",
        "--cluster",
        &name,
        "--idle-exit",
        "20",
    ]);
    let (ok, stdout, stderr) = finish(server, Duration::from_secs(240));
    assert!(ok, "{stderr}");
    let line = stdout
        .lines()
        .find(|l| l.starts_with("episode:"))
        .unwrap_or_else(|| panic!("{stdout}"));
    let misses: Vec<u64> = line[line.find('[').unwrap() + 1..line.find(']').unwrap()]
        .split(", ")
        .map(|v| v.parse().unwrap())
        .collect();
    assert_eq!(misses.len(), 4);
    assert!(
        misses[..3].iter().all(|&m| m >= 10),
        "workers missed while no agent drove them: {line}"
    );
    assert!(
        misses[3] < misses[0],
        "the station agent kept answering: {line}"
    );
    assert!(
        line.contains("coverage 100.00%"),
        "the replacement finished the job: {line}"
    );
    let (ok, _, stderr) = finish(replacement, Duration::from_secs(30));
    assert!(ok, "{stderr}");
    let (ok, _, stderr) = finish(agents.pop().unwrap(), Duration::from_secs(30));
    assert!(ok, "{stderr}");
}

#[test]
fn another_cluster_name_sees_nothing() {
    let a = cluster("a");
    let b = cluster("b");
    let server = world_server(&a, "star", "5000");
    let lonely = spawn(&[
        "agent",
        "--role",
        "worker",
        "--cluster",
        &b,
        "--idle-exit",
        "1.5",
    ]);
    let (ok, _, stderr) = finish(lonely, Duration::from_secs(30));
    assert!(!ok && stderr.contains("no world-server"), "{stderr}");
    let agents = agents(&a, "greedy");
    let (ok, stdout, stderr) = finish(server, Duration::from_secs(120));
    assert!(
        ok && stdout.contains("coverage 100.00%"),
        "{stdout}{stderr}"
    );
    for agent in agents {
        finish(agent, Duration::from_secs(30));
    }
}

#[test]
fn a_killed_world_server_leaves_nothing_that_stops_the_next_one() {
    let name = cluster("stale");
    let mut first = world_server(&name, "corridor", "5000");
    let agents_first = agents(&name, "greedy");
    std::thread::sleep(Duration::from_millis(1200));
    first.kill().unwrap();
    first.wait().unwrap();
    for mut agent in agents_first {
        agent.kill().unwrap();
        agent.wait().unwrap();
    }
    let second = world_server(&name, "star", "5000");
    let agents = agents(&name, "greedy");
    let (ok, stdout, stderr) = finish(second, Duration::from_secs(120));
    assert!(
        ok && stdout.contains("misses per agent [0, 0, 0]"),
        "{stdout}{stderr}"
    );
    for agent in agents {
        finish(agent, Duration::from_secs(30));
    }
}

#[test]
fn a_live_recording_of_a_cluster_replays_and_verifies() {
    let name = cluster("record");
    let dir = common::temp_dir("live-record");
    let file = dir.join("live.mcap");
    let server = world_server(&name, "star", "5000");
    let recorder = spawn(&[
        "record",
        "--cluster",
        &name,
        "--out",
        file.to_str().unwrap(),
        "--idle-exit",
        "20",
    ]);
    std::thread::sleep(Duration::from_millis(300));
    let agents = agents(&name, "greedy");
    let (ok, served, stderr) = finish(server, Duration::from_secs(120));
    assert!(ok, "{stderr}");
    let (ok, recorded, stderr) = finish(recorder, Duration::from_secs(60));
    assert!(ok, "{stderr}");
    for agent in agents {
        finish(agent, Duration::from_secs(30));
    }
    let (ok, replayed, stderr) = tender(&["replay", file.to_str().unwrap(), "--verify"]);
    assert!(ok && replayed.contains("verify: OK"), "{replayed}{stderr}");
    if recorded.contains("(episode finished)") {
        assert_eq!(
            t_finish(&recorded),
            t_finish(&served),
            "{recorded} vs {served}"
        );
    } else {
        // On a loaded machine the recorder may fall behind; it must then say so and stop cleanly.
        assert!(recorded.contains("(gap)"), "{recorded}");
    }
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn cluster_up_supervises_restarts_a_killed_agent_and_goes_down() {
    let name = cluster("up");
    let up = spawn(&[
        "cluster",
        "up",
        "--name",
        &name,
        "--scenario",
        "corridor",
        "--action-timeout",
        "20",
    ]);
    std::thread::sleep(Duration::from_millis(1500));
    let (ok, status, stderr) = tender(&["cluster", "status", "--name", &name]);
    assert!(ok && status.contains("running"), "{status}{stderr}");
    let worker_pid: u32 = status
        .lines()
        .find(|l| l.starts_with("| worker-agent |"))
        .and_then(|l| l.split('|').nth(2))
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or_else(|| panic!("{status}"));
    Command::new("kill")
        .args(["-9", &worker_pid.to_string()])
        .status()
        .unwrap();
    // The supervisor notices within a fraction of a second and starts a new worker agent.
    let start = Instant::now();
    let restarted = loop {
        let (_, status, _) = tender(&["cluster", "status", "--name", &name]);
        let line = status
            .lines()
            .find(|l| l.starts_with("| worker-agent |"))
            .unwrap_or("")
            .to_string();
        if line.ends_with("| 1 |") && line.contains("| yes |") {
            break line;
        }
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "no restart: {status}"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    assert!(
        !restarted.contains(&format!("| {worker_pid} |")),
        "{restarted}"
    );
    let (ok, out, stderr) = tender(&["cluster", "down", "--name", &name]);
    assert!(ok && out.contains("down"), "{out}{stderr}");
    let (_, _, stderr) = finish(up, Duration::from_secs(30));
    assert!(stderr.contains("restarting"), "{stderr}");
    let (_, status, _) = tender(&["cluster", "status", "--name", &name]);
    assert!(
        status.contains("stopped") && !status.contains("| yes |"),
        "{status}"
    );
}

#[test]
fn cluster_up_ends_by_itself_after_its_episodes() {
    let name = cluster("done");
    let up = spawn(&[
        "cluster",
        "up",
        "--name",
        &name,
        "--scenario",
        "star",
        "--episodes",
        "1",
        "--action-timeout",
        "5000",
    ]);
    let (ok, stdout, stderr) = finish(up, Duration::from_secs(120));
    assert!(ok, "{stderr}");
    assert!(
        stdout.contains("coverage 100.00%") && stdout.contains("misses per agent [0, 0, 0]"),
        "{stdout}"
    );
    let (ok, _, stderr) = tender(&["cluster", "up", "--name", "bad name!"]);
    assert!(!ok && stderr.contains("bad name!"), "{stderr}");
}
