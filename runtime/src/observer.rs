//! A passive observer of a cluster's state stream (used by `tender record --cluster` and `tender view
//! --cluster`): it never answers, so it cannot slow the world-server down; if it falls behind, the gap is
//! reported.

use std::time::{Duration, Instant};

use tender_world::{Action, EnergyMode, Scenario};

use crate::{RuntimeError, StateHeader, create_node, ipc, open_services};

/// How long the observer sleeps when it has drained every state. It polls instead of listening to the step
/// event, so it wakes at most a thousand times a second, not once per step (a star world steps 20-30k
/// times a second across processes: a fourth process woken that often takes the agents' core time). The
/// subscriber's buffer of [`crate::STATE_BUFFER`] samples holds 4 ms of states even at that rate.
const POLL: Duration = Duration::from_millis(1);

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
    /// empty after `idle_exit` without one); up to a shutdown state, which comes last. One hand-over per
    /// poll instead of one per state: a recorder's thread that takes them then wakes a thousand times a
    /// second at most.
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
            loop {
                let mut spare = spares.pop().unwrap_or_default();
                let observed = self.take_waiting(world, &mut spare, keep)?;
                if spare.capacity() > 0 {
                    spares.push(spare);
                }
                let Some(observed) = observed else {
                    break;
                };
                let shutdown = observed.shutdown;
                out.push(observed);
                if shutdown {
                    return Ok(());
                }
            }
            if !out.is_empty() || self.idle_exit.is_some_and(|limit| start.elapsed() > limit) {
                return Ok(());
            }
            std::thread::sleep(POLL);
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
