//! The local cluster as real processes: a world-server with agent processes finishes star exactly like the
//! single-process run (one agent process per role, or one for the whole team); an agent killed with SIGKILL mid-episode is replaced and the misses are counted; a
//! second cluster name sees nothing of the first; a killed world-server's leftovers do not stop a new one.

use std::process::Command;
use std::time::{Duration, Instant};

mod common;
use common::{Process, agent, agents, finish, json, spawn, tender};

fn cluster(name: &str) -> String {
    format!("test-{name}-{}", std::process::id())
}

/// A world-server that prints its episodes and totals as JSON (`--json`) when it ends.
fn world_server(cluster: &str, scenario: &str, action_timeout_ms: &str) -> Process {
    world_server_with(cluster, scenario, action_timeout_ms, &[])
}

fn world_server_with(
    cluster: &str,
    scenario: &str,
    action_timeout_ms: &str,
    extra: &[&str],
) -> Process {
    let mut args = vec![
        "world-server",
        "--cluster",
        cluster,
        "--scenario",
        scenario,
        "--action-timeout",
        action_timeout_ms,
        "--json",
    ];
    args.extend_from_slice(extra);
    spawn(&args)
}

/// Corridor episodes a test that kills processes mid-run asks for: greedy takes 10,977 steps per episode,
/// which a fast machine's agents drive in about a second, so one episode could end before the kill.
const CORRIDOR_EPISODES: &str = "4";

/// The first episode of a world-server's `--json` summary.
fn first_episode(summary: &str) -> serde_json::Value {
    json(summary)["episodes"][0].clone()
}

/// Waits for the server and its agents to end; the server's first episode (and its whole output), which
/// must have no misses.
fn episode_without_misses(server: Process, agents: Vec<Process>) -> (serde_json::Value, String) {
    let (ok, stdout, stderr) = finish(server, Duration::from_secs(120));
    for a in agents {
        let (agent_ok, _, agent_err) = finish(a, Duration::from_secs(30));
        assert!(agent_ok, "{agent_err}");
    }
    assert!(ok, "{stderr}");
    let episode = first_episode(&stdout);
    assert_eq!(episode["misses"], serde_json::json!([0, 0, 0]), "{stdout}");
    (episode, stdout)
}

#[test]
fn cross_process_episode_equals_the_single_process_run() {
    // `learned` without --checkpoint: the agents load star's shipped policy, as `tender run` does.
    for planner in ["greedy", "static-mstc", "learned"] {
        let name = cluster(&format!("same-{planner}"));
        let server = world_server(&name, "star", "5000");
        let agents = agents(&name, planner);
        let (episode, stdout) = episode_without_misses(server, agents);
        let (ok, single, stderr) = tender(&[
            "run",
            "--json",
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
        let single = json(&single);
        assert!(episode["t_finish"].is_f64(), "{planner}: {stdout}");
        assert_eq!(
            episode["t_finish"], single["t_finish"],
            "{planner}: {stdout} vs {single}"
        );
    }
}

#[test]
fn agents_run_a_middle_scale_policy_as_one_process_does() {
    // star's shipped policy given the middle-scale channel with zero weights: a policy whose workers
    // observe 900 more floats, acting as the shipped one does. The agents size their observations by the
    // checkpoint; the episode is the single-process one, and the shipped policy's.
    let dir = common::temp_dir("middle-scale-agents");
    let shipped = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../policies/star.tck");
    let mut checkpoint = tender_trainer::Checkpoint::read(&shipped).unwrap();
    checkpoint.add_middle_scale_channel().unwrap();
    let widened = dir.join("star-middle.tck");
    checkpoint.write(&widened).unwrap();
    let widened = widened.to_str().unwrap();
    let name = cluster("middle-scale");
    let server = world_server(&name, "star", "5000");
    let agents = ["worker", "station"]
        .iter()
        .map(|role| {
            agent(
                &name,
                role,
                "learned",
                &["--checkpoint", widened, "--idle-exit", "20"],
            )
        })
        .collect();
    let (episode, stdout) = episode_without_misses(server, agents);
    let single = |checkpoint: &str| {
        let (ok, out, stderr) = tender(&[
            "run",
            "--json",
            "--scenario",
            "star",
            "--planner",
            "learned",
            "--checkpoint",
            checkpoint,
            "--out",
            dir.join("run.png").to_str().unwrap(),
        ]);
        assert!(ok, "{stderr}");
        json(&out)["t_finish"].clone()
    };
    assert!(episode["t_finish"].is_f64(), "{stdout}");
    assert_eq!(episode["t_finish"], single(widened), "{stdout}");
    assert_eq!(episode["t_finish"], single(shipped.to_str().unwrap()));
}

#[test]
fn a_pipelined_world_server_plays_every_episode_as_the_sequential_one() {
    // Three worlds: the pipeline's halves are one world and two. The same episodes (world, seed, steps,
    // T_finish, coverage), none with a miss.
    let mut runs = Vec::new();
    for pipeline in [false, true] {
        let name = cluster(&format!("pipeline-{pipeline}"));
        let mut extra = vec!["--worlds", "3", "--episodes", "3"];
        if pipeline {
            extra.push("--pipeline");
        }
        let server = world_server_with(&name, "star", "5000", &extra);
        let agents = agents(&name, "greedy");
        let (ok, stdout, stderr) = finish(server, Duration::from_secs(120));
        for a in agents {
            let (agent_ok, agent_out, agent_err) = finish(a, Duration::from_secs(30));
            assert!(agent_ok, "{agent_err}");
            // Where an agent's time went: answering, or waiting for the server.
            let busy: f64 = agent_out
                .split("busy answering ")
                .nth(1)
                .and_then(|rest| rest.split('%').next())
                .and_then(|n| n.parse().ok())
                .unwrap_or_else(|| panic!("no busy share in {agent_out:?}"));
            assert!((0.0..=100.0).contains(&busy), "{agent_out}");
        }
        assert!(ok, "{stderr}");
        let waiting = json(&stdout)["waiting_for_agents"].as_f64().unwrap();
        assert!(waiting > 0.0 && waiting < 1.0, "{stdout}");
        let mut episodes: Vec<serde_json::Value> =
            json(&stdout)["episodes"].as_array().unwrap().clone();
        assert_eq!(episodes.len(), 3, "{stdout}");
        for e in &episodes {
            assert!(e["t_finish"].is_f64(), "{stdout}");
            assert_eq!(e["misses"], serde_json::json!([0, 0, 0]), "{stdout}");
        }
        episodes.sort_by_key(|e| e["world"].as_u64());
        runs.push(episodes);
    }
    assert_eq!(runs[0], runs[1]);
}

#[test]
fn one_agent_process_for_the_whole_team_finishes_like_two() {
    // `--role team`: one process answers for both roles, with planners that plan the whole team (mobile
    // MSTC*'s stations follow its workers' plan, which one role's process alone must rebuild).
    let mut finishes = Vec::new();
    for split in [false, true] {
        let name = cluster(&format!("team-{split}"));
        let server = world_server(&name, "star", "5000");
        let agents = if split {
            agents(&name, "mobile-mstc")
        } else {
            vec![agent(&name, "team", "mobile-mstc", &["--idle-exit", "20"])]
        };
        let (episode, stdout) = episode_without_misses(server, agents);
        assert!(episode["t_finish"].is_f64(), "{stdout}");
        finishes.push(episode["t_finish"].clone());
    }
    assert_eq!(finishes[0], finishes[1]);
}

#[test]
fn sigkilled_agent_is_replaced_and_its_misses_are_counted() {
    let name = cluster("kill");
    let server = world_server_with(&name, "corridor", "20", &["--episodes", CORRIDOR_EPISODES]);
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
    let episodes = json(&stdout)["episodes"]
        .as_array()
        .cloned()
        .unwrap_or_else(|| panic!("{stdout}"));
    assert_eq!(episodes.len(), 4, "{stdout}");
    // Misses per agent, summed over the episodes (the kill falls in one of them).
    let mut misses = [0u64; 4];
    for episode in &episodes {
        let per_agent = episode["misses"]
            .as_array()
            .unwrap_or_else(|| panic!("{stdout}"));
        assert_eq!(per_agent.len(), 4, "{stdout}");
        for (sum, m) in misses.iter_mut().zip(per_agent) {
            *sum += m.as_u64().unwrap();
        }
        assert_eq!(
            episode["coverage"], 1.0,
            "the replacement finished the job: {episode}"
        );
    }
    assert!(
        misses[..3].iter().all(|&m| m >= 10),
        "workers missed while no agent drove them: {misses:?}"
    );
    assert!(
        misses[3] < misses[0],
        "the station agent kept answering: {misses:?}"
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
    assert!(ok, "{stdout}{stderr}");
    assert_eq!(first_episode(&stdout)["coverage"], 1.0, "{stdout}");
    for agent in agents {
        finish(agent, Duration::from_secs(30));
    }
}

#[test]
fn a_killed_world_server_leaves_nothing_that_stops_the_next_one() {
    let name = cluster("stale");
    let mut first = world_server_with(
        &name,
        "corridor",
        "5000",
        &["--episodes", CORRIDOR_EPISODES],
    );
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
    assert!(ok, "{stdout}{stderr}");
    assert_eq!(
        first_episode(&stdout)["misses"],
        serde_json::json!([0, 0, 0]),
        "{stdout}"
    );
    for agent in agents {
        finish(agent, Duration::from_secs(30));
    }
}

#[test]
fn a_live_recording_of_a_cluster_replays_and_verifies() {
    live_recording_replays_and_verifies("record", &[], "0");
}

#[test]
fn a_live_recording_of_a_pipelined_cluster_replays_and_verifies() {
    // World 1 of two: the pipeline's second half, in samples of its own.
    live_recording_replays_and_verifies(
        "record-pipeline",
        &["--worlds", "2", "--episodes", "2", "--pipeline"],
        "1",
    );
}

#[test]
fn a_live_recording_of_a_pipelined_cluster_stopped_on_its_step_limit_verifies() {
    // A pipelining server that stops on `--steps` sends the first half's last state again with its
    // shutdown: the recording must end there, not take it for a state that follows no step.
    let (_, recorded) = record_live(
        "record-steps",
        &["--worlds", "2", "--steps", "300", "--pipeline"],
        "0",
    );
    if !fell_behind(&recorded) {
        assert_eq!(recorded["ended"], "server shut down", "{recorded}");
        assert_eq!(recorded["steps"], 300, "{recorded}");
    }
}

/// Records world `world` of a star cluster (`server_args` added to the world-server's) with greedy agents
/// and checks that the file replays and verifies; the world-server's summary and the recorder's.
fn record_live(
    label: &str,
    server_args: &[&str],
    world: &str,
) -> (serde_json::Value, serde_json::Value) {
    let name = cluster(label);
    let dir = common::temp_dir(&format!("live-{label}"));
    let file = dir.join("live.mcap");
    let server = world_server_with(&name, "star", "5000", server_args);
    let recorder = spawn(&[
        "record",
        "--cluster",
        &name,
        "--world",
        world,
        "--out",
        file.to_str().unwrap(),
        "--idle-exit",
        "20",
        "--json",
    ]);
    std::thread::sleep(Duration::from_millis(300));
    let agents = agents(&name, "greedy");
    let (ok, served, stderr) = finish(server, Duration::from_secs(120));
    assert!(ok, "{stderr}");
    let (ok, recorded, stderr) = finish(recorder, Duration::from_secs(60));
    assert!(ok, "{recorded}{stderr}");
    for agent in agents {
        finish(agent, Duration::from_secs(30));
    }
    let (ok, replayed, stderr) = tender(&["replay", file.to_str().unwrap(), "--verify"]);
    assert!(ok && replayed.contains("verify: OK"), "{replayed}{stderr}");
    std::fs::remove_dir_all(dir).unwrap();
    (json(&served), json(&recorded))
}

/// Whether the recorder fell behind (a loaded machine): then it must say so, with the samples it lost.
fn fell_behind(recorded: &serde_json::Value) -> bool {
    let gap = recorded["ended"] == "gap";
    if gap {
        assert!(
            recorded["missed_samples"].as_u64().unwrap() > 0,
            "{recorded}"
        );
    }
    gap
}

/// Attempts at a live recording: on a loaded machine the recorder may fall behind and stop at a gap, but
/// one of these must record the whole episode (a recorder that took a pipelined world's own alternate
/// states for a gap stopped at its second state every time). Six, not three: with three, the every-episode
/// test fell behind in every attempt in 6 of 40 runs of it alone on this 2-core machine (a server of 2
/// pipelined worlds, two recorders and two agents on two cores; a state buffer of 128 is a few ms of
/// slack), and once in CI.
const RECORDING_ATTEMPTS: usize = 6;

fn live_recording_replays_and_verifies(label: &str, server_args: &[&str], world: &str) {
    let finished = (0..RECORDING_ATTEMPTS)
        .map(|attempt| live_recording_attempt(&format!("{label}-{attempt}"), server_args, world))
        .find(|&finished| finished);
    assert_eq!(
        finished,
        Some(true),
        "no attempt of {RECORDING_ATTEMPTS} recorded a whole episode"
    );
}

/// One live recording, replayed and verified; true if it recorded the whole episode.
fn live_recording_attempt(label: &str, server_args: &[&str], world: &str) -> bool {
    let (served, recorded) = record_live(label, server_args, world);
    if fell_behind(&recorded) {
        return false;
    }
    assert_eq!(recorded["ended"], "episode finished", "{recorded}");
    let episode = served["episodes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["world"].as_u64().map(|w| w.to_string()).as_deref() == Some(world))
        .unwrap_or_else(|| panic!("no episode of world {world}: {served}"))
        .clone();
    assert_eq!(
        recorded["t_finish"], episode["t_finish"],
        "{recorded} vs {served}"
    );
    true
}

#[test]
fn a_live_recorder_records_every_episode_until_shutdown_drawing_every_fifth_state_as_every_one() {
    let attempts: Vec<bool> = (0..RECORDING_ATTEMPTS)
        .map(every_episode_attempt)
        .take_while(|&whole| !whole)
        .collect();
    assert!(
        attempts.len() < RECORDING_ATTEMPTS,
        "every attempt of {RECORDING_ATTEMPTS} fell behind"
    );
}

/// Two recorders of world 1 of a pipelined star cluster, until the server stops after five episodes: one
/// drawing every state (each restored), one every fifth (only those copied and restored, the rest
/// kept as actions). Both must write one file per episode of that world, the same actions and final
/// states, the server's T_finish, and each file must verify. False if a recorder fell behind.
fn every_episode_attempt(attempt: usize) -> bool {
    let name = cluster(&format!("record-all-{attempt}"));
    let dir = common::temp_dir(&format!("live-all-{attempt}"));
    let server = world_server_with(
        &name,
        "star",
        "5000",
        &["--worlds", "2", "--episodes", "5", "--pipeline"],
    );
    let recorder = |label: &str, every: &str| {
        let out = dir.join(format!("{label}-{{episode}}.mcap"));
        spawn(&[
            "record",
            "--cluster",
            &name,
            "--world",
            "1",
            "--episodes",
            "0",
            "--record-every",
            every,
            "--out",
            out.to_str().unwrap(),
            "--idle-exit",
            "20",
            "--json",
        ])
    };
    let (every_state, every_fifth) = (recorder("every-state", "1"), recorder("every-fifth", "5"));
    std::thread::sleep(Duration::from_millis(300));
    let agents = agents(&name, "greedy");
    let (ok, served, stderr) = finish(server, Duration::from_secs(120));
    assert!(ok, "{stderr}");
    for agent in agents {
        finish(agent, Duration::from_secs(30));
    }
    let results = |recorder| {
        let (ok, out, stderr) = finish(recorder, Duration::from_secs(60));
        assert!(ok, "{out}{stderr}");
        out.lines().map(json).collect::<Vec<_>>()
    };
    let (dense, sparse) = (results(every_state), results(every_fifth));
    if dense.iter().chain(&sparse).any(fell_behind) {
        std::fs::remove_dir_all(dir).unwrap();
        return false;
    }
    let served = json(&served);
    let finished: Vec<_> = served["episodes"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["world"] == 1)
        .collect();
    assert!(finished.len() >= 2, "{served}");
    // Every episode of world 1 the server finished, then the one it was in when it stopped.
    assert_eq!(dense.len(), finished.len() + 1, "{dense:?} vs {served}");
    for results in [&dense, &sparse] {
        assert_eq!(results.len(), dense.len(), "{results:?} vs {dense:?}");
        for recorded in results.iter() {
            // The other half's samples are not this world's, not rejected ones.
            assert_eq!(recorded["rejected_samples"], 0, "{recorded}");
        }
        for (recorded, episode) in results.iter().zip(&finished) {
            assert_eq!(recorded["ended"], "episode finished", "{recorded}");
            assert_eq!(
                recorded["t_finish"], episode["t_finish"],
                "{recorded} vs {episode}"
            );
        }
        assert_eq!(
            results.last().unwrap()["ended"],
            "server shut down",
            "{results:?}"
        );
    }
    for (d, s) in dense.iter().zip(&sparse) {
        assert_eq!(d["steps"], s["steps"], "{d} vs {s}");
        let read = |r: &serde_json::Value| {
            let path = r["recording"].as_str().unwrap();
            let (ok, replayed, stderr) = tender(&["replay", path, "--verify"]);
            assert!(
                ok && replayed.contains("verify: OK"),
                "{path}: {replayed}{stderr}"
            );
            tender_tools::replay::read(std::path::Path::new(path)).unwrap()
        };
        let (d, s) = (read(d), read(s));
        assert_eq!(d.actions, s.actions);
        assert_eq!(d.final_state, s.final_state);
        assert_eq!(d.episode["seed"], s.episode["seed"]);
    }
    std::fs::remove_dir_all(dir).unwrap();
    true
}

#[test]
fn a_live_recorder_of_a_world_the_cluster_does_not_have_says_so() {
    let name = cluster("record-no-world");
    let server = world_server_with(&name, "star", "5000", &["--worlds", "2", "--pipeline"]);
    let recorder = spawn(&[
        "record",
        "--cluster",
        &name,
        "--world",
        "2",
        "--out",
        "/dev/null/never.mcap",
        "--idle-exit",
        "20",
    ]);
    std::thread::sleep(Duration::from_millis(300));
    let agents = agents(&name, "greedy");
    let (ok, _, stderr) = finish(server, Duration::from_secs(120));
    assert!(ok, "{stderr}");
    for agent in agents {
        finish(agent, Duration::from_secs(30));
    }
    let (ok, out, stderr) = finish(recorder, Duration::from_secs(30));
    assert!(!ok, "{out}");
    assert!(
        stderr.contains(&name) && stderr.contains("no world 2"),
        "{stderr}"
    );
}

#[test]
fn a_live_recorder_of_several_episodes_needs_a_numbered_path() {
    let (ok, out, stderr) = tender(&[
        "record",
        "--cluster",
        "never-started",
        "--episodes",
        "3",
        "--out",
        "live.mcap",
    ]);
    assert!(!ok, "{out}");
    assert!(
        stderr.contains("--out live.mcap") && stderr.contains("{episode}"),
        "{stderr}"
    );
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
        "--episodes",
        CORRIDOR_EPISODES,
    ]);
    std::thread::sleep(Duration::from_millis(1500));
    let worker_agent = |status: &serde_json::Value| {
        status["processes"]
            .as_array()
            .and_then(|ps| ps.iter().find(|p| p["role"] == "worker-agent"))
            .cloned()
            .unwrap_or_else(|| panic!("{status}"))
    };
    let (ok, status, stderr) = tender(&["cluster", "status", "--name", &name, "--json"]);
    assert!(ok, "{status}{stderr}");
    let status = json(&status);
    assert_eq!(status["state"], "running", "{status}");
    let worker_pid = worker_agent(&status)["pid"].as_u64().unwrap();
    Command::new("kill")
        .args(["-9", &worker_pid.to_string()])
        .status()
        .unwrap();
    // The supervisor notices within a fraction of a second and starts a new worker agent.
    let start = Instant::now();
    let restarted = loop {
        let (_, status, _) = tender(&["cluster", "status", "--name", &name, "--json"]);
        let agent = worker_agent(&json(&status));
        if agent["restarts"] == 1 && agent["alive"] == true {
            break agent;
        }
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "no restart: {status}"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    assert_ne!(restarted["pid"], worker_pid, "{restarted}");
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

/// `tender cluster up` of star (`extra` added to its flags), run to its end: (success, stdout, stderr).
fn cluster_up_to_the_end(label: &str, extra: &[&str]) -> (bool, String, String) {
    let name = cluster(label);
    let mut args = vec![
        "cluster",
        "up",
        "--name",
        &name,
        "--scenario",
        "star",
        "--action-timeout",
        "5000",
    ];
    args.extend_from_slice(extra);
    finish(spawn(&args), Duration::from_secs(120))
}

#[test]
fn cluster_up_ends_by_itself_after_its_episodes() {
    let (ok, stdout, stderr) = cluster_up_to_the_end("done", &["--episodes", "1"]);
    assert!(ok, "{stderr}");
    assert!(
        stdout.contains("coverage 100.00%") && stdout.contains("misses per agent [0, 0, 0]"),
        "{stdout}"
    );
    let (ok, _, stderr) = tender(&["cluster", "up", "--name", "bad name!"]);
    assert!(!ok && stderr.contains("bad name!"), "{stderr}");
}

#[test]
fn cluster_up_brings_up_one_team_agent_pipelined_and_spinning() {
    // The fastest layout on two cores (docs/runtime.md): the world-server and one agent for the team.
    let (ok, stdout, stderr) = cluster_up_to_the_end(
        "fast",
        &[
            "--worlds",
            "2",
            "--episodes",
            "2",
            "--pipeline",
            "--agents",
            "team",
            "--wake-up",
            "spin:200",
        ],
    );
    assert!(ok, "{stderr}");
    assert!(stderr.contains("up (2 processes)"), "{stderr}");
    assert_eq!(
        stdout.matches("coverage 100.00%").count(),
        2,
        "two episodes, both finished: {stdout}"
    );
    assert_eq!(
        stdout.matches("misses per agent [0, 0, 0]").count(),
        2,
        "{stdout}"
    );
}

/// SIGKILL of the world-server: its agents notice (iceoryx2's dead-node cleanup leaves its state service
/// without a publisher) and exit with a clear message within about a second, instead of waiting silently.
#[test]
fn agents_of_a_killed_world_server_exit_with_a_clear_message() {
    let name = cluster("server-killed");
    // Several episodes: greedy's incremental end game drives a whole cuhksz-1 episode (30,600 steps) in
    // under the 2.5 s before the kill, and a server that ended its one episode is not a dead server.
    let mut server = world_server_with(&name, "cuhksz-1", "5000", &["--episodes", "4"]);
    let agents: Vec<Process> = ["worker", "station"]
        .iter()
        .map(|role| agent(&name, role, "greedy", &[]))
        .collect();
    std::thread::sleep(Duration::from_millis(2500));
    server.kill().unwrap();
    server.wait().unwrap();
    let killed = Instant::now();
    for agent in agents {
        let (ok, stdout, stderr) = finish(agent, Duration::from_secs(10));
        let took = killed.elapsed();
        assert!(
            !ok,
            "an agent of a dead server must not end as a success: {stdout}{stderr}"
        );
        assert!(
            stderr.contains("world-server is gone"),
            "unclear message: {stderr}"
        );
        assert!(took < Duration::from_secs(3), "noticed only after {took:?}");
    }
}

/// An agent of another protocol version (another tender build) is refused with a clear error instead of
/// answering with samples the server would silently drop.
#[test]
fn an_agent_of_another_protocol_version_exits_with_a_clear_error() {
    let name = cluster("version");
    let server = world_server(&name, "star", "5000");
    let refused = agent(&name, "worker", "greedy", &["--protocol-version", "999"]);
    let (ok, _, stderr) = finish(refused, Duration::from_secs(20));
    assert!(!ok, "the agent of another version must fail");
    assert!(
        stderr.contains(&format!(
            "protocol version {}",
            tender_runtime::PROTOCOL_VERSION
        )) && stderr.contains("version 999"),
        "unclear message: {stderr}"
    );
    let mut server = server;
    let _ = server.kill();
    let _ = server.wait();
}

/// `tender bench ipc` runs every row with both agent layouts, and the rows with observations also give the
/// in-process rate that writes them and the ratio to it.
#[test]
fn bench_ipc_measures_both_agent_layouts() {
    let (ok, stdout, stderr) = tender(&[
        "bench",
        "ipc",
        "--steps",
        "30",
        "--worlds",
        "2",
        "--scenarios",
        "star",
        "--agents",
        "roles,team",
        "--wake-ups",
        "event",
        "--json",
    ]);
    assert!(ok, "{stderr}");
    let rows = json(&stdout)["tables"]["cross_process"]
        .as_array()
        .cloned()
        .unwrap();
    // Pipelined or not, with observations or not, two layouts each.
    assert_eq!(rows.len(), 8, "{stdout}");
    for layout in ["roles", "team"] {
        assert_eq!(
            rows.iter().filter(|r| r["agents"] == layout).count(),
            4,
            "{stdout}"
        );
    }
    for row in &rows {
        assert!(row["cross_process"].as_f64().unwrap() > 0.0, "{row}");
        // The median pair's ratio lies between the lowest and the highest pair's; each round trip is read
        // against its own pair's floor.
        let ratio = |key: &str| row[key].as_f64().unwrap();
        assert!(
            ratio("ratio_low") <= ratio("ratio") && ratio("ratio") <= ratio("ratio_high"),
            "{row}"
        );
        assert!(
            ratio("floor_p50_us") > 0.0 && ratio("p50_over_floor") > 0.0,
            "{row}"
        );
        let observing = row["in_process_observing"].as_f64();
        if row["observations"] == "yes" {
            assert!(observing.unwrap() > 0.0, "{row}");
            assert!(ratio("ratio_observing") > 0.0, "{row}");
            assert!(
                ratio("ratio_observing_low") <= ratio("ratio_observing")
                    && ratio("ratio_observing") <= ratio("ratio_observing_high"),
                "{row}"
            );
        } else {
            assert!(observing.is_none(), "{row}");
            assert!(row["ratio_observing_low"].is_null(), "{row}");
        }
    }
}

/// `tender bench ipc --tables` measures only the tables named, `--pairs` times each row; `--pairs 0` is an
/// error that names it.
#[test]
fn bench_ipc_measures_only_the_tables_asked_for() {
    let (ok, stdout, stderr) = tender(&[
        "bench",
        "ipc",
        "--steps",
        "200",
        "--worlds",
        "1",
        "--scenarios",
        "star",
        "--tables",
        "recorder",
        "--pairs",
        "1",
        "--record-every",
        "5,50",
        "--json",
    ]);
    assert!(ok, "{stderr}");
    let report = json(&stdout);
    let tables = report["tables"].as_object().unwrap();
    assert_eq!(tables.keys().collect::<Vec<_>>(), ["recorder"], "{stdout}");
    let rows = tables["recorder"].as_array().unwrap();
    // One row per frame interval asked for.
    assert_eq!(rows.len(), 2, "{stdout}");
    for (row, every) in rows.iter().zip([5, 50]) {
        assert_eq!(row["record_every"], every, "{stdout}");
        assert!(row["with_recorder"].as_f64().unwrap() > 0.0, "{stdout}");
        assert!(row["ratio"].as_f64().unwrap() > 0.0, "{stdout}");
        // One pair: its ratio is the lowest and the highest.
        assert_eq!(row["ratio_low"], row["ratio"], "{stdout}");
        assert_eq!(row["ratio_high"], row["ratio"], "{stdout}");
    }

    let (ok, _, stderr) = tender(&["bench", "ipc", "--pairs", "0"]);
    assert!(!ok && stderr.contains("--pairs"), "{stderr}");
    let (ok, _, stderr) = tender(&["bench", "ipc", "--record-every", "0"]);
    assert!(!ok && stderr.contains("--record-every"), "{stderr}");
}
