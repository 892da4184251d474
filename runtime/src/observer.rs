//! A passive observer of a cluster's state stream (used by `tender record --cluster` and `tender view
//! --cluster`): it never answers, so it cannot slow the world-server down; if it falls behind, the gap is
//! reported.

use std::time::{Duration, Instant};

use tender_world::{Action, EnergyMode, Scenario};

use crate::{RuntimeError, StateHeader, create_node, ipc, open_services};

/// The sleep between two polls of the state stream that find nothing new (and the shortest sleep of a
/// paced [`StateObserver::next_waiting`]). The observer polls instead of listening to the
/// step event, so it wakes at most a thousand times a second, not once per step (a star world steps 20-30k
/// times a second across processes: a fourth process woken that often takes the agents' core time). The
/// subscriber's buffer of [`crate::STATE_BUFFER`] samples holds 4 ms of states even at that rate.
const POLL: Duration = Duration::from_millis(1);
/// The longest sleep between two polls, when states come slowly (a batch of 16 worlds publishes a few
/// thousand samples a second): every wake-up of an observer takes a core from the cluster's processes.
const POLL_MAX: Duration = Duration::from_millis(8);
/// Samples the observer lets arrive between two polls: a quarter of its buffer, so a poll three times later
/// than planned (a busy machine) still loses none.
const POLL_SAMPLES: f64 = crate::STATE_BUFFER as f64 / 4.0;
/// The shortest time a sample rate is measured over (a pipelining server publishes two samples at once).
const RATE_WINDOW: Duration = Duration::from_millis(5);

/// One world's part of one state sample.
pub struct Observed {
    pub server_step: u64,
    /// State samples the observer lost (its buffer overflowed) since the last one it returned, of any
    /// world: a pipelining server's samples alternate between the halves of its batch, so a world's own
    /// `server_step`s are not consecutive, but the stream's are.
    pub missed: u64,
    pub shutdown: bool,
    pub mode: EnergyMode,
    /// The state, empty if the caller's filter did not keep it ([`StateObserver::next_waiting`]).
    pub snapshot: Vec<u8>,
    /// Actions applied in the step that produced this state.
    pub applied: Vec<Action>,
}

/// When [`StateObserver::next_waiting`] drains the buffer next: plain data, so that the pacing is tested
/// without a cluster.
#[derive(Default)]
struct Pace {
    /// When the buffer was last drained.
    drained: Option<Instant>,
    /// The start of the window the sample rate is being measured over, and the samples received by then.
    window: Option<(Instant, u64)>,
    /// The highest sample rate measured (per second, over at least [`RATE_WINDOW`]).
    peak_rate: f64,
    /// The time from a drain to the next.
    interval: Duration,
}

impl Pace {
    /// How long to sleep at `now` before the next drain, if at all.
    fn wait(&self, now: Instant) -> Option<Duration> {
        let since = now.duration_since(self.drained?);
        (since < self.interval).then(|| self.interval - since)
    }

    /// A drain that started at `now`, when `received` samples had been received in all, found states of
    /// the observed world (`found`) or not: measures the rate and sets the interval to the next.
    fn drained(&mut self, now: Instant, received: u64, found: bool) {
        let (window_start, received_then) = *self.window.get_or_insert((now, received));
        let seconds = now.duration_since(window_start).as_secs_f64();
        if seconds >= RATE_WINDOW.as_secs_f64() {
            let rate = received.saturating_sub(received_then) as f64 / seconds;
            self.peak_rate = self.peak_rate.max(rate);
            self.window = Some((now, received));
        }
        let interval = if self.peak_rate > 0.0 {
            Duration::from_secs_f64((POLL_SAMPLES / self.peak_rate).min(POLL_MAX.as_secs_f64()))
        } else {
            // No rate yet: the stream may start at any speed.
            POLL
        };
        self.interval = match (interval < POLL, found) {
            (true, true) => Duration::ZERO,
            (true, false) => POLL,
            (false, _) => interval,
        };
        self.drained = Some(now);
    }
}

pub struct StateObserver {
    _node: iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>,
    subscriber:
        iceoryx2::port::subscriber::Subscriber<iceoryx2::prelude::ipc::Service, [u8], StateHeader>,
    cluster: String,
    scenario: Scenario,
    idle_exit: Option<Duration>,
    /// State samples rejected for another protocol version or shape (not those of the other half of a
    /// pipelining server's batch).
    pub rejected: u64,
    /// The `server_step` of the last sample received, of any world.
    last_received: Option<u64>,
    /// Samples lost since the last [`Observed`] returned.
    missed: u64,
    /// Samples received so far (of any world, rejected ones too): all of them fill the buffer.
    received: u64,
    pace: Pace,
}

impl StateObserver {
    /// Attaches to `cluster` and waits for its scenario (up to `idle_exit`).
    pub fn attach(
        cluster: &str,
        idle_exit: Option<Duration>,
    ) -> Result<StateObserver, RuntimeError> {
        let node = create_node(&format!("tender-observer-{cluster}"))?;
        let services = open_services(&node, cluster)?;
        let scenario_subscriber = ipc(
            services.scenario.subscriber_builder().create(),
            "scenario subscriber",
        )?;
        let subscriber = ipc(
            services
                .state
                .subscriber_builder()
                .buffer_size(crate::STATE_BUFFER)
                .create(),
            "state subscriber",
        )?;
        let start = Instant::now();
        let scenario = loop {
            if let Some(sample) = ipc(scenario_subscriber.receive(), "receive scenario")? {
                let text = String::from_utf8_lossy(sample.payload()).into_owned();
                break Scenario::from_toml(&text, &format!("cluster {cluster}"))?;
            }
            if idle_exit.is_some_and(|limit| start.elapsed() > limit) {
                return Err(RuntimeError::Cluster(
                    cluster.to_string(),
                    "no world-server published a scenario".into(),
                ));
            }
            std::thread::sleep(Duration::from_millis(5));
        };
        Ok(StateObserver {
            _node: node,
            subscriber,
            cluster: cluster.to_string(),
            scenario,
            idle_exit,
            rejected: 0,
            last_received: None,
            missed: 0,
            received: 0,
            pace: Pace::default(),
        })
    }

    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The next state sample's part for world `world`, in order; `None` after `idle_exit` without one.
    pub fn next(&mut self, world: usize) -> Result<Option<Observed>, RuntimeError> {
        let mut spare = Vec::new();
        let start = Instant::now();
        loop {
            if let Some(observed) = self.take_waiting(world, &mut spare, &mut |_, _| true)? {
                return Ok(Some(observed));
            }
            if self.idle_exit.is_some_and(|limit| start.elapsed() > limit) {
                return Ok(None);
            }
            std::thread::sleep(POLL);
        }
    }

    /// Every state of world `world` waiting, in order, into `out`, after waiting for the first (`out` stays
    /// empty after `idle_exit` without one); up to a shutdown state, which comes last.
    ///
    /// Calls are paced like polls when states come slowly: a call made sooner after the last drain than
    /// the poll interval sleeps first. The interval is the time [`POLL_SAMPLES`] samples take at the
    /// highest rate the stream has shown (it comes back to that rate at once after a pause, such as
    /// the agents' reset between episodes), up to [`POLL_MAX`]: a recorder of one world of a 16-world
    /// batch wakes a few hundred times a second, not a thousand. When that time is shorter than [`POLL`]
    /// (one world a message: 40-60 thousand samples a second), a call drains at once, and sleeps [`POLL`]
    /// only if nothing is waiting: a millisecond's sleep on a machine the cluster keeps busy can last long
    /// enough to overflow the buffer.
    ///
    /// `keep(snapshot, shutdown)` says which states' snapshots to copy: the others come with an empty
    /// [`Observed::snapshot`] (a recorder that draws every fifth state copies a fifth of them). Snapshots
    /// are copied into buffers taken from `spares` (earlier [`Observed::snapshot`]s given back: fresh
    /// buffers of a middle-size world's 25 KB each cost a recorder more in page faults than the rest of its
    /// work).
    pub fn next_waiting(
        &mut self,
        world: usize,
        spares: &mut Vec<Vec<u8>>,
        out: &mut Vec<Observed>,
        keep: &mut impl FnMut(&[u8], bool) -> bool,
    ) -> Result<(), RuntimeError> {
        let start = Instant::now();
        loop {
            if let Some(wait) = self.pace.wait(Instant::now()) {
                std::thread::sleep(wait);
            }
            let drain_start = Instant::now();
            let mut shutdown = false;
            while !shutdown {
                let mut spare = spares.pop().unwrap_or_default();
                let observed = self.take_waiting(world, &mut spare, keep)?;
                if spare.capacity() > 0 {
                    spares.push(spare);
                }
                let Some(observed) = observed else {
                    break;
                };
                shutdown = observed.shutdown;
                out.push(observed);
            }
            self.pace
                .drained(drain_start, self.received, !out.is_empty());
            if shutdown
                || !out.is_empty()
                || self.idle_exit.is_some_and(|limit| start.elapsed() > limit)
            {
                return Ok(());
            }
        }
    }

    /// The next waiting state sample's part for world `world`, its snapshot moved out of `spare` (filled
    /// first) if `keep` says so, else left empty; `None` if no such sample is waiting.
    fn take_waiting(
        &mut self,
        world: usize,
        spare: &mut Vec<u8>,
        keep: &mut impl FnMut(&[u8], bool) -> bool,
    ) -> Result<Option<Observed>, RuntimeError> {
        while let Some(sample) = ipc(self.subscriber.receive(), "receive state")? {
            self.received += 1;
            let h: StateHeader = *sample.user_header();
            let block = h.block_len();
            if !h.is_well_formed(sample.payload().len()) {
                self.rejected += 1;
                continue;
            }
            if let Some(last) = self.last_received {
                self.missed += h.server_step.saturating_sub(last + 1);
            }
            self.last_received = Some(h.server_step);
            // A pipelining server sends each half of its batch in its own samples.
            let end = h.first_world as usize + h.worlds as usize;
            let Some(index) = world
                .checked_sub(h.first_world as usize)
                .filter(|&i| i < h.worlds as usize)
            else {
                // The second half, and the shutdown sample, end where the batch ends.
                if world >= end && (h.first_world > 0 || h.shutdown != 0) {
                    return Err(RuntimeError::Cluster(
                        self.cluster.clone(),
                        format!("its batch has {end} worlds: there is no world {world}"),
                    ));
                }
                continue;
            };
            let bytes = &sample.payload()[index * block..(index + 1) * block];
            let (snapshot, actions) = bytes.split_at(h.snapshot_len as usize);
            let shutdown = h.shutdown != 0;
            let snapshot = if keep(snapshot, shutdown) {
                spare.clear();
                spare.extend_from_slice(snapshot);
                std::mem::take(spare)
            } else {
                Vec::new()
            };
            return Ok(Some(Observed {
                server_step: h.server_step,
                missed: std::mem::take(&mut self.missed),
                shutdown,
                mode: h.energy_mode(),
                snapshot,
                applied: crate::read_applied_actions(actions),
            }));
        }
        Ok(None)
    }
}

#[cfg(test)]
mod tests {
    use std::time::{Duration, Instant};

    use super::{POLL, POLL_MAX, Pace};

    /// Drains every `every` from `start` with `per_drain` samples each, `drains` times; the last drain's
    /// time.
    fn stream(
        pace: &mut Pace,
        start: Instant,
        every: Duration,
        per_drain: u64,
        drains: u32,
    ) -> Instant {
        let mut received = 0;
        let mut now = start;
        for _ in 0..drains {
            received += per_drain;
            pace.drained(now, received, true);
            now += every;
        }
        now - every
    }

    #[test]
    fn a_slow_stream_is_drained_less_often_and_a_fast_one_at_once() {
        let start = Instant::now();
        // Before any rate is known, every millisecond.
        let mut pace = Pace::default();
        pace.drained(start, 0, false);
        assert_eq!(pace.wait(start), Some(POLL));

        // 4,000 samples a second (a 16-world batch): a quarter of the buffer arrives in 8 ms.
        let mut slow = Pace::default();
        let last = stream(&mut slow, start, Duration::from_millis(2), 8, 50);
        let wait = slow.wait(last).unwrap();
        assert!(wait > 4 * POLL && wait <= POLL_MAX, "{wait:?}");

        // 50,000 a second (one world): drain again at once while states keep coming, and sleep a
        // millisecond when none was waiting.
        let mut fast = Pace::default();
        let last = stream(&mut fast, start, Duration::from_micros(100), 5, 100);
        assert_eq!(fast.wait(last), None);
        fast.drained(last, 500, false);
        assert_eq!(fast.wait(last), Some(POLL));

        // A pause (an episode's reset) does not slow the polls down: the stream comes back at its peak.
        let pause = last + Duration::from_millis(30);
        fast.drained(pause, 501, true);
        assert_eq!(fast.wait(pause), None);
    }
}
