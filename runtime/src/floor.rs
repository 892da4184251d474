//! The transport floor: the round trip of a cluster's own services (the `state` and `actions/<role>`
//! publish-subscribe services and the `step` and `acted` events, opened by [`open_services`] exactly as the
//! world-server and the agents open them) with empty payloads and no work on either side. A pinging process
//! plays the world-server, two echo processes play the worker and station agents; [`ping`] measures what
//! the world-server measures for a step (publish, notify, until both roles answered). `tender bench ipc`
//! prints it beside every row, so a cluster's round trip can be read against the limit of the transport.

use std::time::{Duration, Instant};

use iceoryx2::port::update_connections::UpdateConnections;

use tender_world::{EnergyMode, Role};

use crate::{
    ActionHeader, PeerWait, RuntimeError, StateHeader, WakeUp, create_node, ipc, open_services,
};

/// How long the ping side waits for the echoes to attach (their first answer).
const STARTUP_TIMEOUT: Duration = Duration::from_secs(30);
/// How long it waits for one answer later (a lost step is counted, not waited for forever).
const ANSWER_TIMEOUT: Duration = Duration::from_secs(1);
/// The world-server's own poll while it waits for actions (`server.rs`), so both wait alike.
const CONNECT_POLL: Duration = Duration::from_millis(5);

/// What [`ping`] measured.
#[derive(Clone, Debug, Default)]
pub struct FloorStats {
    /// Round trips in microseconds, sorted (the first, attaching step is left out).
    pub round_trips_us: Vec<f32>,
    /// Steps on which not both roles answered within [`ANSWER_TIMEOUT`].
    pub lost: u64,
}

impl FloorStats {
    /// The `q`-quantile of the round trips in microseconds (NaN without any).
    pub fn quantile(&self, q: f64) -> f64 {
        let n = self.round_trips_us.len();
        if n == 0 {
            return f64::NAN;
        }
        self.round_trips_us[((n - 1) as f64 * q).round() as usize] as f64
    }
}

/// The world-server's side: `rounds` steps of an empty state sample, a step event, and waiting for an
/// empty action sample of each role; then a shutdown state, which ends the echoes.
pub fn ping(cluster: &str, rounds: u64, wake_up: WakeUp) -> Result<FloorStats, RuntimeError> {
    let node = create_node(&format!("tender-floor-ping-{cluster}"))?;
    let services = open_services(&node, cluster)?;
    let state = ipc(
        services
            .state
            .publisher_builder()
            .initial_max_slice_len(1)
            .create(),
        "state publisher",
    )?;
    let (subscribers, notifier, listener) = services.server_step_ports()?;
    let peer_wait = PeerWait::new(wake_up)?;
    let _attached = peer_wait.attach(&listener)?;
    let answers_waiting = || crate::actions_waiting(&subscribers);
    let publish = |step: u64, shutdown: bool| -> Result<(), RuntimeError> {
        let mut sample = ipc(state.loan_slice(0), "loan state")?;
        *sample.user_header_mut() = StateHeader::new(0, 0, 0, step, shutdown, EnergyMode::Hard);
        ipc(sample.send(), "send state")?;
        ipc(notifier.notify(), "notify step")?;
        Ok(())
    };
    let mut stats = FloorStats::default();
    for step in 1..=rounds + 1 {
        let started = Instant::now();
        publish(step, false)?;
        let deadline = started
            + if step == 1 {
                STARTUP_TIMEOUT
            } else {
                ANSWER_TIMEOUT
            };
        let mut answered = [false; 2];
        loop {
            for (role, subscriber) in Role::ALL.into_iter().zip(&subscribers) {
                while let Some(sample) = ipc(subscriber.receive(), "receive actions")? {
                    let h = *sample.user_header();
                    if h.accepts(role, 0, 0, sample.payload().len()) && h.server_step == step {
                        answered[role.index()] = true;
                    }
                }
            }
            if answered == [true, true] {
                break;
            }
            let now = Instant::now();
            if now >= deadline {
                break;
            }
            peer_wait.wait(
                &listener,
                (deadline - now).min(CONNECT_POLL),
                answers_waiting,
                "wait for actions",
            )?;
            ipc(state.update_connections(), "state connections")?;
        }
        if answered != [true, true] {
            if step == 1 {
                return Err(RuntimeError::Cluster(
                    cluster.into(),
                    "the transport floor's echo processes did not answer".into(),
                ));
            }
            stats.lost += 1;
        } else if step > 1 {
            stats
                .round_trips_us
                .push(started.elapsed().as_secs_f32() * 1e6);
        }
    }
    publish(rounds + 2, true)?;
    stats.round_trips_us.sort_by(f32::total_cmp);
    Ok(stats)
}

/// An agent's side: answers every new state with an empty action sample of `role` and an `acted` event,
/// until a shutdown state or `idle_exit` without state. Returns the steps answered.
pub fn echo(
    cluster: &str,
    role: Role,
    idle_exit: Duration,
    wake_up: WakeUp,
) -> Result<u64, RuntimeError> {
    let node = create_node(&format!("tender-floor-echo-{cluster}-{role:?}").to_lowercase())?;
    let services = open_services(&node, cluster)?;
    let subscriber = ipc(
        services.state.subscriber_builder().create(),
        "state subscriber",
    )?;
    let publisher = ipc(
        services.actions[role.index()]
            .publisher_builder()
            .initial_max_slice_len(1)
            .create(),
        "action publisher",
    )?;
    let listener = ipc(services.step.listener_builder().create(), "step listener")?;
    let notifier = ipc(services.acted.notifier_builder().create(), "acted notifier")?;
    let peer_wait = PeerWait::new(wake_up)?;
    let _attached = peer_wait.attach(&listener)?;
    let (mut answered, mut last_step, mut last_state) = (0u64, 0u64, Instant::now());
    loop {
        let mut newest = None;
        while let Some(sample) = ipc(subscriber.receive(), "receive state")? {
            newest = Some(*sample.user_header());
        }
        let Some(h) = newest else {
            if last_state.elapsed() > idle_exit {
                return Ok(answered);
            }
            peer_wait.wait(
                &listener,
                Duration::from_millis(50),
                || ipc(subscriber.has_samples(), "poll state"),
                "wait for a step",
            )?;
            continue;
        };
        last_state = Instant::now();
        if h.shutdown != 0 {
            return Ok(answered);
        }
        if h.server_step <= last_step {
            continue;
        }
        last_step = h.server_step;
        let mut sample = ipc(publisher.loan_slice(0), "loan actions")?;
        *sample.user_header_mut() = ActionHeader::new(role, 0, 0, h.server_step);
        ipc(sample.send(), "send actions")?;
        ipc(notifier.notify(), "notify acted")?;
        answered += 1;
    }
}
