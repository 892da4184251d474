//! An agent process: drives every agent of one role in every world of a cluster. It mirrors the worlds from
//! the server's snapshots, runs any planner on the mirrors, and answers each step with one action sample.
//! It can join at any time (the scenario text and the latest state are kept for late joiners) and can be
//! killed at any time: the server then stops its agents and counts misses until a new one attaches.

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
    pub role: Role,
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
    /// State samples rejected for another protocol version or scenario shape.
    pub rejected: u64,
}

/// Runs until the server shuts down (or `idle_exit` passes without state). `make_planner` builds one planner
/// per world, for the scenario the server publishes.
pub fn run(
    config: &AgentConfig,
    make_planner: impl Fn(&Scenario) -> Result<Box<dyn Planner>, String>,
) -> Result<AgentStats, RuntimeError> {
    let node =
        create_node(&format!("tender-agent-{}-{:?}", config.cluster, config.role).to_lowercase())?;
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
    let role = config.role.index();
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
    let range = if config.role == Role::Worker {
        0..m
    } else {
        m..agents
    };
    let snapshot_len = base.snapshot_len();
    let mut mirrors: Vec<World> = Vec::new();
    let mut planners: Vec<Box<dyn Planner>> = Vec::new();
    let mut last_steps: Vec<u32> = Vec::new();
    let mut publisher = None;
    let mut all_actions: Vec<Action> = vec![[0.0, 0.0]; agents];
    let mut stats = AgentStats::default();
    let mut last_answered = 0u64;
    let mut last_server_check = Instant::now();
    loop {
        // The newest state; older ones are stale.
        let mut newest = None;
        while let Some(sample) = ipc(state_subscriber.receive(), "receive state")? {
            newest = Some(sample);
        }
        let Some(sample) = newest else {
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
        while mirrors.len() < worlds {
            mirrors.push(World::with_map(
                base.scenario_arc().clone(),
                base.map_arc().clone(),
                EnergyMode::Hard,
            ));
            let mut planner = make_planner(base.scenario()).map_err(RuntimeError::Planner)?;
            // This process answers for one role: the other role's agent process plans the rest.
            planner.plan_only(config.role);
            planners.push(planner);
            last_steps.push(u32::MAX);
        }
        if publisher.is_none() {
            publisher = Some(ipc(
                services.actions[role]
                    .publisher_builder()
                    .initial_max_slice_len(worlds * range.len() * 2)
                    .create(),
                "action publisher",
            )?);
        }
        let publisher = publisher.as_ref().expect("just made");
        let mut out = ipc(
            publisher.loan_slice(worlds * range.len() * 2),
            "loan actions",
        )?;
        let mut header = ActionHeader::new(config.role, worlds, range.len(), h.server_step);
        header.protocol_version = config.protocol_version;
        *out.user_header_mut() = header;
        let payload = out.payload_mut();
        for (w, block) in sample
            .payload()
            .chunks(snapshot_len + h.actions_len as usize)
            .enumerate()
        {
            let mirror = &mut mirrors[w];
            if mirror.restore_snapshot(&block[..snapshot_len]).is_err() {
                stats.rejected += 1;
                continue;
            }
            // A new episode, or our first look at this world: plan from here.
            if last_steps[w] == u32::MAX || mirror.steps() < last_steps[w] {
                planners[w].reset(mirror);
            }
            last_steps[w] = mirror.steps();
            planners[w].act(mirror, &mut all_actions);
            let per_world = range.len() * 2;
            crate::write_role_actions(
                &all_actions,
                range.clone(),
                &mut payload[w * per_world..(w + 1) * per_world],
            );
        }
        drop(sample);
        ipc(out.send(), "send actions")?;
        ipc(notifier.notify(), "notify acted")?;
        last_answered = h.server_step;
        stats.answered += 1;
    }
}
