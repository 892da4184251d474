//! `tender record`: records a running cluster's episode to MCAP, as an observer that never slows the world.

use std::time::Duration;

use anyhow::{Context, Result, bail};

#[derive(clap::Args)]
pub struct RecordArgs {
    /// Cluster to observe.
    #[arg(long)]
    cluster: String,
    /// The MCAP file to write (one episode of one world).
    #[arg(long)]
    out: std::path::PathBuf,
    /// Which world of the batch to record.
    #[arg(long, default_value_t = 0)]
    world: usize,
    /// Steps between recorded frames; actions are recorded every step.
    #[arg(long, default_value_t = 5)]
    record_every: u32,
    /// Give up after this many seconds without a state.
    #[arg(long, default_value_t = 30.0)]
    idle_exit: f64,
    /// Print the result as one JSON object instead of a line of text.
    #[arg(long)]
    json: bool,
}

/// Records one episode of a running cluster: from the first state it sees to the episode's end (or the
/// server's shutdown). It records the server's own snapshots, restored one by one, with the actions the
/// server applied, without simulating (but for an episode's last step, which the stream does not carry);
/// the file replays and `tender replay --verify` checks it.
pub fn run(args: RecordArgs) -> Result<()> {
    use tender_runtime::observer::{Observed, StateObserver};
    use tender_world::World;
    if args.out.extension().is_none_or(|e| e != "mcap") {
        bail!("--out {}: give a path ending in .mcap", args.out.display());
    }
    // A reader thread (iceoryx2 ports stay on the thread that made them) drains the state stream as fast as it
    // arrives, so that compressing the file never lets the bounded subscriber buffer overflow.
    enum Message {
        Scenario(Box<tender_world::Scenario>),
        /// The states waiting at one poll, in order (never empty).
        States(Vec<Observed>),
    }
    let (sender, messages) = std::sync::mpsc::channel();
    // Snapshot buffers given back once recorded, for the reader to fill again.
    let (recycle, recycled) = std::sync::mpsc::channel::<Vec<u8>>();
    // The reader starts draining states once the recorder's world (its map, tens of milliseconds on a
    // campus) is built: states queued meanwhile, at tens of thousands a second, cost the reader page faults
    // enough to fall behind. Until then the subscriber keeps the newest states.
    let (start_reading, reading_started) = std::sync::mpsc::channel::<()>();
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
        if reading_started.recv().is_err() {
            return Ok(observer.rejected);
        }
        let mut spares = Vec::new();
        loop {
            spares.extend(recycled.try_iter());
            let mut states = Vec::new();
            observer.next_waiting(index, &mut spares, &mut states)?;
            let shutdown = states.last().is_some_and(|o| o.shutdown);
            if states.is_empty() || sender.send(Message::States(states)).is_err() || shutdown {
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
    let _ = start_reading.send(());
    let mut waiting = std::collections::VecDeque::new();
    let first = match messages.recv() {
        Ok(Message::States(states)) => {
            waiting.extend(states);
            waiting
                .pop_front()
                .context("an empty hand-over of states")?
        }
        _ => {
            finish_reader(reader)?;
            bail!(
                "cluster {}: no state arrived within {} s",
                args.cluster,
                args.idle_exit
            );
        }
    };
    let mut world = World::with_map(
        map_built.scenario_arc().clone(),
        map_built.map_arc().clone(),
        first.mode,
    );
    world
        .restore_snapshot(&first.snapshot)
        .map_err(|e| anyhow::anyhow!("cluster {}: {e}", args.cluster))?;
    let mut recorder = crate::recording::Recorder::create(
        &args.out,
        &world,
        "live",
        args.record_every,
        Some(&first.snapshot),
    )?;
    // On stderr, so `--json` keeps stdout one object; `tender bench ipc` waits for this line.
    eprintln!(
        "recording world {} of cluster {} from step {} of its episode",
        args.world,
        args.cluster,
        world.steps()
    );
    let mut missed = 0u64;
    // A state that does not follow `world`'s (a new episode's, or a repeated one), restored to look at.
    let mut next = world.clone();
    let mut note = "episode finished";
    while !world.terminated() && !world.truncated() {
        if waiting.is_empty() {
            let Ok(Message::States(states)) = messages.recv() else {
                note = "no more states (idle)";
                break;
            };
            waiting.extend(states);
        }
        let Some(mut observed) = waiting.pop_front() else {
            continue;
        };
        if observed.missed > 0 {
            eprintln!(
                "warning: missed {} state samples before state {} (the recorder fell behind); the recording \
                 ends before them",
                observed.missed, observed.server_step
            );
            missed = observed.missed;
            note = "gap";
            break;
        }
        // The usual case: the next state of the episode, restored onto the world one step behind it (its
        // coverage derived, `tender_world::Restored::NextStep`).
        let follows = world.snapshot_steps(&observed.snapshot) == Some(world.steps() + 1);
        if follows {
            let seed = world.seed();
            world
                .restore_snapshot(&observed.snapshot)
                .map_err(|e| anyhow::anyhow!("cluster {}: {e}", args.cluster))?;
            if world.seed() != seed {
                bail!(
                    "cluster {}: state {} is the next step of another episode",
                    args.cluster,
                    observed.server_step
                );
            }
        } else {
            next.restore_snapshot(&observed.snapshot)
                .map_err(|e| anyhow::anyhow!("cluster {}: {e}", args.cluster))?;
        }
        // The reader may be gone already (the server shut down): then the buffer is just dropped.
        let _ = recycle.send(std::mem::take(&mut observed.snapshot));
        // A pipelining server that stops on its step limit sends the first half's last state again in its
        // shutdown sample: nothing new to record.
        if !follows
            && observed.shutdown
            && next.steps() == world.steps()
            && next.seed() == world.seed()
        {
            note = "server shut down";
            break;
        }
        // The server resets a world that ended before it publishes, so the episode's last state is not in
        // the stream: it is the one step simulated here (`tender replay --verify` checks it).
        if !follows {
            world.step(&observed.applied);
        }
        recorder.record_step(&world, &observed.applied, None, Vec::new)?;
        if !follows && !world.terminated() && !world.truncated() {
            bail!(
                "cluster {}: state {} is neither the next step nor a new episode",
                args.cluster,
                observed.server_step
            );
        }
        if observed.shutdown {
            if !world.terminated() && !world.truncated() {
                note = "server shut down";
            }
            break;
        }
    }
    drop(messages);
    let path = recorder.finish(&world)?;
    let rejected = finish_reader(reader)?;
    if args.json {
        #[derive(serde::Serialize)]
        struct Summary<'a> {
            recording: &'a std::path::Path,
            ended: &'a str,
            steps: u32,
            t_finish: Option<f32>,
            coverage: f64,
            rejected_samples: u64,
            /// State samples lost before the gap that ended the recording (0 unless it ended on one).
            missed_samples: u64,
        }
        let summary = Summary {
            recording: &path,
            ended: note,
            steps: world.steps(),
            t_finish: world.t_finish(),
            coverage: world.coverage(),
            rejected_samples: rejected,
            missed_samples: missed,
        };
        println!("{}", serde_json::to_string_pretty(&summary)?);
        return Ok(());
    }
    println!(
        "recorded {} ({note}): steps {} | T_finish {} | coverage {:.2}% | {} rejected samples",
        path.display(),
        world.steps(),
        world
            .t_finish()
            .map_or("unfinished".to_string(), |t| format!("{t:.1} s")),
        world.coverage() * 100.0,
        rejected
    );
    Ok(())
}
