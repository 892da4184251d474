//! MCAP recordings of an episode, laid out for Foxglove's 3D and Plot panels (JSON messages with JSON
//! Schemas named after the Foxglove types), plus what `tender replay` needs to re-simulate: the scenario
//! text, seed, energy mode and every step's actions.
//!
//! Channels (log time = simulation time):
//! - `/episode` (`tender.Episode`, once): scenario name and TOML text, seed, planner, energy, version.
//! - `/actions` (`tender.Actions`, every frame): the actions the world was stepped with in each step since
//!   the last message (`first_step`, then `steps`: one list of actions per step).
//! - `/tf` (`foxglove.FrameTransforms`, every frame): `world` -> `worker_i` / `station_j` / `interferer_k`.
//! - `/map` (`foxglove.SceneUpdate`, once): area outline and obstacles as line loops.
//! - `/scene` (`foxglove.SceneUpdate`, every frame): robot bodies, heading arrows, labels; every
//!   [`TRAIL_EVERY_FRAMES`] frames also each body's trail (entity `<frame>/trail`).
//! - `/coverage` (`foxglove.Grid`, every 10 frames and at the end): covered percentage per cell.
//! - `/paths` (`foxglove.PosesInFrame`, every 10 frames): planned paths of planners that have them.
//! - `/metrics` (`tender.Metrics`, every frame): coverage, charges, reward, collisions, recharges.
//! - `/final` (`tender.FinalState`, once at the end): the exact final state as f32 bit patterns.
//!
//! The file is written as `F.part` and renamed to `F` when complete; a killed run leaves `F.part`, whose
//! complete chunks replay. Chunks are flushed every [`FLUSH_STEPS`] steps.

use glam::Vec2;
use std::collections::{BTreeMap, VecDeque};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use base64::Engine as _;
use serde_json::{Value, json};

use tender_world::files::WriteTarget;
use tender_world::{Action, BodyKind, EnergyMode, World};

/// Format version of our own channels. Version 2 batches `/actions` (one message per frame, `first_step`
/// and `steps`) and `/tf` (`foxglove.FrameTransforms`, one message per frame); replay reads versions
/// [`OLDEST_READABLE_VERSION`] to this one and refuses others.
pub const RECORDING_VERSION: u32 = 2;
/// Version 1 wrote one `/actions` message per step (`step`, `actions`).
pub const OLDEST_READABLE_VERSION: u32 = 1;
/// Steps between chunk flushes: a killed run loses at most this much.
pub const FLUSH_STEPS: u32 = 500;
/// Trail points kept per body in `/scene`, one every [`TRAIL_POINT_FRAMES`] frames (100 s of trail at the
/// default 0.5 s between frames).
const TRAIL_POINTS: usize = 100;
const TRAIL_POINT_FRAMES: u32 = 2;
/// Frames between two updates of the trails (entities `<body>/trail` of `/scene`, kept by the viewer in
/// between): a trail is most of a frame's bytes, and a 2 s lag at the default frame rate is invisible.
const TRAIL_EVERY_FRAMES: u32 = 4;
/// Largest coverage grid sent, in cells (coarser cells beyond that).
const GRID_CELLS: usize = 60_000;

/// A message's log time, simulated time in nanoseconds: whole steps of `dt` rounded to the microsecond (`dt = 0.1` read as an `f32` is
/// 0.100000001 s; the viewer's clock needs no nanoseconds of it, and short numbers compress better).
fn time_nanos(world: &World) -> u64 {
    let step_micros = (f64::from(world.scenario().sim.dt) * 1e6).round() as u64;
    u64::from(world.steps()) * step_micros * 1000
}

/// The messages written every step or frame, as plain structs in the Foxglove types' JSON layout: serialized
/// straight into a reused buffer, with no `serde_json::Value` tree in between (building those trees, a map per
/// point of every trail, was most of a recording's cost: `tender run --record` took 8x the CPU of the
/// episode itself on cuhksz-2).
mod messages {
    use serde::Serialize;

    #[derive(Serialize, Clone, Copy)]
    pub struct Time {
        pub sec: u64,
        pub nsec: u64,
    }
    impl Time {
        /// The world's simulated time.
        pub fn of(world: &tender_world::World) -> Time {
            let nanos = super::time_nanos(world);
            Time {
                sec: nanos / 1_000_000_000,
                nsec: nanos % 1_000_000_000,
            }
        }
        /// A lifetime that never ends.
        pub const FOREVER: Time = Time { sec: 0, nsec: 0 };
    }
    #[derive(Serialize, Clone, Copy)]
    pub struct Vec3 {
        pub x: f32,
        pub y: f32,
        pub z: f32,
    }
    #[derive(Serialize, Clone, Copy)]
    pub struct Quaternion {
        pub x: f32,
        pub y: f32,
        pub z: f32,
        pub w: f32,
    }
    #[derive(Serialize, Clone, Copy)]
    pub struct Pose {
        pub position: Vec3,
        pub orientation: Quaternion,
    }
    #[derive(Serialize, Clone, Copy)]
    pub struct Color {
        pub r: f32,
        pub g: f32,
        pub b: f32,
        pub a: f32,
    }
    /// Kinds of primitive we never send: always an empty array.
    pub type None_ = [(); 0];

    #[derive(Serialize)]
    pub struct FrameTransform<'a> {
        pub timestamp: Time,
        pub parent_frame_id: &'a str,
        pub child_frame_id: &'a str,
        pub translation: Vec3,
        pub rotation: Quaternion,
    }
    #[derive(Serialize)]
    pub struct KeyValue<'a> {
        pub key: &'a str,
        pub value: &'a str,
    }
    #[derive(Serialize)]
    pub struct Arrow {
        pub pose: Pose,
        pub shaft_length: f32,
        pub shaft_diameter: f32,
        pub head_length: f32,
        pub head_diameter: f32,
        pub color: Color,
    }
    #[derive(Serialize)]
    pub struct Cylinder {
        pub pose: Pose,
        pub size: Vec3,
        pub bottom_scale: f32,
        pub top_scale: f32,
        pub color: Color,
    }
    #[derive(Serialize)]
    pub struct Line {
        #[serde(rename = "type")]
        pub kind: u8,
        pub pose: Pose,
        pub thickness: f32,
        pub scale_invariant: bool,
        pub points: Vec<Vec3>,
        pub color: Color,
        pub colors: None_,
        pub indices: None_,
    }
    #[derive(Serialize)]
    pub struct Text {
        pub pose: Pose,
        pub billboard: bool,
        pub font_size: f32,
        pub scale_invariant: bool,
        pub color: Color,
        pub text: String,
    }
    #[derive(Serialize)]
    pub struct Entity<'a> {
        pub timestamp: Time,
        pub frame_id: &'a str,
        pub id: String,
        pub lifetime: Time,
        pub frame_locked: bool,
        pub metadata: Vec<KeyValue<'a>>,
        pub arrows: Vec<Arrow>,
        pub cubes: None_,
        pub spheres: None_,
        pub cylinders: Vec<Cylinder>,
        pub lines: Vec<Line>,
        pub triangles: None_,
        pub texts: Vec<Text>,
        pub models: None_,
    }
    #[derive(Serialize)]
    pub struct SceneUpdate<'a> {
        pub deletions: None_,
        pub entities: Vec<Entity<'a>>,
    }
    #[derive(Serialize)]
    pub struct Metrics {
        pub step: u32,
        pub time: f32,
        pub coverage_percent: f64,
        pub charges: Vec<f32>,
        pub reward: f32,
        pub collisions: u64,
        pub recharges: u32,
    }
    /// The actions of the steps since the last message: replay must read back the very f32 the world was
    /// stepped with ([`ExactF32`]).
    #[derive(Serialize)]
    pub struct Actions<'a> {
        pub first_step: u32,
        pub steps: &'a [Vec<[ExactF32; 2]>],
    }
    /// An `f32` written as the shortest text that reads back as the same `f32` the way replay reads it
    /// (`serde_json` parses a number to `f64`, then it is cast to `f32`; the cast rounds a second time, so
    /// the shortest `f32` text is checked by reading it back, and written as the exact `f64` text of the
    /// value where the check fails). Both are plain JSON numbers: version-2 readers read either.
    #[derive(Clone, Copy)]
    pub struct ExactF32(pub f32);
    impl Serialize for ExactF32 {
        fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
            let v = self.0;
            // An f32's JSON text is at most 16 bytes ("-1.1754944e-38").
            let mut text = [0u8; 32];
            let mut cursor = std::io::Cursor::new(&mut text[..]);
            let short_reads_back = serde_json::to_writer(&mut cursor, &v).is_ok() && {
                let len = cursor.position() as usize;
                serde_json::from_slice::<f64>(&text[..len])
                    .is_ok_and(|back| (back as f32).to_bits() == v.to_bits())
            };
            if short_reads_back {
                serializer.serialize_f32(v)
            } else {
                serializer.serialize_f64(f64::from(v))
            }
        }
    }
    #[derive(Serialize)]
    pub struct FrameTransforms<'a> {
        pub transforms: Vec<FrameTransform<'a>>,
    }
    #[derive(Serialize)]
    pub struct CellSize {
        pub x: f32,
        pub y: f32,
    }
    #[derive(Serialize)]
    pub struct PackedElementField {
        pub name: &'static str,
        pub offset: u32,
        #[serde(rename = "type")]
        pub kind: u8,
    }
    /// `foxglove.Grid`, its bytes in base64 (the JSON encoding of a `bytes` field).
    #[derive(Serialize)]
    pub struct Grid {
        pub timestamp: Time,
        pub frame_id: &'static str,
        pub pose: Pose,
        pub column_count: usize,
        pub cell_size: CellSize,
        pub row_stride: usize,
        pub cell_stride: usize,
        pub fields: [PackedElementField; 1],
        pub data: String,
    }
    #[derive(Serialize)]
    pub struct PosesInFrame {
        pub timestamp: Time,
        pub frame_id: &'static str,
        pub worker: usize,
        pub poses: Vec<Pose>,
    }

    /// `v` to `step` (a power of ten): what the viewer shows needs no more, and the shortest text of the
    /// rounded f32 is a few digits instead of nine. (Replay reads only `/actions` and `/final`, exact.)
    fn rounded(v: f32, step: f64) -> f32 {
        ((f64::from(v) / step).round() * step) as f32
    }
    /// A point, to the millimetre.
    pub fn vec3(x: f32, y: f32, z: f32) -> Vec3 {
        Vec3 {
            x: rounded(x, 1e-3),
            y: rounded(y, 1e-3),
            z: rounded(z, 1e-3),
        }
    }
    /// A rotation about the vertical, components to 1e-4 (under 0.02 degrees).
    pub fn yaw(h: f32) -> Quaternion {
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: rounded((h * 0.5).sin(), 1e-4),
            w: rounded((h * 0.5).cos(), 1e-4),
        }
    }
    pub fn pose(x: f32, y: f32, z: f32, h: f32) -> Pose {
        Pose {
            position: vec3(x, y, z),
            orientation: yaw(h),
        }
    }
    pub fn colour(r: f32, g: f32, b: f32, a: f32) -> Color {
        Color { r, g, b, a }
    }
}

/// A body's frame name.
pub fn frame_name(world: &World, body: usize) -> String {
    let m = world.worker_count();
    let n = world.station_count();
    match world.kind(body) {
        BodyKind::Worker => format!("worker_{body}"),
        BodyKind::Station => format!("station_{}", body - m),
        BodyKind::Interferer => format!("interferer_{}", body - m - n),
    }
}

/// JSON Schemas: enough structure for Foxglove to recognise each type by name and decode base64 bytes.
fn schema(name: &str) -> Value {
    let num = json!({"type": "number"});
    let time = json!({"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}});
    let v3 = json!({"type": "object", "properties": {"x": num, "y": num, "z": num}});
    let quat = json!({"type": "object", "properties": {"x": num, "y": num, "z": num, "w": num}});
    let pose = json!({"type": "object", "properties": {"position": v3, "orientation": quat}});
    let colour = json!({"type": "object", "properties": {"r": num, "g": num, "b": num, "a": num}});
    let array = |items: Value| json!({"type": "array", "items": items});
    let string = json!({"type": "string"});
    let body = match name {
        "foxglove.FrameTransforms" => {
            let transform = json!({"type": "object", "properties": {"timestamp": time,
                "parent_frame_id": string, "child_frame_id": string, "translation": v3, "rotation": quat}});
            json!({"transforms": array(transform)})
        }
        "foxglove.SceneUpdate" => {
            let line = json!({"type": "object", "properties": {"type": {"type": "integer"}, "pose": pose,
                "thickness": num, "scale_invariant": {"type": "boolean"}, "points": array(v3.clone()),
                "color": colour, "colors": array(colour.clone()), "indices": array(json!({"type": "integer"}))}});
            let cylinder = json!({"type": "object", "properties": {"pose": pose, "size": v3, "bottom_scale": num,
                "top_scale": num, "color": colour}});
            let arrow = json!({"type": "object", "properties": {"pose": pose, "shaft_length": num,
                "shaft_diameter": num, "head_length": num, "head_diameter": num, "color": colour}});
            let text = json!({"type": "object", "properties": {"pose": pose, "billboard": {"type": "boolean"},
                "font_size": num, "scale_invariant": {"type": "boolean"}, "color": colour, "text": string}});
            let kv = json!({"type": "object", "properties": {"key": string, "value": string}});
            let entity = json!({"type": "object", "properties": {"timestamp": time, "frame_id": string, "id": string,
                "lifetime": time, "frame_locked": {"type": "boolean"}, "metadata": array(kv),
                "arrows": array(arrow), "cubes": array(json!({})), "spheres": array(json!({})),
                "cylinders": array(cylinder), "lines": array(line), "triangles": array(json!({})),
                "texts": array(text), "models": array(json!({}))}});
            let deletion = json!({"type": "object", "properties": {"timestamp": time, "type": {"type": "integer"},
                "id": string}});
            json!({"deletions": array(deletion), "entities": array(entity)})
        }
        "foxglove.Grid" => {
            let field = json!({"type": "object", "properties": {"name": string, "offset": {"type": "integer"},
                "type": {"type": "integer"}}});
            json!({"timestamp": time, "frame_id": string, "pose": pose, "column_count": {"type": "integer"},
                "cell_size": {"type": "object", "properties": {"x": num, "y": num}},
                "row_stride": {"type": "integer"}, "cell_stride": {"type": "integer"}, "fields": array(field),
                "data": {"type": "string", "contentEncoding": "base64"}})
        }
        "foxglove.PosesInFrame" => {
            json!({"timestamp": time, "frame_id": string, "poses": array(pose)})
        }
        _ => json!({}),
    };
    json!({"title": name, "type": "object", "properties": body})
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
    frames: u32,
    trails: Vec<VecDeque<Vec2>>,
    last_reward: f32,
    /// The last message's JSON, its allocation kept for the next.
    buffer: Vec<u8>,
    /// Actions of the steps not written yet (from step `pending_from` on).
    pending_actions: Vec<Vec<[messages::ExactF32; 2]>>,
    pending_from: u32,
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
            .emit_message_indexes(false);
        let mut writer = options
            .create(BufWriter::new(file))
            .with_context(|| format!("{}: cannot start the MCAP file", path.display()))?;
        let channel = |writer: &mut mcap::Writer<BufWriter<File>>,
                       topic: &str,
                       schema_name: &str|
         -> Result<u16> {
            let data = serde_json::to_vec(&schema(schema_name))?;
            let schema_id = writer.add_schema(schema_name, "jsonschema", &data)?;
            Ok(writer.add_channel(schema_id, topic, "json", &BTreeMap::new())?)
        };
        let channels = Channels {
            episode: channel(&mut writer, "/episode", "tender.Episode")?,
            actions: channel(&mut writer, "/actions", "tender.Actions")?,
            tf: channel(&mut writer, "/tf", "foxglove.FrameTransforms")?,
            map: channel(&mut writer, "/map", "foxglove.SceneUpdate")?,
            scene: channel(&mut writer, "/scene", "foxglove.SceneUpdate")?,
            coverage: channel(&mut writer, "/coverage", "foxglove.Grid")?,
            paths: channel(&mut writer, "/paths", "foxglove.PosesInFrame")?,
            metrics: channel(&mut writer, "/metrics", "tender.Metrics")?,
            final_state: channel(&mut writer, "/final", "tender.FinalState")?,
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
            frames: 0,
            trails: vec![VecDeque::new(); world.body_count()],
            last_reward: 0.0,
            buffer: Vec::new(),
            pending_actions: Vec::new(),
            pending_from: 0,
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
        recorder.write(world, recorder.channels.episode, &episode)?;
        let map = recorder.map_message(world);
        recorder.write(world, recorder.channels.map, &map)?;
        recorder.frame(world, &[])?;
        Ok(recorder)
    }

    fn write(
        &mut self,
        world: &World,
        channel: u16,
        message: &impl serde::Serialize,
    ) -> Result<()> {
        let nanos = time_nanos(world);
        let mut data = std::mem::take(&mut self.buffer);
        data.clear();
        serde_json::to_writer(&mut data, message)?;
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

    fn map_message(&self, world: &World) -> messages::SceneUpdate<'static> {
        use messages::{Entity, Line, Time, colour, pose, vec3};
        let walls = &world.map().walls;
        let lines = std::iter::once(walls.outer())
            .chain(walls.obstacles().iter().map(|o| o.as_slice()))
            .map(|ring| Line {
                kind: 1,
                pose: pose(0.0, 0.0, 0.0, 0.0),
                thickness: 0.15,
                scale_invariant: false,
                points: ring.iter().map(|p| vec3(p[0], p[1], 0.0)).collect(),
                color: colour(0.15, 0.15, 0.15, 1.0),
                colors: [],
                indices: [],
            })
            .collect();
        messages::SceneUpdate {
            deletions: [],
            entities: vec![Entity {
                timestamp: Time::of(world),
                frame_id: "world",
                id: "map".into(),
                lifetime: Time::FOREVER,
                frame_locked: true,
                metadata: Vec::new(),
                arrows: Vec::new(),
                cubes: [],
                spheres: [],
                cylinders: Vec::new(),
                lines,
                triangles: [],
                texts: Vec::new(),
                models: [],
            }],
        }
    }

    fn coverage_message(&self, world: &World) -> messages::Grid {
        let map = world.map();
        let raster = &map.raster;
        let factor = ((raster.len() as f64 / GRID_CELLS as f64).sqrt().ceil() as usize).max(1);
        let (cols, rows) = (raster.cols.div_ceil(factor), raster.rows.div_ceil(factor));
        let mut data = vec![0u8; cols * rows];
        for (cell, value) in data.iter_mut().enumerate() {
            let (gc, gr) = (cell % cols, cell / cols);
            let (mut coverable, mut covered) = (0u32, 0u32);
            for r in gr * factor..((gr + 1) * factor).min(raster.rows) {
                for c in gc * factor..((gc + 1) * factor).min(raster.cols) {
                    if map.coverable.get(c, r) {
                        coverable += 1;
                        covered += world.covered().get(c, r) as u32;
                    }
                }
            }
            // 0-100: covered percentage; 255: nothing to cover here.
            *value = (covered * 100)
                .checked_div(coverable)
                .map_or(255, |p| p as u8);
        }
        let size = raster.resolution * factor as f32;
        messages::Grid {
            timestamp: messages::Time::of(world),
            frame_id: "world",
            pose: messages::pose(raster.origin[0], raster.origin[1], -0.05, 0.0),
            column_count: cols,
            cell_size: messages::CellSize { x: size, y: size },
            row_stride: cols,
            cell_stride: 1,
            // 1: UINT8.
            fields: [messages::PackedElementField {
                name: "covered_percent",
                offset: 0,
                kind: 1,
            }],
            data: base64::engine::general_purpose::STANDARD.encode(&data),
        }
    }

    fn frame(&mut self, world: &World, paths: &[(usize, Vec<Vec2>)]) -> Result<()> {
        use messages::{
            Arrow, Cylinder, Entity, FrameTransform, KeyValue, Line, Metrics, PosesInFrame,
            SceneUpdate, Text, colour, pose, vec3, yaw,
        };
        self.write_actions(world)?;
        let stamp = messages::Time::of(world);
        let forever = messages::Time::FOREVER;
        let mut entities = Vec::with_capacity(world.body_count());
        let names: Vec<String> = (0..world.body_count())
            .map(|body| frame_name(world, body))
            .collect();
        let transforms = messages::FrameTransforms {
            transforms: names
                .iter()
                .enumerate()
                .map(|(body, name)| {
                    let p = world.position(body);
                    FrameTransform {
                        timestamp: stamp,
                        parent_frame_id: "world",
                        child_frame_id: name,
                        translation: vec3(p[0], p[1], 0.0),
                        rotation: yaw(world.heading(body)),
                    }
                })
                .collect(),
        };
        self.write(world, self.channels.tf, &transforms)?;
        for (body, name) in names.into_iter().enumerate() {
            let p = world.position(body);
            let h = world.heading(body);
            let trail = &mut self.trails[body];
            if self.frames.is_multiple_of(TRAIL_POINT_FRAMES) {
                trail.push_back(p);
                if trail.len() > TRAIL_POINTS {
                    trail.pop_front();
                }
            }
            let r = world.body_radius(body);
            let (state, fill, label) = match world.kind(body) {
                BodyKind::Worker => {
                    let state = if world.docked_on(body).is_some() {
                        "docked"
                    } else if world.is_exhausted(body) {
                        "exhausted"
                    } else {
                        "normal"
                    };
                    let fill = match state {
                        "docked" => colour(0.5, 0.3, 0.9, 1.0),
                        "exhausted" => colour(0.9, 0.5, 0.1, 1.0),
                        _ => colour(0.12, 0.35, 0.8, 1.0),
                    };
                    (
                        state,
                        fill,
                        format!("W{body} {:.0}%", world.charge(body) * 100.0),
                    )
                }
                BodyKind::Station => (
                    "station",
                    colour(0.9, 0.6, 0.1, 1.0),
                    format!("S{}", body - world.worker_count()),
                ),
                BodyKind::Interferer => {
                    ("interferer", colour(0.85, 0.15, 0.15, 0.9), String::new())
                }
            };
            let texts = if label.is_empty() {
                Vec::new()
            } else {
                vec![Text {
                    pose: pose(p[0], p[1], 0.8, 0.0),
                    billboard: true,
                    font_size: 14.0,
                    scale_invariant: true,
                    color: colour(0.0, 0.0, 0.0, 1.0),
                    text: label,
                }]
            };
            if self.frames.is_multiple_of(TRAIL_EVERY_FRAMES) {
                entities.push(Entity {
                    timestamp: stamp,
                    frame_id: "world",
                    id: format!("{name}/trail"),
                    lifetime: forever,
                    frame_locked: false,
                    metadata: Vec::new(),
                    arrows: Vec::new(),
                    cubes: [],
                    spheres: [],
                    cylinders: Vec::new(),
                    lines: vec![Line {
                        kind: 0,
                        pose: pose(0.0, 0.0, 0.0, 0.0),
                        thickness: 0.06,
                        scale_invariant: false,
                        // The trail ends at the body, wherever the last kept point is.
                        points: self.trails[body]
                            .iter()
                            .chain(std::iter::once(&p))
                            .map(|q| vec3(q[0], q[1], 0.02))
                            .collect(),
                        color: colour(0.2, 0.2, 0.2, 0.6),
                        colors: [],
                        indices: [],
                    }],
                    triangles: [],
                    texts: Vec::new(),
                    models: [],
                });
            }
            entities.push(Entity {
                timestamp: stamp,
                frame_id: "world",
                id: name,
                lifetime: forever,
                frame_locked: false,
                metadata: vec![KeyValue {
                    key: "state",
                    value: state,
                }],
                arrows: vec![Arrow {
                    pose: pose(p[0], p[1], 0.35, h),
                    shaft_length: 2.0 * r,
                    shaft_diameter: 0.08,
                    head_length: 0.3,
                    head_diameter: 0.25,
                    color: colour(0.0, 0.0, 0.0, 1.0),
                }],
                cubes: [],
                spheres: [],
                cylinders: vec![Cylinder {
                    pose: pose(p[0], p[1], 0.15, h),
                    size: vec3(2.0 * r, 2.0 * r, 0.3),
                    bottom_scale: 1.0,
                    top_scale: 1.0,
                    color: fill,
                }],
                lines: Vec::new(),
                triangles: [],
                texts,
                models: [],
            });
        }
        let scene = SceneUpdate {
            deletions: [],
            entities,
        };
        self.write(world, self.channels.scene, &scene)?;
        let m = world.worker_count();
        let metrics = Metrics {
            step: world.steps(),
            time: world.time(),
            coverage_percent: world.coverage() * 100.0,
            charges: (0..m).map(|w| world.charge(w)).collect(),
            reward: self.last_reward,
            collisions: world.total_collisions(),
            recharges: world.total_recharges(),
        };
        self.write(world, self.channels.metrics, &metrics)?;
        if self.frames.is_multiple_of(10) {
            let coverage = self.coverage_message(world);
            self.write(world, self.channels.coverage, &coverage)?;
            // One message per worker, tagged with an extra `worker` field.
            for (worker, points) in paths {
                let message = PosesInFrame {
                    timestamp: stamp,
                    frame_id: "world",
                    worker: *worker,
                    poses: points.iter().map(|q| pose(q[0], q[1], 0.05, 0.0)).collect(),
                };
                self.write(world, self.channels.paths, &message)?;
            }
        }
        self.frames += 1;
        Ok(())
    }

    /// Records the actions the world was just stepped with (call after `World::step`).
    pub fn record_step(
        &mut self,
        world: &World,
        actions: &[Action],
        reward: f32,
        paths: impl FnOnce() -> Vec<(usize, Vec<Vec2>)>,
    ) -> Result<()> {
        self.last_reward = reward;
        if self.pending_actions.is_empty() {
            self.pending_from = world.steps();
        }
        self.pending_actions.push(
            actions
                .iter()
                .map(|a| [messages::ExactF32(a[0]), messages::ExactF32(a[1])])
                .collect(),
        );
        if world.steps().is_multiple_of(self.frame_every) {
            let paths = if self.frames.is_multiple_of(10) {
                paths()
            } else {
                Vec::new()
            };
            self.frame(world, &paths)?;
        }
        if world.steps().is_multiple_of(FLUSH_STEPS) {
            self.write_actions(world)?;
            let file = self.path.display().to_string();
            self.writer()
                .flush()
                .with_context(|| format!("{file}: cannot write the recording"))?;
        }
        Ok(())
    }

    /// Writes the final state, closes the file and moves it into place.
    pub fn finish(mut self, world: &World) -> Result<PathBuf> {
        self.write_actions(world)?;
        let coverage = self.coverage_message(world);
        self.write(world, self.channels.coverage, &coverage)?;
        let state = final_state(world);
        self.write(world, self.channels.final_state, &state)?;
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

    /// Writes the actions of the steps since the last `/actions` message, if any.
    fn write_actions(&mut self, world: &World) -> Result<()> {
        if self.pending_actions.is_empty() {
            return Ok(());
        }
        let steps = std::mem::take(&mut self.pending_actions);
        let message = messages::Actions {
            first_step: self.pending_from,
            steps: &steps,
        };
        let written = self.write(world, self.channels.actions, &message);
        self.pending_actions = steps;
        self.pending_actions.clear();
        written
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
    use super::messages::ExactF32;

    /// What replay does with an action component: a JSON number parsed to `f64`, cast to `f32`.
    fn read_back(text: &str) -> f32 {
        serde_json::from_str::<f64>(text).unwrap() as f32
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
            let text = serde_json::to_string(&ExactF32(v)).unwrap();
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
