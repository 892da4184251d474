//! The worker-station coverage world: scenarios, coverage raster, energy, motion and collisions,
//! interferers, observations and rewards. Plain data, no IPC, no learning.
//!
//! The API follows PettingZoo's parallel API: [`World::reset`] with a seed, [`World::step`] with one action
//! per agent returning the shared reward and the end flags, [`World::observe`] writing each agent's
//! observation into a caller's buffer, and [`WorldBatch`] for many worlds at once.

pub mod batch;
pub mod bound;
pub mod files;
pub mod frontier;
pub mod generate;
pub mod geometry;
pub mod map;
pub mod observe;
pub mod scenario;
pub mod snapshot;
pub mod world;

pub use batch::WorldBatch;
pub use bound::{LowerBound, lower_bound};
pub use frontier::{Frontier, FrontierGraph};
pub use map::Map;
pub use observe::{
    COMMUNICATION_SIZE, ObservationLayout, ObservationOptions, PERCEPTION_SIZE, ZERO_RANGE_LEN,
};
pub use scenario::{CoverReward, EnergyPenalty, Scenario, ScenarioError};
pub use snapshot::{Restored, SnapshotError, StepReader};
pub use world::{Action, BodyKind, EnergyMode, RewardParts, Role, StepResult, World};
