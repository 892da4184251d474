//! An agent process: drives every agent of one role (or both) in every world of a cluster. It reads each
//! state the server publishes, hands the worlds' snapshots to a [`TeamDriver`] (a planner on mirrors of the
//! worlds, [`run`]; or whatever else answers, [`run_driver`]), and answers each step with one action sample
//! per role it drives. It can join at any time (the scenario text and the latest state are kept for late
//! joiners) and can be killed at any time: the server then stops its agents and counts misses until a new
//! one attaches.

use std::time::{Duration, Instant};

use iceoryx2::service::port_factory::PortFactory as _;
use tender_agents::Planner;
use tender_world::{Action, EnergyMode, Role, Scenario, World};

use crate::{ActionHeader, RuntimeError, StateHeader, create_node, ipc, open_services};

/// How often an agent waiting for state checks that the world-server still exists.
pub const SERVER_CHECK_PERIOD: Duration = Duration::from_millis(300);

/// How an agent process runs.
pub struct AgentConfig {
    pub cluster: String,
    /// The roles this process answers for: one (a worker or a station agent), or both (the whole team).
    pub roles: Vec<Role>,
    /// Exit when no state arrived for this long (`None`: wait forever).
    pub idle_exit: Option<Duration>,
    /// The protocol version this agent speaks: [`crate::PROTOCOL_VERSION`] (another value only in tests of
    /// the refusal).
    pub protocol_version: u32,
    /// How the agent sleeps while it waits for the next state.
    pub wake_up: crate::WakeUp,
}

/// Totals of an agent run.
#[derive(Debug, Clone, Default)]
pub struct AgentStats {
    pub answered: u64,
    /// State samples rejected for another protocol version or scenario shape, and snapshots a driver could
    /// not restore.
    pub rejected: u64,
    /// Time from the first state answered to the last answer sent.
    pub active: Duration,
    /// Of `active`, the time spent answering (restoring, planning, sending): the rest is waiting for the
    /// server's next state. Near all of `active`: this agent is the bottleneck.
    pub busy: Duration,
}

/// One state of the server's worlds, as a driver sees it.
pub struct ServerState<'a> {
    /// The server's publication counter ([`StateHeader::server_step`]): it rises by one per published state
    /// over all episodes (per step, or per half-step of a pipelining server).
    pub server_step: u64,
    /// Index in the server's batch of the first world here: `worlds[i]` is world `first_world + i`
    /// (0 unless the server pipelines, [`StateHeader::first_world`]).
    pub first_world: usize,
    pub energy: EnergyMode,
    /// Each world's snapshot ([`World::restore_snapshot`]) and the actions applied in the step that led to
    /// it (every agent's, as [`crate::read_applied_actions`] decodes them).
    pub worlds: Vec<(&'a [u8], &'a [u8])>,
}

/// What a driver says besides its actions.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Answer {
    /// Worlds whose snapshots it could not use (counted as rejected).
    pub rejected: u32,
    /// This was the last answer: the agent process stops after sending it.
    pub stop: bool,
}

/// What answers the server's states: writes, for each world of the state (`actions[i]` for
/// `state.worlds[i]`), an action for every agent of the team (the entries of roles this process does not
/// answer for are ignored).
pub trait TeamDriver {
    fn act(
        &mut self,
        state: &ServerState<'_>,
        actions: &mut [Vec<Action>],
    ) -> Result<Answer, RuntimeError>;
}

/// A planner per world on mirrors restored from the server's snapshots: the agent process of
/// `tender agent`.
struct PlannerDriver<F> {
    base: World,
    make_planner: F,
    /// `Some(role)`: this process answers for one role only, so its planners plan only that role.
    only: Option<Role>,
    mirrors: Vec<World>,
    planners: Vec<Box<dyn Planner>>,
    /// Each mirror's step count at its last state (`u32::MAX`: not seen yet), to tell a new episode.
    last_steps: Vec<u32>,
}

impl<F: Fn(&Scenario) -> Result<Box<dyn Planner>, String>> TeamDriver for PlannerDriver<F> {
    fn act(
        &mut self,
        state: &ServerState<'_>,
        actions: &mut [Vec<Action>],
    ) -> Result<Answer, RuntimeError> {
        while self.mirrors.len() < state.first_world + state.worlds.len() {
            self.mirrors.push(World::with_map(
                self.base.scenario_arc().clone(),
                self.base.map_arc().clone(),
                EnergyMode::Hard,
            ));
            let mut planner =
                (self.make_planner)(self.base.scenario()).map_err(RuntimeError::Planner)?;
            if let Some(role) = self.only {
                // The other role's agent process plans the rest.
                planner.plan_only(role);
            }
            self.planners.push(planner);
            self.last_steps.push(u32::MAX);
        }
        let mut rejected = 0;
        for (i, (snapshot, _)) in state.worlds.iter().enumerate() {
            let w = state.first_world + i;
            let mirror = &mut self.mirrors[w];
            if mirror.restore_snapshot(snapshot).is_err() {
                rejected += 1;
                continue;
            }
            // A new episode, or our first look at this world: plan from here.
            if self.last_steps[w] == u32::MAX || mirror.steps() < self.last_steps[w] {
                self.planners[w].reset(mirror);
            }
            self.last_steps[w] = mirror.steps();
            self.planners[w].act(mirror, &mut actions[i]);
        }
        Ok(Answer {
            rejected,
            stop: false,
        })
    }
}

/// Runs until the server shuts down (or `idle_exit` passes without state). `make_planner` builds one planner
/// per world, for the scenario the server publishes.
pub fn run(
    config: &AgentConfig,
    make_planner: impl Fn(&Scenario) -> Result<Box<dyn Planner>, String>,
) -> Result<AgentStats, RuntimeError> {
    let only = match config.roles[..] {
        [role] => Some(role),
        _ => None,
    };
    run_driver(config, |scenario| {
        Ok(PlannerDriver {
            base: World::new(scenario.clone(), EnergyMode::Hard),
            make_planner,
            only,
            mirrors: Vec::new(),
            planners: Vec::new(),
            last_steps: Vec::new(),
        })
    })
}

/// Runs until the server shuts down (or `idle_exit` passes without state), answering every state with the
/// driver `make_driver` builds for the scenario the server publishes.
pub fn run_driver<D: TeamDriver>(
    config: &AgentConfig,
    make_driver: impl FnOnce(&Scenario) -> Result<D, RuntimeError>,
) -> Result<AgentStats, RuntimeError> {
    if config.roles.is_empty() {
        return Err(RuntimeError::Cluster(
            config.cluster.clone(),
            "an agent process must answer for at least one role".into(),
        ));
    }
    let label = match config.roles[..] {
        [role] => format!("{role:?}"),
        _ => "team".to_string(),
    };
    let node = create_node(&format!("tender-agent-{}-{label}", config.cluster).to_lowercase())?;
    let services = open_services(&node, &config.cluster)?;
    let scenario_subscriber = ipc(
        services.scenario.subscriber_builder().create(),
        "scenario subscriber",
    )?;
    let state_subscriber = ipc(
        services.state.subscriber_builder().create(),
        "state subscriber",
    )?;
    let listener = ipc(services.step.listener_builder().create(), "step listener")?;
    let notifier = ipc(services.acted.notifier_builder().create(), "acted notifier")?;
    let peer_wait = crate::PeerWait::new(config.wake_up)?;
    let _attached = peer_wait.attach(&listener)?;
    let mut last_state = Instant::now();
    let idle = |since: Instant| {
        config
            .idle_exit
            .is_some_and(|limit| since.elapsed() > limit)
    };

    // The scenario, as published by the server (history keeps it for late joiners).
    let scenario = loop {
        if let Some(sample) = ipc(scenario_subscriber.receive(), "receive scenario")? {
            let text = String::from_utf8_lossy(sample.payload()).into_owned();
            break Scenario::from_toml(&text, &format!("cluster {}", config.cluster))?;
        }
        if idle(last_state) {
            return Err(RuntimeError::Cluster(
                config.cluster.clone(),
                "no world-server published a scenario".into(),
            ));
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    let base = World::new(scenario, EnergyMode::Hard);
    let (m, agents) = (base.worker_count(), base.agent_count());
    let snapshot_len = base.snapshot_len();
    let mut driver = make_driver(base.scenario())?;
    let ranges: Vec<(Role, std::ops::Range<usize>)> = config
        .roles
        .iter()
        .map(|&role| match role {
            Role::Worker => (role, 0..m),
            Role::Station => (role, m..agents),
        })
        .collect();
    let mut publishers = Vec::new();
    let mut all_actions: Vec<Vec<Action>> = Vec::new();
    let mut stats = AgentStats::default();
    let mut last_answered = 0u64;
    let mut last_server_check = Instant::now();
    // A state received while looking ahead, answered next.
    let mut ahead = None;
    let mut first_state: Option<Instant> = None;
    loop {
        // The state to answer: the oldest waiting, unless the next one waiting is a newer state of the same
        // worlds (the older is then stale). A pipelining server has one state of each half of its batch in
        // flight; at most two samples are held at once (iceoryx2's default borrow limit).
        let mut current = match ahead.take() {
            Some(sample) => Some(sample),
            None => ipc(state_subscriber.receive(), "receive state")?,
        };
        while let Some(held) = &current {
            let Some(next) = ipc(state_subscriber.receive(), "receive state")? else {
                break;
            };
            if next.user_header().first_world == held.user_header().first_world {
                current = Some(next);
            } else {
                ahead = Some(next);
                break;
            }
        }
        let Some(sample) = current else {
            if idle(last_state) {
                return Ok(stats);
            }
            // A server killed with SIGKILL sends no shutdown: its node is dead, and once iceoryx2's dead-node
            // cleanup has removed it, the state service has no publisher left. Checked while no state
            // arrives, a few times a second.
            if last_state.elapsed() > SERVER_CHECK_PERIOD
                && last_server_check.elapsed() > SERVER_CHECK_PERIOD
            {
                last_server_check = Instant::now();
                let _ = node.try_cleanup_dead_nodes();
                if services.state.dynamic_config().number_of_publishers() == 0 {
                    return Err(RuntimeError::Cluster(
                        config.cluster.clone(),
                        format!(
                            "the world-server is gone (no state for {:.1} s and no process publishes it any more); \
                             this agent exits: start it again with the next world-server",
                            last_state.elapsed().as_secs_f64()
                        ),
                    ));
                }
            }
            peer_wait.wait(
                &listener,
                Duration::from_millis(50),
                || ipc(state_subscriber.has_samples(), "poll state"),
                "wait for a step",
            )?;
            continue;
        };
        last_state = Instant::now();
        let first_answer = *first_state.get_or_insert(last_state);
        let h: StateHeader = *sample.user_header();
        if h.protocol_version != config.protocol_version {
            return Err(RuntimeError::Cluster(
                config.cluster.clone(),
                format!(
                    "the world-server speaks protocol version {}, this agent version {}: run the same tender \
                     build on both sides",
                    h.protocol_version, config.protocol_version
                ),
            ));
        }
        if !h.accepts_snapshots(sample.payload().len(), snapshot_len, agents) {
            stats.rejected += 1;
            continue;
        }
        if h.shutdown != 0 {
            return Ok(stats);
        }
        if h.server_step <= last_answered {
            continue;
        }
        let worlds = h.worlds as usize;
        let first_world = h.first_world as usize;
        if publishers.is_empty() {
            for (role, range) in &ranges {
                publishers.push(ipc(
                    services.actions[role.index()]
                        .publisher_builder()
                        .initial_max_slice_len(worlds * range.len() * 2)
                        // A pipelining server's halves of an odd batch differ by one world.
                        .allocation_strategy(iceoryx2::prelude::AllocationStrategy::PowerOfTwo)
                        .create(),
                    "action publisher",
                )?);
            }
        }
        all_actions.resize_with(worlds, || vec![[0.0, 0.0]; agents]);
        let state = ServerState {
            server_step: h.server_step,
            first_world,
            energy: h.energy_mode(),
            worlds: sample
                .payload()
                .chunks(h.block_len())
                .map(|block| block.split_at(snapshot_len))
                .collect(),
        };
        let answer = driver.act(&state, &mut all_actions)?;
        stats.rejected += answer.rejected as u64;
        drop(state);
        for ((role, range), publisher) in ranges.iter().zip(&publishers) {
            let per_world = range.len() * 2;
            let mut out = ipc(publisher.loan_slice(worlds * per_world), "loan actions")?;
            let mut header = ActionHeader::new(*role, worlds, range.len(), h.server_step);
            header.protocol_version = config.protocol_version;
            header.first_world = h.first_world;
            *out.user_header_mut() = header;
            let payload = out.payload_mut();
            for (w, world_actions) in all_actions.iter().enumerate() {
                crate::write_role_actions(
                    world_actions,
                    range.clone(),
                    &mut payload[w * per_world..(w + 1) * per_world],
                );
            }
            ipc(out.send(), "send actions")?;
        }
        drop(sample);
        ipc(notifier.notify(), "notify acted")?;
        last_answered = h.server_step;
        stats.answered += 1;
        stats.busy += last_state.elapsed();
        stats.active = first_answer.elapsed();
        if answer.stop {
            return Ok(stats);
        }
    }
}
