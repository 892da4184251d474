//! What a viewer shows of a world, as messages of Foxglove's own schemas (the `foxglove` crate's
//! `schemas`, encoded as protobuf): the map, each body's transform and marker, the bodies' trails, the
//! coverage grid and the planners' paths. One builder serves both the MCAP recordings
//! ([`crate::recording`]) and the live view of a cluster ([`crate::view`]), so a file and a live session
//! show the same channels.
//!
//! Schemas: <https://docs.foxglove.dev/docs/visualization/message-schemas/introduction>.

use std::collections::VecDeque;

use foxglove::schemas::{
    ArrowPrimitive, Color, CylinderPrimitive, Duration, FrameTransform, FrameTransforms, Grid,
    KeyValuePair, LinePrimitive, PackedElementField, Point3, Pose, Quaternion, SceneEntity,
    SceneEntityDeletion, SceneUpdate, TextPrimitive, Timestamp, Vector2, Vector3, line_primitive,
    packed_element_field, scene_entity_deletion,
};
use glam::Vec2;

use tender_world::{BodyKind, World};

/// Frames between two trail segments (entities `<body>/trail/<k>` of `/scene`): a trail is sent as short
/// pieces that the viewer keeps for their lifetime, never resent whole.
pub const TRAIL_EVERY_FRAMES: u32 = 4;
/// Trail segments kept per body: at the default 0.5 s between frames, 50 segments of 2 s are 100 s of trail.
/// Segment ids cycle through this many, so a new segment replaces the one that has just expired.
pub const TRAIL_SEGMENTS: u32 = 50;
/// Frames between two coverage grids (and, in a recording, planned paths).
pub const COVERAGE_EVERY_FRAMES: u32 = 10;
/// Largest coverage grid sent, in cells (coarser cells beyond that).
const GRID_CELLS: usize = 60_000;

/// A message's log time, simulated time in nanoseconds: whole steps of `dt` rounded to the microsecond
/// (`dt = 0.1` read as an `f32` is 0.100000001 s; the viewer's clock needs no nanoseconds of it).
pub fn time_nanos(world: &World) -> u64 {
    u64::from(world.steps()) * step_nanos(world)
}

/// One step's share of [`time_nanos`].
pub fn step_nanos(world: &World) -> u64 {
    (f64::from(world.scenario().sim.dt) * 1e6).round() as u64 * 1000
}

fn timestamp(nanos: u64) -> Timestamp {
    // Simulated time: u32 seconds are 136 years of it.
    Timestamp::new(
        (nanos / 1_000_000_000) as u32,
        (nanos % 1_000_000_000) as u32,
    )
}

fn point(x: f32, y: f32, z: f32) -> Point3 {
    Point3 {
        x: f64::from(x),
        y: f64::from(y),
        z: f64::from(z),
    }
}

fn vector(x: f32, y: f32, z: f32) -> Vector3 {
    Vector3 {
        x: f64::from(x),
        y: f64::from(y),
        z: f64::from(z),
    }
}

/// A rotation by `h` about the vertical.
fn yaw(h: f32) -> Quaternion {
    let h = f64::from(h);
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: (h * 0.5).sin(),
        w: (h * 0.5).cos(),
    }
}

fn pose(x: f32, y: f32, z: f32, h: f32) -> Option<Pose> {
    Some(Pose {
        position: Some(vector(x, y, z)),
        orientation: Some(yaw(h)),
    })
}

fn colour(r: f64, g: f64, b: f64, a: f64) -> Option<Color> {
    Some(Color { r, g, b, a })
}

fn line(
    kind: line_primitive::Type,
    points: Vec<Point3>,
    thickness: f64,
    colour: Option<Color>,
) -> LinePrimitive {
    LinePrimitive {
        r#type: kind as i32,
        pose: pose(0.0, 0.0, 0.0, 0.0),
        thickness,
        scale_invariant: false,
        points,
        color: colour,
        colors: Vec::new(),
        indices: Vec::new(),
    }
}

/// An entity in the `world` frame.
fn entity(nanos: u64, id: String) -> SceneEntity {
    SceneEntity {
        timestamp: Some(timestamp(nanos)),
        frame_id: "world".into(),
        id,
        ..SceneEntity::default()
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

/// The area's outline and obstacles as closed lines (`/map`).
pub fn map(world: &World) -> SceneUpdate {
    let walls = &world.map().walls;
    let lines = std::iter::once(walls.outer())
        .chain(walls.obstacles().iter().map(|o| o.as_slice()))
        .map(|ring| {
            line(
                line_primitive::Type::LineLoop,
                ring.iter().map(|p| point(p[0], p[1], 0.0)).collect(),
                0.15,
                colour(0.15, 0.15, 0.15, 1.0),
            )
        })
        .collect();
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![SceneEntity {
            frame_locked: true,
            lines,
            ..entity(time_nanos(world), "map".into())
        }],
    }
}

/// Every body's transform from `world` (`/tf`).
pub fn transforms(world: &World) -> FrameTransforms {
    let stamp = timestamp(time_nanos(world));
    FrameTransforms {
        transforms: (0..world.body_count())
            .map(|body| {
                let p = world.position(body);
                FrameTransform {
                    timestamp: Some(stamp),
                    parent_frame_id: "world".into(),
                    child_frame_id: frame_name(world, body),
                    translation: Some(vector(p[0], p[1], 0.0)),
                    rotation: Some(yaw(world.heading(body))),
                }
            })
            .collect(),
    }
}

/// The `/coverage` grid, the covered percentage per cell (0-100, or 255 where there is nothing to cover),
/// kept up to date between calls: each call counts only the points covered since the
/// last (a live recorder draws the grid every 50 steps; a campus raster has ~10^5 points and its grid
/// ~5 x 10^4 cells, too many to count anew each time).
pub struct CoverageGrid {
    /// Raster points per grid cell side.
    factor: usize,
    cols: usize,
    /// Coverable raster points per grid cell (the map's; fixed).
    coverable: Vec<u32>,
    /// Covered points per grid cell, as of `seen`.
    covered: Vec<u32>,
    /// The world's coverage bits the counts were taken from.
    seen: Vec<u64>,
    /// The grid's values, as of `seen`.
    data: Vec<u8>,
}

impl CoverageGrid {
    pub fn new(world: &World) -> CoverageGrid {
        let map = world.map();
        let raster = &map.raster;
        let factor = ((raster.len() as f64 / GRID_CELLS as f64).sqrt().ceil() as usize).max(1);
        let (cols, rows) = (raster.cols.div_ceil(factor), raster.rows.div_ceil(factor));
        let mut grid = CoverageGrid {
            factor,
            cols,
            coverable: vec![0; cols * rows],
            covered: vec![0; cols * rows],
            seen: vec![0; map.coverable.words.len()],
            data: vec![0; cols * rows],
        };
        let words_per_row = map.coverable.words_per_row;
        for (w, &word) in map.coverable.words.iter().enumerate() {
            grid.for_each_bit(w, word, words_per_row, |cell, counts| {
                counts.coverable[cell] += 1
            });
        }
        for cell in 0..cols * rows {
            grid.update(cell);
        }
        grid
    }

    /// Calls `count(cell, self)` for each set bit of raster word `w` (`word`), with the grid cell it is in.
    fn for_each_bit(
        &mut self,
        w: usize,
        mut word: u64,
        words_per_row: usize,
        mut count: impl FnMut(usize, &mut CoverageGrid),
    ) {
        let (row, first_col) = (w / words_per_row, (w % words_per_row) * 64);
        let cell_row = (row / self.factor) * self.cols;
        while word != 0 {
            let col = first_col + word.trailing_zeros() as usize;
            count(cell_row + col / self.factor, self);
            word &= word - 1;
        }
    }

    fn update(&mut self, cell: usize) {
        self.data[cell] = (self.covered[cell] * 100)
            .checked_div(self.coverable[cell])
            .map_or(255, |p| p as u8);
    }

    /// The grid of `world`'s coverage now.
    pub fn grid(&mut self, world: &World) -> Grid {
        let covered = world.covered();
        let words_per_row = covered.words_per_row;
        for w in 0..self.seen.len() {
            let (now, before) = (covered.words[w], self.seen[w]);
            if now == before {
                continue;
            }
            // Coverage only grows in an episode; a new one (or a restored snapshot) may clear bits.
            self.for_each_bit(w, before & !now, words_per_row, |cell, grid| {
                grid.covered[cell] -= 1;
                grid.update(cell);
            });
            self.for_each_bit(w, now & !before, words_per_row, |cell, grid| {
                grid.covered[cell] += 1;
                grid.update(cell);
            });
            self.seen[w] = now;
        }
        let map = world.map();
        let raster = &map.raster;
        let size = f64::from(raster.resolution) * self.factor as f64;
        Grid {
            timestamp: Some(timestamp(time_nanos(world))),
            frame_id: "world".into(),
            pose: pose(raster.origin[0], raster.origin[1], -0.05, 0.0),
            // The grid's sides are bounded by the raster's (a few thousand cells); `u32` holds them.
            column_count: self.cols as u32,
            cell_size: Some(Vector2 { x: size, y: size }),
            row_stride: self.cols as u32,
            cell_stride: 1,
            fields: vec![PackedElementField {
                name: "covered_percent".into(),
                offset: 0,
                r#type: packed_element_field::NumericType::Uint8 as i32,
            }],
            data: self.data.clone().into(),
        }
    }
}

/// The planners' paths (`/paths`): one line entity `path/worker_<i>` per worker that has one.
pub fn paths(world: &World, paths: &[(usize, Vec<Vec2>)]) -> SceneUpdate {
    let nanos = time_nanos(world);
    SceneUpdate {
        deletions: Vec::new(),
        entities: paths
            .iter()
            .map(|(worker, points)| SceneEntity {
                lines: vec![line(
                    line_primitive::Type::LineStrip,
                    points.iter().map(|q| point(q[0], q[1], 0.05)).collect(),
                    0.1,
                    colour(0.1, 0.6, 0.2, 0.8),
                )],
                ..entity(nanos, format!("path/worker_{worker}"))
            })
            .collect(),
    }
}

/// The `/scene` channel frame by frame: bodies (cylinder, heading arrow, label) every frame, and every
/// [`TRAIL_EVERY_FRAMES`] frames one trail segment per body, kept by the viewer for
/// [`TRAIL_SEGMENTS`] segments. [`SceneFrames::frame`] builds the message, [`SceneFrames::frame_encoded`]
/// its protobuf bytes (the same bytes) from each body's marker as last encoded.
pub struct SceneFrames {
    frames: u32,
    /// Each body's positions since its last trail segment, starting with that segment's last point.
    pending: Vec<VecDeque<Vec2>>,
    /// Segments published so far (their ids cycle through [`TRAIL_SEGMENTS`]).
    segments: u32,
    /// A segment's lifetime: [`TRAIL_SEGMENTS`] segments' worth of simulated time.
    trail_lifetime: Duration,
    coverage: CoverageGrid,
    /// Each body's frame name ([`frame_name`]).
    names: Vec<String>,
    /// Each body's marker as last encoded, for [`SceneFrames::frame_encoded`].
    markers: Vec<Option<EncodedMarker>>,
}

/// A body's marker encoded without its timestamp (the rest of a `SceneEntity`'s fields, as protobuf
/// bytes), and the look it was encoded for: the marker changes only with the look, the timestamp every
/// frame.
struct EncodedMarker {
    look: Look,
    bytes: Vec<u8>,
}

/// What a body's marker shows that changes: its state (its metadata and colour) and its label.
#[derive(Clone, PartialEq)]
struct Look {
    state: BodyState,
    label: String,
}

#[derive(Clone, Copy, PartialEq)]
enum BodyState {
    Docked,
    Exhausted,
    Normal,
    Station,
    Interferer,
}

impl BodyState {
    /// The entity's `state` metadata.
    fn name(self) -> &'static str {
        match self {
            BodyState::Docked => "docked",
            BodyState::Exhausted => "exhausted",
            BodyState::Normal => "normal",
            BodyState::Station => "station",
            BodyState::Interferer => "interferer",
        }
    }

    /// The cylinder's colour.
    fn fill(self) -> Option<Color> {
        match self {
            BodyState::Docked => colour(0.5, 0.3, 0.9, 1.0),
            BodyState::Exhausted => colour(0.9, 0.5, 0.1, 1.0),
            BodyState::Normal => colour(0.12, 0.35, 0.8, 1.0),
            BodyState::Station => colour(0.9, 0.6, 0.1, 1.0),
            BodyState::Interferer => colour(0.85, 0.15, 0.15, 0.9),
        }
    }
}

impl SceneFrames {
    /// Frames are `frame_every` world steps apart.
    pub fn new(world: &World, frame_every: u32) -> SceneFrames {
        let segment_seconds = f64::from(world.scenario().sim.dt)
            * f64::from(frame_every.max(1))
            * f64::from(TRAIL_EVERY_FRAMES);
        let lifetime = segment_seconds * f64::from(TRAIL_SEGMENTS);
        SceneFrames {
            frames: 0,
            pending: vec![VecDeque::new(); world.body_count()],
            segments: 0,
            trail_lifetime: Duration::new(
                lifetime.floor().min(f64::from(i32::MAX)) as i32,
                (lifetime.fract() * 1e9) as u32,
            ),
            coverage: CoverageGrid::new(world),
            names: (0..world.body_count())
                .map(|body| frame_name(world, body))
                .collect(),
            markers: (0..world.body_count()).map(|_| None).collect(),
        }
    }

    /// `/coverage` now ([`CoverageGrid`]).
    pub fn coverage(&mut self, world: &World) -> Grid {
        self.coverage.grid(world)
    }

    /// Frames built so far.
    pub fn frames(&self) -> u32 {
        self.frames
    }

    /// Forgets the trails (a new episode) and returns the update that removes every entity shown.
    pub fn reset(&mut self, world: &World) -> SceneUpdate {
        self.pending.iter_mut().for_each(VecDeque::clear);
        self.frames = 0;
        SceneUpdate {
            deletions: vec![SceneEntityDeletion {
                timestamp: Some(timestamp(time_nanos(world))),
                r#type: scene_entity_deletion::Type::All as i32,
                id: String::new(),
            }],
            entities: Vec::new(),
        }
    }

    /// The next frame of `/scene`.
    pub fn frame(&mut self, world: &World) -> SceneUpdate {
        let nanos = time_nanos(world);
        let with_trails = self.frames.is_multiple_of(TRAIL_EVERY_FRAMES);
        let mut entities = Vec::with_capacity(world.body_count() * 2);
        for body in 0..world.body_count() {
            if let Some(trail) = self.trail_segment(world, body, with_trails, nanos) {
                entities.push(trail);
            }
            let look = look(world, body);
            entities.push(body_entity(
                world,
                body,
                look,
                self.names[body].clone(),
                nanos,
            ));
        }
        self.end_frame(with_trails);
        SceneUpdate {
            deletions: Vec::new(),
            entities,
        }
    }

    /// The next frame of `/scene` as protobuf, appended to `out`: the bytes of [`SceneFrames::frame`]'s
    /// message, at a fraction of the work. A `SceneUpdate` is its `entities` fields one after another, and an
    /// entity's timestamp is its first field, so each body's entity is the frame's timestamp field followed
    /// by the body's marker as last encoded, re-encoded only when its look changes.
    pub fn frame_encoded(&mut self, world: &World, out: &mut Vec<u8>) -> anyhow::Result<()> {
        let nanos = time_nanos(world);
        let with_trails = self.frames.is_multiple_of(TRAIL_EVERY_FRAMES);
        let stamp = {
            let mut field = Vec::new();
            encode_entity_field(
                SceneEntity {
                    timestamp: Some(timestamp(nanos)),
                    ..SceneEntity::default()
                },
                &mut field,
            )?;
            entity_bytes(&field)?.to_vec()
        };
        for body in 0..world.body_count() {
            if let Some(trail) = self.trail_segment(world, body, with_trails, nanos) {
                encode_entity_field(trail, out)?;
            }
            let look = look(world, body);
            let marker = match &mut self.markers[body] {
                Some(marker) if marker.look == look => marker,
                slot => {
                    let mut field = Vec::new();
                    let name = self.names[body].clone();
                    let entity = SceneEntity {
                        timestamp: None,
                        ..body_entity(world, body, look.clone(), name, nanos)
                    };
                    encode_entity_field(entity, &mut field)?;
                    let bytes = entity_bytes(&field)?.to_vec();
                    slot.insert(EncodedMarker { look, bytes })
                }
            };
            out.push(ENTITIES_FIELD_TAG);
            prost::encoding::encode_varint((stamp.len() + marker.bytes.len()) as u64, out);
            out.extend_from_slice(&stamp);
            out.extend_from_slice(&marker.bytes);
        }
        self.end_frame(with_trails);
        Ok(())
    }

    /// Adds the body's position to its trail, and every [`TRAIL_EVERY_FRAMES`] frames (`with_trails`)
    /// returns the trail's segment since the last.
    fn trail_segment(
        &mut self,
        world: &World,
        body: usize,
        with_trails: bool,
        nanos: u64,
    ) -> Option<SceneEntity> {
        let p = world.position(body);
        let pending = &mut self.pending[body];
        pending.push_back(p);
        let segment = (with_trails && pending.len() > 1).then(|| SceneEntity {
            lifetime: Some(self.trail_lifetime),
            lines: vec![line(
                line_primitive::Type::LineStrip,
                pending.iter().map(|q| point(q[0], q[1], 0.02)).collect(),
                0.06,
                colour(0.2, 0.2, 0.2, 0.6),
            )],
            ..entity(
                nanos,
                format!(
                    "{}/trail/{}",
                    self.names[body],
                    self.segments % TRAIL_SEGMENTS
                ),
            )
        });
        if with_trails {
            // The next segment starts where this one ended.
            pending.clear();
            pending.push_back(p);
        }
        segment
    }

    fn end_frame(&mut self, with_trails: bool) {
        if with_trails {
            self.segments += 1;
        }
        self.frames += 1;
    }
}

/// The tag of a `SceneUpdate`'s `entities` field (field 2, length-delimited).
const ENTITIES_FIELD_TAG: u8 = 2 << 3 | 2;

/// Appends `entity` as one `entities` field of a `SceneUpdate`: a `SceneUpdate` of that one entity.
fn encode_entity_field(entity: SceneEntity, out: &mut Vec<u8>) -> anyhow::Result<()> {
    use foxglove::Encode as _;
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![entity],
    }
    .encode(out)
    .map_err(|e| anyhow::anyhow!("cannot encode a scene entity: {e}"))
}

/// The entity's own bytes in an `entities` field ([`encode_entity_field`]): what follows the tag and the
/// length.
fn entity_bytes(field: &[u8]) -> anyhow::Result<&[u8]> {
    let malformed = || {
        anyhow::anyhow!(
            "a scene entity encoded as {} bytes, not one field",
            field.len()
        )
    };
    let (&tag, mut rest) = field.split_first().ok_or_else(malformed)?;
    let len = prost::encoding::decode_varint(&mut rest).map_err(|_| malformed())?;
    if tag != ENTITIES_FIELD_TAG || rest.len() as u64 != len {
        return Err(malformed());
    }
    Ok(rest)
}

/// A body's state and label ([`body_entity`]).
fn look(world: &World, body: usize) -> Look {
    match world.kind(body) {
        BodyKind::Worker => {
            let state = if world.docked_on(body).is_some() {
                BodyState::Docked
            } else if world.is_exhausted(body) {
                BodyState::Exhausted
            } else {
                BodyState::Normal
            };
            Look {
                state,
                label: format!("W{body} {:.0}%", world.charge(body) * 100.0),
            }
        }
        BodyKind::Station => Look {
            state: BodyState::Station,
            label: format!("S{}", body - world.worker_count()),
        },
        BodyKind::Interferer => Look {
            state: BodyState::Interferer,
            label: String::new(),
        },
    }
}

/// A body's marker: a cylinder coloured by its state, an arrow for its heading, a label with its charge.
/// It is drawn in the body's own frame (`frame_locked`), which `/tf` moves and turns: the primitives'
/// poses are the same every frame and mostly zeros, which protobuf leaves out (15% fewer `/scene` bytes
/// per frame to encode and compress on star and cuhksz-2 than with the pose written three times in
/// `world`; docs/data/recorder/recording-body-frames.md).
fn body_entity(world: &World, body: usize, look: Look, name: String, nanos: u64) -> SceneEntity {
    let r = world.body_radius(body);
    let Look { state, label } = look;
    let texts = if label.is_empty() {
        Vec::new()
    } else {
        vec![TextPrimitive {
            pose: pose(0.0, 0.0, 0.8, 0.0),
            billboard: true,
            font_size: 14.0,
            scale_invariant: true,
            color: colour(0.0, 0.0, 0.0, 1.0),
            text: label,
        }]
    };
    SceneEntity {
        metadata: vec![KeyValuePair {
            key: "state".into(),
            value: state.name().into(),
        }],
        arrows: vec![ArrowPrimitive {
            pose: pose(0.0, 0.0, 0.35, 0.0),
            shaft_length: f64::from(2.0 * r),
            shaft_diameter: 0.08,
            head_length: 0.3,
            head_diameter: 0.25,
            color: colour(0.0, 0.0, 0.0, 1.0),
        }],
        cylinders: vec![CylinderPrimitive {
            pose: pose(0.0, 0.0, 0.15, 0.0),
            size: Some(vector(2.0 * r, 2.0 * r, 0.3)),
            bottom_scale: 1.0,
            top_scale: 1.0,
            color: state.fill(),
        }],
        texts,
        frame_id: name.clone(),
        frame_locked: true,
        ..entity(nanos, name)
    }
}

#[cfg(test)]
mod tests {
    use tender_world::{EnergyMode, Scenario, World};

    /// The grid as first written, a point at a time.
    fn coverage_point_by_point(world: &World) -> Vec<u8> {
        let map = world.map();
        let raster = &map.raster;
        let factor = ((raster.len() as f64 / super::GRID_CELLS as f64)
            .sqrt()
            .ceil() as usize)
            .max(1);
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
            *value = (covered * 100)
                .checked_div(coverable)
                .map_or(255, |p| p as u8);
        }
        data
    }

    #[test]
    fn the_coverage_grid_kept_between_calls_counts_as_point_by_point() {
        // cuhksz-2's raster is coarsened (several points a cell, rows several words wide); star's is not.
        for name in ["star", "cuhksz-2"] {
            let mut world = World::new(Scenario::load(name).unwrap(), EnergyMode::Soft);
            let mut kept = super::CoverageGrid::new(&world);
            let actions = vec![[1.0, 0.3]; world.agent_count()];
            // Through a new episode too, which clears the coverage the grid has counted.
            for episode in 0..2 {
                for step in 0..300 {
                    world.step(&actions);
                    if step % 50 == 49 {
                        let expected = coverage_point_by_point(&world);
                        assert_eq!(
                            kept.grid(&world).data.as_ref(),
                            expected.as_slice(),
                            "{name}, episode {episode}, step {step}"
                        );
                        let fresh = super::CoverageGrid::new(&world).grid(&world);
                        assert_eq!(fresh.data.as_ref(), expected.as_slice());
                    }
                }
                assert!(world.covered_count() > 0, "{name}: nothing covered");
                assert!(
                    coverage_point_by_point(&world)
                        .iter()
                        .any(|&v| v > 0 && v != 255),
                    "{name}: no covered cell"
                );
                world.reset(1);
            }
        }
    }

    /// `frame_encoded` writes the bytes of `frame`'s message, frame after frame, through every state a
    /// worker's marker shows (normal, exhausted, docked), labels that change with the charge, trails, and
    /// a new episode.
    #[test]
    fn encoded_frames_are_the_frames_encoded() {
        use foxglove::Encode as _;
        use tender_agents::Planner as _;
        let mut world = World::new(Scenario::load("star").unwrap(), EnergyMode::Hard);
        let mut planner = tender_agents::GreedyPlanner::default();
        let mut built = super::SceneFrames::new(&world, 5);
        let mut encoded = super::SceneFrames::new(&world, 5);
        let mut actions = vec![[0.0, 0.0]; world.agent_count()];
        let mut states = std::collections::BTreeSet::new();
        let (mut expected, mut got) = (Vec::new(), Vec::new());
        for episode in 0..2 {
            world.reset(episode);
            planner.reset(&world);
            built.reset(&world);
            encoded.reset(&world);
            for step in 0..2000 {
                planner.act(&world, &mut actions);
                world.step(&actions);
                if step % 5 != 4 {
                    continue;
                }
                expected.clear();
                built.frame(&world).encode(&mut expected).unwrap();
                got.clear();
                encoded.frame_encoded(&world, &mut got).unwrap();
                assert_eq!(got, expected, "episode {episode}, step {step}");
                for body in 0..world.worker_count() {
                    states.insert(super::look(&world, body).state.name());
                }
                if world.terminated() {
                    break;
                }
            }
        }
        assert_eq!(
            states.into_iter().collect::<Vec<_>>(),
            ["docked", "exhausted", "normal"]
        );
    }
}
