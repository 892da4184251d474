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

pub mod agent;
pub mod observer;
pub mod server;

use iceoryx2::prelude::*;

/// Bumped on any change of a message layout or meaning; peers with another version are rejected.
pub const PROTOCOL_VERSION: u32 = 1;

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
    pub reserved: u32,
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
    pub reserved: u32,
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
    pub reserved: u32,
    /// The `server_step` of the state these actions answer.
    pub server_step: u64,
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
            actions_len: (agents * 8) as u32,
            energy: match energy {
                tender_world::EnergyMode::Hard => 0,
                tender_world::EnergyMode::Soft => 1,
            },
            reserved: 0,
        }
    }

    /// Whether a sample with this header and a payload of `payload_len` bytes is well formed: this protocol
    /// version and layout, whole actions, and a payload of exactly `worlds` blocks.
    pub fn is_well_formed(&self, payload_len: usize) -> bool {
        self.protocol_version == PROTOCOL_VERSION
            && self.header_size as usize == size_of::<StateHeader>()
            && self.actions_len.is_multiple_of(8)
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
            && self.actions_len as usize == agents * 8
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
            reserved: 0,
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

/// State samples a subscriber can hold: room for an observer that is briefly slower than the server.
pub const STATE_BUFFER: usize = 128;

/// Publishers and subscribers a cluster allows (agents come and go during live swaps).
const MAX_PORTS: usize = 8;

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
            .subscriber_max_buffer_size(2)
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
                .subscriber_max_buffer_size(4)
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
