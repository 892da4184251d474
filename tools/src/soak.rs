//! `tender soak`: a local cluster (a world-server with several worlds, one agent process per role and a
//! recorder; with `--training`, also a learner and two rollout workers on a second cluster) runs for a set
//! time while its agent and rollout processes, and now and then its learner, are SIGKILLed and restarted at
//! random. It samples every process's resident memory and the shared-memory files, and fails when an
//! episode or the training stalls, memory grows after warm-up, shared-memory files pile up, or the learner
//! rejected a chunk (a killed worker must never leave a partial one).
//!
//! The shared-memory files are iceoryx2's entries in `/dev/shm` (`iox2_*`); their names hash the service
//! names, so they are counted for the whole machine: run a soak alone.

use std::io::BufRead;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use rand::{RngExt, SeedableRng};
use serde_json::json;

#[derive(clap::Args)]
pub struct SoakArgs {
    /// How long the cluster runs, in minutes.
    #[arg(long, default_value_t = 60.0)]
    minutes: f64,
    /// Seconds between two SIGKILLs of a randomly chosen agent process (which is then restarted).
    #[arg(long, default_value_t = 20.0)]
    kill_every: f64,
    /// Test-case name or scenario TOML path.
    #[arg(long, default_value = "star")]
    scenario: String,
    /// Worlds of the world-server's batch.
    #[arg(long, default_value_t = 4)]
    worlds: usize,
    /// The agents' planner.
    #[arg(long, default_value = "greedy")]
    planner: String,
    /// Seed of the kills (which process, and when within a period) and of the world-server.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Fail when no episode ends for this many seconds.
    #[arg(long, default_value_t = 120.0)]
    stall_seconds: f64,
    /// Seconds between two samples of memory and shared-memory files.
    #[arg(long, default_value_t = 5.0)]
    sample_every: f64,
    /// The share of the run before memory is compared (warm-up), in (0, 1).
    #[arg(long, default_value_t = 0.2)]
    warm_up: f64,
    /// Also train (distributed, stage 1 of the scenario, default hyperparameters): a `tender learner` and
    /// two `tender rollout` workers on a second cluster. The rollout workers join the kill pool, and every
    /// `LEARNER_KILL_EVERY`-th kill is the learner's, restarted `--from` its last checkpoint.
    #[arg(long)]
    training: bool,
    /// How the world-server and the agents sleep while they wait for each other (`event`, `waitset`,
    /// `spin:US`; `tender bench ipc` measures them): a soak shows whether one holds up for hours.
    #[arg(long, default_value_t = tender_runtime::WakeUp::default())]
    wake_up: tender_runtime::WakeUp,
    /// The world-server steps its batch as two halves in a pipeline (`tender world-server --pipeline`).
    #[arg(long)]
    pipeline: bool,
    /// The agent processes killed and restarted: a worker and a station agent (`roles`), or one for the
    /// whole team (`team`).
    #[arg(long, value_enum, default_value_t = crate::cluster::AgentLayout::Roles)]
    agents: crate::cluster::AgentLayout,
    /// Folder for the recordings and the samples CSV (default: a new temporary folder).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print the result as one JSON object.
    #[arg(long)]
    json: bool,
}

/// Largest growth of a process's resident memory after warm-up before the soak fails.
const MEMORY_GROWTH_LIMIT: f64 = 0.05;
/// A process's memory counts as still rising when its last third of samples peaks this fraction above its
/// middle third ([`still_rising`]).
const PLATEAU_TOLERANCE: f64 = 0.01;
/// Shared-memory files allowed above the count at warm-up: a killed agent's files live until the next
/// process's dead-node cleanup removes them.
const SHM_SLACK: usize = 16;

struct Process {
    role: String,
    args: Vec<String>,
    child: Child,
    /// Resident memory (KiB) samples of the current process: (seconds since start, KiB).
    rss: Vec<(f64, u64)>,
    /// The parts of each sample in `rss`: anonymous (heap, stacks), file-backed, shared memory (iceoryx2's
    /// segments count as the pages a process has touched), KiB.
    parts: Vec<[u64; 3]>,
    restarts: u32,
    /// Exits it made by itself (not killed by the soak).
    unexpected_exits: u32,
    /// When the current process started, seconds since the soak's start.
    born: f64,
}

impl Process {
    /// Starts `tender <args>` as the soak's process `role`.
    fn start(role: impl Into<String>, args: Vec<String>, stdout: Stdio) -> Result<Process> {
        Ok(Process {
            role: role.into(),
            child: spawn(&args, stdout)?,
            args,
            rss: Vec::new(),
            parts: Vec::new(),
            restarts: 0,
            unexpected_exits: 0,
            born: 0.0,
        })
    }
}

/// An agent or recorder process is compared from this long after its own start (it allocates its mirrors and
/// planner state first), and only if it then lived at least as long again.
const PROCESS_WARM_UP: f64 = 30.0;
/// The learner fills its first update buffer and runs its first evaluation before its memory settles.
const LEARNER_WARM_UP: f64 = 90.0;
/// With `--training`, every this many-th kill is the learner's (the others hit agents and rollout workers).
const LEARNER_KILL_EVERY: u32 = 5;
/// Rollout workers of the soak's training (each steps half of the run's worlds on one core).
const ROLLOUT_WORKERS: u32 = 2;

fn spawn(args: &[String], stdout: Stdio) -> Result<Child> {
    Command::new(std::env::current_exe()?)
        .args(args)
        .stdin(Stdio::null())
        .stdout(stdout)
        .stderr(Stdio::null())
        .spawn()
        .context("starting a soak process")
}

/// Resident memory of `pid` in KiB and its parts (`VmRSS`, `RssAnon`, `RssFile`, `RssShmem` of
/// `/proc/<pid>/status`), so that a growth can be told apart: the heap, mapped files, or shared memory.
fn rss_kib(pid: u32) -> Option<(u64, [u64; 3])> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let field = |name: &str| -> Option<u64> {
        let line = status.lines().find(|l| l.starts_with(name))?;
        line.split_whitespace().nth(1)?.parse().ok()
    };
    Some((
        field("VmRSS:")?,
        [field("RssAnon:")?, field("RssFile:")?, field("RssShmem:")?],
    ))
}

/// iceoryx2's shared-memory files on this machine that belong to services and ports. Its one global
/// management file (`iox2_<hash>_node.<version>.global_mgmt`, 16 bytes, created by the first node on a machine
/// and kept for all later ones) is not counted: it is not the cluster's, and a soak on a machine where no
/// iceoryx2 process ran before would otherwise end with one file "left" (seen in a one-hour soak).
fn shm_files() -> usize {
    std::fs::read_dir("/dev/shm").map_or(0, |entries| {
        entries
            .filter_map(|e| e.ok())
            .filter(|e| is_service_shm(&e.file_name().to_string_lossy()))
            .count()
    })
}

/// The learner's counts of chunks (`chunks.json` in its run folder), if it has written them.
fn chunk_counts(run: &std::path::Path) -> Option<serde_json::Value> {
    serde_json::from_str(&std::fs::read_to_string(run.join("chunks.json")).ok()?).ok()
}

/// The last `agent_steps` of the learner's `metrics.csv`, if any.
fn trained_decisions(run: &std::path::Path) -> Option<u64> {
    let text = std::fs::read_to_string(run.join("metrics.csv")).ok()?;
    text.lines().last()?.split(',').nth(1)?.parse().ok()
}

fn is_service_shm(name: &str) -> bool {
    name.starts_with("iox2_") && !name.ends_with(".global_mgmt")
}

/// Growth of the last sample over the warm-up's high-water mark (the highest sample up to the first one at
/// or after `warm`), if the samples span `min_span` seconds after that first one: (index of that first
/// sample, the high-water KiB, the last KiB, the growth fraction).
///
/// The high-water mark, not the sample at the end of warm-up: an allocator hands freed pages back to the
/// kernel and takes them again later, so a process can step back up to a size it had during warm-up without
/// holding anything more (a 20-minute soak's world-server: 23.6 MB at 20 s, 18.4 MB from 240 s, 22.0 MB from
/// 699 s to the end, all of it anonymous memory). A leak grows past the mark.
fn growth_after(rss: &[(f64, u64)], warm: f64, min_span: f64) -> Option<(usize, u64, u64, f64)> {
    let index = rss.iter().position(|(t, _)| *t >= warm)?;
    let (first, last) = (rss[index], *rss.last()?);
    if last.0 - first.0 < min_span.max(f64::MIN_POSITIVE) {
        return None;
    }
    let high_water = rss[..=index].iter().map(|s| s.1).max()?;
    Some((
        index,
        high_water,
        last.1,
        last.1 as f64 / high_water.max(1) as f64 - 1.0,
    ))
}

/// Whether memory still rises at the end of the compared samples (those from `index` on): the highest
/// sample of their last third is above the highest of their middle third by more than
/// [`PLATEAU_TOLERANCE`]. A leak keeps rising; a one-off step (an allocator taking a larger arena, more
/// iceoryx2 sample slots touched once) rises and then stays flat, and is not a failure by itself (a 20-minute
/// soak's world-server: 9.4 -> 12.9 MB of heap in one step between 573 s and 668 s, flat for the last nine
/// minutes). Fewer than three compared samples: rising (the growth decides alone).
fn still_rising(rss: &[(f64, u64)], index: usize) -> bool {
    let compared = &rss[index.min(rss.len())..];
    if compared.len() < 3 {
        return true;
    }
    let third = compared.len() / 3;
    let peak = |part: &[(f64, u64)]| part.iter().map(|s| s.1).max().unwrap_or(0);
    let middle = peak(&compared[third..compared.len() - third]);
    let last = peak(&compared[compared.len() - third..]);
    last as f64 > middle as f64 * (1.0 + PLATEAU_TOLERANCE)
}

pub fn run(args: SoakArgs) -> Result<()> {
    if !(args.minutes.is_finite() && args.minutes > 0.0) {
        bail!("--minutes {}: must be a positive number", args.minutes);
    }
    if !(args.kill_every.is_finite() && args.kill_every > 0.0) {
        bail!(
            "--kill-every {}: must be a positive number of seconds",
            args.kill_every
        );
    }
    if !(args.sample_every.is_finite() && args.sample_every > 0.0) {
        bail!(
            "--sample-every {}: must be a positive number of seconds",
            args.sample_every
        );
    }
    if !(args.warm_up > 0.0 && args.warm_up < 1.0) {
        bail!(
            "--warm-up {}: must be a fraction between 0 and 1",
            args.warm_up
        );
    }
    if args.worlds == 0 {
        bail!("--worlds must be at least 1");
    }
    let scenario = tender_world::Scenario::load(&args.scenario)?;
    crate::planners::make(&args.planner, None, &scenario)
        .map_err(|e| anyhow::anyhow!("--planner: {e:#}"))?;
    let out = match &args.out {
        Some(dir) => dir.clone(),
        None => std::env::temp_dir().join(format!("tender-soak-{}", std::process::id())),
    };
    std::fs::create_dir_all(&out).with_context(|| format!("{}: cannot create", out.display()))?;
    let cluster = format!("soak-{}", std::process::id());
    let s = |v: &str| v.to_string();
    let shm_at_start = shm_files();
    let started = Instant::now();
    let total = Duration::from_secs_f64(args.minutes * 60.0);
    let warm = total.as_secs_f64() * args.warm_up;

    // The world-server, whose episode lines arrive through a reader thread.
    let mut server_args = vec![
        s("world-server"),
        s("--cluster"),
        cluster.clone(),
        s("--scenario"),
        args.scenario.clone(),
        s("--worlds"),
        args.worlds.to_string(),
        s("--episodes"),
        u32::MAX.to_string(),
        s("--seed"),
        args.seed.to_string(),
        s("--action-timeout"),
        s("50"),
        s("--wake-up"),
        args.wake_up.to_string(),
    ];
    if args.pipeline {
        server_args.push(s("--pipeline"));
    }
    let mut server = Process::start("world-server", server_args, Stdio::piped())?;
    let (episodes_tx, episodes_rx) = mpsc::channel::<bool>();
    let stdout = server.child.stdout.take().context("the server's output")?;
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stdout)
            .lines()
            .map_while(Result::ok)
        {
            if line.starts_with("episode:") {
                let finished = !line.contains("T_finish unfinished");
                if episodes_tx.send(finished).is_err() {
                    break;
                }
            }
        }
    });
    let agent = |role: &str| {
        vec![
            s("agent"),
            s("--role"),
            s(role),
            s("--planner"),
            args.planner.clone(),
            s("--cluster"),
            cluster.clone(),
            s("--idle-exit"),
            s("30"),
            s("--wake-up"),
            args.wake_up.to_string(),
        ]
    };
    let mut agents = Vec::new();
    for &(role, name) in args.agents.processes() {
        let a = agent(role);
        agents.push(Process::start(name, a, Stdio::null())?);
    }
    // The recorder records one episode of world 0 per file; a new one starts when it is done. The last
    // two files are kept.
    let mut recordings = 0u32;
    let record_args = |n: u32| {
        vec![
            s("record"),
            s("--cluster"),
            cluster.clone(),
            s("--out"),
            out.join(format!("soak-{}.mcap", n % 2))
                .display()
                .to_string(),
            s("--idle-exit"),
            s("30"),
        ]
    };
    let r = record_args(0);
    let mut recorder = Process::start("recorder", r, Stdio::null())?;

    // Training on a cluster of its own: the learner, and rollout workers that share the kill pool with the
    // agents. The learner is restarted from its last checkpoint (written at each evaluation).
    let training_cluster = format!("{cluster}-train");
    let learner_run = out.join("learner");
    let learner_args = || {
        let mut a = vec![
            s("learner"),
            s("--cluster"),
            training_cluster.clone(),
            s("--scenario"),
            args.scenario.clone(),
            s("--stage"),
            s("1"),
            s("--out"),
            learner_run.display().to_string(),
            s("--steps"),
            s("1000000000000"),
            s("--eval-every"),
            s("2"),
            s("--eval-seeds"),
            s("1"),
            s("--seed"),
            args.seed.to_string(),
        ];
        let checkpoint = learner_run.join("checkpoint.tck");
        if checkpoint.exists() {
            a.extend([s("--from"), checkpoint.display().to_string()]);
        }
        a
    };
    let mut learner = None;
    if args.training {
        let a = learner_args();
        learner = Some(Process::start("learner", a, Stdio::null())?);
        for id in 0..ROLLOUT_WORKERS {
            let a = vec![
                s("rollout"),
                s("--cluster"),
                training_cluster.clone(),
                s("--id"),
                id.to_string(),
                s("--share"),
                ROLLOUT_WORKERS.to_string(),
                s("--threads"),
                s("1"),
                s("--idle-exit"),
                s("60"),
            ];
            agents.push(Process::start(format!("rollout-{id}"), a, Stdio::null())?);
        }
    }
    let mut last_training_progress = (Instant::now(), None::<std::time::SystemTime>);

    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(args.seed);
    let period = Duration::from_secs_f64(args.kill_every);
    let mut next_kill = started + period.mul_f64(rng.random_range(0.5..1.5));
    let mut next_sample = started;
    let mut samples =
        String::from("seconds,process,pid,rss_kib,anon_kib,file_kib,shmem_kib,shm_files\n");
    let (mut episodes, mut finished, mut kills, mut learner_kills) = (0u64, 0u64, 0u32, 0u32);
    let mut last_episode = Instant::now();
    let mut shm_at_warm: Option<usize> = None;
    let mut shm_peak_after_warm = 0usize;
    let mut failures: Vec<String> = Vec::new();
    let progress = indicatif::ProgressBar::new(total.as_secs());
    progress.set_style(
        indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} s {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    while started.elapsed() < total {
        while let Ok(done) = episodes_rx.try_recv() {
            episodes += 1;
            finished += done as u64;
            last_episode = Instant::now();
        }
        if last_episode.elapsed().as_secs_f64() > args.stall_seconds {
            failures.push(format!(
                "no episode ended for {:.0} s (--stall-seconds {})",
                last_episode.elapsed().as_secs_f64(),
                args.stall_seconds
            ));
            break;
        }
        if let Some(status) = server.child.try_wait()? {
            failures.push(format!("the world-server exited ({status})"));
            break;
        }
        if let Some(l) = &mut learner {
            if let Some(status) = l.child.try_wait()? {
                failures.push(format!("the learner exited ({status})"));
                break;
            }
            // Training progress: the learner rewrites metrics.csv after every update.
            let modified = std::fs::metadata(learner_run.join("metrics.csv"))
                .and_then(|m| m.modified())
                .ok();
            if modified != last_training_progress.1 {
                last_training_progress = (Instant::now(), modified);
            } else if last_training_progress.0.elapsed().as_secs_f64() > args.stall_seconds {
                failures.push(format!(
                    "the learner finished no update for {:.0} s (--stall-seconds {})",
                    last_training_progress.0.elapsed().as_secs_f64(),
                    args.stall_seconds
                ));
                break;
            }
        }
        // Agents that exit by themselves are restarted too, and counted.
        for p in &mut agents {
            if p.child.try_wait()?.is_some() {
                p.unexpected_exits += 1;
                p.child = spawn(&p.args, Stdio::null())?;
                p.rss.clear();
                p.parts.clear();
                p.born = started.elapsed().as_secs_f64();
                p.restarts += 1;
            }
        }
        if let Some(status) = recorder.child.try_wait()? {
            if status.success() {
                recordings += 1;
            } else {
                recorder.unexpected_exits += 1;
            }
            recorder.args = record_args(recordings);
            recorder.child = spawn(&recorder.args, Stdio::null())?;
            recorder.rss.clear();
            recorder.parts.clear();
            recorder.born = started.elapsed().as_secs_f64();
            recorder.restarts += 1;
        }
        let now = Instant::now();
        if now >= next_kill {
            kills += 1;
            let victim = match &mut learner {
                Some(l) if kills.is_multiple_of(LEARNER_KILL_EVERY) => {
                    learner_kills += 1;
                    l.child.kill()?; // SIGKILL
                    l.child.wait()?;
                    l.args = learner_args();
                    l
                }
                _ => {
                    let n = agents.len();
                    let victim = &mut agents[rng.random_range(0..n)];
                    victim.child.kill()?; // SIGKILL
                    victim.child.wait()?;
                    victim
                }
            };
            victim.child = spawn(&victim.args, Stdio::null())?;
            victim.rss.clear();
            victim.parts.clear();
            victim.born = started.elapsed().as_secs_f64();
            victim.restarts += 1;
            next_kill = now + period.mul_f64(rng.random_range(0.5..1.5));
        }
        if now >= next_sample {
            let t = started.elapsed().as_secs_f64();
            let shm = shm_files();
            for p in std::iter::once(&mut server)
                .chain(agents.iter_mut())
                .chain(std::iter::once(&mut recorder))
                .chain(learner.as_mut())
            {
                let pid = p.child.id();
                if let Some((kib, parts)) = rss_kib(pid) {
                    p.rss.push((t, kib));
                    p.parts.push(parts);
                    let [anon, file, shmem] = parts;
                    samples.push_str(&format!(
                        "{t:.1},{},{pid},{kib},{anon},{file},{shmem},{shm}\n",
                        p.role
                    ));
                }
            }
            if t >= warm {
                let at_warm = *shm_at_warm.get_or_insert(shm);
                shm_peak_after_warm = shm_peak_after_warm.max(shm);
                if shm > at_warm + SHM_SLACK {
                    failures.push(format!(
                        "shared-memory files pile up: {shm} at {t:.0} s, {at_warm} after warm-up"
                    ));
                    break;
                }
            }
            next_sample = now + Duration::from_secs_f64(args.sample_every);
            progress.set_position(started.elapsed().as_secs());
            progress.set_message(format!(
                "{episodes} episodes, {kills} kills, {shm} shm files"
            ));
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    progress.finish_and_clear();
    let seconds = started.elapsed().as_secs_f64();

    // Memory after warm-up: the world-server lives the whole run and is compared from the end of the soak's
    // warm-up; an agent or recorder process from PROCESS_WARM_UP after its own start, if it lived long
    // enough.
    let mut memory = Vec::new();
    for p in std::iter::once(&server)
        .chain(agents.iter())
        .chain(std::iter::once(&recorder))
        .chain(learner.as_ref())
    {
        let (start_kib, end_kib) = (p.rss.first().map(|s| s.1), p.rss.last().map(|s| s.1));
        let growth = match p.role.as_str() {
            "world-server" => growth_after(&p.rss, warm, 0.0),
            "learner" => growth_after(&p.rss, warm.max(p.born + LEARNER_WARM_UP), PROCESS_WARM_UP),
            _ => growth_after(&p.rss, p.born + PROCESS_WARM_UP, PROCESS_WARM_UP),
        };
        // Which part grew, from the first compared sample to the last.
        let part_growth = growth.and_then(|(first, _, _, _)| {
            let (a, b) = (p.parts.get(first)?, p.parts.last()?);
            Some([0, 1, 2].map(|i| b[i] as i64 - a[i] as i64))
        });
        let rising = growth.is_some_and(|(first, _, _, _)| still_rising(&p.rss, first));
        if let Some((_, _, _, g)) = growth
            && g > MEMORY_GROWTH_LIMIT
            && rising
        {
            let parts = part_growth.map_or(String::new(), |[anon, file, shmem]| {
                format!(
                    " (anonymous {anon:+} KiB, files {file:+} KiB, shared memory {shmem:+} KiB)"
                )
            });
            failures.push(format!(
                "{}: resident memory grew {:.1}% after warm-up and was still rising at the end{parts}",
                p.role,
                g * 100.0
            ));
        }
        memory.push(json!({
            "process": p.role,
            "rss_kib_first": start_kib,
            "rss_kib_last": end_kib,
            "growth_after_warm_up": growth.map(|g| g.3),
            "growth_kib_anon_file_shmem": part_growth,
            "still_rising": growth.map(|_| rising),
            "restarts": p.restarts,
            "unexpected_exits": p.unexpected_exits,
        }));
    }

    // Stop: SIGKILL the server (its agents notice and exit), then end the rest; a new node's dead-node
    // cleanup removes what the killed processes left, and the files must be back to the start count.
    server.child.kill()?;
    server.child.wait()?;
    if let Some(l) = &mut learner {
        l.child.kill()?;
        l.child.wait()?;
    }
    for p in agents.iter_mut().chain(std::iter::once(&mut recorder)) {
        let deadline = Instant::now() + Duration::from_secs(5);
        while p.child.try_wait()?.is_none() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = p.child.kill();
        let _ = p.child.wait();
    }
    drop(tender_runtime::create_node("tender-soak-cleanup")?);
    let shm_at_end = shm_files();
    if shm_at_end > shm_at_start {
        failures.push(format!(
            "{} shared-memory files left after cleanup (there were {shm_at_start} before the soak)",
            shm_at_end
        ));
    }
    if episodes == 0 {
        failures.push("no episode ended".into());
    }
    let training = if args.training {
        let counts = chunk_counts(&learner_run);
        let count = |key: &str| counts.as_ref().and_then(|c| c[key].as_u64());
        let decisions = trained_decisions(&learner_run);
        if count("rejected").unwrap_or(0) > 0 {
            failures.push(format!(
                "the learner rejected {} chunks (last: {})",
                count("rejected").unwrap_or(0),
                counts
                    .as_ref()
                    .map_or(serde_json::Value::Null, |c| c["last_rejection"].clone())
            ));
        }
        if decisions.unwrap_or(0) == 0 {
            failures.push("the learner trained on nothing".into());
        }
        json!({
            "learner_kills": learner_kills,
            "decisions_trained": decisions,
            "chunks_accepted": count("accepted"),
            "chunks_stale": count("stale"),
            "chunks_rejected": count("rejected"),
            "run": learner_run.display().to_string(),
        })
    } else {
        serde_json::Value::Null
    };
    let csv = out.join("soak-samples.csv");
    crate::write_atomically(&csv, samples.as_bytes())?;

    let summary = json!({
        "cluster": cluster,
        "scenario": scenario.name,
        "worlds": args.worlds,
        "wake_up": args.wake_up.to_string(),
        "planner": args.planner,
        "seconds": seconds,
        "kills": kills,
        "episodes": episodes,
        "episodes_finished": finished,
        "recordings": recordings,
        "training": training,
        "shm_files": {"start": shm_at_start, "after_warm_up": shm_at_warm, "peak_after_warm_up": shm_peak_after_warm, "end": shm_at_end},
        "memory": memory,
        "samples_csv": csv.display().to_string(),
        "failures": failures,
    });
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        println!(
            "soak: {seconds:.0} s on {} ({} worlds, {}) | {kills} processes SIGKILLed and restarted | {episodes} episodes ended ({finished} finished) | {recordings} recordings",
            scenario.name, args.worlds, args.planner
        );
        if args.training {
            println!(
                "training: {} decisions trained | chunks {} accepted, {} stale, {} rejected | learner SIGKILLed and resumed {learner_kills} times",
                training["decisions_trained"],
                training["chunks_accepted"],
                training["chunks_stale"],
                training["chunks_rejected"]
            );
        }
        println!(
            "shared-memory files: {shm_at_start} before, {} after warm-up, peak {shm_peak_after_warm}, {shm_at_end} after cleanup",
            shm_at_warm.map_or("-".to_string(), |n| n.to_string())
        );
        println!(
            "| process | RSS first (KiB) | RSS last (KiB) | growth after warm-up | restarts | unexpected exits |"
        );
        println!("|---|---|---|---|---|---|");
        for m in &memory {
            println!(
                "| {} | {} | {} | {} | {} | {} |",
                m["process"].as_str().unwrap_or("?"),
                m["rss_kib_first"],
                m["rss_kib_last"],
                m["growth_after_warm_up"]
                    .as_f64()
                    .map_or("-".to_string(), |g| format!("{:+.1}%", g * 100.0)),
                m["restarts"],
                m["unexpected_exits"]
            );
        }
        println!("samples: {}", csv.display());
    }
    if !failures.is_empty() {
        bail!("soak failed: {}", failures.join("; "));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn memory_back_at_the_warm_up_high_water_mark_is_no_growth_and_past_it_is() {
        // The world-server of a 20-minute soak (KiB, from its samples CSV): a peak during warm-up, a dip,
        // then back up near the peak for good.
        let rss = [
            (0.0, 9212),
            (20.2, 23564),
            (125.7, 18824),
            (241.4, 18380),
            (663.6, 18380),
            (698.8, 22020),
            (1146.0, 22028),
        ];
        let (index, high_water, last, growth) = growth_after(&rss, 240.0, 0.0).unwrap();
        assert_eq!((index, high_water, last), (3, 23564, 22028));
        assert!(growth < 0.0, "{growth}");
        // 5% past the mark is growth.
        let mut leaking = rss.to_vec();
        leaking.push((1200.0, 24800));
        let (_, _, _, growth) = growth_after(&leaking, 240.0, 0.0).unwrap();
        assert!(growth > MEMORY_GROWTH_LIMIT, "{growth}");
        // Too short a span after warm-up: not compared.
        assert!(growth_after(&rss, 1146.0, 60.0).is_none());
    }

    #[test]
    fn a_step_that_stays_flat_is_not_rising_and_a_ramp_is() {
        // A step up in the middle third, then flat: not rising.
        let step: Vec<(f64, u64)> = (0..30)
            .map(|i| (i as f64 * 4.0, if i < 14 { 9_400 } else { 12_900 }))
            .collect();
        assert!(!still_rising(&step, 0));
        // The same step inside the last third: rising (it looks like the start of a leak).
        let late: Vec<(f64, u64)> = (0..30)
            .map(|i| (i as f64 * 4.0, if i < 25 { 9_400 } else { 12_900 }))
            .collect();
        assert!(still_rising(&late, 0));
        // A steady leak of 0.2% per sample: rising.
        let ramp: Vec<(f64, u64)> = (0..30)
            .map(|i| (i as f64 * 4.0, (10_000.0 * (1.0 + 0.002 * i as f64)) as u64))
            .collect();
        assert!(still_rising(&ramp, 0));
        // Only the samples from the index on count: the step before it is not seen.
        assert!(!still_rising(&late, 26));
        assert!(still_rising(&ramp, 28), "too few samples to tell: rising");
    }

    #[test]
    fn the_global_management_file_is_not_a_service_file() {
        assert!(!is_service_shm(
            "iox2_9204dd183d1c4d8e1ff592a30766ffa6765aa8b5_node.0_10_0.global_mgmt"
        ));
        assert!(is_service_shm(
            "iox2_0354a209029e7d094a819e2d4030ea331e6caaf0_396141016279732096408920019567.data"
        ));
        assert!(!is_service_shm("sem.other"));
    }
}
