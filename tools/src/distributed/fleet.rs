//! The rollout workers `tender train --rollout-workers K` starts and supervises: K `tender rollout`
//! children on one cluster, each stepping its share of the run's worlds with its share of the cores. A
//! child that dies (a crash, a SIGKILL: any exit but a clean one, which is the learner's shutdown) is
//! started again; dropping the fleet stops them all.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};

/// A rollout worker without a learner for this long exits (the learner's process is gone for good: a
/// fleet's learner only restarts with its supervisor).
const ORPHAN_EXIT_SECONDS: u32 = 60;
/// How often the supervisor looks at its children.
const SUPERVISE_PERIOD: Duration = Duration::from_millis(100);
/// How long a stopped child gets to exit after SIGTERM before it is killed.
const STOP_GRACE: Duration = Duration::from_secs(3);

pub struct Fleet {
    stop: Arc<AtomicBool>,
    /// Restarts per worker id.
    restarts: Arc<Vec<AtomicU64>>,
    supervisor: Option<JoinHandle<()>>,
}

impl Fleet {
    /// Starts `workers` rollout processes on `cluster`, their output appended to `logs/rollout-<i>.log`.
    pub fn start(cluster: &str, workers: u32, logs: &Path) -> Result<Fleet> {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get()) as u32;
        let threads = (cores / workers).max(1);
        let exe = std::env::current_exe().context("finding the tender binary")?;
        let mut children = Vec::new();
        for id in 0..workers {
            let args: Vec<String> = vec![
                "rollout".into(),
                "--cluster".into(),
                cluster.into(),
                "--id".into(),
                id.to_string(),
                "--share".into(),
                workers.to_string(),
                "--threads".into(),
                threads.to_string(),
                "--idle-exit".into(),
                ORPHAN_EXIT_SECONDS.to_string(),
            ];
            let log = logs.join(format!("rollout-{id}.log"));
            let child = spawn(&exe, &args, &log)?;
            children.push((args, log, child));
        }
        let stop = Arc::new(AtomicBool::new(false));
        let restarts = Arc::new((0..workers).map(|_| AtomicU64::new(0)).collect::<Vec<_>>());
        let supervisor = {
            let (stop, restarts) = (Arc::clone(&stop), Arc::clone(&restarts));
            std::thread::spawn(move || supervise(&exe, children, &stop, &restarts))
        };
        Ok(Fleet {
            stop,
            restarts,
            supervisor: Some(supervisor),
        })
    }

    /// Workers started again after they died, in all.
    pub fn restarts(&self) -> u64 {
        self.restarts
            .iter()
            .map(|r| r.load(Ordering::Relaxed))
            .sum()
    }

    /// The restart counters per worker id (shared with the supervisor thread).
    pub fn restart_counters(&self) -> Arc<Vec<AtomicU64>> {
        Arc::clone(&self.restarts)
    }
}

impl Drop for Fleet {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(handle) = self.supervisor.take() {
            let _ = handle.join();
        }
    }
}

fn spawn(exe: &Path, args: &[String], log: &Path) -> Result<Child> {
    let file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(log)
        .with_context(|| format!("{}: cannot open the rollout worker's log", log.display()))?;
    let err = file.try_clone()?;
    Command::new(exe)
        .args(args)
        .stdin(Stdio::null())
        .stdout(file)
        .stderr(err)
        .spawn()
        .context("starting a rollout worker")
}

fn supervise(
    exe: &Path,
    mut children: Vec<(Vec<String>, std::path::PathBuf, Child)>,
    stop: &AtomicBool,
    restarts: &[AtomicU64],
) {
    while !stop.load(Ordering::Relaxed) {
        for (id, (args, log, child)) in children.iter_mut().enumerate() {
            if let Ok(Some(status)) = child.try_wait() {
                // A clean exit is the learner's shutdown (its last weights say so): nothing to restart.
                if stop.load(Ordering::Relaxed) || status.success() {
                    continue;
                }
                eprintln!(
                    "rollout worker {} exited ({status}); starting it again (log: {})",
                    args[4],
                    log.display()
                );
                match spawn(exe, args, log) {
                    Ok(new) => {
                        *child = new;
                        restarts[id].fetch_add(1, Ordering::Relaxed);
                    }
                    Err(e) => eprintln!("could not restart rollout worker {}: {e:#}", args[4]),
                }
            }
        }
        std::thread::sleep(SUPERVISE_PERIOD);
    }
    for (_, _, child) in children.iter_mut() {
        if let Ok(None) = child.try_wait() {
            // SAFETY: `kill` with a child's pid (which we have not reaped yet, so it names that process)
            // and a valid signal number has no memory-safety preconditions.
            unsafe {
                libc::kill(child.id() as libc::pid_t, libc::SIGTERM);
            }
        }
    }
    let deadline = Instant::now() + STOP_GRACE;
    for (_, _, child) in children.iter_mut() {
        while Instant::now() < deadline {
            if let Ok(Some(_)) = child.try_wait() {
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = child.kill();
        let _ = child.wait();
    }
}
