//! MCAP recordings of an episode, laid out for Foxglove's 3D and Plot panels (Foxglove's own schemas in
//! protobuf, built by [`crate::scene`], the same messages `tender view` serves live), plus what `tender
//! replay` needs to re-simulate, in JSON: the scenario text, seed, energy mode and every step's actions.
//!
//! Channels (log time = simulation time):
//! - `/episode` (`tender.Episode`, once): scenario name and TOML text, seed, planner, energy, version.
//! - `/actions` (`tender.Actions`, every frame): the actions the world was stepped with in each step since
//!   the last message (`first_step`, then `steps`: one list of actions per step).
//! - `/tf` (`foxglove.FrameTransforms`, every frame): `world` -> `worker_i` / `station_j` / `interferer_k`.
//! - `/map` (`foxglove.SceneUpdate`, once): area outline and obstacles as line loops.
//! - `/scene` (`foxglove.SceneUpdate`, every frame): robot bodies, heading arrows, labels, each in its
//!   body's frame of `/tf`; every [`scene::TRAIL_EVERY_FRAMES`] frames also one trail segment per body
//!   (entity `<frame>/trail/<k>`, kept by the viewer for its lifetime).
//! - `/coverage` (`foxglove.Grid`, every 10 frames and at the end): covered percentage per cell.
//! - `/paths` (`foxglove.SceneUpdate`, every 10 frames): planned paths of planners that have them, one line
//!   entity `path/worker_<i>` each.
//! - `/metrics` (`tender.Metrics`, every frame): coverage, charges, reward, collisions, recharges.
//! - `/final` (`tender.FinalState`, once at the end): the exact final state as f32 bit patterns.
//!
//! The file is written as `F.part` and renamed to `F` when complete; a killed run leaves `F.part`, whose
//! complete chunks replay. Chunks are flushed every [`FLUSH_STEPS`] steps.

use glam::Vec2;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use base64::Engine as _;
use serde_json::{Value, json};

use tender_world::files::WriteTarget;
use tender_world::{Action, EnergyMode, World};

use crate::scene::{self, SceneFrames, step_nanos, time_nanos};
use foxglove::schemas::{FrameTransforms, Grid, SceneUpdate};

/// Format version of the file. Version 3 writes Foxglove's channels in protobuf (trails as segments,
/// `/paths` as a scene update); version 2 batched `/actions` (one message per frame, `first_step` and
/// `steps`) and `/tf` (one message per frame). Replay reads only our JSON channels, unchanged since version
/// 2, and reads versions [`OLDEST_READABLE_VERSION`] to this one and refuses others.
pub const RECORDING_VERSION: u32 = 3;
/// Version 1 wrote one `/actions` message per step (`step`, `actions`).
pub const OLDEST_READABLE_VERSION: u32 = 1;
/// Steps between chunk flushes: a killed run loses at most this much.
pub const FLUSH_STEPS: u32 = 500;
/// Our own JSON messages written every frame: plain structs serialized straight into a reused buffer.
pub(crate) mod messages {
    use serde::Serialize;

    /// `/metrics`, for Foxglove's Plot panel.
    #[derive(Serialize)]
    pub struct Metrics {
        pub step: u32,
        pub time: f32,
        pub coverage_percent: f64,
        pub charges: Vec<f32>,
        /// The team's reward in the last step (`null` in the live view and in live recordings, which see
        /// states, not rewards).
        pub reward: Option<f32>,
        pub collisions: u64,
        pub recharges: u32,
    }
    /// `/actions`: the actions of the steps since the last message, `{"first_step":N,"steps":[[[v,w],
    /// ...],...]}` (one list of `[linear, angular]` per step), written by hand: it is most of what a
    /// recording writes per step. Replay must read back the very f32 the world was stepped with
    /// ([`write_exact_f32`]).
    pub fn write_actions(out: &mut Vec<u8>, first_step: u32, agents: usize, actions: &[[f32; 2]]) {
        use std::io::Write as _;
        let _ = write!(out, "{{\"first_step\":{first_step},\"steps\":[");
        for (i, step) in actions.chunks(agents.max(1)).enumerate() {
            out.extend_from_slice(if i == 0 { b"[" } else { b",[" });
            for (j, [v, w]) in step.iter().enumerate() {
                out.extend_from_slice(if j == 0 { b"[" } else { b",[" });
                write_exact_f32(out, *v);
                out.push(b',');
                write_exact_f32(out, *w);
                out.push(b']');
            }
            out.push(b']');
        }
        out.extend_from_slice(b"]}");
    }

    /// Whole `f32`s below this (2^24) are written by the fast path of [`write_exact_f32`]: each fits a
    /// `u32`, and serde_json writes it with `.0` and no exponent (it writes one from 1e16 on).
    const WHOLE_F32_BELOW: f32 = 16_777_216.0;

    /// Appends `v` as the shortest text that reads back as the same `f32` the way replay reads it
    /// (`serde_json` parses a number to the nearest `f64`, then it is cast to `f32`; the cast rounds a
    /// second time, so the shortest `f32` text is checked by reading it back the same way, and written as
    /// the exact `f64` text of the value where the check fails). Both are plain JSON numbers: version-2
    /// readers read either.
    pub fn write_exact_f32(out: &mut Vec<u8>, v: f32) {
        // Whole numbers (0, 1 and -1 are 45% of greedy's components on star) are exact in both types:
        // written as serde_json writes them (`1.0`, `-0.0`), without formatting and reading back.
        if v.fract() == 0.0 && v.abs() < WHOLE_F32_BELOW {
            use std::io::Write as _;
            if v.is_sign_negative() {
                out.push(b'-');
            }
            let _ = write!(out, "{}.0", v.abs() as u32);
            return;
        }
        let start = out.len();
        let _ = serde_json::to_writer(&mut *out, &v);
        // Rust's parser rounds to the nearest `f64`, as serde_json's does with `float_roundtrip`.
        let reads_back = std::str::from_utf8(&out[start..])
            .ok()
            .and_then(|text| text.parse::<f64>().ok())
            .is_some_and(|back| (back as f32).to_bits() == v.to_bits());
        if !reads_back {
            out.truncate(start);
            let _ = serde_json::to_writer(&mut *out, &f64::from(v));
        }
    }
}

/// The JSON Schema of one of our own channels: its name, for the viewer's message list.
pub(crate) fn json_schema(name: &str) -> Value {
    json!({"title": name, "type": "object"})
}

struct Channels {
    episode: u16,
    actions: u16,
    tf: u16,
    map: u16,
    scene: u16,
    coverage: u16,
    paths: u16,
    metrics: u16,
    final_state: u16,
}

/// The `/metrics` message of the world's state.
pub(crate) fn metrics(world: &World, reward: Option<f32>) -> messages::Metrics {
    messages::Metrics {
        step: world.steps(),
        time: world.time(),
        coverage_percent: world.coverage() * 100.0,
        charges: (0..world.worker_count()).map(|w| world.charge(w)).collect(),
        reward,
        collisions: world.total_collisions(),
        recharges: world.total_recharges(),
    }
}

/// A protobuf channel of one of Foxglove's schemas, its schema the `foxglove` crate's file descriptor set.
fn proto_channel<T: foxglove::Encode>(
    writer: &mut mcap::Writer<BufWriter<File>>,
    topic: &str,
) -> Result<u16> {
    let schema = T::get_schema().context("a Foxglove schema without a descriptor")?;
    let schema_id = writer.add_schema(&schema.name, &schema.encoding, &schema.data)?;
    Ok(writer.add_channel(
        schema_id,
        topic,
        &T::get_message_encoding(),
        &BTreeMap::new(),
    )?)
}

/// Writes one episode to an MCAP file.
pub struct Recorder {
    /// Open until [`Recorder::finish`].
    writer: Option<mcap::Writer<BufWriter<File>>>,
    /// The `.part` file and the file it is renamed over at the end (`path` with symbolic links resolved);
    /// `None` when `path` is a device or a pipe, written in place.
    part: Option<(PathBuf, PathBuf)>,
    path: PathBuf,
    channels: Channels,
    sequence: u32,
    frame_every: u32,
    scene: SceneFrames,
    last_reward: Option<f32>,
    /// The last message's bytes, its allocation kept for the next.
    buffer: Vec<u8>,
    /// Actions of the steps not written yet (from step `pending_from` on), `agents` per step.
    pending_actions: Vec<[f32; 2]>,
    pending_from: u32,
    agents: usize,
    /// Simulated nanoseconds per step ([`scene::step_nanos`]).
    step_nanos: u64,
}

impl Recorder {
    /// Opens `path.part`, writes the header records, the episode description and the map. A recording that
    /// starts mid-episode (a live observer) passes the world's snapshot as `start`, so that replay can
    /// restore it before applying the recorded actions.
    pub fn create(
        path: &Path,
        world: &World,
        planner: &str,
        frame_every: u32,
        start: Option<&[u8]>,
    ) -> Result<Recorder> {
        let target = tender_world::files::write_target(path)
            .with_context(|| format!("{}: cannot write", path.display()))?;
        let WriteTarget::Replace(final_path) = target else {
            // A device or a pipe (`--record /dev/null`) is written in place, never replaced.
            let file = std::fs::OpenOptions::new()
                .write(true)
                .open(path)
                .with_context(|| format!("{}: cannot open", path.display()))?;
            return Self::start(file, None, path, world, planner, frame_every, start);
        };
        let part = PathBuf::from(format!("{}.part", final_path.display()));
        let file =
            File::create(&part).with_context(|| format!("{}: cannot create", part.display()))?;
        // Once the recorder exists its `Drop` removes an unfinished file; before that, this does.
        Self::start(
            file,
            Some((&part, &final_path)),
            path,
            world,
            planner,
            frame_every,
            start,
        )
        .inspect_err(|_| {
            let _ = std::fs::remove_file(&part);
        })
    }

    fn start(
        file: File,
        part: Option<(&Path, &Path)>,
        path: &Path,
        world: &World,
        planner: &str,
        frame_every: u32,
        start: Option<&[u8]>,
    ) -> Result<Recorder> {
        let options = mcap::WriteOptions::new()
            .library(format!("tender {}", env!("CARGO_PKG_VERSION")))
            .emit_message_indexes(false)
            // zstd's fastest level: a quarter less CPU for the live recorder than the default (3), for
            // files 3-4% larger (docs/data/recorder/recorder-cpu-zstd-level.md).
            .compression_level(1)
            // Compress on the writing thread: zstd's worker threads (one per physical CPU by default)
            // start with every file, and a live recorder writes one per episode; without them it used
            // 21-26% less CPU on one star world (docs/data/recorder/recorder-cpu-zstd-threads.md).
            .compression_threads(0);
        let mut writer = options
            .create(BufWriter::new(file))
            .with_context(|| format!("{}: cannot start the MCAP file", path.display()))?;
        let json_channel = |writer: &mut mcap::Writer<BufWriter<File>>,
                            topic: &str,
                            schema_name: &str|
         -> Result<u16> {
            let data = serde_json::to_vec(&json_schema(schema_name))?;
            let schema_id = writer.add_schema(schema_name, "jsonschema", &data)?;
            Ok(writer.add_channel(schema_id, topic, "json", &BTreeMap::new())?)
        };
        let channels = Channels {
            episode: json_channel(&mut writer, "/episode", "tender.Episode")?,
            actions: json_channel(&mut writer, "/actions", "tender.Actions")?,
            tf: proto_channel::<FrameTransforms>(&mut writer, "/tf")?,
            map: proto_channel::<SceneUpdate>(&mut writer, "/map")?,
            scene: proto_channel::<SceneUpdate>(&mut writer, "/scene")?,
            coverage: proto_channel::<Grid>(&mut writer, "/coverage")?,
            paths: proto_channel::<SceneUpdate>(&mut writer, "/paths")?,
            metrics: json_channel(&mut writer, "/metrics", "tender.Metrics")?,
            final_state: json_channel(&mut writer, "/final", "tender.FinalState")?,
        };
        let scenario = world.scenario();
        let energy = match world.energy_mode() {
            EnergyMode::Hard => "hard",
            EnergyMode::Soft => "soft",
        };
        let mut metadata = BTreeMap::new();
        for (k, v) in [
            ("scenario", scenario.name.clone()),
            ("scenario_source", scenario.source.clone()),
            ("seed", world.seed().to_string()),
            ("planner", planner.to_string()),
            ("energy", energy.to_string()),
            ("tender_version", env!("CARGO_PKG_VERSION").to_string()),
            ("recording_version", RECORDING_VERSION.to_string()),
        ] {
            metadata.insert(k.to_string(), v);
        }
        writer.write_metadata(&mcap::records::Metadata {
            name: "tender.episode".into(),
            metadata,
        })?;
        let mut recorder = Recorder {
            writer: Some(writer),
            part: part.map(|(part, to)| (part.to_path_buf(), to.to_path_buf())),
            path: path.to_path_buf(),
            channels,
            sequence: 0,
            frame_every: frame_every.max(1),
            scene: SceneFrames::new(world, frame_every),
            last_reward: None,
            buffer: Vec::new(),
            pending_actions: Vec::new(),
            pending_from: 0,
            agents: world.agent_count(),
            step_nanos: step_nanos(world),
        };
        let episode = json!({
            "recording_version": RECORDING_VERSION,
            "tender_version": env!("CARGO_PKG_VERSION"),
            "scenario": scenario.name,
            "scenario_source": scenario.source,
            "scenario_toml": scenario.text,
            "seed": world.seed(),
            "planner": planner,
            "energy": energy,
            "frame_every": recorder.frame_every,
            "start_step": world.steps(),
            "start_snapshot": start.map(|b| base64::engine::general_purpose::STANDARD.encode(b)),
        });
        let nanos = time_nanos(world);
        recorder.write(nanos, recorder.channels.episode, &episode)?;
        recorder.write_proto(nanos, recorder.channels.map, &scene::map(world))?;
        recorder.frame(world, &[])?;
        Ok(recorder)
    }

    fn write(&mut self, nanos: u64, channel: u16, message: &impl serde::Serialize) -> Result<()> {
        self.write_with(nanos, channel, |_, data| {
            Ok(serde_json::to_writer(data, message)?)
        })
    }

    /// Writes one message of Foxglove's schemas, protobuf-encoded.
    fn write_proto(
        &mut self,
        nanos: u64,
        channel: u16,
        message: &impl foxglove::Encode,
    ) -> Result<()> {
        self.write_with(nanos, channel, |_, data| {
            message
                .encode(data)
                .map_err(|e| anyhow::anyhow!("cannot encode a message: {e}"))
        })
    }

    /// Writes to `channel` the message `encode` puts into the buffer (whose allocation is kept).
    fn write_with(
        &mut self,
        nanos: u64,
        channel: u16,
        encode: impl FnOnce(&mut Recorder, &mut Vec<u8>) -> Result<()>,
    ) -> Result<()> {
        let mut data = std::mem::take(&mut self.buffer);
        data.clear();
        let encoded = encode(self, &mut data);
        self.buffer = data;
        encoded?;
        self.write_bytes(nanos, channel)
    }

    /// Writes the message in `self.buffer` to `channel` at simulated time `nanos`.
    fn write_bytes(&mut self, nanos: u64, channel: u16) -> Result<()> {
        let data = std::mem::take(&mut self.buffer);
        let sequence = self.sequence;
        let written = self.writer().write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: channel,
                sequence,
                log_time: nanos,
                publish_time: nanos,
            },
            &data,
        );
        self.buffer = data;
        written.with_context(|| format!("{}: cannot write the recording", self.path.display()))?;
        self.sequence += 1;
        Ok(())
    }

    fn frame(&mut self, world: &World, paths: &[(usize, Vec<Vec2>)]) -> Result<()> {
        let nanos = time_nanos(world);
        self.write_actions(nanos)?;
        let every_tenth = self
            .scene
            .frames()
            .is_multiple_of(scene::COVERAGE_EVERY_FRAMES);
        self.write_proto(nanos, self.channels.tf, &scene::transforms(world))?;
        // The bodies' markers from their last encoding: the same bytes as the frame's message encoded,
        // at 38% of the instructions (docs/data/recorder/scene-markers-encoded-once.md).
        self.write_with(nanos, self.channels.scene, |recorder, data| {
            recorder.scene.frame_encoded(world, data)
        })?;
        let metrics = metrics(world, self.last_reward);
        self.write(nanos, self.channels.metrics, &metrics)?;
        if every_tenth {
            let grid = self.scene.coverage(world);
            self.write_proto(nanos, self.channels.coverage, &grid)?;
            if !paths.is_empty() {
                self.write_proto(nanos, self.channels.paths, &scene::paths(world, paths))?;
            }
        }
        Ok(())
    }

    /// Records the actions the world was just stepped with (call after `World::step`), and draws a frame
    /// if the step is one of every `frame_every`.
    pub fn record_step(
        &mut self,
        world: &World,
        actions: &[Action],
        reward: Option<f32>,
        paths: impl FnOnce() -> Vec<(usize, Vec<Vec2>)>,
    ) -> Result<()> {
        self.last_reward = reward;
        let step = world.steps();
        self.push_actions(step, actions)?;
        if step.is_multiple_of(self.frame_every) {
            let paths = if self
                .scene
                .frames()
                .is_multiple_of(scene::COVERAGE_EVERY_FRAMES)
            {
                paths()
            } else {
                Vec::new()
            };
            self.frame(world, &paths)?;
        }
        self.flush_at(step)
    }

    /// Records the actions of a step whose state is not drawn (`step` is the world's step count after it,
    /// never a multiple of `frame_every`), without the world: a live recorder copies and restores only
    /// the states it draws. Steps come in order, as with [`Recorder::record_step`].
    pub fn record_actions(&mut self, step: u32, actions: &[Action]) -> Result<()> {
        debug_assert!(!step.is_multiple_of(self.frame_every));
        self.push_actions(step, actions)?;
        self.flush_at(step)
    }

    fn push_actions(&mut self, step: u32, actions: &[Action]) -> Result<()> {
        let pending = (self.pending_actions.len() / self.agents.max(1)) as u32;
        if pending == 0 {
            self.pending_from = step;
        } else if self.pending_from + pending != step {
            anyhow::bail!(
                "{}: the actions of step {step} do not follow those of step {}",
                self.path.display(),
                self.pending_from + pending - 1
            );
        }
        if actions.len() != self.agents {
            anyhow::bail!(
                "{}: {} actions for step {step}, the world has {} agents",
                self.path.display(),
                actions.len(),
                self.agents
            );
        }
        self.pending_actions.extend_from_slice(actions);
        Ok(())
    }

    /// Every [`FLUSH_STEPS`] steps, writes the actions and flushes the chunk.
    fn flush_at(&mut self, step: u32) -> Result<()> {
        if step.is_multiple_of(FLUSH_STEPS) {
            self.write_actions(u64::from(step) * self.step_nanos)?;
            let file = self.path.display().to_string();
            self.writer()
                .flush()
                .with_context(|| format!("{file}: cannot write the recording"))?;
        }
        Ok(())
    }

    /// Writes the final state, closes the file and moves it into place.
    pub fn finish(mut self, world: &World) -> Result<PathBuf> {
        let nanos = time_nanos(world);
        self.write_actions(nanos)?;
        let grid = self.scene.coverage(world);
        self.write_proto(nanos, self.channels.coverage, &grid)?;
        let state = final_state(world);
        self.write(nanos, self.channels.final_state, &state)?;
        let file = self.path.display().to_string();
        let mut writer = self.writer.take().expect("open until finish");
        writer
            .finish()
            .with_context(|| format!("{file}: cannot write the recording"))?;
        drop(writer);
        if let Some((part, to)) = &self.part {
            std::fs::rename(part, to).with_context(|| {
                format!("{file}: cannot move the finished recording into place")
            })?;
        }
        Ok(self.path.clone())
    }

    /// Writes the actions of the steps since the last `/actions` message, if any, at time `nanos`.
    fn write_actions(&mut self, nanos: u64) -> Result<()> {
        if self.pending_actions.is_empty() {
            return Ok(());
        }
        let channel = self.channels.actions;
        self.write_with(nanos, channel, |recorder, data| {
            messages::write_actions(
                data,
                recorder.pending_from,
                recorder.agents,
                &recorder.pending_actions,
            );
            recorder.pending_actions.clear();
            Ok(())
        })
    }

    fn writer(&mut self) -> &mut mcap::Writer<BufWriter<File>> {
        self.writer.as_mut().expect("open until finish")
    }
}

/// A recording that did not finish (an error on the way, a full disk) leaves no `.part` file behind.
impl Drop for Recorder {
    fn drop(&mut self) {
        if self.writer.is_some() {
            self.writer = None;
            if let Some((part, _)) = &self.part {
                let _ = std::fs::remove_file(part);
            }
        }
    }
}

/// The exact state at the end of an episode: f32 values as their bit patterns.
pub fn final_state(world: &World) -> Value {
    let bits = |v: f32| v.to_bits();
    json!({
        "steps": world.steps(),
        "terminated": world.terminated(),
        "truncated": world.truncated(),
        "t_finish": world.t_finish(),
        "covered_count": world.covered_count(),
        "coverage": world.coverage(),
        "collisions": world.total_collisions(),
        "recharges": world.total_recharges(),
        "positions": (0..world.body_count()).map(|b| [bits(world.position(b)[0]), bits(world.position(b)[1])]).collect::<Vec<_>>(),
        "headings": (0..world.body_count()).map(|b| bits(world.heading(b))).collect::<Vec<_>>(),
        "energies": (0..world.worker_count()).map(|w| bits(world.energy(w))).collect::<Vec<_>>(),
    })
}

#[cfg(test)]
mod tests {
    use super::messages::{write_actions, write_exact_f32};

    /// What replay does with an action component: a JSON number parsed to `f64`, cast to `f32`.
    fn read_back(text: &str) -> f32 {
        serde_json::from_str::<f64>(text).unwrap() as f32
    }

    #[test]
    fn a_final_state_reads_back_exactly() {
        // serde_json's default parser read this coverage back one ulp off (as 0.9490511551155116), and
        // `tender replay --verify` failed a correct recording.
        let state = serde_json::json!({ "coverage": 4601.0f64 / 4848.0 });
        let back: serde_json::Value = serde_json::from_str(&state.to_string()).unwrap();
        assert_eq!(back, state);
    }

    #[test]
    fn an_actions_message_is_the_json_replay_reads() {
        let actions = [[0.5f32, -1.0], [0.1, 0.0], [1e-45, f32::MAX], [-0.0, 0.3]];
        let mut out = Vec::new();
        write_actions(&mut out, 7, 2, &actions);
        let message: serde_json::Value = serde_json::from_slice(&out).unwrap();
        assert_eq!(message["first_step"], 7);
        let steps: Vec<Vec<[f32; 2]>> = serde_json::from_value(message["steps"].clone()).unwrap();
        let bits = |a: &[[f32; 2]]| a.iter().flatten().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(steps.len(), 2);
        assert_eq!(bits(&steps.concat()), bits(&actions));
        assert_eq!(
            String::from_utf8(out).unwrap(),
            r#"{"first_step":7,"steps":[[[0.5,-1.0],[0.1,0.0]],[[1e-45,3.4028235e+38],[-0.0,0.3]]]}"#
        );
    }

    #[test]
    fn whole_action_components_are_written_as_serde_json_writes_them() {
        let whole = (-3000..3000).map(|i| i as f32).chain([
            -0.0,
            16_777_215.0,
            -16_777_215.0,
            16_777_216.0,
            1e16,
            65_536.0,
        ]);
        for v in whole {
            let mut bytes = Vec::new();
            write_exact_f32(&mut bytes, v);
            assert_eq!(
                String::from_utf8(bytes).unwrap(),
                serde_json::to_string(&v).unwrap(),
                "{v:e}"
            );
        }
    }

    #[test]
    fn action_components_read_back_bit_for_bit() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let (mut short, mut long) = (0u32, 0u32);
        let special = [
            0.0f32,
            -0.0,
            1.0,
            -1.0,
            0.1,
            f32::MIN_POSITIVE,
            f32::MAX,
            -f32::MAX,
            1e-45,
        ];
        let random = (0..400_000).map(|_| f32::from_bits(rng.random::<u32>()));
        for v in special.into_iter().chain(random).filter(|v| v.is_finite()) {
            let mut bytes = Vec::new();
            write_exact_f32(&mut bytes, v);
            let text = String::from_utf8(bytes).unwrap();
            assert_eq!(
                read_back(&text).to_bits(),
                v.to_bits(),
                "{v:e} written as {text}"
            );
            if text == serde_json::to_string(&v).unwrap() {
                short += 1;
            } else {
                long += 1;
            }
        }
        assert!(
            short > 390_000,
            "the shortest text almost always reads back ({long} long)"
        );
    }
}
