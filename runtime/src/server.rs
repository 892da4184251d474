//! The world-server: steps a batch of worlds; each step it writes every world's snapshot and every agent's
//! observation straight into loaned iceoryx2 samples, wakes the agents, gathers one action sample per role
//! until the deadline, stops the agents of a role that did not answer (and counts the miss), and steps.

use std::time::{Duration, Instant};

use iceoryx2::port::update_connections::UpdateConnections;

use tender_world::{Action, EnergyMode, Role, Scenario, World};

use crate::{
    ObservationHeader, PROTOCOL_VERSION, RuntimeError, Services, StateHeader, create_node, ipc,
    open_services,
};

/// Longest single wait for actions, so that newly attached agents are served their history promptly.
const CONNECT_POLL: Duration = Duration::from_millis(5);

/// How a world-server runs.
pub struct ServerConfig {
    pub cluster: String,
    pub scenario: Scenario,
    pub mode: EnergyMode,
    /// Worlds stepped together; world `i` of episode round `r` uses seed `seed + r * worlds + i`.
    pub worlds: usize,
    pub seed: u64,
    /// Exit after this many finished (or truncated) episodes over all worlds.
    pub episodes: u64,
    /// How long to wait for each role's actions before stopping its agents for this step.
    pub action_timeout: Duration,
    /// How long the first step waits for the agents to attach (then `action_timeout` applies).
    pub startup_timeout: Duration,
    /// Also stop after this many steps of the batch (for benchmarks).
    pub max_steps: Option<u64>,
    /// Publish every agent's observation each step (learned policies need them; planners that read the
    /// mirrored worlds do not).
    pub publish_observations: bool,
    /// How the server sleeps while it waits for actions.
    pub wake_up: crate::WakeUp,
    /// Step the batch as two halves in a pipeline (with at least two worlds): the server steps one half
    /// while the agents plan for the other, instead of a ping-pong of the whole batch. Every world's
    /// episode is the same, step for step, as without it ([`pipeline_groups`]).
    pub pipeline: bool,
}

/// The groups of worlds a server publishes and steps in turn: the whole batch, or with `pipeline` (and
/// at least two worlds) its two halves. Stepped in this order every step (group 0 of step s, group 1 of
/// step s, group 0 of step s + 1, ...), every world still takes its steps in the same order relative to
/// every other world, and episodes that end in one step take the next seeds in world order, so a
/// pipelined run is the sequential one, episode for episode.
pub fn pipeline_groups(worlds: usize, pipeline: bool) -> Vec<std::ops::Range<usize>> {
    if pipeline && worlds >= 2 {
        vec![0..worlds / 2, worlds / 2..worlds]
    } else {
        std::iter::once(0..worlds).collect()
    }
}

/// One finished episode.
#[derive(Debug, Clone)]
pub struct EpisodeReport {
    pub world: usize,
    pub seed: u64,
    pub steps: u32,
    pub t_finish: Option<f32>,
    pub coverage: f64,
    /// Steps in which each agent's role sent no valid action in time.
    pub misses: Vec<u64>,
}

/// Totals of a server run.
#[derive(Debug, Clone, Default)]
pub struct ServerStats {
    pub steps: u64,
    /// Action samples rejected for another protocol version or a wrong shape.
    pub rejected: u64,
    /// Wall time from the moment every group of worlds had its first answer (the agents' attaching and
    /// their first answer's setup, such as building their planners, excluded).
    pub elapsed: Duration,
    /// Of `steps`, those stepped before `elapsed` began (the first answer's groups): the rate is
    /// `(steps - untimed_steps) / elapsed`.
    pub untimed_steps: u64,
    /// Round trips (state published -> every role's actions in), microseconds, the first excluded: all of
    /// them up to [`ROUND_TRIP_SAMPLES`], beyond that a uniform sample of that many (sorted at the end).
    pub round_trips_us: Vec<f32>,
    /// Round trips seen (the sample's denominator).
    pub round_trips_seen: u64,
    /// Of `elapsed`, the time spent gathering actions (waiting for the agents): the rest is the server's
    /// own work (stepping, writing and publishing). Near all of `elapsed`: the agents are the bottleneck.
    pub waiting: Duration,
    /// State of the sampling generator (xorshift64*).
    sample_state: u64,
}

/// Round trips kept for the quantiles: exact for runs of up to this many steps, a uniform sample beyond,
/// so that a long-running server's memory stays bounded (a one-hour soak once grew it by 57 MB).
pub const ROUND_TRIP_SAMPLES: usize = 100_000;

impl ServerStats {
    /// World steps per second over `elapsed`.
    pub fn rate(&self) -> f64 {
        (self.steps - self.untimed_steps) as f64 / self.elapsed.as_secs_f64().max(1e-9)
    }

    /// The `q`-quantile (0..1) of the round trips, microseconds.
    pub fn round_trip_quantile(&self, q: f64) -> Option<f32> {
        let n = self.round_trips_us.len();
        (n > 0).then(|| self.round_trips_us[((n - 1) as f64 * q).round() as usize])
    }

    /// Adds one round trip to the sample (Vitter's reservoir sampling, Algorithm R).
    fn record_round_trip(&mut self, us: f32) {
        self.round_trips_seen += 1;
        if self.round_trips_us.len() < ROUND_TRIP_SAMPLES {
            self.round_trips_us.push(us);
            return;
        }
        // xorshift64* (Vigna 2016): a fixed seed, so a run's figures do not depend on anything else.
        let mut x = self.sample_state.max(1);
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.sample_state = x;
        let pick = x.wrapping_mul(0x2545_F491_4F6C_DD1D) % self.round_trips_seen;
        if let Some(slot) = self.round_trips_us.get_mut(pick as usize) {
            *slot = us;
        }
    }
}

/// The server's ports of a cluster's services: the scenario (sent once, kept as history for late joiners),
/// state and observation publishers, one action subscriber per role, and the two events.
struct Ports {
    scenario_publisher: iceoryx2::port::publisher::Publisher<ipc::Service, [u8], ()>,
    state_publisher: StatePublisher,
    obs_publisher: ObservationPublisher,
    action_subscribers: [crate::ActionSubscriber; 2],
    notifier: iceoryx2::port::notifier::Notifier<ipc::Service>,
    listener: iceoryx2::port::listener::Listener<ipc::Service>,
}

impl Ports {
    /// Opens every port and publishes the scenario; `state_bytes` and `obs_floats` size one batch's samples.
    fn open(
        services: &Services,
        config: &ServerConfig,
        state_bytes: usize,
        obs_floats: usize,
    ) -> Result<Ports, RuntimeError> {
        let scenario_publisher = ipc(
            services
                .scenario
                .publisher_builder()
                .initial_max_slice_len(config.scenario.text.len().max(1))
                .create(),
            "scenario publisher",
        )?;
        let text = config.scenario.text.as_bytes();
        let sample = ipc(
            scenario_publisher.loan_slice_uninit(text.len()),
            "loan scenario",
        )?;
        ipc(sample.write_from_slice(text).send(), "send scenario")?;
        let state_publisher = ipc(
            services
                .state
                .publisher_builder()
                .initial_max_slice_len(state_bytes)
                .create(),
            "state publisher",
        )?;
        let obs_publisher = ipc(
            services
                .observations
                .publisher_builder()
                .initial_max_slice_len(obs_floats)
                .create(),
            "observation publisher",
        )?;
        let (action_subscribers, notifier, listener) = services.server_step_ports()?;
        Ok(Ports {
            scenario_publisher,
            state_publisher,
            obs_publisher,
            action_subscribers,
            notifier,
            listener,
        })
    }
}

/// A miss for every agent of each role that did not answer this step, in every world.
fn count_misses(
    roles: &[(Role, std::ops::Range<usize>)],
    answered: [bool; 2],
    misses: &mut [Vec<u64>],
) {
    for (role, range) in roles {
        if !answered[role.index()] {
            for per_world in misses.iter_mut() {
                for agent in range.clone() {
                    per_world[agent] += 1;
                }
            }
        }
    }
}

/// Steps every world with its agents' actions; a finished episode is reported (with its misses) and its
/// world reset with the next seed. Returns how many episodes finished.
fn step_worlds(
    first_world: usize,
    worlds: &mut [World],
    actions: &[Action],
    misses: &mut [Vec<u64>],
    next_seed: &mut u64,
    stats: &mut ServerStats,
    on_episode: &mut impl FnMut(&EpisodeReport),
) -> u64 {
    let agents = worlds[0].agent_count();
    let mut finished = 0;
    for (i, world) in worlds.iter_mut().enumerate() {
        world.step(&actions[i * agents..(i + 1) * agents]);
        stats.steps += 1;
        if world.terminated() || world.truncated() {
            on_episode(&EpisodeReport {
                world: first_world + i,
                seed: world.seed(),
                steps: world.steps(),
                t_finish: world.t_finish(),
                coverage: world.coverage(),
                misses: std::mem::replace(&mut misses[i], vec![0; agents]),
            });
            finished += 1;
            world.reset(*next_seed);
            *next_seed += 1;
        }
    }
    finished
}

/// The batch of worlds on one shared map, world `i` starting with seed `config.seed + i`.
fn start_worlds(config: &ServerConfig) -> Vec<World> {
    let first = World::new(config.scenario.clone(), config.mode);
    (0..config.worlds.max(1))
        .map(|i| {
            let mut w = World::with_map(
                first.scenario_arc().clone(),
                first.map_arc().clone(),
                config.mode,
            );
            w.reset(config.seed + i as u64);
            w
        })
        .collect()
}

/// Runs until `config.episodes` episodes have finished; calls `on_episode` for each.
pub fn run(
    config: &ServerConfig,
    mut on_episode: impl FnMut(&EpisodeReport),
) -> Result<ServerStats, RuntimeError> {
    let node = create_node(&format!("tender-world-server-{}", config.cluster))?;
    let services = open_services(&node, &config.cluster)?;
    let mut worlds = start_worlds(config);
    let worlds_n = worlds.len();
    let agents = worlds[0].agent_count();
    let m = worlds[0].worker_count();
    let roles: Vec<(Role, std::ops::Range<usize>)> =
        [(Role::Worker, 0..m), (Role::Station, m..agents)]
            .into_iter()
            .filter(|(_, r)| !r.is_empty())
            .collect();
    let snapshot_len = worlds[0].snapshot_len();
    let obs_len = worlds[0].observations_len();

    let Ports {
        scenario_publisher,
        state_publisher,
        obs_publisher,
        action_subscribers,
        notifier,
        listener,
    } = Ports::open(
        &services,
        config,
        worlds_n * (snapshot_len + agents * crate::APPLIED_ACTION_BYTES),
        worlds_n * obs_len,
    )?;
    let peer_wait = crate::PeerWait::new(config.wake_up)?;
    let _attached = peer_wait.attach(&listener)?;
    let actions_waiting = || crate::actions_waiting(&action_subscribers);

    let mut stats = ServerStats::default();
    let mut warned_version = false;
    let mut start = Instant::now();
    let mut misses = vec![vec![0u64; agents]; worlds_n];
    let mut actions: Vec<Action> = vec![[0.0, 0.0]; worlds_n * agents];
    let mut finished = 0u64;
    let mut next_seed = config.seed + worlds_n as u64;
    let groups = pipeline_groups(worlds_n, config.pipeline);
    // Every publication (one group's state) has its own `server_step`, rising by one; the agents echo it.
    let mut publication = 0u64;
    let mut pending = vec![(0u64, Instant::now()); groups.len()];
    // Answers that came in for another group than the one gathered (kept until their group's turn).
    let mut early: Vec<EarlyAnswer> = Vec::new();
    let mut publish_group = |g: usize,
                             worlds: &[World],
                             actions: &[Action],
                             pending: &mut [(u64, Instant)]|
     -> Result<(), RuntimeError> {
        publication += 1;
        let range = groups[g].clone();
        pending[g] = (publication, Instant::now());
        // Delivers the scenario (history 1) to agents that joined since the last step.
        ipc(
            scenario_publisher.update_connections(),
            "scenario connections",
        )?;
        publish(
            &state_publisher,
            &obs_publisher,
            &Publication {
                worlds: &worlds[range.clone()],
                first_world: range.start,
                applied: &actions[range.start * agents..range.end * agents],
                server_step: publication,
                snapshot_len,
                obs_len,
                shutdown: false,
                with_observations: config.publish_observations,
            },
        )?;
        ipc(notifier.notify(), "notify step").map(|_| ())
    };
    // The first state of group 0 only: the agents attach to it (a late joiner is served the newest state
    // alone), and each later group's first state goes out when its turn comes in step 1.
    publish_group(0, &worlds, &actions, &mut pending)?;
    let mut step = 0u64;
    'steps: loop {
        step += 1;
        for (g, range) in groups.iter().enumerate() {
            if step == 1 && g > 0 {
                publish_group(g, &worlds, &actions, &mut pending)?;
            }
            let (expected, published_at) = pending[g];
            // Gather this group's actions until every role answered or the deadline passed.
            let wait = if step == 1 {
                config.startup_timeout
            } else {
                config.action_timeout
            };
            let gathering = Instant::now();
            let deadline = gathering + wait;
            let mut answered = [false; 2];
            let group_actions = &mut actions[range.start * agents..range.end * agents];
            group_actions.fill([0.0, 0.0]);
            // Only answers to a publication still pending are kept (a group's first state in step 1 goes out
            // after the next state of the groups before it, so publication order is not gathering order).
            early.retain(|answer| pending.iter().any(|(p, _)| *p == answer.server_step));
            for answer in early.iter().filter(|a| a.server_step == expected) {
                let (role, role_range) = &roles[answer.role_slot];
                crate::read_role_actions(&answer.payload, role_range, agents, group_actions);
                answered[role.index()] = true;
            }
            loop {
                for (slot, (role, role_range)) in roles.iter().enumerate() {
                    let subscriber = &action_subscribers[role.index()];
                    while !answered[role.index()] {
                        let Some(sample) = ipc(subscriber.receive(), "receive actions")? else {
                            break;
                        };
                        let h = *sample.user_header();
                        let fits = groups.iter().position(|r| {
                            h.first_world as usize == r.start
                                && h.accepts(
                                    *role,
                                    r.len(),
                                    role_range.len(),
                                    sample.payload().len(),
                                )
                        });
                        let Some(answer_group) = fits else {
                            if h.protocol_version != crate::PROTOCOL_VERSION && !warned_version {
                                warned_version = true;
                                eprintln!(
                                    "world-server {}: refusing actions of protocol version {} (this server speaks {}): \
                                     an agent of another tender build is attached",
                                    config.cluster,
                                    h.protocol_version,
                                    crate::PROTOCOL_VERSION
                                );
                            }
                            stats.rejected += 1;
                            continue;
                        };
                        if h.server_step == expected && answer_group == g {
                            crate::read_role_actions(
                                sample.payload(),
                                role_range,
                                agents,
                                group_actions,
                            );
                            answered[role.index()] = true;
                        } else if answer_group != g && h.server_step == pending[answer_group].0 {
                            // The other group's answer, come in first: kept for its turn.
                            early.push(EarlyAnswer {
                                server_step: h.server_step,
                                role_slot: slot,
                                payload: sample.payload().to_vec(),
                            });
                        }
                        // Anything else is a late answer to an earlier publication.
                    }
                }
                if roles.iter().all(|(r, _)| answered[r.index()]) {
                    break;
                }
                let now = Instant::now();
                if now >= deadline {
                    break;
                }
                peer_wait.wait(
                    &listener,
                    (deadline - now).min(CONNECT_POLL),
                    actions_waiting,
                    "wait for actions",
                )?;
                // Agents that attach now get the scenario and the latest state from the publishers' history.
                ipc(
                    scenario_publisher.update_connections(),
                    "scenario connections",
                )?;
                ipc(state_publisher.update_connections(), "state connections")?;
                ipc(
                    obs_publisher.update_connections(),
                    "observation connections",
                )?;
            }
            if step == 1 {
                // Timing starts once the agents are attached and have answered every group once: a
                // pipelining server's second half is the agents' first look at those worlds, whose setup
                // (a planner per world) is not a step's work.
                if g + 1 == groups.len() {
                    start = Instant::now();
                    stats.untimed_steps = stats.steps;
                }
            } else {
                stats.record_round_trip(published_at.elapsed().as_secs_f32() * 1e6);
                stats.waiting += gathering.elapsed();
            }
            count_misses(&roles, answered, &mut misses[range.clone()]);
            finished += step_worlds(
                range.start,
                &mut worlds[range.clone()],
                &actions[range.start * agents..range.end * agents],
                &mut misses[range.clone()],
                &mut next_seed,
                &mut stats,
                &mut on_episode,
            );
            let last_group = g + 1 == groups.len();
            if last_group
                && (finished >= config.episodes || config.max_steps.is_some_and(|max| step >= max))
            {
                break 'steps;
            }
            publish_group(g, &worlds, &actions, &mut pending)?;
        }
    }
    // Tell the agents we are done.
    publish(
        &state_publisher,
        &obs_publisher,
        &Publication {
            worlds: &worlds,
            first_world: 0,
            applied: &actions,
            server_step: publication + 1,
            snapshot_len,
            obs_len,
            shutdown: true,
            with_observations: config.publish_observations,
        },
    )?;
    ipc(notifier.notify(), "notify shutdown")?;
    stats.elapsed = start.elapsed();
    stats.round_trips_us.sort_by(f32::total_cmp);
    Ok(stats)
}

/// One role's answer for another group than the one being gathered, copied out of its sample.
struct EarlyAnswer {
    server_step: u64,
    /// Index into the server's role list.
    role_slot: usize,
    payload: Vec<f32>,
}

type StatePublisher = iceoryx2::port::publisher::Publisher<ipc::Service, [u8], StateHeader>;
type ObservationPublisher =
    iceoryx2::port::publisher::Publisher<ipc::Service, [f32], ObservationHeader>;

/// What one publication carries.
struct Publication<'a> {
    /// The worlds of this sample, from index `first_world` of the batch.
    worlds: &'a [World],
    first_world: usize,
    /// Actions applied in the last step, world-major.
    applied: &'a [Action],
    server_step: u64,
    snapshot_len: usize,
    obs_len: usize,
    shutdown: bool,
    with_observations: bool,
}

fn publish(
    state: &StatePublisher,
    observations: &ObservationPublisher,
    p: &Publication,
) -> Result<(), RuntimeError> {
    let (worlds, snapshot_len, obs_len) = (p.worlds, p.snapshot_len, p.obs_len);
    let agents = worlds[0].agent_count();
    let actions_len = agents * crate::APPLIED_ACTION_BYTES;
    let block = snapshot_len + actions_len;
    let mut sample = ipc(state.loan_slice(worlds.len() * block), "loan state")?;
    let mut header = StateHeader::new(
        worlds.len(),
        snapshot_len,
        agents,
        p.server_step,
        p.shutdown,
        worlds[0].energy_mode(),
    );
    header.first_world = p.first_world as u32;
    *sample.user_header_mut() = header;
    for (i, (world, chunk)) in worlds
        .iter()
        .zip(sample.payload_mut().chunks_mut(block))
        .enumerate()
    {
        let (snapshot, actions) = chunk.split_at_mut(snapshot_len);
        world.write_snapshot(snapshot);
        crate::write_applied_actions(&p.applied[i * agents..(i + 1) * agents], actions);
    }
    ipc(sample.send(), "send state")?;
    if !p.with_observations {
        return Ok(());
    }
    let mut sample = ipc(
        observations.loan_slice(worlds.len() * obs_len),
        "loan observations",
    )?;
    *sample.user_header_mut() = ObservationHeader {
        protocol_version: PROTOCOL_VERSION,
        worlds: worlds.len() as u32,
        floats_per_world: obs_len as u32,
        first_world: p.first_world as u32,
        server_step: p.server_step,
    };
    for (world, chunk) in worlds.iter().zip(sample.payload_mut().chunks_mut(obs_len)) {
        world.observe_all(chunk);
    }
    ipc(sample.send(), "send observations")?;
    Ok(())
}
