//! The bodies of the fuzz targets (`fuzz/fuzz_targets/*.rs` call these; `tools/tests/fuzz_corpora.rs`
//! replays the committed corpora through them in the normal test suite, on the stable toolchain).
//!
//! Each takes arbitrary bytes and drives one reader Tender exposes to users or to other processes, then
//! uses what it accepted a little (builds the map, steps the world, plans), within a small budget so that
//! one input stays far below a second. The promise they check: no input panics, hangs or eats memory; a
//! bad one is an `Err`. A target returns normally for every input; a panic is the finding.
//! How to run a campaign: `docs/fuzzing.md`.

use std::path::Path;
use std::sync::OnceLock;

use tender_agents::grid::FineGrid;
use tender_agents::mstc::{self, Split};
use tender_agents::{GreedyPlanner, Planner};
use tender_runtime::{ActionHeader, StateHeader, TrajectoryHeader, WeightsHeader};
use tender_trainer::checkpoint::Checkpoint;
use tender_trainer::planner::LearnedPlanner;
use tender_world::{Action, EnergyMode, Role, Scenario, World};

/// Largest coverage raster (sample points) a fuzzed scenario is built and stepped with; bigger valid
/// scenarios are only parsed and validated (building one is seconds, not a fuzzing step).
pub const SCENARIO_RASTER_BUDGET: f64 = 40_000.0;
/// World steps a fuzzed scenario or snapshot is run for.
pub const STEP_BUDGET: usize = 8;
/// Largest MovingAI grid (fine cells) a fuzzed map is planned on.
pub const GRID_BUDGET: usize = 4_096;
/// Largest recording (actions replayed) a fuzzed recording is stepped through.
pub const REPLAY_STEP_BUDGET: usize = 32;

/// How far an input got: the corpus test checks that the seed inputs reach [`Reached::Used`], so that a
/// target which rejects everything (a format drifted from its seeds) fails a test instead of fuzzing nothing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Reached {
    /// The reader returned an error (or the input could not be read at all).
    Rejected,
    /// Accepted, but beyond the budget (or not of the mirror's shape) and so not used further.
    Accepted,
    /// Accepted and used: built, stepped, planned or acted on.
    Used,
}

/// Whether a valid scenario is small enough to build and step here.
fn within_budget(scenario: &Scenario) -> bool {
    let res = scenario.sim.raster_resolution as f64;
    let (min, max) = tender_world::geometry::bounds(&scenario.area.outer);
    let cells = ((max[0] - min[0]) as f64 / res) * ((max[1] - min[1]) as f64 / res);
    cells <= SCENARIO_RASTER_BUDGET
}

/// Actions for `agents` agents taken from `bytes` (cycled; any bit pattern, NaN and infinities included).
fn actions_from(bytes: &[u8], agents: usize) -> Vec<Action> {
    (0..agents)
        .map(|a| {
            let f = |k: usize| {
                let mut b = [0u8; 4];
                for (j, byte) in b.iter_mut().enumerate() {
                    *byte = bytes
                        .get((a * 8 + k * 4 + j) % bytes.len().max(1))
                        .copied()
                        .unwrap_or(0);
                }
                f32::from_le_bytes(b)
            };
            [f(0), f(1)]
        })
        .collect()
}

/// Scenario TOML: parse, validate, and when small enough build the map, reset, observe and step.
pub fn scenario_toml(data: &[u8]) -> Reached {
    let Ok(text) = std::str::from_utf8(data) else {
        return Reached::Rejected;
    };
    let Ok(scenario) = Scenario::from_toml(text, "fuzz.toml") else {
        return Reached::Rejected;
    };
    if !within_budget(&scenario) {
        return Reached::Accepted;
    }
    let mut world = World::new(scenario, EnergyMode::Soft);
    world.reset(data.len() as u64);
    let mut obs = vec![0.0; world.observations_len()];
    let actions = actions_from(data, world.agent_count());
    for _ in 0..STEP_BUDGET {
        world.step(&actions);
        world.observe_all(&mut obs);
    }
    Reached::Used
}

/// A small scenario (the world every message target mirrors): 2 workers, 1 station, 1 interferer.
fn mirror() -> &'static World {
    static MIRROR: OnceLock<World> = OnceLock::new();
    MIRROR.get_or_init(|| {
        let text = r#"
name = "fuzz-mirror"
[area]
outer = [[0.0, 0.0], [12.0, 0.0], [12.0, 10.0], [0.0, 10.0]]
obstacles = [[[5.0, 4.0], [7.0, 4.0], [7.0, 6.0], [5.0, 6.0]]]
[sim]
max_steps = 500
raster_resolution = 0.5
[workers]
count = 2
start = [[1.0, 1.0, 0.0], [2.0, 1.0, 0.0]]
cover_radius = 1.0
energy_capacity = 5.0
discharge_rate = 1.0
charge_rate = 5.0
[stations]
count = 1
start = [[1.5, 3.0, 0.0]]
[interferers]
count = 1
start = [[10.0, 8.0]]
"#;
        let scenario =
            Scenario::from_toml(text, "fuzz-mirror.toml").expect("the mirror scenario is valid");
        let mut world = World::new(scenario, EnergyMode::Hard);
        world.reset(0);
        world
    })
}

/// Reads a `#[repr(C)]` header of `N` little-endian fields from the front of `data`.
fn words<const N: usize>(data: &[u8]) -> Option<[u32; N]> {
    let mut out = [0u32; N];
    for (i, w) in out.iter_mut().enumerate() {
        *w = u32::from_le_bytes(data.get(i * 4..i * 4 + 4)?.try_into().ok()?);
    }
    Some(out)
}

/// A `state` sample as an agent or recorder receives it: a [`StateHeader`] (its 40 bytes first) and a
/// payload; when the header accepts the payload, every world's block is restored into a mirror, which
/// is then observed, planned on and stepped with the block's applied actions.
pub fn state_sample(data: &[u8]) -> Reached {
    let Some(w) = words::<10>(data) else {
        return Reached::Rejected;
    };
    let header = StateHeader {
        protocol_version: w[0],
        header_size: w[1],
        worlds: w[2],
        snapshot_len: w[3],
        server_step: w[4] as u64 | ((w[5] as u64) << 32),
        shutdown: w[6],
        actions_len: w[7],
        energy: w[8],
        first_world: w[9],
    };
    let payload = &data[40..];
    let template = mirror();
    let agents = template.agent_count();
    if !header.accepts_snapshots(payload.len(), template.snapshot_len(), agents) {
        return Reached::Rejected;
    }
    let mut reached = Reached::Accepted;
    for block in payload.chunks_exact(header.block_len()) {
        let (snapshot, applied) = block.split_at(header.snapshot_len as usize);
        let mut world = template.clone();
        if world.restore_snapshot(snapshot).is_err() {
            continue;
        }
        let mut obs = vec![0.0; world.observations_len()];
        world.observe_all(&mut obs);
        let mut planned = vec![[0.0; 2]; agents];
        let mut greedy = GreedyPlanner::default();
        greedy.reset(&world);
        greedy.act(&world, &mut planned);
        let actions = actions_from(applied, agents);
        for _ in 0..STEP_BUDGET {
            world.step(&actions);
        }
        reached = Reached::Used;
    }
    reached
}

/// An `actions/<role>` sample as the world-server receives it: an [`ActionHeader`] (its 32 bytes first)
/// and a float payload; accepted answers are applied to the mirror and stepped.
pub fn action_sample(data: &[u8]) -> Reached {
    let Some(w) = words::<8>(data) else {
        return Reached::Rejected;
    };
    let header = ActionHeader {
        protocol_version: w[0],
        header_size: w[1],
        role: w[2],
        worlds: w[3],
        agents: w[4],
        first_world: w[5],
        server_step: w[6] as u64 | ((w[7] as u64) << 32),
    };
    let floats: Vec<f32> = data[32..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
        .collect();
    let mut world = mirror().clone();
    let mut reached = Reached::Rejected;
    for role in Role::ALL {
        let range: Vec<usize> = (0..world.agent_count())
            .filter(|&a| world.role(a) == role)
            .collect();
        if !header.accepts(role, 1, range.len(), floats.len()) {
            continue;
        }
        let mut actions = vec![[0.0; 2]; world.agent_count()];
        for (k, &agent) in range.iter().enumerate() {
            actions[agent] = [floats[2 * k], floats[2 * k + 1]];
        }
        for _ in 0..STEP_BUDGET {
            world.step(&actions);
        }
        reached = Reached::Used;
    }
    reached
}

/// The learner that fuzzed trajectory chunks are fed to (its buffer emptied after each input).
fn fuzz_learner() -> &'static std::sync::Mutex<tender_trainer::poca::Learner> {
    static LEARNER: OnceLock<std::sync::Mutex<tender_trainer::poca::Learner>> = OnceLock::new();
    LEARNER.get_or_init(|| {
        let hyper = tender_trainer::Hyperparameters {
            use_curiosity: true,
            ..Default::default()
        };
        let mut learner = tender_trainer::poca::Learner::new(
            mirror().scenario(),
            hyper,
            tender_trainer::Networks::new(0),
            0,
            0,
        );
        // Curiosity rewards are computed only after the ICM's first update: reach that code too.
        learner.nets.curiosity_updates = 1;
        std::sync::Mutex::new(learner)
    })
}

/// The header of a trajectory sample from its first 72 bytes.
fn trajectory_header(w: &[u32; 18]) -> TrajectoryHeader {
    let long = |i: usize| w[i] as u64 | ((w[i + 1] as u64) << 32);
    TrajectoryHeader {
        protocol_version: w[0],
        header_size: w[1],
        learner_run: long(2),
        weights_version: long(4),
        sequence: long(6),
        rollout_id: w[8],
        horizon: w[9],
        worlds: w[10],
        workers: w[11],
        stations: w[12],
        worker_obs_len: w[13],
        station_obs_len: w[14],
        finals: w[15],
        pid: w[16],
        reserved: w[17],
    }
}

/// A valid trajectory chunk of the mirror's team and its header (two worlds, a short horizon, episodes
/// that end inside it): what the structured trajectory target damages.
fn base_chunk() -> &'static (TrajectoryHeader, Vec<f32>) {
    static BASE: OnceLock<(TrajectoryHeader, Vec<f32>)> = OnceLock::new();
    BASE.get_or_init(|| {
        let hyper = tender_trainer::Hyperparameters {
            envs: 2,
            time_horizon: 6,
            episode_decisions: 4,
            ..Default::default()
        };
        let scenario = mirror().scenario().clone();
        let team = tender_trainer::poca::Team::of(&scenario);
        let mut rollout = tender_trainer::poca::Rollout::new(&scenario, &hyper, 3);
        let mut chunk = tender_trainer::poca::Chunk::default();
        tender_trainer::poca::collect_chunk(&mut rollout, fuzz_actors(), &hyper, &mut chunk);
        let header = crate::distributed::chunk_header(&chunk, team, 1, 0, 0, 0);
        let mut payload = vec![0.0; header.payload_len().expect("a valid shape")];
        crate::distributed::write_chunk(&chunk, header.split_mut(&mut payload).expect("sized"));
        (header, payload)
    })
}

/// Largest payload (floats) a damaged sample is built with.
const DAMAGED_PAYLOAD_BUDGET: usize = 1 << 21;

/// The payload of a damaged sample: `base` cycled to the header's `len` (off by `delta` in -1..=2, so that
/// lengths that disagree with the header occur too), then `edits` applied: 8 bytes each, a little-endian
/// index (modulo the length) and the `f32` written there (any bit pattern, NaN and infinities included).
fn damaged_payload(base: &[f32], len: usize, delta: u32, edits: &[u8]) -> Vec<f32> {
    let len = match delta & 3 {
        3 => len.saturating_sub(1),
        d => len + d as usize,
    };
    let mut payload: Vec<f32> = (0..len).map(|i| base[i % base.len()]).collect();
    for edit in edits.chunks_exact(8) {
        if payload.is_empty() {
            break;
        }
        let at =
            u32::from_le_bytes(edit[..4].try_into().expect("4 bytes")) as usize % payload.len();
        payload[at] = f32::from_le_bytes(edit[4..].try_into().expect("4 bytes"));
    }
    payload
}

/// A `training/trajectories/<id>` sample as the learner receives it, fuzzed with structure (raw bytes would
/// never make a valid chunk of several hundred kilobytes): the first 72 bytes are XORed into the header of
/// a valid chunk of the mirror's team (all zeros: that chunk), the word at bytes 68..72 also shifts the
/// payload length, and the rest are edits of the payload ([`damaged_payload`]). The learner's checks run
/// in its order (the runtime's header and length check, the team's shape, `ChunkView::check`); a chunk
/// that passes them all is accepted into a learner (critic values, curiosity rewards, λ-returns, the
/// update buffer).
pub fn trajectory_sample(data: &[u8]) -> Reached {
    let Some(w) = words::<18>(data) else {
        return Reached::Rejected;
    };
    let (base_header, base_payload) = base_chunk();
    let b = trajectory_words(base_header);
    let mixed: [u32; 18] = std::array::from_fn(|i| b[i] ^ w[i]);
    let header = trajectory_header(&mixed);
    let Ok(len) = header.payload_len() else {
        return Reached::Rejected;
    };
    if len > DAMAGED_PAYLOAD_BUDGET {
        return Reached::Rejected;
    }
    let payload = damaged_payload(base_payload, len, w[17], &data[72..]);
    let Ok(sections) = header.split(&payload) else {
        return Reached::Rejected;
    };
    let mut learner = fuzz_learner().lock().unwrap_or_else(|e| e.into_inner());
    let Ok(view) = crate::distributed::chunk_view(&header, sections, learner.team) else {
        return Reached::Accepted;
    };
    learner.accept(&view);
    learner.buffer.clear();
    learner.finished.clear();
    Reached::Used
}

/// A header's 18 words in field order (the inverse of [`trajectory_header`]).
fn trajectory_words(h: &TrajectoryHeader) -> [u32; 18] {
    let long = |v: u64| [v as u32, (v >> 32) as u32];
    let mut w = [0u32; 18];
    w[..2].copy_from_slice(&[h.protocol_version, h.header_size]);
    w[2..4].copy_from_slice(&long(h.learner_run));
    w[4..6].copy_from_slice(&long(h.weights_version));
    w[6..8].copy_from_slice(&long(h.sequence));
    w[8..].copy_from_slice(&[
        h.rollout_id,
        h.horizon,
        h.worlds,
        h.workers,
        h.stations,
        h.worker_obs_len,
        h.station_obs_len,
        h.finals,
        h.pid,
        h.reserved,
    ]);
    w
}

/// A `training/weights` sample as a rollout worker receives it, fuzzed like [`trajectory_sample`]: the
/// first 56 bytes are XORed into the header of the weights of fresh actors, the word at bytes 52..56 also
/// shifts the payload length, the rest edit the payload. Accepted weights are loaded into actors, which
/// then act on the mirror.
pub fn weights_sample(data: &[u8]) -> Reached {
    let Some(w) = words::<14>(data) else {
        return Reached::Rejected;
    };
    let base = base_weights();
    let mut actors = fuzz_actors().clone();
    let n = base.len() as u64;
    let b: [u32; 14] = [
        tender_runtime::PROTOCOL_VERSION,
        size_of::<WeightsHeader>() as u32,
        1,
        0,
        3,
        0,
        1000,
        0,
        n as u32,
        (n >> 32) as u32,
        0,
        0,
        512,
        0,
    ];
    let m: [u32; 14] = std::array::from_fn(|i| b[i] ^ w[i]);
    let long = |i: usize| m[i] as u64 | ((m[i + 1] as u64) << 32);
    let header = WeightsHeader {
        protocol_version: m[0],
        header_size: m[1],
        learner_run: long(2),
        version: long(4),
        agent_steps: long(6),
        floats: long(8),
        goal_level: m[10],
        shutdown: m[11],
        chunk_quota: m[12],
        reserved: m[13],
    };
    if header.floats > DAMAGED_PAYLOAD_BUDGET as u64 {
        return Reached::Rejected;
    }
    let payload = damaged_payload(base, header.floats as usize, w[13], &data[56..]);
    if header.check(payload.len()).is_err() {
        return Reached::Rejected;
    }
    if crate::distributed::read_actor_weights(&mut actors, &payload).is_err() {
        return Reached::Accepted;
    }
    let mut obs = vec![0.0; mirror().observation_layout(0).len()];
    mirror().observe(0, &mut obs);
    let mut cache = tender_trainer::nets::ActorCache::default();
    actors[0].forward(&obs, 1, &mut cache);
    Reached::Used
}

/// The weights of [`fuzz_actors`], as a weights payload.
fn base_weights() -> &'static [f32] {
    static WEIGHTS: OnceLock<Vec<f32>> = OnceLock::new();
    WEIGHTS.get_or_init(|| {
        let mut actors = fuzz_actors().clone();
        let mut weights = vec![0.0; crate::distributed::actor_floats(&mut actors)];
        crate::distributed::write_actor_weights(&mut actors, &mut weights);
        weights
    })
}

/// Fresh actors, the shape weights samples are loaded into.
fn fuzz_actors() -> &'static [tender_trainer::nets::Actor; 2] {
    static ACTORS: OnceLock<[tender_trainer::nets::Actor; 2]> = OnceLock::new();
    ACTORS.get_or_init(|| tender_trainer::Networks::new(1).actors)
}

/// A checkpoint file. Its trailing CRC-32 is computed here (the fuzzer could never guess it), so the
/// bytes reach the header and tensor parsers; an accepted checkpoint is loaded as a learned planner and
/// acts once on the mirror.
pub fn checkpoint(data: &[u8]) -> Reached {
    let mut bytes = data.to_vec();
    bytes.extend_from_slice(&crc32fast::hash(data).to_le_bytes());
    let Ok(checkpoint) = Checkpoint::from_bytes(&bytes, Path::new("fuzz.tck")) else {
        return Reached::Rejected;
    };
    let Ok(mut planner) = LearnedPlanner::from_loaded(&checkpoint) else {
        return Reached::Accepted;
    };
    let world = mirror();
    let mut actions = vec![[0.0; 2]; world.agent_count()];
    planner.reset(world);
    planner.act(world, &mut actions);
    Reached::Used
}

/// A MovingAI `.map` and a depot list (`r,c;r,c`), separated by the first NUL byte: parsed, and when
/// small enough planned with Balanced-MSTC*.
pub fn moving_ai(data: &[u8]) -> Reached {
    let split = data.iter().position(|&b| b == 0).unwrap_or(data.len());
    let (map, depots) = (&data[..split], data.get(split + 1..).unwrap_or(&[]));
    let (Ok(map), Ok(depots)) = (std::str::from_utf8(map), std::str::from_utf8(depots)) else {
        return Reached::Rejected;
    };
    let Ok(grid) = FineGrid::parse_map(map, "fuzz.map") else {
        return Reached::Rejected;
    };
    let Ok(depots) = grid.parse_depots(depots) else {
        return Reached::Rejected;
    };
    if grid.rows * grid.cols > GRID_BUDGET {
        return Reached::Accepted;
    }
    match mstc::plan(&grid, &depots, Split::Balanced) {
        Ok(_) => Reached::Used,
        Err(_) => Reached::Accepted,
    }
}

/// An MCAP recording as `tender replay` reads it: parsed, and an accepted one rebuilt and stepped
/// through (at most [`REPLAY_STEP_BUDGET`] of its actions), as replay and `--verify` do.
pub fn recording(data: &[u8]) -> Reached {
    let Ok(recording) = crate::replay::read_bytes(data, "fuzz.mcap") else {
        return Reached::Rejected;
    };
    let scenario_text = recording
        .episode
        .get("scenario_toml")
        .and_then(|v| v.as_str());
    match scenario_text.map(|t| Scenario::from_toml(t, "fuzz.mcap:/episode")) {
        Some(Ok(scenario)) if within_budget(&scenario) => {}
        _ => return Reached::Accepted,
    }
    let Ok(mut world) = crate::replay::world_of(&recording, "fuzz.mcap") else {
        return Reached::Accepted;
    };
    for actions in recording.actions.iter().take(REPLAY_STEP_BUDGET) {
        if actions.len() != world.agent_count() {
            return Reached::Accepted;
        }
        world.step(actions);
    }
    Reached::Used
}

/// The mirror's scenario text (a seed of the scenario target too).
fn mirror_toml() -> &'static str {
    &mirror().scenario().text
}

/// One seed input of a target.
pub struct Seed {
    pub target: &'static str,
    pub name: String,
    pub bytes: Vec<u8>,
    /// How far the seed must get ([`Reached`]): the corpus test checks it.
    pub reaches: Reached,
}

/// Well-formed inputs of every target, written by Tender's own writers (so they follow the formats as they
/// are today): the starting corpus of a campaign (`tools/examples/fuzz_seeds.rs` writes them to
/// `fuzz/corpus/`) and a check, in the test suite, that each target still gets past its parser.
pub fn seeds() -> Vec<Seed> {
    let mut seeds = Vec::new();
    let mut add = |target, name: String, bytes: Vec<u8>, reaches| {
        seeds.push(Seed {
            target,
            name,
            bytes,
            reaches,
        })
    };
    // Scenarios: the mirror, the built-in test cases (beyond the budget: parsed and validated only) and
    // small generated ones.
    add(
        "scenario_toml",
        "mirror".into(),
        mirror_toml().as_bytes().to_vec(),
        Reached::Used,
    );
    let reaches = |scenario: &Scenario| {
        if within_budget(scenario) {
            Reached::Used
        } else {
            Reached::Accepted
        }
    };
    for (name, _) in tender_world::scenario::BUILTIN_SCENARIOS {
        let scenario = Scenario::load(name).expect("built-in scenarios are valid");
        add(
            "scenario_toml",
            name.into(),
            scenario.text.clone().into_bytes(),
            reaches(&scenario),
        );
    }
    for kind in tender_world::generate::Kind::ALL {
        let scenario =
            tender_world::generate::generate(kind, tender_world::generate::Size::Small, 1)
                .expect("generated scenarios are valid");
        add(
            "scenario_toml",
            format!("gen-{kind}"),
            scenario.text.clone().into_bytes(),
            reaches(&scenario),
        );
    }

    // A state sample of two worlds: the mirror at its start and after some steps, with the applied actions.
    let mut world = mirror().clone();
    let agents = world.agent_count();
    let actions: Vec<Action> = (0..agents).map(|a| [0.8, 0.3 - 0.2 * a as f32]).collect();
    let mut payload = Vec::new();
    for steps in [0, 25] {
        while world.steps() < steps {
            world.step(&actions);
        }
        let mut snapshot = vec![0u8; world.snapshot_len()];
        world.write_snapshot(&mut snapshot);
        payload.extend_from_slice(&snapshot);
        for a in &actions {
            payload.extend_from_slice(&a[0].to_le_bytes());
            payload.extend_from_slice(&a[1].to_le_bytes());
        }
    }
    let header = StateHeader::new(2, world.snapshot_len(), agents, 25, false, EnergyMode::Hard);
    let mut sample: Vec<u8> = [
        header.protocol_version,
        header.header_size,
        header.worlds,
        header.snapshot_len,
        header.server_step as u32,
        (header.server_step >> 32) as u32,
        header.shutdown,
        header.actions_len,
        header.energy,
        header.first_world,
    ]
    .iter()
    .flat_map(|w| w.to_le_bytes())
    .collect();
    sample.extend_from_slice(&payload);
    add("state_sample", "two-worlds".into(), sample, Reached::Used);

    // Action samples of each role for one world.
    for role in Role::ALL {
        let count = (0..agents).filter(|&a| world.role(a) == role).count();
        let h = ActionHeader::new(role, 1, count, 7);
        let mut sample: Vec<u8> = [
            h.protocol_version,
            h.header_size,
            h.role,
            h.worlds,
            h.agents,
            h.first_world,
            h.server_step as u32,
            (h.server_step >> 32) as u32,
        ]
        .iter()
        .flat_map(|w| w.to_le_bytes())
        .collect();
        for k in 0..count * 2 {
            sample.extend_from_slice(&(0.5 - 0.25 * k as f32).to_le_bytes());
        }
        add(
            "action_sample",
            format!("{role:?}").to_lowercase(),
            sample,
            Reached::Used,
        );
    }

    // The structured training targets: all zeros is the valid chunk / weights; a second seed damages
    // one number of each (a NaN in the chunk, an infinity in the weights).
    add(
        "trajectory_sample",
        "valid".into(),
        vec![0; 72],
        Reached::Used,
    );
    let mut nan = vec![0u8; 72];
    nan.extend_from_slice(&5u32.to_le_bytes());
    nan.extend_from_slice(&f32::NAN.to_le_bytes());
    add("trajectory_sample", "nan".into(), nan, Reached::Accepted);
    add("weights_sample", "valid".into(), vec![0; 56], Reached::Used);
    let mut inf = vec![0u8; 56];
    inf.extend_from_slice(&9u32.to_le_bytes());
    inf.extend_from_slice(&f32::INFINITY.to_le_bytes());
    add("weights_sample", "infinite".into(), inf, Reached::Accepted);

    // Checkpoints (without their CRC, which the target appends): a small one of one dense layer, which
    // parses but is no policy, and a whole policy of fresh actors (large: not written to the corpus).
    let meta = || tender_trainer::checkpoint::CheckpointMeta {
        scenario: "fuzz-mirror".into(),
        stage: 1,
        agent_steps: 0,
        updates: 0,
        seed: 0,
        hyperparameters: Some(tender_trainer::Hyperparameters::default()),
        coverage_goal_level: 0,
    };
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
    let mut dense = tender_trainer::nn::Dense::new(
        3,
        2,
        tender_trainer::nn::Activation::Identity,
        tender_trainer::nn::Init::KaimingNormal(1.0),
        &mut rng,
    );
    let without_crc = |c: &Checkpoint| {
        let mut b = c.to_bytes();
        b.truncate(b.len() - 4);
        b
    };
    add(
        "checkpoint",
        "dense".into(),
        without_crc(&Checkpoint::from_module(&mut dense, meta())),
        Reached::Accepted,
    );
    let mut nets = tender_trainer::Networks::new(0);
    add(
        "checkpoint",
        "policy".into(),
        without_crc(&Checkpoint::policy(&mut nets, meta())),
        Reached::Used,
    );

    // A MovingAI map with a hole and two depots.
    let map = "type octile\nheight 6\nwidth 8\nmap\n........\n........\n..@@....\n..@@....\n........\n........\n";
    add(
        "moving_ai",
        "two-depots".into(),
        format!("{map}\0 0,0;4,6").into_bytes(),
        Reached::Used,
    );

    // A recording of the mirror, as `tender run --record` writes it.
    add(
        "recording",
        "mirror".into(),
        mirror_recording(),
        Reached::Used,
    );
    seeds
}

/// The bytes of a short recording of the mirror world.
fn mirror_recording() -> Vec<u8> {
    let dir = std::env::temp_dir().join(format!("tender-fuzz-seed-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a temporary folder");
    let path = dir.join("mirror.mcap");
    let mut world = mirror().clone();
    let mut recorder =
        crate::recording::Recorder::create(&path, &world, "fuzz", 1_000, None).expect("recorder");
    let actions: Vec<Action> = (0..world.agent_count()).map(|_| [0.6, 0.2]).collect();
    for _ in 0..12 {
        let r = world.step(&actions);
        recorder
            .record_step(&world, &actions, Some(r.reward), Vec::new)
            .expect("record a step");
    }
    recorder.finish(&world).expect("finish the recording");
    let bytes = std::fs::read(&path).expect("read the recording back");
    let _ = std::fs::remove_dir_all(&dir);
    bytes
}
