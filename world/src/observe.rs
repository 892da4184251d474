//! Observations (paper Sec. IV-B, Table I) written into caller-provided buffers, and the global state for a
//! centralized critic.
//!
//! One agent's observation is a flat `f32` slice: the zero-range vector, then the perception image, then the
//! communication image, each image channel-major (`[channel][row][col]`). Images are centred on the ego agent
//! and rotated with it: row 0 is the farthest ahead, column 0 the farthest to the left. Pixel `(row, col)` of an
//! image of `size` pixels at `res` metres per pixel has its centre at `forward = (size/2 - row - 0.5) * res`,
//! `right = (col + 0.5 - size/2) * res` in the ego frame.

use glam::Vec2;

use crate::world::{BodyKind, Role, World};

/// Side of the perception image in pixels.
pub const PERCEPTION_SIZE: usize = 20;
/// Side of the communication image in pixels.
pub const COMMUNICATION_SIZE: usize = 30;
/// Length of the zero-range vector: `[x, y, cos(heading), sin(heading), v / v_max, w / w_max, charge, docked]`,
/// with `x`, `y` scaled to [0, 1] over the area's bounding box; a station's charge is 1 and docked 0.
pub const ZERO_RANGE_LEN: usize = 8;
/// Features per body in the global state: `[x, y, cos, sin, v / v_max, w / w_max, charge, docked,
/// is_worker, is_station, is_interferer]`.
pub const GLOBAL_BODY_FEATURES: usize = 11;
/// Trailing global features: `[coverage fraction, elapsed fraction of max_steps]`.
pub const GLOBAL_TAIL: usize = 2;

/// Channel indices of each image (paper Table I).
pub mod channel {
    /// Worker perception image.
    pub mod worker_perception {
        pub const WORKER: usize = 0;
        pub const STATION: usize = 1;
        /// Walls, obstacles, outside the area, interferers.
        pub const OBSTACLE: usize = 2;
        pub const UNCOVERED: usize = 3;
        pub const COUNT: usize = 4;
    }
    /// Worker communication image.
    pub mod worker_communication {
        pub const WORKER: usize = 0;
        pub const STATION: usize = 1;
        /// Uncovered fraction of the coarse cell under the pixel.
        pub const UNCOVERED: usize = 2;
        pub const COUNT: usize = 3;
        /// With [`super::super::ObservationOptions::middle_scale`]: the uncovered fraction at the middle
        /// scale ([`super::super::middle_resolution`]), a channel after the paper's three.
        pub const MIDDLE_UNCOVERED: usize = 3;
    }
    /// Station perception image.
    pub mod station_perception {
        /// Walls, obstacles, outside the area, interferers, other stations.
        pub const OBSTACLE: usize = 0;
        pub const NORMAL_WORKER: usize = 1;
        pub const EXHAUSTED_WORKER: usize = 2;
        pub const COUNT: usize = 3;
    }
    /// Station communication image.
    pub mod station_communication {
        pub const STATION: usize = 0;
        pub const NORMAL_WORKER: usize = 1;
        pub const EXHAUSTED_WORKER: usize = 2;
        pub const COUNT: usize = 3;
    }
}

/// Additions to the paper's observation (Table I) that a policy chooses when it is trained (its checkpoint
/// records them, so that it is run with what it was trained on). The default is the paper's observation.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ObservationOptions {
    /// In a worker's communication image, make uncovered area visible that the paper's pixels cannot show.
    /// A pixel's value is the uncovered fraction of its coarse cell, so the last scattered raster points of
    /// an area are invisible (one point of a 6 m cell at 0.25 m raster is 0.002); and area beyond the image
    /// is not shown at all. With this on, a cell with any uncovered point shows at least [`MARKED_FLOOR`]
    /// (`MARKED_FLOOR + (1 - MARKED_FLOOR) * fraction`), and when the nearest uncovered cell (straight-line
    /// distance) lies outside the image, the border pixel in its direction is set to 1. Ours: the campus and
    /// corridor teams stop short of the last 0.1-3% (`docs/learning.md`); multi-scale coverage maps address
    /// the same blindness in Jonnarth et al., "Learning coverage paths in unknown environments with deep
    /// reinforcement learning", ICML 2024.
    pub mark_uncovered: bool,
    /// Add a channel to a worker's communication image: the uncovered fraction of the area under each
    /// pixel at the middle scale ([`middle_resolution`]: between the perception image's metres per pixel
    /// and the communication image's), the same 30 pixels, centred and rotated like the other channels.
    /// Each pixel's fraction is counted over the coverage raster's points under it (up to
    /// [`MIDDLE_SAMPLES`] per side). With `mark_uncovered` its pixels get the same floor. Ours: on the
    /// campus the 10-m perception image and the 6 m/pixel communication image leave the strips a sweep
    /// leaves between its passes unseen (`docs/learning.md`); the multi-scale maps of Jonnarth et al.,
    /// ICML 2024, stack the same area at several scales for the same reason.
    pub middle_scale: bool,
    /// In a station's communication image, a normal (not exhausted) worker's pixel tells how near it is
    /// to exhaustion: `NEED_FLOOR + (1 - NEED_FLOOR) * need`, `need = 1 - (charge - p_e) / (1 - p_e)`
    /// clamped to [0, 1] (the paper's pixel is 1 whatever the charge; several workers in one pixel: the
    /// neediest). Ours: greedy's stations shadow the worker with the least charge to spare, which the
    /// paper's station cannot see, and the learned stations imitating them stayed behind them
    /// (`docs/learning.md`, "cuhksz-2: greedy's stations on every state").
    pub station_sees_need: bool,
}

/// Least value of a normal worker's pixel in a station's communication image with
/// [`ObservationOptions::station_sees_need`]: a full worker still shows.
pub const NEED_FLOOR: f32 = 0.25;

/// Metres per pixel of the middle scale ([`ObservationOptions::middle_scale`]): the geometric mean of the
/// perception and communication resolutions (the campus: sqrt(0.5 x 6) = 1.73 m, an image 52 m across).
pub fn middle_resolution(observation: &crate::scenario::Observation) -> f32 {
    (observation.perception_resolution * observation.communication_resolution).sqrt()
}

/// Most sample points per side of one middle-scale pixel: the raster's points under it, at most this many
/// (64 samples; the campus's 1.73-m pixel over a 0.25-m raster would be 7 x 7).
pub const MIDDLE_SAMPLES: usize = 8;

/// Least value of a communication pixel whose cell holds any uncovered point, with
/// [`ObservationOptions::mark_uncovered`].
pub const MARKED_FLOOR: f32 = 0.5;

/// Sizes and offsets of one role's observation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ObservationLayout {
    pub perception_channels: usize,
    pub communication_channels: usize,
}

impl ObservationLayout {
    /// The paper's observation of a `role` agent.
    pub const fn for_role(role: Role) -> ObservationLayout {
        ObservationLayout::with(
            role,
            ObservationOptions {
                mark_uncovered: false,
                middle_scale: false,
                station_sees_need: false,
            },
        )
    }
    /// The observation of a `role` agent with `options`.
    pub const fn with(role: Role, options: ObservationOptions) -> ObservationLayout {
        match role {
            Role::Worker => ObservationLayout {
                perception_channels: channel::worker_perception::COUNT,
                communication_channels: channel::worker_communication::COUNT
                    + options.middle_scale as usize,
            },
            Role::Station => ObservationLayout {
                perception_channels: channel::station_perception::COUNT,
                communication_channels: channel::station_communication::COUNT,
            },
        }
    }
    pub const fn perception_offset(&self) -> usize {
        ZERO_RANGE_LEN
    }
    pub const fn perception_len(&self) -> usize {
        self.perception_channels * PERCEPTION_SIZE * PERCEPTION_SIZE
    }
    pub const fn communication_offset(&self) -> usize {
        ZERO_RANGE_LEN + self.perception_len()
    }
    pub const fn communication_len(&self) -> usize {
        self.communication_channels * COMMUNICATION_SIZE * COMMUNICATION_SIZE
    }
    /// Total floats of one observation.
    pub const fn len(&self) -> usize {
        self.communication_offset() + self.communication_len()
    }
    pub const fn is_empty(&self) -> bool {
        false
    }
}

/// 32.32 fixed point of a grid coordinate (far-off coordinates saturate, which stays out of bounds).
#[inline]
fn to_fixed(x: f32) -> i64 {
    (x as f64 * 4_294_967_296.0) as i64
}

/// The image pixel `(row, col)` holding ego-frame point `(forward, right)`, if inside the image.
#[inline]
pub fn pixel_of(forward: f32, right: f32, size: usize, res: f32) -> Option<(usize, usize)> {
    let half = size as f32 * 0.5;
    let row = (half - forward / res).floor();
    let col = (right / res + half).floor();
    if row >= 0.0 && col >= 0.0 && (row as usize) < size && (col as usize) < size {
        Some((row as usize, col as usize))
    } else {
        None
    }
}

/// Centre of the grid cell nearest to `p` (straight-line distance between centres) whose value is positive.
fn nearest_positive_cell(grid: &crate::map::Grid, values: &[f32], p: Vec2) -> Option<Vec2> {
    let mut best: Option<(f32, Vec2)> = None;
    for (i, _) in values.iter().enumerate().filter(|(_, v)| **v > 0.0) {
        let centre = grid.centre(i % grid.cols, i / grid.cols);
        let d = centre.distance_squared(p);
        if best.is_none_or(|(b, _)| d < b) {
            best = Some((d, centre));
        }
    }
    best.map(|(_, centre)| centre)
}

/// The pixel on the border of a `size`-pixel image in the direction of ego-frame offset `(forward, right)`
/// (not zero), for a point beyond the image.
fn border_pixel(forward: f32, right: f32, size: usize) -> (usize, usize) {
    let half = size as f32 * 0.5;
    // Scale the offset onto the square of half-side just under `half` pixels.
    let scale = (half - 0.5) / forward.abs().max(right.abs()).max(f32::MIN_POSITIVE);
    let row = (half - forward * scale)
        .floor()
        .clamp(0.0, size as f32 - 1.0) as usize;
    let col = (right * scale + half).floor().clamp(0.0, size as f32 - 1.0) as usize;
    (row, col)
}

/// An agent's ego frame, for sampling a grid along the rotated rows of an image in 32.32 fixed point: one
/// add and one shift per sample; a negative coordinate becomes a huge `usize` and fails the bounds test.
struct EgoFrame {
    origin: Vec2,
    forward: Vec2,
    right: Vec2,
}

impl EgoFrame {
    fn of(world: &World, agent: usize) -> EgoFrame {
        let (sin, cos) = world.heading[agent].sin_cos();
        EgoFrame {
            origin: world.pos[agent],
            forward: Vec2::new(cos, sin),
            right: Vec2::new(sin, -cos),
        }
    }
    /// Fixed-point grid coordinates `(col, row)` of the ego-frame point `(forward, right)`.
    fn fixed_at(&self, forward: f32, right: f32, grid: &crate::map::Grid) -> (i64, i64) {
        let inv = 1.0 / grid.resolution;
        let (p, f, r) = (self.origin, self.forward, self.right);
        let gx = (p[0] + forward * f[0] + right * r[0] - grid.origin[0]) * inv;
        let gy = (p[1] + forward * f[1] + right * r[1] - grid.origin[1]) * inv;
        (to_fixed(gx), to_fixed(gy))
    }
    /// The fixed-point step of `metres` to the right on `grid`.
    fn fixed_step_right(&self, metres: f32, grid: &crate::map::Grid) -> (i64, i64) {
        let inv = 1.0 / grid.resolution;
        (
            to_fixed(self.right[0] * metres * inv),
            to_fixed(self.right[1] * metres * inv),
        )
    }
    /// `(forward, right)` of a world offset from the ego agent.
    fn project(&self, offset: Vec2) -> (f32, f32) {
        (offset.dot(self.forward), offset.dot(self.right))
    }
}

impl World {
    /// The observation layout of an agent.
    pub fn observation_layout(&self, agent: usize) -> ObservationLayout {
        ObservationLayout::for_role(self.role(agent))
    }

    /// The observation layout of an agent with `options`.
    pub fn observation_layout_with(
        &self,
        agent: usize,
        options: ObservationOptions,
    ) -> ObservationLayout {
        ObservationLayout::with(self.role(agent), options)
    }

    /// Total floats of all agents' observations, back to back in agent order.
    pub fn observations_len(&self) -> usize {
        (0..self.agent_count())
            .map(|a| self.observation_layout(a).len())
            .sum()
    }

    /// Writes every agent's observation back to back, in agent order, into `out`.
    pub fn observe_all(&self, out: &mut [f32]) {
        let mut offset = 0;
        for agent in 0..self.agent_count() {
            let len = self.observation_layout(agent).len();
            self.observe(agent, &mut out[offset..offset + len]);
            offset += len;
        }
    }

    /// Writes one agent's observation into `out` (length `observation_layout(agent).len()`). Allocation-free.
    pub fn observe(&self, agent: usize, out: &mut [f32]) {
        self.observe_with(agent, ObservationOptions::default(), out);
    }

    /// [`World::observe`] with additions to the paper's observation ([`ObservationOptions`]).
    pub fn observe_with(&self, agent: usize, options: ObservationOptions, out: &mut [f32]) {
        let layout = self.observation_layout_with(agent, options);
        assert_eq!(out.len(), layout.len(), "observation buffer length");
        let (zero, rest) = out.split_at_mut(ZERO_RANGE_LEN);
        let (perception, communication) = rest.split_at_mut(layout.perception_len());
        self.write_zero_range(agent, zero);
        self.write_perception(agent, perception);
        self.write_communication(agent, options, communication);
    }

    fn normalized_pose(&self, body: usize, out: &mut [f32]) {
        let raster = &self.map().raster;
        let width = raster.cols as f32 * raster.resolution;
        let height = raster.rows as f32 * raster.resolution;
        let p = self.pos[body];
        let h = self.heading[body];
        out[0] = (p[0] - raster.origin[0]) / width;
        out[1] = (p[1] - raster.origin[1]) / height;
        out[2] = h.cos();
        out[3] = h.sin();
        out[4] = self.linear[body] / self.max_linear_speed(body);
        let max_w = self.max_angular_speed(body);
        out[5] = if max_w > 0.0 {
            self.angular[body] / max_w
        } else {
            0.0
        };
        let worker = body < self.worker_count();
        out[6] = if worker { self.charge(body) } else { 1.0 };
        out[7] = if worker && self.docked_on(body).is_some() {
            1.0
        } else {
            0.0
        };
    }

    /// Writes one agent's zero-range vector (`ZERO_RANGE_LEN` floats: pose, velocity, charge) into `out`.
    pub fn write_zero_range(&self, agent: usize, out: &mut [f32]) {
        self.normalized_pose(agent, out);
    }

    fn write_perception(&self, ego: usize, out: &mut [f32]) {
        out.fill(0.0);
        let size = PERCEPTION_SIZE;
        let plane = size * size;
        let res = self.scenario().observation.perception_resolution;
        let role = self.role(ego);
        let (obstacle_ch, uncovered_ch) = match role {
            Role::Worker => (
                channel::worker_perception::OBSTACLE,
                Some(channel::worker_perception::UNCOVERED),
            ),
            Role::Station => (channel::station_perception::OBSTACLE, None),
        };
        let map = self.map();
        let raster = &map.raster;
        let ego_frame = EgoFrame::of(self, ego);
        let p = ego_frame.origin;
        let (step_x, step_y) = ego_frame.fixed_step_right(res, raster);
        let half = size as f32 * 0.5;
        let wpr = map.inside.words_per_row;
        let (cols, rows) = (raster.cols, raster.rows);
        for row in 0..size {
            let f = (half - row as f32 - 0.5) * res;
            let u0 = (0.5 - half) * res;
            // This row's first pixel centre; then one step per pixel.
            let (mut fx, mut fy) = ego_frame.fixed_at(f, u0, raster);
            for col in 0..size {
                let (c, r) = ((fx >> 32) as usize, (fy >> 32) as usize);
                let pixel = row * size + col;
                if c < cols && r < rows {
                    let word = r * wpr + c / 64;
                    let bit = c % 64;
                    if (map.inside.words[word] >> bit) & 1 == 0 {
                        out[obstacle_ch * plane + pixel] = 1.0;
                    } else if let Some(ch) = uncovered_ch
                        && (map.coverable.words[word] & !self.covered.words[word]) >> bit & 1 == 1
                    {
                        out[ch * plane + pixel] = 1.0;
                    }
                } else {
                    out[obstacle_ch * plane + pixel] = 1.0;
                }
                fx += step_x;
                fy += step_y;
            }
        }
        // Bodies, as their footprints.
        for body in 0..self.body_count() {
            if body == ego {
                continue;
            }
            let ch = match (role, self.kind(body)) {
                (Role::Worker, BodyKind::Worker) => channel::worker_perception::WORKER,
                (Role::Worker, BodyKind::Station) => channel::worker_perception::STATION,
                (Role::Worker, BodyKind::Interferer) => channel::worker_perception::OBSTACLE,
                (Role::Station, BodyKind::Worker) => {
                    if self.is_exhausted(body) {
                        channel::station_perception::EXHAUSTED_WORKER
                    } else {
                        channel::station_perception::NORMAL_WORKER
                    }
                }
                (Role::Station, _) => channel::station_perception::OBSTACLE,
            };
            let (fwd, right) = ego_frame.project(self.pos[body] - p);
            let radius = self.radius[body];
            let reach = half * res + radius;
            if fwd.abs() > reach || right.abs() > reach {
                continue;
            }
            let target = &mut out[ch * plane..(ch + 1) * plane];
            if let Some((r, c)) = pixel_of(fwd, right, size, res) {
                target[r * size + c] = 1.0;
            }
            let span = (radius / res).ceil() as i64;
            let row0 = (half - fwd / res).floor() as i64;
            let col0 = (right / res + half).floor() as i64;
            for r in (row0 - span).max(0)..=(row0 + span).min(size as i64 - 1) {
                for c in (col0 - span).max(0)..=(col0 + span).min(size as i64 - 1) {
                    let pf = (half - r as f32 - 0.5) * res;
                    let pr = (c as f32 + 0.5 - half) * res;
                    if (pf - fwd).powi(2) + (pr - right).powi(2) <= radius * radius {
                        target[r as usize * size + c as usize] = 1.0;
                    }
                }
            }
        }
    }

    fn write_communication(&self, ego: usize, options: ObservationOptions, out: &mut [f32]) {
        out.fill(0.0);
        let size = COMMUNICATION_SIZE;
        let plane = size * size;
        let res = self.scenario().observation.communication_resolution;
        let range = self.scenario().observation.communication_range;
        let role = self.role(ego);
        let ego_frame = EgoFrame::of(self, ego);
        let p = ego_frame.origin;
        let half = size as f32 * 0.5;
        if role == Role::Worker {
            let map = self.map();
            let comm = &map.comm;
            let (step_x, step_y) = ego_frame.fixed_step_right(res, comm);
            let fractions = self.uncovered_fraction_grid();
            let target = &mut out[channel::worker_communication::UNCOVERED * plane..][..plane];
            let (cols, rows) = (comm.cols, comm.rows);
            for row in 0..size {
                let f = (half - row as f32 - 0.5) * res;
                let u0 = (0.5 - half) * res;
                let (mut fx, mut fy) = ego_frame.fixed_at(f, u0, comm);
                for col in 0..size {
                    let (c, r) = ((fx >> 32) as usize, (fy >> 32) as usize);
                    if c < cols && r < rows {
                        let f = fractions[r * comm.cols + c];
                        target[row * size + col] = if options.mark_uncovered && f > 0.0 {
                            MARKED_FLOOR + (1.0 - MARKED_FLOOR) * f
                        } else {
                            f
                        };
                    }
                    fx += step_x;
                    fy += step_y;
                }
            }
            if options.mark_uncovered
                && let Some(nearest) = nearest_positive_cell(comm, fractions, p)
            {
                let (fwd, right) = ego_frame.project(nearest - p);
                if pixel_of(fwd, right, size, res).is_none() {
                    let (r, c) = border_pixel(fwd, right, size);
                    target[r * size + c] = 1.0;
                }
            }
            if options.middle_scale {
                let target =
                    &mut out[channel::worker_communication::MIDDLE_UNCOVERED * plane..][..plane];
                self.write_middle_uncovered(ego, options.mark_uncovered, target);
            }
        }
        for body in 0..self.agent_count() {
            if body == ego {
                continue;
            }
            let rel = self.pos[body] - p;
            if rel.length_squared() > range * range {
                continue;
            }
            let ch = match (role, self.kind(body)) {
                (Role::Worker, BodyKind::Worker) => channel::worker_communication::WORKER,
                (Role::Worker, _) => channel::worker_communication::STATION,
                (Role::Station, BodyKind::Worker) => {
                    if self.is_exhausted(body) {
                        channel::station_communication::EXHAUSTED_WORKER
                    } else {
                        channel::station_communication::NORMAL_WORKER
                    }
                }
                (Role::Station, _) => channel::station_communication::STATION,
            };
            let value = if options.station_sees_need
                && ch == channel::station_communication::NORMAL_WORKER
                && role == Role::Station
            {
                let p_e = self.scenario().workers.exhausted_threshold;
                let need =
                    (1.0 - (self.charge(body) - p_e) / (1.0 - p_e).max(1e-6)).clamp(0.0, 1.0);
                NEED_FLOOR + (1.0 - NEED_FLOOR) * need
            } else {
                1.0
            };
            let (fwd, right) = ego_frame.project(rel);
            if let Some((r, c)) = pixel_of(fwd, right, size, res) {
                let pixel = &mut out[ch * plane + r * size + c];
                *pixel = pixel.max(value);
            }
        }
    }

    /// The middle-scale uncovered channel ([`ObservationOptions::middle_scale`]) of worker `ego`'s
    /// communication image: per pixel, the uncovered share of the coverable raster points among
    /// `n x n` samples spread evenly over the pixel (`n` the raster points per pixel side, at most
    /// [`MIDDLE_SAMPLES`]); 0 where no sample is coverable.
    fn write_middle_uncovered(&self, ego: usize, mark: bool, target: &mut [f32]) {
        let size = COMMUNICATION_SIZE;
        let res = middle_resolution(&self.scenario().observation);
        let map = self.map();
        let raster = &map.raster;
        let samples = ((res / raster.resolution).ceil() as usize).clamp(1, MIDDLE_SAMPLES);
        let sub = res / samples as f32;
        let ego_frame = EgoFrame::of(self, ego);
        // One sample column to the right.
        let (step_x, step_y) = ego_frame.fixed_step_right(sub, raster);
        let half = size as f32 * 0.5;
        let wpr = map.inside.words_per_row;
        let (cols, rows) = (raster.cols, raster.rows);
        let mut coverable = [0u16; COMMUNICATION_SIZE];
        let mut uncovered = [0u16; COMMUNICATION_SIZE];
        for row in 0..size {
            coverable.fill(0);
            uncovered.fill(0);
            for sample_row in 0..samples {
                // Ego-frame forward offset of this sample row, and the right offset of its first sample.
                let f = (half - row as f32) * res - (sample_row as f32 + 0.5) * sub;
                let u0 = -half * res + 0.5 * sub;
                let (mut fx, mut fy) = ego_frame.fixed_at(f, u0, raster);
                for col in 0..size {
                    for _ in 0..samples {
                        let (c, r) = ((fx >> 32) as usize, (fy >> 32) as usize);
                        if c < cols && r < rows {
                            let word = r * wpr + c / 64;
                            let bit = c % 64;
                            let open = map.coverable.words[word] >> bit & 1;
                            coverable[col] += open as u16;
                            uncovered[col] +=
                                (open & !(self.covered.words[word] >> bit)) as u16 & 1;
                        }
                        fx += step_x;
                        fy += step_y;
                    }
                }
            }
            for col in 0..size {
                let f = if coverable[col] == 0 {
                    0.0
                } else {
                    uncovered[col] as f32 / coverable[col] as f32
                };
                target[row * size + col] = if mark && f > 0.0 {
                    MARKED_FLOOR + (1.0 - MARKED_FLOOR) * f
                } else {
                    f
                };
            }
        }
    }

    /// Length of the global state vector.
    pub fn global_state_len(&self) -> usize {
        self.body_count() * GLOBAL_BODY_FEATURES + GLOBAL_TAIL
    }

    /// Writes the global state a centralized critic sees (see [`GLOBAL_BODY_FEATURES`], [`GLOBAL_TAIL`]):
    /// every body in index order, then coverage and elapsed time. The coarse uncovered map is
    /// [`World::uncovered_fraction_grid`].
    pub fn global_state(&self, out: &mut [f32]) {
        assert_eq!(
            out.len(),
            self.global_state_len(),
            "global state buffer length"
        );
        for body in 0..self.body_count() {
            let o = &mut out[body * GLOBAL_BODY_FEATURES..(body + 1) * GLOBAL_BODY_FEATURES];
            self.normalized_pose(body, o);
            let kind = self.kind(body);
            o[8] = (kind == BodyKind::Worker) as u8 as f32;
            o[9] = (kind == BodyKind::Station) as u8 as f32;
            o[10] = (kind == BodyKind::Interferer) as u8 as f32;
        }
        let tail = self.body_count() * GLOBAL_BODY_FEATURES;
        out[tail] = self.coverage() as f32;
        out[tail + 1] = self.steps() as f32 / self.scenario().sim.max_steps as f32;
    }
}
