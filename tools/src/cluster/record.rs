//! `tender record`: records a running cluster's episodes to MCAP, as an observer that never slows the world
//! down but for the CPU it uses.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, Sender};
use std::time::Duration;

use anyhow::{Result, bail};
use tender_runtime::observer::{Observed, StateObserver};
use tender_world::{Action, World};

use crate::recording::Recorder;

/// In `--out`, replaced by each recording's number (from 1).
const EPISODE_PLACEHOLDER: &str = "{episode}";

#[derive(clap::Args)]
pub struct RecordArgs {
    /// Cluster to observe.
    #[arg(long)]
    cluster: String,
    /// The MCAP file to write, one episode of one world. With `--episodes` other than 1, a path holding
    /// `{episode}`, replaced by each recording's number from 1 (`runs/live-{episode}.mcap`).
    #[arg(long)]
    out: PathBuf,
    /// Which world of the batch to record.
    #[arg(long, default_value_t = 0)]
    world: usize,
    /// Steps between recorded frames; actions are recorded every step.
    #[arg(long, default_value_t = 5)]
    record_every: u32,
    /// Episodes to record, one file each; 0 records until the server shuts down. The first recording
    /// starts at the first state seen, mid-episode; the others at their episode's start.
    #[arg(long, default_value_t = 1)]
    episodes: u32,
    /// Give up after this many seconds without a state.
    #[arg(long, default_value_t = 30.0)]
    idle_exit: f64,
    /// Print each recording's result as one line of JSON instead of a line of text.
    #[arg(long)]
    json: bool,
}

/// Hand-overs of states (one per poll of the state stream, a millisecond apart when states keep coming)
/// that may wait for the recorder: about a quarter of a second of them.
const BACKLOG_POLLS: usize = 256;

/// What the reader thread hands the recorder.
enum Message {
    Scenario(Box<tender_world::Scenario>),
    /// The states waiting at one poll, in order (never empty), and the samples rejected so far.
    States(Vec<Observed>, u64),
}

/// Records episodes of one world of a running cluster: from the first state it sees to the end of the
/// `--episodes`-th episode (or the server's shutdown). It records the server's own snapshots, without
/// simulating but for the steps after the last state it draws (at most `--record-every`, at an episode's
/// end: the stream does not carry the last state); the files replay and `tender replay --verify` checks
/// them.
///
/// Only the states it draws, every `--record-every`-th, are copied out of shared memory and restored; of
/// the others it keeps the actions (docs/runtime.md, "The live recorder").
pub fn run(args: RecordArgs) -> Result<()> {
    if args.out.extension().is_none_or(|e| e != "mcap") {
        bail!("--out {}: give a path ending in .mcap", args.out.display());
    }
    let numbered = args.out.to_string_lossy().contains(EPISODE_PLACEHOLDER);
    if args.episodes != 1 && (!numbered || args.out.to_str().is_none()) {
        bail!(
            "--out {}: recording {} needs `{EPISODE_PLACEHOLDER}` in the (UTF-8) path, replaced by each \
             recording's number, e.g. live-{EPISODE_PLACEHOLDER}.mcap",
            args.out.display(),
            if args.episodes == 0 {
                "until the server shuts down".to_string()
            } else {
                format!("{} episodes", args.episodes)
            }
        );
    }
    let every = args.record_every.max(1);
    // A reader thread (iceoryx2 ports stay on the thread that made them) drains the state stream as fast as it
    // arrives, so that compressing the file never lets the bounded subscriber buffer overflow.
    // Bounded: a recorder that cannot keep up stops its reader, whose subscriber then loses states, and the
    // recording ends on the gap, instead of holding more and more of them.
    let (sender, messages) = std::sync::mpsc::sync_channel(BACKLOG_POLLS);
    // Snapshot buffers given back once recorded, for the reader to fill again.
    let (recycle, recycled) = std::sync::mpsc::channel::<Vec<u8>>();
    // The reader starts draining states once the recorder's world (its map, tens of milliseconds on a
    // campus) is built: states queued meanwhile, at tens of thousands a second, cost the reader page faults
    // enough to fall behind. Until then the subscriber keeps the newest states.
    let (start_reading, reading_started) = std::sync::mpsc::channel::<tender_world::StepReader>();
    let (cluster, index) = (args.cluster.clone(), args.world);
    let idle = Some(Duration::from_secs_f64(args.idle_exit.max(0.1)));
    let reader = std::thread::spawn(move || -> Result<u64, tender_runtime::RuntimeError> {
        let mut observer = StateObserver::attach(&cluster, idle)?;
        if sender
            .send(Message::Scenario(Box::new(observer.scenario().clone())))
            .is_err()
        {
            return Ok(observer.rejected);
        }
        let Ok(steps_of) = reading_started.recv() else {
            return Ok(observer.rejected);
        };
        // Copies the snapshots the recorder restores: every `every`-th state, any state that does not
        // follow the one before by one step (the first, a new episode's, one after a gap), and the
        // shutdown's. An unreadable one is copied too, for the recorder to report.
        let mut last_steps: Option<u32> = None;
        let mut keep = move |snapshot: &[u8], shutdown: bool| {
            let steps = steps_of.steps(snapshot);
            let follows =
                matches!((last_steps, steps), (Some(l), Some(s)) if l.checked_add(1) == Some(s));
            last_steps = steps;
            shutdown || !follows || steps.is_some_and(|s| s.is_multiple_of(every))
        };
        let mut spares = Vec::new();
        loop {
            spares.extend(recycled.try_iter());
            let mut states = Vec::new();
            observer.next_waiting(index, &mut spares, &mut states, &mut keep)?;
            let shutdown = states.last().is_some_and(|o| o.shutdown);
            if states.is_empty()
                || sender
                    .send(Message::States(states, observer.rejected))
                    .is_err()
                || shutdown
            {
                break;
            }
        }
        Ok(observer.rejected)
    });
    let finish_reader = |reader: std::thread::JoinHandle<
        Result<u64, tender_runtime::RuntimeError>,
    >|
     -> Result<u64> {
        Ok(reader
            .join()
            .map_err(|_| anyhow::anyhow!("the state reader thread panicked"))??)
    };
    let scenario = match messages.recv() {
        Ok(Message::Scenario(s)) => *s,
        _ => {
            finish_reader(reader)?;
            bail!("cluster {}: the state reader stopped", args.cluster);
        }
    };
    let map_built = World::new(scenario, tender_world::EnergyMode::Hard);
    let _ = start_reading.send(map_built.snapshot_step_reader());
    let mut states = States {
        messages,
        waiting: VecDeque::new(),
        recycle,
        rejected: 0,
    };
    let Some(first) = states.next() else {
        finish_reader(reader)?;
        bail!(
            "cluster {}: no state arrived within {} s",
            args.cluster,
            args.idle_exit
        );
    };
    let cluster = args.cluster.as_str();
    let mut world = World::with_map(
        map_built.scenario_arc().clone(),
        map_built.map_arc().clone(),
        first.mode,
    );
    // A state that does not follow `world`'s (a new episode's, or a repeated one), restored to look at.
    let mut next = world.clone();
    let mut start = Some(first);
    let mut recorded = 0u32;
    let mut rejected_before = 0;
    while args.episodes == 0 || recorded < args.episodes {
        // The state the recording starts from: the first seen, a new episode's, or after a gap the next
        // episode's start.
        let Some(first) = start.take().or_else(|| states.next_episode_start(&world)) else {
            break;
        };
        world
            .restore_snapshot(&first.snapshot)
            .map_err(|e| anyhow::anyhow!("cluster {cluster}: {e}"))?;
        let path = recording_path(&args.out, recorded + 1);
        let mut recorder = Recorder::create(&path, &world, "live", every, Some(&first.snapshot))?;
        // On stderr, so `--json` keeps stdout to results; `tender bench ipc` waits for this line.
        eprintln!(
            "recording world {} of cluster {cluster} from step {} of its episode to {}",
            args.world,
            world.steps(),
            path.display()
        );
        let shutdown = first.shutdown;
        states.recycle(first);
        let ended = if shutdown {
            Ended::Shutdown
        } else {
            record_episode(&mut states, &mut world, &mut next, &mut recorder, cluster)?
        };
        let path = recorder.finish(&world)?;
        recorded += 1;
        let summary = Summary {
            recording: &path,
            ended: ended.note(),
            steps: world.steps(),
            t_finish: world.t_finish(),
            coverage: world.coverage(),
            rejected_samples: states.rejected - rejected_before,
            missed_samples: match ended {
                Ended::Gap(missed) => missed,
                _ => 0,
            },
        };
        rejected_before = states.rejected;
        summary.print(args.json)?;
        match ended {
            Ended::Finished(next_start) => start = next_start,
            Ended::Gap(_) => {}
            Ended::Shutdown | Ended::Idle => break,
        }
    }
    drop(states);
    finish_reader(reader)?;
    Ok(())
}

/// The file of recording number `n` (from 1): `out` with [`EPISODE_PLACEHOLDER`] replaced.
fn recording_path(out: &Path, n: u32) -> PathBuf {
    match out.to_str() {
        Some(text) if text.contains(EPISODE_PLACEHOLDER) => {
            PathBuf::from(text.replace(EPISODE_PLACEHOLDER, &n.to_string()))
        }
        _ => out.to_path_buf(),
    }
}

/// The states handed over by the reader thread, one at a time.
struct States {
    messages: Receiver<Message>,
    waiting: VecDeque<Observed>,
    /// Where snapshot buffers go back to the reader (which may be gone: then they are just dropped).
    recycle: Sender<Vec<u8>>,
    /// Samples the reader rejected so far.
    rejected: u64,
}

impl States {
    /// The next state of the recorded world; `None` once the reader stopped (idle, or an error it
    /// reports when joined).
    fn next(&mut self) -> Option<Observed> {
        loop {
            if let Some(observed) = self.waiting.pop_front() {
                return Some(observed);
            }
            match self.messages.recv() {
                Ok(Message::States(states, rejected)) => {
                    self.waiting.extend(states);
                    self.rejected = rejected;
                }
                Ok(Message::Scenario(_)) => {}
                Err(_) => return None,
            }
        }
    }

    /// Gives a state's snapshot buffer back to the reader.
    fn recycle(&self, observed: Observed) {
        if observed.snapshot.capacity() > 0 {
            let _ = self.recycle.send(observed.snapshot);
        }
    }

    /// Skips states up to the first of an episode (step 0, its snapshot copied by the reader, which copies
    /// every state that does not follow the one before); `None` on the server's shutdown or idle.
    fn next_episode_start(&mut self, world: &World) -> Option<Observed> {
        loop {
            let observed = self.next()?;
            if observed.shutdown {
                self.recycle(observed);
                return None;
            }
            if world.snapshot_steps(&observed.snapshot) == Some(0) {
                return Some(observed);
            }
            self.recycle(observed);
        }
    }
}

/// How one recording ended.
enum Ended {
    /// The episode ended; the next one's first state, unless the server shut down with it.
    Finished(Option<Observed>),
    /// Samples were lost (the recorder fell behind): the recording ends before them.
    Gap(u64),
    Shutdown,
    /// No state within `--idle-exit`.
    Idle,
}

impl Ended {
    fn note(&self) -> &'static str {
        match self {
            Ended::Finished(_) => "episode finished",
            Ended::Gap(_) => "gap",
            Ended::Shutdown => "server shut down",
            Ended::Idle => "no more states (idle)",
        }
    }
}

/// Records the states after `world`'s until its episode ends, samples are lost, or the server shuts down
/// or goes quiet; `world` is then the last state recorded. `next` is scratch space for a state that does
/// not follow.
fn record_episode(
    states: &mut States,
    world: &mut World,
    next: &mut World,
    recorder: &mut Recorder,
    cluster: &str,
) -> Result<Ended> {
    // The actions of the steps after `world`'s state whose states were not copied (not drawn): the world
    // catches up on them only if it must (an episode's end, a gap).
    let mut undrawn: Vec<Vec<Action>> = Vec::new();
    let catch_up = |world: &mut World, undrawn: &mut Vec<Vec<Action>>| {
        for actions in undrawn.drain(..) {
            world.step(&actions);
        }
    };
    loop {
        let Some(observed) = states.next() else {
            catch_up(world, &mut undrawn);
            return Ok(Ended::Idle);
        };
        if observed.missed > 0 {
            eprintln!(
                "warning: missed {} state samples before state {} (the recorder fell behind); the recording \
                 ends before them",
                observed.missed, observed.server_step
            );
            catch_up(world, &mut undrawn);
            let missed = observed.missed;
            states.recycle(observed);
            return Ok(Ended::Gap(missed));
        }
        let expected = world.steps() + undrawn.len() as u32 + 1;
        if observed.snapshot.is_empty() {
            // The next state, not drawn: its actions are all the recording needs.
            recorder.record_actions(expected, &observed.applied)?;
            undrawn.push(observed.applied);
            continue;
        }
        if world.snapshot_steps(&observed.snapshot) == Some(expected) {
            // The state to draw (or the shutdown's), restored onto the world: with the coverage derived
            // (`tender_world::Restored::NextStep`) when it is one step behind.
            let seed = world.seed();
            world
                .restore_snapshot(&observed.snapshot)
                .map_err(|e| anyhow::anyhow!("cluster {cluster}: {e}"))?;
            if world.seed() != seed {
                bail!(
                    "cluster {cluster}: state {} is the next step of another episode",
                    observed.server_step
                );
            }
            undrawn.clear();
            recorder.record_step(world, &observed.applied, None, Vec::new)?;
            let shutdown = observed.shutdown;
            states.recycle(observed);
            if shutdown {
                return Ok(if world.terminated() || world.truncated() {
                    Ended::Finished(None)
                } else {
                    Ended::Shutdown
                });
            }
            continue;
        }
        next.restore_snapshot(&observed.snapshot)
            .map_err(|e| anyhow::anyhow!("cluster {cluster}: {e}"))?;
        // A pipelining server that stops on its step limit sends the first half's last state again in its
        // shutdown sample: nothing new to record, and it is the state the recording ends on.
        if observed.shutdown && next.steps() + 1 == expected && next.seed() == world.seed() {
            std::mem::swap(world, next);
            states.recycle(observed);
            return Ok(Ended::Shutdown);
        }
        // The server resets a world that ended before it publishes, so the episode's last state is not in
        // the stream: it is simulated here from the last state drawn (`tender replay --verify` checks it).
        catch_up(world, &mut undrawn);
        world.step(&observed.applied);
        recorder.record_step(world, &observed.applied, None, Vec::new)?;
        if !world.terminated() && !world.truncated() {
            bail!(
                "cluster {cluster}: state {} is neither the next step nor a new episode",
                observed.server_step
            );
        }
        if observed.shutdown {
            states.recycle(observed);
            return Ok(Ended::Finished(None));
        }
        return Ok(Ended::Finished(Some(observed)));
    }
}

/// One recording's result, printed as it is finished.
#[derive(serde::Serialize)]
struct Summary<'a> {
    recording: &'a Path,
    ended: &'a str,
    steps: u32,
    t_finish: Option<f32>,
    coverage: f64,
    /// State samples rejected (another protocol version or shape) while it recorded.
    rejected_samples: u64,
    /// State samples lost before the gap that ended the recording (0 unless it ended on one).
    missed_samples: u64,
}

impl Summary<'_> {
    fn print(&self, json: bool) -> Result<()> {
        if json {
            println!("{}", serde_json::to_string(self)?);
            return Ok(());
        }
        println!(
            "recorded {} ({}): steps {} | T_finish {} | coverage {:.2}% | {} rejected samples",
            self.recording.display(),
            self.ended,
            self.steps,
            self.t_finish
                .map_or("unfinished".to_string(), |t| format!("{t:.1} s")),
            self.coverage * 100.0,
            self.rejected_samples
        );
        Ok(())
    }
}
