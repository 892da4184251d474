//! The multi-process runtime: a world-server steps a batch of worlds and publishes their state and
//! observations over iceoryx2 zero-copy shared memory; agent processes (one per role) answer with actions
//! before a deadline. It knows nothing of learning: agents run any `Planner`.
//!
//! Message types live here, `#[repr(C)]` with fixed iceoryx2 type names and a protocol version. Services of
//! a cluster are named `tender/<cluster>/...`, so clusters with different names never see each other:
//! - `scenario` (`[u8]`, history 1): the scenario TOML text, for agents that join late.
//! - `state` (`[u8]` with [`StateHeader`]): every world's snapshot (`World::write_snapshot`) and the actions
//!   applied in the step that produced it (observers record them).
//! - `observations` (`[f32]` with [`ObservationHeader`]): every agent's observation, written by the world
//!   straight into the loaned sample.
//! - `actions/worker`, `actions/station` (`[f32]` with [`ActionHeader`]): one role's actions for every world.
//! - events `step` (server to agents) and `acted` (agents to server) wake the other side.
//!
//! Distributed training has its own services under `tender/<cluster>/training/...` ([`open_training_services`]):
//! - `run` (`[u8]` with [`TrainingRunHeader`], history 1): what the learner trains (scenario, stage,
//!   hyperparameters, as JSON the tools layer writes and reads), for rollout workers that join late.
//! - `weights` (`[f32]` with [`WeightsHeader`], history 1): the latest actor weights and their version.
//! - `trajectories/<id>` (`[f32]` with [`TrajectoryHeader`]), one per rollout worker: fixed-layout
//!   trajectory chunks ([`TrajectorySections`]); no overflow, so a slow learner holds the workers back
//!   instead of losing chunks.
//! - event `training/chunk` (rollout workers to the learner) wakes the learner.
//!
//! The runtime only moves and checks these shapes; what the numbers mean is the trainer's business.

pub mod agent;
pub mod floor;
pub mod observer;
pub mod server;
pub mod training;

use iceoryx2::prelude::*;

/// Bumped on any change of a message layout or meaning; peers with another version are rejected.
/// Version 2: `first_world` in the state, observation and action headers (a pipelining server sends each
/// half of its batch in its own samples). Version 3: snapshots of layout `TWS2`, with the coverage digest
/// that lets a mirror one step behind derive the coverage (`tender_world::Restored::NextStep`).
pub const PROTOCOL_VERSION: u32 = 3;

/// Header of a `state` sample.
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("TenderStateHeader")]
pub struct StateHeader {
    pub protocol_version: u32,
    /// `size_of::<StateHeader>()`, a cheap layout check.
    pub header_size: u32,
    pub worlds: u32,
    /// Bytes of one world's snapshot; the payload is `worlds * snapshot_len` bytes.
    pub snapshot_len: u32,
    /// Incremented every step over all episodes; agents echo it in their actions.
    pub server_step: u64,
    /// 1 in the last sample before the server exits.
    pub shutdown: u32,
    /// Bytes after each world's snapshot: the actions applied in the step that led to this state
    /// (`agents * 2` little-endian f32); a world's block is `snapshot_len + actions_len` bytes.
    pub actions_len: u32,
    /// 0 hard, 1 soft energy: observers that step their own copy need it.
    pub energy: u32,
    /// Index, in the server's batch, of the first world of this sample (0 unless the server pipelines:
    /// `ServerConfig::pipeline`, each half of the batch in its own samples); the payload holds `worlds`
    /// worlds from there.
    pub first_world: u32,
}

/// Header of an `observations` sample.
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("TenderObservationHeader")]
pub struct ObservationHeader {
    pub protocol_version: u32,
    pub worlds: u32,
    /// Floats of one world's observations (`World::observations_len`).
    pub floats_per_world: u32,
    /// Index of the first world of this sample in the server's batch (see [`StateHeader::first_world`]).
    pub first_world: u32,
    pub server_step: u64,
}

/// Header of an `actions/<role>` sample.
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("TenderActionHeader")]
pub struct ActionHeader {
    pub protocol_version: u32,
    pub header_size: u32,
    /// 0 worker, 1 station.
    pub role: u32,
    pub worlds: u32,
    /// Agents of this role per world; the payload is `worlds * agents * 2` floats.
    pub agents: u32,
    /// Index of the first world these actions are for, echoed from the state
    /// ([`StateHeader::first_world`]).
    pub first_world: u32,
    /// The `server_step` of the state these actions answer.
    pub server_step: u64,
}

/// Header of a `training/run` sample; the payload is the run description (UTF-8 JSON).
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("TenderTrainingRunHeader")]
pub struct TrainingRunHeader {
    pub protocol_version: u32,
    pub header_size: u32,
    /// A random number the learner draws for each stage it trains; weights and chunks carry it, so that
    /// nothing from another learner (a killed one, an earlier stage) is ever mixed in.
    pub learner_run: u64,
}

/// Header of a `training/weights` sample; the payload is every actor parameter in the trainer's fixed
/// order (`floats` of them).
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("TenderWeightsHeader")]
pub struct WeightsHeader {
    pub protocol_version: u32,
    pub header_size: u32,
    pub learner_run: u64,
    /// Updates behind these weights; chunks echo it, and the learner measures their lag with it.
    pub version: u64,
    pub agent_steps: u64,
    pub floats: u64,
    /// The coverage-goal curriculum's level, which rollout workers follow.
    pub goal_level: u32,
    /// 1 in the last sample before the learner exits: rollout workers exit too.
    pub shutdown: u32,
    /// Team steps (decisions x worlds) each rollout worker sends on these weights before it waits for the
    /// next ones (its share of the learner's next update), so that nothing is collected only to be
    /// dropped as stale; 0: no limit. The learner raises it (same version) when it waits too long.
    pub chunk_quota: u32,
    pub reserved: u32,
}

/// Header of a `training/trajectories` sample: one chunk of `horizon` decisions of `worlds` worlds.
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("TenderTrajectoryHeader")]
pub struct TrajectoryHeader {
    pub protocol_version: u32,
    pub header_size: u32,
    pub learner_run: u64,
    /// The weights version the chunk's actions were sampled with.
    pub weights_version: u64,
    /// Chunks this rollout worker sent before this one in this run.
    pub sequence: u64,
    pub rollout_id: u32,
    pub horizon: u32,
    pub worlds: u32,
    pub workers: u32,
    pub stations: u32,
    pub worker_obs_len: u32,
    pub station_obs_len: u32,
    /// Episodes that ended inside the chunk (each has a final observation and an episode end).
    pub finals: u32,
    /// The rollout worker's process id (for `tender cluster status`).
    pub pid: u32,
    pub reserved: u32,
}

/// Floats per action in a trajectory chunk (linear, angular).
pub const TRAJECTORY_ACTION_FLOATS: usize = 2;

/// Floats per ended episode in a trajectory chunk (return, coverage, T_finish or -1, steps, success).
pub const EPISODE_END_FLOATS: usize = 5;

/// Largest shapes a trajectory header may declare (far beyond any real run; they keep a damaged header's
/// arithmetic small).
const MAX_TRAJECTORY_WORLDS: usize = 4096;
const MAX_TRAJECTORY_HORIZON: usize = 100_000;
const MAX_TRAJECTORY_AGENTS: usize = 1024;
const MAX_OBSERVATION_FLOATS: usize = 1 << 20;

/// The sections of a trajectory payload, in payload order. `S` is `&[f32]` to read, `&mut [f32]` to write.
/// Rows are `[t][world]` team steps; agent rows within a team step are workers, then stations.
#[derive(Debug)]
pub struct TrajectorySections<S> {
    /// `(horizon + 1) · worlds · workers · worker_obs_len`: the last row is the state after the chunk.
    pub worker_obs: S,
    pub station_obs: S,
    /// `horizon · worlds · (workers + stations) · 2`: raw actions and their per-component log-probs.
    pub actions: S,
    pub log_probs: S,
    /// `horizon · worlds` each: rewards, end flags (0 or 1), and the index of the row's final observation
    /// (-1 where no episode ended).
    pub rewards: S,
    pub terminated: S,
    pub truncated: S,
    pub final_index: S,
    /// `finals · workers · worker_obs_len`, `finals · stations · station_obs_len`.
    pub final_worker_obs: S,
    pub final_station_obs: S,
    /// `finals · EPISODE_END_FLOATS`.
    pub episodes: S,
}

/// Why a trajectory or weights sample was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MessageError {
    #[error("protocol version {found} (this build speaks {PROTOCOL_VERSION})")]
    Version { found: u32 },
    #[error("header size {found} (expected {expected})")]
    HeaderSize { found: u32, expected: usize },
    #[error("{field} = {value} is out of range (at most {max})")]
    Shape {
        field: &'static str,
        value: u64,
        max: usize,
    },
    #[error("payload of {found} floats; the header's shape needs {expected}")]
    PayloadLength { found: usize, expected: usize },
}

impl TrajectoryHeader {
    /// Section lengths in payload order (see [`TrajectorySections`]), or why the shape is not acceptable.
    pub fn section_lens(&self) -> Result<[usize; 11], MessageError> {
        if self.protocol_version != PROTOCOL_VERSION {
            return Err(MessageError::Version {
                found: self.protocol_version,
            });
        }
        if self.header_size as usize != size_of::<TrajectoryHeader>() {
            return Err(MessageError::HeaderSize {
                found: self.header_size,
                expected: size_of::<TrajectoryHeader>(),
            });
        }
        let bounded = |field: &'static str, value: u32, max: usize| {
            if value as usize > max {
                Err(MessageError::Shape {
                    field,
                    value: value as u64,
                    max,
                })
            } else {
                Ok(value as usize)
            }
        };
        let horizon = bounded("horizon", self.horizon, MAX_TRAJECTORY_HORIZON)?;
        let worlds = bounded("worlds", self.worlds, MAX_TRAJECTORY_WORLDS)?;
        let workers = bounded("workers", self.workers, MAX_TRAJECTORY_AGENTS)?;
        let stations = bounded("stations", self.stations, MAX_TRAJECTORY_AGENTS)?;
        let w_len = bounded(
            "worker_obs_len",
            self.worker_obs_len,
            MAX_OBSERVATION_FLOATS,
        )?;
        let s_len = bounded(
            "station_obs_len",
            self.station_obs_len,
            MAX_OBSERVATION_FLOATS,
        )?;
        let rows = horizon * worlds;
        let finals = bounded("finals", self.finals, rows)?;
        let slots = workers + stations;
        // Bounded factors: horizon · worlds < 2^29 and agents · floats ≤ 2^30, so no product or sum overflows.
        let lens = [
            (rows + worlds) * workers * w_len,
            (rows + worlds) * stations * s_len,
            rows * slots * TRAJECTORY_ACTION_FLOATS,
            rows * slots * TRAJECTORY_ACTION_FLOATS,
            rows,
            rows,
            rows,
            rows,
            finals * workers * w_len,
            finals * stations * s_len,
            finals * EPISODE_END_FLOATS,
        ];
        let total: usize = lens.iter().sum();
        // A payload beyond this is no chunk any rollout worker sends (4 GiB of floats).
        const MAX_PAYLOAD: usize = 1 << 30;
        if total > MAX_PAYLOAD {
            return Err(MessageError::Shape {
                field: "payload floats",
                value: total as u64,
                max: MAX_PAYLOAD,
            });
        }
        Ok(lens)
    }

    /// Floats of the payload this header describes.
    pub fn payload_len(&self) -> Result<usize, MessageError> {
        Ok(self.section_lens()?.iter().sum())
    }

    /// The section lengths, after checking that a payload of `len` floats is exactly what they need.
    fn lens_for(&self, len: usize) -> Result<[usize; 11], MessageError> {
        let lens = self.section_lens()?;
        let expected: usize = lens.iter().sum();
        if len != expected {
            return Err(MessageError::PayloadLength {
                found: len,
                expected,
            });
        }
        Ok(lens)
    }

    /// The sections of `payload`, after checking the header and the payload's length. (The numbers
    /// themselves, finite values and consistent end flags, are the trainer's check: `ChunkView::check`.)
    pub fn split<'a>(
        &self,
        payload: &'a [f32],
    ) -> Result<TrajectorySections<&'a [f32]>, MessageError> {
        let mut rest = payload;
        Ok(TrajectorySections::from_parts(
            self.lens_for(payload.len())?.map(|len| {
                let (head, tail) = rest.split_at(len);
                rest = tail;
                head
            }),
        ))
    }

    /// The sections of a payload being written (it must be [`TrajectoryHeader::payload_len`] long).
    pub fn split_mut<'a>(
        &self,
        payload: &'a mut [f32],
    ) -> Result<TrajectorySections<&'a mut [f32]>, MessageError> {
        let lens = self.lens_for(payload.len())?;
        let mut rest = payload;
        Ok(TrajectorySections::from_parts(lens.map(|len| {
            let (head, tail) = std::mem::take(&mut rest).split_at_mut(len);
            rest = tail;
            head
        })))
    }
}

impl<S> TrajectorySections<S> {
    /// The sections from their parts in payload order.
    fn from_parts(parts: [S; 11]) -> TrajectorySections<S> {
        let [
            worker_obs,
            station_obs,
            actions,
            log_probs,
            rewards,
            terminated,
            truncated,
            final_index,
            final_worker_obs,
            final_station_obs,
            episodes,
        ] = parts;
        TrajectorySections {
            worker_obs,
            station_obs,
            actions,
            log_probs,
            rewards,
            terminated,
            truncated,
            final_index,
            final_worker_obs,
            final_station_obs,
            episodes,
        }
    }
}

impl WeightsHeader {
    /// Checks the header and that the payload holds exactly `floats` floats.
    pub fn check(&self, payload_len: usize) -> Result<(), MessageError> {
        if self.protocol_version != PROTOCOL_VERSION {
            return Err(MessageError::Version {
                found: self.protocol_version,
            });
        }
        if self.header_size as usize != size_of::<WeightsHeader>() {
            return Err(MessageError::HeaderSize {
                found: self.header_size,
                expected: size_of::<WeightsHeader>(),
            });
        }
        if self.floats != payload_len as u64 {
            return Err(MessageError::PayloadLength {
                found: payload_len,
                expected: self.floats.min(usize::MAX as u64) as usize,
            });
        }
        Ok(())
    }
}

impl TrainingRunHeader {
    pub fn new(learner_run: u64) -> TrainingRunHeader {
        TrainingRunHeader {
            protocol_version: PROTOCOL_VERSION,
            header_size: size_of::<TrainingRunHeader>() as u32,
            learner_run,
        }
    }

    pub fn check(&self) -> Result<(), MessageError> {
        if self.protocol_version != PROTOCOL_VERSION {
            return Err(MessageError::Version {
                found: self.protocol_version,
            });
        }
        if self.header_size as usize != size_of::<TrainingRunHeader>() {
            return Err(MessageError::HeaderSize {
                found: self.header_size,
                expected: size_of::<TrainingRunHeader>(),
            });
        }
        Ok(())
    }
}

impl StateHeader {
    /// The header of a state sample of `worlds` worlds (one snapshot of `snapshot_len` bytes and the applied
    /// actions of `agents` agents each).
    pub fn new(
        worlds: usize,
        snapshot_len: usize,
        agents: usize,
        server_step: u64,
        shutdown: bool,
        energy: tender_world::EnergyMode,
    ) -> StateHeader {
        StateHeader {
            protocol_version: PROTOCOL_VERSION,
            header_size: size_of::<StateHeader>() as u32,
            worlds: worlds as u32,
            snapshot_len: snapshot_len as u32,
            server_step,
            shutdown: shutdown as u32,
            actions_len: (agents * APPLIED_ACTION_BYTES) as u32,
            energy: match energy {
                tender_world::EnergyMode::Hard => 0,
                tender_world::EnergyMode::Soft => 1,
            },
            first_world: 0,
        }
    }

    /// Whether a sample with this header and a payload of `payload_len` bytes is well formed: this protocol
    /// version and layout, whole actions, and a payload of exactly `worlds` blocks.
    pub fn is_well_formed(&self, payload_len: usize) -> bool {
        self.protocol_version == PROTOCOL_VERSION
            && self.header_size as usize == size_of::<StateHeader>()
            && (self.actions_len as usize).is_multiple_of(APPLIED_ACTION_BYTES)
            // Checked: a damaged header's worlds x block length can overflow (found by fuzzing).
            && (self.worlds as usize).checked_mul(self.block_len()) == Some(payload_len)
    }

    /// Whether a well-formed sample (see [`StateHeader::is_well_formed`]) also fits a mirror whose
    /// snapshots are `snapshot_len` bytes, for `agents` agents: what an agent checks before restoring.
    pub fn accepts_snapshots(
        &self,
        payload_len: usize,
        snapshot_len: usize,
        agents: usize,
    ) -> bool {
        self.is_well_formed(payload_len)
            && self.snapshot_len as usize == snapshot_len
            && self.actions_len as usize == agents * APPLIED_ACTION_BYTES
    }

    /// Bytes of one world's block: its snapshot, then its applied actions.
    pub fn block_len(&self) -> usize {
        self.snapshot_len as usize + self.actions_len as usize
    }
}

impl ActionHeader {
    /// The header of `role`'s actions (`agents` per world) for `worlds` worlds, answering `server_step`.
    pub fn new(
        role: tender_world::Role,
        worlds: usize,
        agents: usize,
        server_step: u64,
    ) -> ActionHeader {
        ActionHeader {
            protocol_version: PROTOCOL_VERSION,
            header_size: size_of::<ActionHeader>() as u32,
            role: role.index() as u32,
            worlds: worlds as u32,
            agents: agents as u32,
            first_world: 0,
            server_step,
        }
    }

    /// Whether a sample with this header and `payload_len` floats is a well-formed answer of `role` for
    /// `worlds` worlds of `agents` agents of that role (for any step).
    pub fn accepts(
        &self,
        role: tender_world::Role,
        worlds: usize,
        agents: usize,
        payload_len: usize,
    ) -> bool {
        self.protocol_version == PROTOCOL_VERSION
            && self.header_size as usize == size_of::<ActionHeader>()
            && self.role as usize == role.index()
            && self.worlds as usize == worlds
            && self.agents as usize == agents
            && payload_len == worlds * agents * 2
    }
}

impl StateHeader {
    /// The energy rule of the worlds, as the server set it.
    pub fn energy_mode(&self) -> tender_world::EnergyMode {
        if self.energy == 1 {
            tender_world::EnergyMode::Soft
        } else {
            tender_world::EnergyMode::Hard
        }
    }
}

// The payload layouts, each encoded and decoded here only.

/// Bytes of one agent's applied action in a state block: (linear, angular) as little-endian `f32`s.
pub const APPLIED_ACTION_BYTES: usize = 8;

/// Writes the actions applied to one world (all its agents) after its snapshot in a state block.
pub fn write_applied_actions(applied: &[tender_world::Action], out: &mut [u8]) {
    for (action, bytes) in applied
        .iter()
        .zip(out.chunks_exact_mut(APPLIED_ACTION_BYTES))
    {
        bytes[..4].copy_from_slice(&action[0].to_le_bytes());
        bytes[4..].copy_from_slice(&action[1].to_le_bytes());
    }
}

/// Reads what [`write_applied_actions`] wrote.
pub fn read_applied_actions(bytes: &[u8]) -> Vec<tender_world::Action> {
    let f = |b: &[u8]| f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
    bytes
        .chunks_exact(APPLIED_ACTION_BYTES)
        .map(|b| [f(&b[..4]), f(&b[4..])])
        .collect()
}

/// Writes the actions of one world's agents `range` (taken from `all`, every agent of the world) into that
/// world's part of an `actions/<role>` payload (`range.len() * 2` floats).
pub fn write_role_actions(
    all: &[tender_world::Action],
    range: std::ops::Range<usize>,
    out: &mut [f32],
) {
    for (agent, pair) in range.zip(out.chunks_exact_mut(2)) {
        pair.copy_from_slice(&all[agent]);
    }
}

/// Scatters an `actions/<role>` payload (`(worlds, range.len(), 2)` floats) into the batch's actions
/// (world-major, `agents` per world).
pub fn read_role_actions(
    payload: &[f32],
    range: &std::ops::Range<usize>,
    agents: usize,
    actions: &mut [tender_world::Action],
) {
    for (w, per_world) in payload.chunks_exact(range.len() * 2).enumerate() {
        for (agent, action) in range.clone().zip(per_world.chunks_exact(2)) {
            actions[w * agents + agent] = [action[0], action[1]];
        }
    }
}

/// Why the runtime stopped.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    #[error("iceoryx2: {context}: {detail}")]
    Ipc { context: String, detail: String },
    #[error("cluster `{0}`: {1}")]
    Cluster(String, String),
    #[error(transparent)]
    Scenario(#[from] tender_world::ScenarioError),
    #[error("planner: {0}")]
    Planner(String),
}

pub(crate) fn ipc<T, E: core::fmt::Debug>(
    result: Result<T, E>,
    context: &str,
) -> Result<T, RuntimeError> {
    result.map_err(|e| RuntimeError::Ipc {
        context: context.to_string(),
        detail: format!("{e:?}"),
    })
}

/// Checks a cluster name: it becomes part of service names.
pub fn check_cluster_name(name: &str) -> Result<(), RuntimeError> {
    if name.is_empty()
        || name.len() > 64
        || !name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
    {
        return Err(RuntimeError::Cluster(
            name.to_string(),
            "a cluster name is 1-64 characters of letters, digits, `-` and `_`".into(),
        ));
    }
    Ok(())
}

/// The services of one cluster, opened or created with the same settings by every process.
pub struct Services {
    pub scenario:
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [u8], ()>,
    pub state: iceoryx2::service::port_factory::publish_subscribe::PortFactory<
        ipc::Service,
        [u8],
        StateHeader,
    >,
    pub observations: iceoryx2::service::port_factory::publish_subscribe::PortFactory<
        ipc::Service,
        [f32],
        ObservationHeader,
    >,
    pub actions: [iceoryx2::service::port_factory::publish_subscribe::PortFactory<
        ipc::Service,
        [f32],
        ActionHeader,
    >; 2],
    pub step: iceoryx2::service::port_factory::event::PortFactory<ipc::Service>,
    pub acted: iceoryx2::service::port_factory::event::PortFactory<ipc::Service>,
}

/// A world-server's subscriber to one role's actions.
pub type ActionSubscriber =
    iceoryx2::port::subscriber::Subscriber<ipc::Service, [f32], ActionHeader>;

/// What [`Services::server_step_ports`] opens.
pub type ServerStepPorts = (
    [ActionSubscriber; 2],
    iceoryx2::port::notifier::Notifier<ipc::Service>,
    iceoryx2::port::listener::Listener<ipc::Service>,
);

impl Services {
    /// The world-server's side of the step: subscribers to both roles' actions (worker, station), the
    /// `step` notifier and the `acted` listener.
    pub fn server_step_ports(&self) -> Result<ServerStepPorts, RuntimeError> {
        let subscribers = [
            ipc(
                self.actions[0].subscriber_builder().create(),
                "worker action subscriber",
            )?,
            ipc(
                self.actions[1].subscriber_builder().create(),
                "station action subscriber",
            )?,
        ];
        let notifier = ipc(self.step.notifier_builder().create(), "step notifier")?;
        let listener = ipc(self.acted.listener_builder().create(), "acted listener")?;
        Ok((subscribers, notifier, listener))
    }
}

/// State samples a subscriber can hold: room for an observer that is briefly slower than the server.
pub const STATE_BUFFER: usize = 128;

/// Publishers and subscribers a cluster allows (agents come and go during live swaps).
pub const MAX_PORTS: usize = 8;

/// Samples an `observations` subscriber can hold.
pub const OBSERVATION_BUFFER: usize = 2;

/// Samples an `actions/<role>` subscriber can hold.
pub const ACTION_BUFFER: usize = 4;

/// One field of a message header: name, byte offset, byte size (all fields are `u32` or `u64`).
pub type FieldLayout = (&'static str, usize, usize);

/// The iceoryx2 type name, size, alignment and fields of every message header, for peers in other
/// languages (the Python agent's ctypes mirrors are checked against this).
pub fn message_layouts() -> Vec<(&'static str, usize, usize, Vec<FieldLayout>)> {
    macro_rules! layout {
        ($t:ty, [$($field:ident),*]) => {
            (
                // SAFETY: `type_name` only returns the `#[type_name]` string; its safety contract (the
                // same layout in every language) is what this function's caller checks.
                unsafe { <$t as ZeroCopySend>::type_name() },
                size_of::<$t>(),
                align_of::<$t>(),
                vec![$((
                    stringify!($field),
                    std::mem::offset_of!($t, $field),
                    size_of_val(&<$t>::default().$field),
                )),*],
            )
        };
    }
    vec![
        layout!(
            StateHeader,
            [
                protocol_version,
                header_size,
                worlds,
                snapshot_len,
                server_step,
                shutdown,
                actions_len,
                energy,
                first_world
            ]
        ),
        layout!(
            ObservationHeader,
            [
                protocol_version,
                worlds,
                floats_per_world,
                first_world,
                server_step
            ]
        ),
        layout!(
            ActionHeader,
            [
                protocol_version,
                header_size,
                role,
                worlds,
                agents,
                first_world,
                server_step
            ]
        ),
        layout!(
            TrainingRunHeader,
            [protocol_version, header_size, learner_run]
        ),
        layout!(
            WeightsHeader,
            [
                protocol_version,
                header_size,
                learner_run,
                version,
                agent_steps,
                floats,
                goal_level,
                shutdown,
                chunk_quota,
                reserved
            ]
        ),
        layout!(
            TrajectoryHeader,
            [
                protocol_version,
                header_size,
                learner_run,
                weights_version,
                sequence,
                rollout_id,
                horizon,
                worlds,
                workers,
                stations,
                worker_obs_len,
                station_obs_len,
                finals,
                pid,
                reserved
            ]
        ),
    ]
}

fn name(cluster: &str, suffix: &str) -> Result<ServiceName, RuntimeError> {
    ipc(
        ServiceName::new(&format!("tender/{cluster}/{suffix}")),
        "service name",
    )
}

/// Opens (or creates) every service of `cluster`.
pub fn open_services(node: &Node<ipc::Service>, cluster: &str) -> Result<Services, RuntimeError> {
    check_cluster_name(cluster)?;
    let scenario = ipc(
        node.service_builder(&name(cluster, "scenario")?)
            .publish_subscribe::<[u8]>()
            .history_size(1)
            .subscriber_max_buffer_size(1)
            .max_publishers(MAX_PORTS)
            .max_subscribers(MAX_PORTS)
            .open_or_create(),
        "scenario service",
    )?;
    let state = ipc(
        node.service_builder(&name(cluster, "state")?)
            .publish_subscribe::<[u8]>()
            .user_header::<StateHeader>()
            .history_size(1)
            .subscriber_max_buffer_size(STATE_BUFFER)
            .max_publishers(MAX_PORTS)
            .max_subscribers(MAX_PORTS)
            .open_or_create(),
        "state service",
    )?;
    let observations = ipc(
        node.service_builder(&name(cluster, "observations")?)
            .publish_subscribe::<[f32]>()
            .user_header::<ObservationHeader>()
            .history_size(1)
            .subscriber_max_buffer_size(OBSERVATION_BUFFER)
            .max_publishers(MAX_PORTS)
            .max_subscribers(MAX_PORTS)
            .open_or_create(),
        "observation service",
    )?;
    let action = |role: &str| {
        ipc(
            node.service_builder(&name(cluster, &format!("actions/{role}"))?)
                .publish_subscribe::<[f32]>()
                .user_header::<ActionHeader>()
                .subscriber_max_buffer_size(ACTION_BUFFER)
                .max_publishers(MAX_PORTS)
                .max_subscribers(MAX_PORTS)
                .open_or_create(),
            "action service",
        )
    };
    let event = |suffix: &str| {
        ipc(
            node.service_builder(&name(cluster, suffix)?)
                .event()
                .max_notifiers(MAX_PORTS)
                .max_listeners(MAX_PORTS)
                .open_or_create(),
            "event service",
        )
    };
    Ok(Services {
        scenario,
        state,
        observations,
        actions: [action("worker")?, action("station")?],
        step: event("step")?,
        acted: event("acted")?,
    })
}

/// Rollout workers a cluster allows at once.
pub const MAX_ROLLOUT_WORKERS: usize = 16;

/// Chunks a learner's subscriber holds per rollout worker: a worker whose chunk finds the buffer full
/// waits and retries rather than dropping it (no overflow on this service).
pub const TRAJECTORY_BUFFER: usize = 2;

pub(crate) type PubSub<P, H> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, P, H>;

/// The distributed-training services of one cluster (see the crate docs) that the learner and every
/// rollout worker share, opened or created with the same settings by all of them.
pub struct TrainingServices {
    pub run: PubSub<[u8], TrainingRunHeader>,
    pub weights: PubSub<[f32], WeightsHeader>,
    /// Rollout workers notify it after each chunk; the learner waits on it.
    pub chunk: iceoryx2::service::port_factory::event::PortFactory<ipc::Service>,
}

/// Ports on the shared services: every rollout worker, the learner, a restarted learner whose killed
/// predecessor is not cleaned up yet, and an observer.
const TRAINING_PORTS: usize = MAX_ROLLOUT_WORKERS + 4;

/// Opens (or creates) the shared distributed-training services of `cluster`.
pub fn open_training_services(
    node: &Node<ipc::Service>,
    cluster: &str,
) -> Result<TrainingServices, RuntimeError> {
    check_cluster_name(cluster)?;
    let run = ipc(
        node.service_builder(&name(cluster, "training/run")?)
            .publish_subscribe::<[u8]>()
            .user_header::<TrainingRunHeader>()
            .history_size(1)
            .subscriber_max_buffer_size(1)
            .max_publishers(4)
            .max_subscribers(TRAINING_PORTS)
            .open_or_create(),
        "training run service",
    )?;
    let weights = ipc(
        node.service_builder(&name(cluster, "training/weights")?)
            .publish_subscribe::<[f32]>()
            .user_header::<WeightsHeader>()
            .history_size(1)
            .subscriber_max_buffer_size(1)
            .max_publishers(4)
            .max_subscribers(TRAINING_PORTS)
            .open_or_create(),
        "weights service",
    )?;
    let chunk = ipc(
        node.service_builder(&name(cluster, "training/chunk")?)
            .event()
            .max_notifiers(TRAINING_PORTS)
            .max_listeners(4)
            .open_or_create(),
        "chunk event service",
    )?;
    Ok(TrainingServices {
        run,
        weights,
        chunk,
    })
}

/// Opens (or creates) rollout worker `id`'s trajectory service of `cluster`. Each worker has its own, so
/// that the learner can take chunks from its workers in turn (one subscriber polls its publishers in a
/// fixed order, which would starve all but the first busy one).
pub fn open_trajectory_service(
    node: &Node<ipc::Service>,
    cluster: &str,
    id: u32,
) -> Result<PubSub<[f32], TrajectoryHeader>, RuntimeError> {
    check_cluster_name(cluster)?;
    if id as usize >= MAX_ROLLOUT_WORKERS {
        return Err(RuntimeError::Cluster(
            cluster.to_string(),
            format!("rollout worker id {id}: ids are 0..{MAX_ROLLOUT_WORKERS}"),
        ));
    }
    ipc(
        node.service_builder(&name(cluster, &format!("training/trajectories/{id}"))?)
            .publish_subscribe::<[f32]>()
            .user_header::<TrajectoryHeader>()
            .enable_safe_overflow(false)
            .subscriber_max_buffer_size(TRAJECTORY_BUFFER)
            // The worker, and a restarted one before its killed predecessor is cleaned up (two workers
            // given the same id also share it; the learner warns).
            .max_publishers(2)
            // The learner, and a restarted one before its killed predecessor is cleaned up: every
            // subscriber slot costs the worker TRAJECTORY_BUFFER chunk-sized samples.
            .max_subscribers(2)
            .open_or_create(),
        "trajectory service",
    )
}

/// A node named `label`, after removing what dead nodes (killed processes) left behind.
pub fn create_node(label: &str) -> Result<Node<ipc::Service>, RuntimeError> {
    // iceoryx2 warns on every start that it found no config file; keep its log to errors unless asked.
    set_log_level_from_env_or(LogLevel::Error);
    let node_name = ipc(NodeName::new(label), "node name")?;
    let node = ipc(
        NodeBuilder::new().name(&node_name).create::<ipc::Service>(),
        "node",
    )?;
    // Processes killed with SIGKILL leave their ports behind; remove them before we connect.
    let _ = node.try_cleanup_dead_nodes();
    Ok(node)
}

/// Whether either role's action subscriber holds a sample (what a spinning world-server polls).
pub fn actions_waiting(subscribers: &[ActionSubscriber; 2]) -> Result<bool, RuntimeError> {
    for subscriber in subscribers {
        if ipc(subscriber.has_samples(), "poll actions")? {
            return Ok(true);
        }
    }
    Ok(false)
}

/// How a process sleeps until the other side of a step has sent (`--wake-up`; measured by `tender bench
/// ipc`'s wake-up table, `docs/runtime.md`). The default is the event: a spin is faster with one world per
/// message, but in the two-minute soak with training its world-server's memory grew past the soak's limit
/// (twice in two runs, the event's did not), which is not explained yet.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum WakeUp {
    /// Sleep on the iceoryx2 event (`Listener::timed_wait`): the kernel wakes the process when the peer
    /// notifies.
    #[default]
    Event,
    /// Sleep in an iceoryx2 `WaitSet` with the event attached (the reactor iceoryx2 recommends for a process
    /// waiting on several things; here there is one).
    WaitSet,
    /// Poll for the peer's sample for up to this long, giving up the core between two polls
    /// (`sched_yield`), then sleep on the event. A sleeping process is woken through the scheduler, which
    /// on a busy two-core machine can take longer than the work it waited for; a spin costs the core.
    Spin(std::time::Duration),
}

impl std::str::FromStr for WakeUp {
    type Err = String;
    fn from_str(text: &str) -> Result<WakeUp, String> {
        let bad = || {
            format!(
                "wake-up {text:?}: expected \"event\", \"waitset\" or \"spin:US\" (microseconds, 1-100000)"
            )
        };
        match text {
            "event" => Ok(WakeUp::Event),
            "waitset" => Ok(WakeUp::WaitSet),
            _ => {
                let us: u64 = text
                    .strip_prefix("spin:")
                    .and_then(|n| n.parse().ok())
                    .ok_or_else(bad)?;
                if !(1..=100_000).contains(&us) {
                    return Err(bad());
                }
                Ok(WakeUp::Spin(std::time::Duration::from_micros(us)))
            }
        }
    }
}

impl std::fmt::Display for WakeUp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            WakeUp::Event => f.write_str("event"),
            WakeUp::WaitSet => f.write_str("waitset"),
            WakeUp::Spin(d) => write!(f, "spin:{}", d.as_micros()),
        }
    }
}

/// The waiting side of a [`WakeUp`]: one per process, used with that process's one listener.
pub struct PeerWait {
    mode: WakeUp,
    waitset: Option<WaitSet<ipc::Service>>,
}

/// Keeps a listener attached to a [`PeerWait`]'s waitset (dropping it detaches).
pub type PeerWaitGuard<'w, 'l> = Option<WaitSetGuard<'w, 'l, ipc::Service>>;

impl PeerWait {
    pub fn new(mode: WakeUp) -> Result<PeerWait, RuntimeError> {
        let waitset = match mode {
            // No signal handler: the processes keep their own SIGTERM/SIGINT behaviour.
            WakeUp::WaitSet => Some(ipc(
                WaitSetBuilder::new()
                    .signal_handling_mode(SignalHandlingMode::Disabled)
                    .create::<ipc::Service>(),
                "waitset",
            )?),
            _ => None,
        };
        Ok(PeerWait { mode, waitset })
    }

    /// Attaches `listener` (the one later passed to [`PeerWait::wait`]) when this waits in a waitset.
    pub fn attach<'w, 'l>(
        &'w self,
        listener: &'l iceoryx2::port::listener::Listener<ipc::Service>,
    ) -> Result<PeerWaitGuard<'w, 'l>, RuntimeError> {
        self.waitset
            .as_ref()
            .map(|w| ipc(w.attach_notification(listener), "waitset attachment"))
            .transpose()
    }

    /// Returns once `ready` holds (polled only while spinning), the `listener` fires, or `timeout` passes.
    /// Events that came with a sample already taken are drained, so the next wait does not return at once.
    pub fn wait(
        &self,
        listener: &iceoryx2::port::listener::Listener<ipc::Service>,
        timeout: std::time::Duration,
        mut ready: impl FnMut() -> Result<bool, RuntimeError>,
        what: &str,
    ) -> Result<(), RuntimeError> {
        match (self.mode, &self.waitset) {
            (WakeUp::WaitSet, Some(waitset)) => {
                ipc(
                    waitset.wait_and_process_once_with_timeout(
                        |_| CallbackProgression::Continue,
                        timeout,
                    ),
                    what,
                )?;
                ipc(listener.try_wait(|_| {}), what)?;
            }
            (WakeUp::Spin(spin), _) => {
                let start = std::time::Instant::now();
                let spin = spin.min(timeout);
                loop {
                    if ready()? {
                        ipc(listener.try_wait(|_| {}), what)?;
                        return Ok(());
                    }
                    if start.elapsed() >= spin {
                        break;
                    }
                    std::thread::yield_now();
                }
                ipc(listener.timed_wait(|_| {}, timeout), what)?;
            }
            _ => {
                ipc(listener.timed_wait(|_| {}, timeout), what)?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn payload_layouts_round_trip() {
        let applied = [[0.5, -1.0], [f32::MIN_POSITIVE, 3.25]];
        let mut bytes = vec![0u8; applied.len() * APPLIED_ACTION_BYTES];
        write_applied_actions(&applied, &mut bytes);
        assert_eq!(read_applied_actions(&bytes), applied);
        // Two worlds of three agents; the role is agents 1..3.
        let all = [[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]];
        let mut payload = vec![0.0f32; 2 * 2 * 2];
        write_role_actions(&all, 1..3, &mut payload[..4]);
        write_role_actions(&all, 1..3, &mut payload[4..]);
        assert_eq!(payload, [3.0, 4.0, 5.0, 6.0, 3.0, 4.0, 5.0, 6.0]);
        let mut batch = vec![[0.0; 2]; 6];
        read_role_actions(&payload, &(1..3), 3, &mut batch);
        assert_eq!(
            batch,
            [
                [0.0, 0.0],
                [3.0, 4.0],
                [5.0, 6.0],
                [0.0, 0.0],
                [3.0, 4.0],
                [5.0, 6.0]
            ]
        );
    }

    fn trajectory_header() -> TrajectoryHeader {
        TrajectoryHeader {
            protocol_version: PROTOCOL_VERSION,
            header_size: size_of::<TrajectoryHeader>() as u32,
            horizon: 3,
            worlds: 2,
            workers: 2,
            stations: 1,
            worker_obs_len: 5,
            station_obs_len: 4,
            finals: 1,
            ..Default::default()
        }
    }

    #[test]
    fn trajectory_sections_tile_the_payload_in_order() {
        let header = trajectory_header();
        let lens = header.section_lens().unwrap();
        // (3 + 1) · 2 rows of 2 workers x 5 and 1 station x 4; 6 team steps x 3 agents x 2; one final.
        assert_eq!(lens, [80, 32, 36, 36, 6, 6, 6, 6, 10, 4, 5]);
        let len = header.payload_len().unwrap();
        let mut payload: Vec<f32> = (0..len).map(|i| i as f32).collect();
        {
            let sections = header.split_mut(&mut payload).unwrap();
            sections.episodes.fill(-7.0);
        }
        let read = header.split(&payload).unwrap();
        assert_eq!(read.worker_obs[0], 0.0);
        assert_eq!(read.station_obs[0], 80.0);
        assert_eq!(read.final_index[0], (80 + 32 + 36 + 36 + 18) as f32);
        assert_eq!(read.episodes, [-7.0; 5]);
        assert_eq!(
            header.split(&payload[1..]).unwrap_err(),
            MessageError::PayloadLength {
                found: len - 1,
                expected: len
            }
        );
    }

    #[test]
    fn damaged_trajectory_headers_are_refused_without_overflow() {
        let ok = trajectory_header();
        let refused = |edit: fn(&mut TrajectoryHeader)| {
            let mut h = ok;
            edit(&mut h);
            h.section_lens().unwrap_err()
        };
        assert!(matches!(
            refused(|h| h.protocol_version = PROTOCOL_VERSION + 1),
            MessageError::Version { found } if found == PROTOCOL_VERSION + 1
        ));
        assert!(matches!(
            refused(|h| h.header_size = 8),
            MessageError::HeaderSize { .. }
        ));
        assert!(matches!(
            refused(|h| h.finals = 7),
            MessageError::Shape {
                field: "finals",
                ..
            }
        ));
        for edit in [
            (|h: &mut TrajectoryHeader| h.worlds = u32::MAX) as fn(&mut TrajectoryHeader),
            |h| h.horizon = u32::MAX,
            |h| h.worker_obs_len = u32::MAX,
        ] {
            assert!(matches!(refused(edit), MessageError::Shape { .. }));
        }
        // Every field at its bound: still no overflow, refused by the payload cap.
        let mut big = ok;
        (big.horizon, big.worlds, big.workers, big.worker_obs_len) = (
            MAX_TRAJECTORY_HORIZON as u32,
            MAX_TRAJECTORY_WORLDS as u32,
            MAX_TRAJECTORY_AGENTS as u32,
            MAX_OBSERVATION_FLOATS as u32,
        );
        big.finals = big.horizon * big.worlds;
        assert!(matches!(
            big.section_lens().unwrap_err(),
            MessageError::Shape {
                field: "payload floats",
                ..
            }
        ));
    }

    #[test]
    fn weights_and_run_headers_check_their_version_and_length() {
        let weights = WeightsHeader {
            protocol_version: PROTOCOL_VERSION,
            header_size: size_of::<WeightsHeader>() as u32,
            floats: 10,
            ..Default::default()
        };
        assert_eq!(weights.check(10), Ok(()));
        assert!(weights.check(9).is_err());
        let old = WeightsHeader {
            protocol_version: PROTOCOL_VERSION + 1,
            ..weights
        };
        assert!(matches!(old.check(10), Err(MessageError::Version { .. })));
        assert_eq!(TrainingRunHeader::new(5).check(), Ok(()));
        let mut run = TrainingRunHeader::new(5);
        run.header_size = 0;
        assert!(run.check().is_err());
    }

    #[test]
    fn message_layouts_list_every_field_of_every_header() {
        let layouts = message_layouts();
        let names: Vec<&str> = layouts.iter().map(|l| l.0).collect();
        assert_eq!(
            names,
            [
                "TenderStateHeader",
                "TenderObservationHeader",
                "TenderActionHeader",
                "TenderTrainingRunHeader",
                "TenderWeightsHeader",
                "TenderTrajectoryHeader"
            ]
        );
        for (name, size, _, fields) in layouts {
            // The headers have no padding, so a field left out of the list shows as missing bytes.
            let listed: usize = fields.iter().map(|f| f.2).sum();
            assert_eq!(listed, size, "{name}: fields {fields:?}");
            let mut end = 0;
            for (field, offset, len) in fields {
                assert_eq!(offset, end, "{name}.{field} follows the previous field");
                end = offset + len;
            }
        }
    }
}
