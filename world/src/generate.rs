//! Seeded procedural scenarios (`tender gen`): buildings of rooms, halls split into lanes, ring-shaped yards
//! around a building, open fields with scattered obstacles, and random polygons with holes, each with a team,
//! batteries from generous to tight, and interferers.
//!
//! Valid by construction: walls are laid out so that no two obstacles overlap and every obstacle lies inside
//! the outline, bodies are placed with clearance, and the result is still parsed and checked by
//! [`Scenario::from_toml`] (a generated file that fails validation is a bug here, reported as such). The same
//! kind, size and seed always give the same TOML text.

use std::f32::consts::{PI, TAU};
use std::fmt;

use glam::Vec2;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use toml::{Table, Value};

use crate::geometry::{self, Walls};
use crate::scenario::{Scenario, ScenarioError};

/// The family of layouts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// A building: a grid of rooms whose walls each have a door (some walls left out).
    Rooms,
    /// A hall split by long parallel walls into lanes, joined by gaps at the wall ends.
    Lanes,
    /// A yard around a building (rectangular or L-shaped), in a rectangular or cut-corner outline.
    Ring,
    /// A large open field with scattered small obstacles and a bigger team with a wider cover tool.
    Field,
    /// A random star-shaped outline with random rectangles and triangles as holes.
    Random,
}

impl Kind {
    pub const ALL: [Kind; 5] = [
        Kind::Rooms,
        Kind::Lanes,
        Kind::Ring,
        Kind::Field,
        Kind::Random,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Kind::Rooms => "rooms",
            Kind::Lanes => "lanes",
            Kind::Ring => "ring",
            Kind::Field => "field",
            Kind::Random => "random",
        }
    }

    pub fn parse(name: &str) -> Option<Kind> {
        Kind::ALL.into_iter().find(|k| k.name() == name)
    }
}

impl fmt::Display for Kind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// How large the area is: a scale on every length of the layout (the team grows with the area).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Size {
    Small,
    Medium,
    Large,
}

impl Size {
    pub const ALL: [Size; 3] = [Size::Small, Size::Medium, Size::Large];

    pub fn name(self) -> &'static str {
        match self {
            Size::Small => "small",
            Size::Medium => "medium",
            Size::Large => "large",
        }
    }

    pub fn parse(name: &str) -> Option<Size> {
        Size::ALL.into_iter().find(|s| s.name() == name)
    }

    /// Scale on the layout's lengths. A large field is about 400 x 300 m.
    fn scale(self) -> f32 {
        match self {
            Size::Small => 1.0,
            Size::Medium => 1.7,
            Size::Large => 3.0,
        }
    }
}

impl fmt::Display for Size {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Why no scenario came out.
#[derive(Debug, thiserror::Error)]
pub enum GenError {
    /// The generated text failed the validator: a bug in the generator.
    #[error("generated scenario `{name}` failed validation (a generator bug): {source}")]
    Invalid {
        name: String,
        #[source]
        source: ScenarioError,
    },
    /// No free spot was found for a body (the layout left too little room).
    #[error("generated scenario `{name}`: no free place for {what} after {tries} tries")]
    Placement {
        name: String,
        what: String,
        tries: usize,
    },
}

/// Coordinates in the files are multiples of 5 cm: short to print, and the same numbers in every file.
const STEPS_PER_METRE: f32 = 20.0;
/// Thickness of interior walls (rooms), metres.
const WALL_THICKNESS: f32 = 0.4;
/// A slit this wide is left where a wall would touch another wall or the outline, so that obstacles never
/// touch (the validator's rule); a worker body (0.7 m across) cannot pass it.
const SLIT: f32 = 0.3;
/// Worker and station body radii (the scenario defaults) and the margin kept beyond them when placing.
const WORKER_RADIUS: f32 = 0.35;
const STATION_RADIUS: f32 = 0.5;
const INTERFERER_RADIUS: f32 = 0.4;
const PLACEMENT_MARGIN: f32 = 0.15;
/// Workers start on a ring of this radius around their station.
const START_RING: f32 = 1.4;
/// Energy per battery and the exhausted threshold (the scenario defaults): a battery gives
/// `CAPACITY * (1 - THRESHOLD)` of work before the worker is exhausted.
const CAPACITY: f32 = 100.0;
const THRESHOLD: f32 = 0.25;
const PLACEMENT_TRIES: usize = 2_000;

/// An outline and its holes, before rounding to the coordinate grid.
struct Layout {
    outer: Vec<Vec2>,
    obstacles: Vec<Vec<Vec2>>,
}

/// Generates the scenario of `kind`, `size` and `seed`; its TOML text is in `Scenario::text`.
pub fn generate(kind: Kind, size: Size, seed: u64) -> Result<Scenario, GenError> {
    let name = format!("gen-{kind}-{size}-{seed}");
    // The kind and size are mixed into the seed so that `rooms 3` and `lanes 3` draw different numbers.
    let mixed = seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(((kind as u64) << 8) | size as u64);
    let mut rng = ChaCha8Rng::seed_from_u64(mixed);
    let s = size.scale();
    let layout = match kind {
        Kind::Rooms => rooms(&mut rng, s),
        Kind::Lanes => lanes(&mut rng, s),
        Kind::Ring => ring(&mut rng, s),
        Kind::Field => field(&mut rng, s),
        Kind::Random => random_polygon(&mut rng, s),
    };
    let outer = round_ring(&layout.outer);
    let obstacles: Vec<Vec<[f32; 2]>> = layout.obstacles.iter().map(|o| round_ring(o)).collect();
    let walls = Walls::new(&outer, &obstacles);
    let area = geometry::signed_area(&outer).abs()
        - obstacles
            .iter()
            .map(|o| geometry::signed_area(o).abs())
            .sum::<f64>();
    let (min, max) = geometry::bounds(&outer);
    let diagonal = (max - min).length();

    // The team: a cover tool, then enough workers for a sweep of a few hundred seconds.
    let cover_radius = round(if kind == Kind::Field {
        rng.random_range(2.5..3.0f32)
    } else {
        rng.random_range(1.0..2.0f32)
    });
    let target_sweep = rng.random_range(120.0..450.0f32);
    let workers = ((area as f32 / (2.0 * cover_radius * target_sweep)).ceil() as usize).clamp(1, 8);
    let stations = (workers.div_ceil(3) + rng.random_range(0..2usize)).clamp(1, 3.min(workers));
    let sweep_per_worker = area as f32 / (2.0 * cover_radius * workers as f32);
    // Batteries from tight (a quarter of a worker's share of the sweep) to generous (more than all of it),
    // but always enough to cross a good part of the area.
    let battery_seconds =
        (rng.random_range(0.25..1.3f32) * sweep_per_worker).max(60.0f32.max(0.8 * diagonal));
    let discharge_rate = CAPACITY * (1.0 - THRESHOLD) / battery_seconds;

    // Starts: stations spread over the free space, each with its workers on a ring around it.
    let mut placed: Vec<(Vec2, f32)> = Vec::new();
    let depots = spread_points(&mut rng, &walls, min, max, stations, START_RING + 0.9)
        .ok_or_else(|| placement_error(&name, "the stations"))?;
    let mut station_starts = Vec::new();
    for depot in &depots {
        placed.push((*depot, STATION_RADIUS));
        station_starts.push(pose(*depot, rng.random_range(-180.0..180.0f32)));
    }
    let mut worker_starts = Vec::new();
    for k in 0..workers {
        let group = k % stations;
        let depot = depots[group];
        let in_group = k / stations;
        let group_size = workers.div_ceil(stations);
        let turn = rng.random_range(0.0..TAU);
        let mut found = None;
        for attempt in 0..24 {
            let angle = turn + TAU * (in_group as f32 + attempt as f32 / 24.0) / group_size as f32;
            let p = round_point(depot + START_RING * Vec2::from_angle(angle));
            if fits(&walls, &placed, p, WORKER_RADIUS) {
                found = Some(p);
                break;
            }
        }
        let p = found.ok_or_else(|| placement_error(&name, &format!("worker {k}")))?;
        placed.push((p, WORKER_RADIUS));
        worker_starts.push(pose(p, rng.random_range(-180.0..180.0f32)));
    }
    let interferers = rng.random_range(0..=((area / 400.0) as usize).min(6));
    let mut interferer_starts = Vec::new();
    for k in 0..interferers {
        let p = free_point(&mut rng, &walls, min, max, |p| {
            fits(&walls, &placed, p, INTERFERER_RADIUS)
                && depots.iter().all(|d| d.distance(p) > 4.0)
        })
        .ok_or_else(|| placement_error(&name, &format!("interferer {k}")))?;
        placed.push((p, INTERFERER_RADIUS));
        interferer_starts.push(Value::Array(vec![num(p.x), num(p.y)]));
    }

    // Time: ten times the sweep alone, so that a run that does not finish has clearly failed.
    let max_steps = ((10.0 * sweep_per_worker / 0.1).ceil() as i64).clamp(10_000, 400_000);
    let raster = if kind == Kind::Field { 0.5 } else { 0.25 };
    let communication_resolution = ((max.x - min.x).max(max.y - min.y) / 30.0 * 2.0)
        .round()
        .clamp(4.0, 16.0)
        / 2.0;

    let mut area_table = Table::new();
    area_table.insert("outer".into(), points(&outer));
    area_table.insert(
        "obstacles".into(),
        Value::Array(obstacles.iter().map(|o| points(o)).collect()),
    );
    let sections = [
        ("area", area_table),
        (
            "sim",
            table([
                ("dt", Value::Float(0.1)),
                ("max_steps", Value::Integer(max_steps)),
                ("raster_resolution", Value::Float(raster)),
            ]),
        ),
        (
            "workers",
            table([
                ("count", Value::Integer(workers as i64)),
                ("start", Value::Array(worker_starts)),
                ("cover_radius", num(cover_radius)),
                ("energy_capacity", num(CAPACITY)),
                ("discharge_rate", Value::Float(significant(discharge_rate))),
                ("charge_rate", Value::Float(25.0)),
                ("exhausted_threshold", num(THRESHOLD)),
            ]),
        ),
        (
            "stations",
            table([
                ("count", Value::Integer(stations as i64)),
                ("start", Value::Array(station_starts)),
            ]),
        ),
        (
            "interferers",
            table([
                ("count", Value::Integer(interferers as i64)),
                ("start", Value::Array(interferer_starts)),
            ]),
        ),
        (
            "observation",
            table([
                ("communication_resolution", num(communication_resolution)),
                ("communication_range", num(communication_resolution * 15.0)),
            ]),
        ),
    ];
    let mut text = format!(
        "# Generated by `tender gen --kind {kind} --size {size} --seed {seed}`: {area:.0} m2, {workers} workers, \
         {stations} stations, {interferers} interferers, a battery lasts {battery_seconds:.0} s of work.\n\
         name = \"{name}\"\n"
    );
    // One section at a time, in the order of the documented schema (a whole table would come out sorted).
    for (section, entries) in sections {
        let body = toml::to_string(&entries).expect("strings, numbers and arrays serialize");
        text.push_str(&format!("\n[{section}]\n{body}"));
    }
    Scenario::from_toml(&text, &name).map_err(|source| GenError::Invalid { name, source })
}

fn placement_error(name: &str, what: &str) -> GenError {
    GenError::Placement {
        name: name.to_string(),
        what: what.to_string(),
        tries: PLACEMENT_TRIES,
    }
}

/// A building of `cols x rows` rooms. Every wall between two rooms is one or two thin rectangles around a
/// door (so every room is reachable), stopping a slit short of the walls it meets.
fn rooms(rng: &mut ChaCha8Rng, s: f32) -> Layout {
    let width = rng.random_range(30.0..55.0) * s;
    let height = rng.random_range(20.0..40.0) * s;
    let cols = rng.random_range(2..=4) + (s > 1.5) as usize * 2;
    let rows = rng.random_range(1..=3) + (s > 1.5) as usize;
    let lines = |rng: &mut ChaCha8Rng, length: f32, n: usize| -> Vec<f32> {
        let cell = length / n as f32;
        let mut at = vec![0.0];
        at.extend((1..n).map(|i| i as f32 * cell + rng.random_range(-0.15..0.15) * cell));
        at.push(length);
        at
    };
    let xs = lines(rng, width, cols);
    let ys = lines(rng, height, rows);
    let mut obstacles = Vec::new();
    let half = WALL_THICKNESS / 2.0;
    // Walls along x = const (vertical, between consecutive y lines) and along y = const (horizontal).
    for vertical in [true, false] {
        let (across, along) = if vertical { (&xs, &ys) } else { (&ys, &xs) };
        for &c in &across[1..across.len() - 1] {
            for pair in along.windows(2) {
                let end_gap = |edge: bool| if edge { SLIT } else { half + SLIT };
                let start = pair[0] + end_gap(pair[0] == 0.0);
                let end = pair[1] - end_gap(pair[1] == *along.last().unwrap());
                if rng.random_range(0.0..1.0) < 0.15 {
                    continue; // an open wall
                }
                let door = rng.random_range(1.2..3.0f32);
                if end - start < door + 2.0 * SLIT {
                    continue;
                }
                let door_at = rng.random_range(start + SLIT * 0.5..end - door - SLIT * 0.5);
                for (a, b) in [(start, door_at), (door_at + door, end)] {
                    if b - a >= SLIT {
                        obstacles.push(if vertical {
                            rect(c - half, a, c + half, b)
                        } else {
                            rect(a, c - half, b, c + half)
                        });
                    }
                }
            }
        }
    }
    Layout {
        outer: rect(0.0, 0.0, width, height),
        obstacles,
    }
}

/// A hall with `n` lanes: long walls across its length, joined by gaps at one end (a serpentine), at both
/// ends, or in the middle.
fn lanes(rng: &mut ChaCha8Rng, s: f32) -> Layout {
    let width = rng.random_range(40.0..80.0) * s;
    let height = rng.random_range(16.0..32.0) * s;
    let n = rng.random_range(3..=6usize);
    let thickness = rng.random_range(0.3..0.8f32);
    let mut obstacles = Vec::new();
    for j in 1..n {
        let y = height * j as f32 / n as f32 + rng.random_range(-0.1..0.1) * height / n as f32;
        let gap = rng.random_range(1.5..4.0f32);
        let (y0, y1) = (y - thickness / 2.0, y + thickness / 2.0);
        match rng.random_range(0..10) {
            // Serpentine: the gap alternates between the two ends.
            0..=5 if j % 2 == 1 => obstacles.push(rect(gap, y0, width - SLIT, y1)),
            0..=5 => obstacles.push(rect(SLIT, y0, width - gap, y1)),
            6..=7 => obstacles.push(rect(gap, y0, width - gap, y1)),
            _ => {
                let at = rng.random_range(0.3..0.7) * width;
                obstacles.push(rect(SLIT, y0, at - gap / 2.0, y1));
                obstacles.push(rect(at + gap / 2.0, y0, width - SLIT, y1));
            }
        }
    }
    Layout {
        outer: rect(0.0, 0.0, width, height),
        obstacles,
    }
}

/// A yard around one building, the yard 2.5-8 m wide on each side; the building is rectangular or
/// L-shaped, the outline rectangular or with its corners cut.
fn ring(rng: &mut ChaCha8Rng, s: f32) -> Layout {
    let width = rng.random_range(30.0..60.0) * s;
    let height = rng.random_range(25.0..45.0) * s;
    let yard: [f32; 4] = std::array::from_fn(|_| rng.random_range(2.5..8.0) * s.sqrt());
    let (x0, x1, y0, y1) = (yard[0], width - yard[1], yard[2], height - yard[3]);
    let building = if rng.random_range(0.0..1.0) < 0.5 {
        rect(x0, y0, x1, y1)
    } else {
        // An L: the top-right quarter (or so) cut out of the rectangle.
        let cx = x0 + (x1 - x0) * rng.random_range(0.4..0.7);
        let cy = y0 + (y1 - y0) * rng.random_range(0.4..0.7);
        vec![
            Vec2::new(x0, y0),
            Vec2::new(x1, y0),
            Vec2::new(x1, cy),
            Vec2::new(cx, cy),
            Vec2::new(cx, y1),
            Vec2::new(x0, y1),
        ]
    };
    // Cut corners no deeper than the narrower yard beside them, so the building stays inside.
    let cut = rng.random_range(0.0..1.0) * yard.iter().copied().fold(f32::MAX, f32::min);
    let outer = if cut < 1.0 {
        rect(0.0, 0.0, width, height)
    } else {
        vec![
            Vec2::new(cut, 0.0),
            Vec2::new(width - cut, 0.0),
            Vec2::new(width, cut),
            Vec2::new(width, height - cut),
            Vec2::new(width - cut, height),
            Vec2::new(cut, height),
            Vec2::new(0.0, height - cut),
            Vec2::new(0.0, cut),
        ]
    };
    Layout {
        outer,
        obstacles: vec![building],
    }
}

/// An open field with scattered small obstacles (rotated rectangles), at least 3 m apart and from the edge.
fn field(rng: &mut ChaCha8Rng, s: f32) -> Layout {
    let width = rng.random_range(80.0..140.0) * s;
    let height = rng.random_range(60.0..100.0) * s;
    let outer = rect(0.0, 0.0, width, height);
    let count = (rng.random_range(3.0..10.0) * s * s) as usize;
    let obstacles = scatter(rng, &outer, count, 3.0, |rng| {
        let size = Vec2::new(rng.random_range(2.0..10.0), rng.random_range(2.0..10.0));
        rotated_rect(size, rng.random_range(0.0..PI))
    });
    Layout { outer, obstacles }
}

/// A star-shaped outline (vertices at sorted angles around a centre, radii 55-100% of the largest) with
/// rectangles and triangles as holes, at least 1.2 m from the outline and from each other.
fn random_polygon(rng: &mut ChaCha8Rng, s: f32) -> Layout {
    let radius = rng.random_range(15.0..30.0) * s;
    let n = rng.random_range(6..=12usize);
    let centre = Vec2::splat(radius);
    let outer: Vec<Vec2> = (0..n)
        .map(|i| {
            // One vertex per equal sector, jittered inside it: sorted and never too close in angle.
            let angle = TAU * (i as f32 + rng.random_range(0.15..0.85)) / n as f32;
            centre + rng.random_range(0.55..1.0) * radius * Vec2::from_angle(angle)
        })
        .collect();
    let count = rng.random_range(2..=8usize);
    let obstacles = scatter(rng, &outer, count, 1.2, |rng| {
        let size = Vec2::new(
            rng.random_range(1.5..6.0) * s,
            rng.random_range(1.5..6.0) * s,
        );
        if rng.random_range(0.0..1.0) < 0.5 {
            rotated_rect(size, rng.random_range(0.0..PI))
        } else {
            let a = rng.random_range(0.0..TAU);
            (0..3)
                .map(|k| size.x * Vec2::from_angle(a + TAU * k as f32 / 3.0))
                .collect()
        }
    });
    Layout { outer, obstacles }
}

/// Up to `count` shapes from `shape` (centred at the origin), moved to random spots inside `outer`, each
/// kept `gap` metres from the outline and from the others (rejection sampling; a shape that does not fit
/// within the tries is left out).
fn scatter(
    rng: &mut ChaCha8Rng,
    outer: &[Vec2],
    count: usize,
    gap: f32,
    mut shape: impl FnMut(&mut ChaCha8Rng) -> Vec<Vec2>,
) -> Vec<Vec<Vec2>> {
    let outer_ring = round_ring(outer);
    let (min, max) = geometry::bounds(&outer_ring);
    let mut obstacles: Vec<Vec<Vec2>> = Vec::new();
    for _ in 0..count {
        let piece = shape(rng);
        for _ in 0..50 {
            let at = Vec2::new(
                rng.random_range(min.x..max.x),
                rng.random_range(min.y..max.y),
            );
            let moved: Vec<Vec2> = piece.iter().map(|&p| p + at).collect();
            let rounded = round_ring(&moved);
            let existing: Vec<Vec<[f32; 2]>> = obstacles.iter().map(|o| round_ring(o)).collect();
            let walls = Walls::new(&outer_ring, &existing);
            // Every vertex and the centre well inside, clear of every wall by `gap`, and no wall vertex
            // inside the new shape (so nothing overlaps, touches or encloses).
            let clear = rounded
                .iter()
                .map(|&p| Vec2::from(p))
                .chain(std::iter::once(at))
                .all(|p| walls.inside(p) && walls.distance(p) > gap)
                && !outer_ring
                    .iter()
                    .chain(existing.iter().flatten())
                    .any(|&v| geometry::point_in_polygon(v, &rounded))
                && !geometry::polygons_cross(&rounded, &outer_ring)
                && existing
                    .iter()
                    .all(|o| !geometry::polygons_cross(&rounded, o));
            if clear && edges_clear(&rounded, &walls, gap) {
                obstacles.push(moved);
                break;
            }
        }
    }
    obstacles
}

/// Points along every edge of `ring` (every half metre) are `gap` from every wall: vertices alone would
/// miss a wall corner poking towards the middle of a long edge.
fn edges_clear(ring: &[[f32; 2]], walls: &Walls, gap: f32) -> bool {
    (0..ring.len()).all(|i| {
        let a = Vec2::from(ring[i]);
        let b = Vec2::from(ring[(i + 1) % ring.len()]);
        let steps = (a.distance(b) / 0.5).ceil().max(1.0) as usize;
        (0..=steps).all(|k| walls.distance(a.lerp(b, k as f32 / steps as f32)) > gap)
    })
}

/// `count` free points with clearance `clearance`, spread out: each next one is the farthest (from the ones
/// chosen) of a set of random free candidates.
fn spread_points(
    rng: &mut ChaCha8Rng,
    walls: &Walls,
    min: Vec2,
    max: Vec2,
    count: usize,
    clearance: f32,
) -> Option<Vec<Vec2>> {
    let candidates: Vec<Vec2> = (0..64)
        .filter_map(|_| free_point(rng, walls, min, max, |p| walls.distance(p) > clearance))
        .collect();
    let first = *candidates.first()?;
    let mut chosen = vec![first];
    while chosen.len() < count {
        let next = candidates
            .iter()
            .copied()
            .max_by(|a, b| {
                let d = |p: &Vec2| {
                    chosen
                        .iter()
                        .map(|c| c.distance(*p))
                        .fold(f32::MAX, f32::min)
                };
                d(a).total_cmp(&d(b))
            })
            .filter(|p| chosen.iter().all(|c| c.distance(*p) > 2.0 * clearance))?;
        chosen.push(next);
    }
    Some(chosen)
}

/// A random point inside the walls (rounded to the coordinate grid) for which `accept` holds.
fn free_point(
    rng: &mut ChaCha8Rng,
    walls: &Walls,
    min: Vec2,
    max: Vec2,
    accept: impl Fn(Vec2) -> bool,
) -> Option<Vec2> {
    (0..PLACEMENT_TRIES).find_map(|_| {
        let p = round_point(Vec2::new(
            rng.random_range(min.x..max.x),
            rng.random_range(min.y..max.y),
        ));
        (walls.inside(p) && accept(p)).then_some(p)
    })
}

/// Whether a body of `radius` at `p` is clear of the walls and of every body placed so far, with a margin.
fn fits(walls: &Walls, placed: &[(Vec2, f32)], p: Vec2, radius: f32) -> bool {
    walls.inside(p)
        && walls.distance(p) > radius + PLACEMENT_MARGIN
        && placed
            .iter()
            .all(|(q, r)| q.distance(p) > radius + r + PLACEMENT_MARGIN)
}

fn rect(x0: f32, y0: f32, x1: f32, y1: f32) -> Vec<Vec2> {
    vec![
        Vec2::new(x0, y0),
        Vec2::new(x1, y0),
        Vec2::new(x1, y1),
        Vec2::new(x0, y1),
    ]
}

fn rotated_rect(size: Vec2, angle: f32) -> Vec<Vec2> {
    let half = size / 2.0;
    let turn = Vec2::from_angle(angle);
    [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
        .into_iter()
        .map(|(sx, sy)| turn.rotate(Vec2::new(sx * half.x, sy * half.y)))
        .collect()
}

/// The nearest multiple of 5 cm (divided last, so that the f32 is the one nearest to the decimal and prints
/// as it).
fn round(v: f32) -> f32 {
    (v * STEPS_PER_METRE).round() / STEPS_PER_METRE
}

fn round_point(p: Vec2) -> Vec2 {
    Vec2::new(round(p.x), round(p.y))
}

fn round_ring(ring: &[Vec2]) -> Vec<[f32; 2]> {
    ring.iter().map(|&p| round_point(p).into()).collect()
}

/// A number as TOML, printed short: the f32's shortest decimal form, read back as f64.
fn num(v: f32) -> Value {
    Value::Float(v.to_string().parse().expect("an f32 prints as a float"))
}

/// Four significant digits (a discharge rate such as 0.1234).
fn significant(v: f32) -> f64 {
    let digits = 3 - (v.abs().log10().floor() as i32);
    let scale = 10f64.powi(digits);
    (v as f64 * scale).round() / scale
}

fn points(ring: &[[f32; 2]]) -> Value {
    Value::Array(
        ring.iter()
            .map(|p| Value::Array(vec![num(p[0]), num(p[1])]))
            .collect(),
    )
}

fn pose(p: Vec2, heading_degrees: f32) -> Value {
    Value::Array(vec![num(p.x), num(p.y), num(heading_degrees.round())])
}

fn table<const N: usize>(entries: [(&str, Value); N]) -> Table {
    entries
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Map;

    #[test]
    fn every_kind_and_size_generates_valid_coverable_scenarios() {
        for kind in Kind::ALL {
            for size in [Size::Small, Size::Medium] {
                for seed in 0..12 {
                    let scenario = generate(kind, size, seed)
                        .unwrap_or_else(|e| panic!("{kind} {size} {seed}: {e}"));
                    let map = Map::build(&scenario);
                    assert!(
                        map.coverable_count > 100,
                        "{kind} {size} {seed}: only {} coverable points",
                        map.coverable_count
                    );
                }
            }
        }
    }

    #[test]
    fn same_seed_same_text_other_seed_other_text() {
        for kind in Kind::ALL {
            let a = generate(kind, Size::Small, 7).unwrap().text;
            let b = generate(kind, Size::Small, 7).unwrap().text;
            let c = generate(kind, Size::Small, 8).unwrap().text;
            assert_eq!(a, b, "{kind}");
            assert_ne!(a, c, "{kind}");
        }
    }

    #[test]
    fn text_reads_back_to_the_same_scenario() {
        let scenario = generate(Kind::Rooms, Size::Small, 3).unwrap();
        let again = Scenario::from_toml(&scenario.text, "again").unwrap();
        assert_eq!(again.area.outer, scenario.area.outer);
        assert_eq!(again.area.obstacles, scenario.area.obstacles);
        assert_eq!(again.workers.start, scenario.workers.start);
        assert!(
            scenario
                .text
                .starts_with("# Generated by `tender gen --kind rooms")
        );
    }

    #[test]
    fn kinds_have_their_shapes() {
        let rooms = generate(Kind::Rooms, Size::Small, 1).unwrap();
        assert!(rooms.area.obstacles.len() >= 2, "rooms have walls");
        let ring = generate(Kind::Ring, Size::Small, 1).unwrap();
        assert_eq!(ring.area.obstacles.len(), 1, "a ring has one building");
        let field = generate(Kind::Field, Size::Large, 1).unwrap();
        let (min, max) = geometry::bounds(&field.area.outer);
        assert!(max.x - min.x >= 240.0, "a large field is large");
        assert!(field.workers.count >= 4);
    }
}
