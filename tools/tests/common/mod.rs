//! Running the `tender` binary from tests, and scratch folders (each test file uses what it needs).
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Runs `tender` with `args`: (success, stdout, stderr).
pub fn tender(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_tender"))
        .args(args)
        .output()
        .expect("run tender");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// A fresh folder for one test.
pub fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("tender-test-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A `tender` process started by a test. It is killed when dropped, so that a test that fails (panics)
/// halfway does not leave cluster processes running behind it; `finish` takes the child out first.
pub struct Process(Option<Child>);

impl Process {
    /// The child, no longer killed on drop.
    pub fn into_child(mut self) -> Child {
        self.0.take().expect("a process is taken out once")
    }
}

impl std::ops::Deref for Process {
    type Target = Child;
    fn deref(&self) -> &Child {
        self.0.as_ref().expect("a process is taken out once")
    }
}

impl std::ops::DerefMut for Process {
    fn deref_mut(&mut self) -> &mut Child {
        self.0.as_mut().expect("a process is taken out once")
    }
}

impl Drop for Process {
    fn drop(&mut self) {
        if let Some(child) = self.0.as_mut()
            && child.try_wait().ok().flatten().is_none()
        {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// Starts `tender` with `args` in the background, its output captured (cluster processes).
pub fn spawn(args: &[&str]) -> Process {
    Process(Some(
        Command::new(env!("CARGO_BIN_EXE_tender"))
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn tender"),
    ))
}

/// Waits for a spawned process (killing it after `limit`): (success, stdout, stderr).
pub fn finish(process: Process, limit: Duration) -> (bool, String, String) {
    let start = Instant::now();
    let mut child = process.into_child();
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

/// Parses a `--json` output.
pub fn json(text: &str) -> serde_json::Value {
    serde_json::from_str(text).unwrap_or_else(|e| panic!("not JSON ({e}): {text}"))
}

/// One agent process of `role` with `extra` arguments.
pub fn agent(cluster: &str, role: &str, planner: &str, extra: &[&str]) -> Process {
    let mut args = vec![
        "agent",
        "--role",
        role,
        "--planner",
        planner,
        "--cluster",
        cluster,
    ];
    args.extend_from_slice(extra);
    spawn(&args)
}

/// A worker agent and a station agent running `planner`, each giving up after 20 s without a state.
pub fn agents(cluster: &str, planner: &str) -> Vec<Process> {
    ["worker", "station"]
        .iter()
        .map(|role| agent(cluster, role, planner, &["--idle-exit", "20"]))
        .collect()
}
