//! PNG pictures of an episode: the area, obstacles, coverage and every robot's trajectory.

use anyhow::{Context, Result};
use glam::Vec2;
use tiny_skia::{
    Color, FillRule, FilterQuality, LineCap, LineJoin, Paint, PathBuilder, Pixmap, PixmapPaint,
    Stroke, Transform,
};

use tender_world::{BodyKind, World};

/// Longest side of the picture, pixels.
const MAX_SIDE: f32 = 1400.0;
const MARGIN: f32 = 16.0;

/// Positions of every body over an episode, sampled every `stride` steps.
pub struct Trails {
    pub stride: u32,
    pub points: Vec<Vec<Vec2>>,
}

impl Trails {
    pub fn new(world: &World, stride: u32) -> Trails {
        let mut t = Trails {
            stride: stride.max(1),
            points: vec![Vec::new(); world.body_count()],
        };
        t.record(world, true);
        t
    }

    /// Forgets every trail so far (the picture then shows only what follows).
    pub fn clear(&mut self) {
        self.points.iter_mut().for_each(Vec::clear);
    }

    /// Records the world's positions if this step is sampled (or `force`).
    pub fn record(&mut self, world: &World, force: bool) {
        if force || world.steps().is_multiple_of(self.stride) {
            for (b, trail) in self.points.iter_mut().enumerate() {
                trail.push(world.position(b));
            }
        }
    }
}

fn worker_colour(i: usize) -> Color {
    const PALETTE: [(u8, u8, u8); 6] = [
        (31, 90, 200),
        (20, 150, 140),
        (120, 60, 190),
        (40, 130, 60),
        (200, 60, 150),
        (60, 60, 60),
    ];
    let (r, g, b) = PALETTE[i % PALETTE.len()];
    Color::from_rgba8(r, g, b, 255)
}

/// Draws the world's final state and the trails to a PNG at `path` (written atomically).
pub fn write_png(world: &World, trails: &Trails, path: &std::path::Path) -> Result<()> {
    let pixmap = draw(world, trails, MAX_SIDE)?;
    let png = pixmap.encode_png().context("encoding the PNG")?;
    crate::write_atomically(path, &png)
}

/// Draws the world's current state and the trails, the longest side `max_side` pixels.
pub fn draw(world: &World, trails: &Trails, max_side: f32) -> Result<Pixmap> {
    let map = world.map();
    let raster = &map.raster;
    let width_m = raster.cols as f32 * raster.resolution;
    let height_m = raster.rows as f32 * raster.resolution;
    let scale = (max_side / width_m.max(height_m)).min(40.0);
    let w = (width_m * scale + 2.0 * MARGIN).ceil() as u32;
    let h = (height_m * scale + 2.0 * MARGIN).ceil() as u32;
    let mut pixmap = Pixmap::new(w, h).context("picture too large")?;
    pixmap.fill(Color::from_rgba8(70, 70, 76, 255));
    // World metres to pixels: y up in the world, down in the picture.
    let to_px = Transform::from_row(
        scale,
        0.0,
        0.0,
        -scale,
        MARGIN - raster.origin[0] * scale,
        MARGIN + (raster.origin[1] + height_m) * scale,
    );

    // Coverage raster: covered, uncovered, dropped (inside but not coverable); outside stays transparent.
    let mut cells =
        Pixmap::new(raster.cols as u32, raster.rows as u32).context("raster too large")?;
    {
        let data = cells.data_mut();
        for row in 0..raster.rows {
            let y = raster.rows - 1 - row;
            for col in 0..raster.cols {
                let rgba: [u8; 4] = if !map.inside.get(col, row) {
                    [0, 0, 0, 0]
                } else if !map.coverable.get(col, row) {
                    [150, 150, 150, 255]
                } else if world.covered().get(col, row) {
                    [170, 214, 250, 255]
                } else {
                    [250, 236, 200, 255]
                };
                let i = (y * raster.cols + col) * 4;
                data[i..i + 4].copy_from_slice(&rgba);
            }
        }
    }
    let cell_transform = Transform::from_row(
        raster.resolution * scale,
        0.0,
        0.0,
        raster.resolution * scale,
        MARGIN,
        MARGIN,
    );
    let paint = PixmapPaint {
        quality: FilterQuality::Nearest,
        ..PixmapPaint::default()
    };
    pixmap.draw_pixmap(0, 0, cells.as_ref(), &paint, cell_transform, None);

    // Outlines.
    let mut outline = PathBuilder::new();
    for ring in
        std::iter::once(map.walls.outer()).chain(map.walls.obstacles().iter().map(|o| o.as_slice()))
    {
        for (i, p) in ring.iter().enumerate() {
            if i == 0 {
                outline.move_to(p[0], p[1]);
            } else {
                outline.line_to(p[0], p[1]);
            }
        }
        outline.close();
    }
    if let Some(path) = outline.finish() {
        let mut ink = Paint::default();
        ink.set_color_rgba8(40, 40, 40, 255);
        ink.anti_alias = true;
        let stroke = Stroke {
            width: 2.0 / scale,
            ..Stroke::default()
        };
        pixmap.stroke_path(&path, &ink, &stroke, to_px, None);
    }

    // Trails and final bodies.
    let mut worker_index = 0;
    for body in 0..world.body_count() {
        let (colour, width) = match world.kind(body) {
            BodyKind::Worker => {
                worker_index += 1;
                (worker_colour(worker_index - 1), 2.0)
            }
            BodyKind::Station => (Color::from_rgba8(230, 150, 20, 255), 2.5),
            BodyKind::Interferer => (Color::from_rgba8(210, 40, 40, 140), 1.0),
        };
        let trail = &trails.points[body];
        let mut pb = PathBuilder::new();
        for (i, p) in trail.iter().enumerate() {
            if i == 0 {
                pb.move_to(p[0], p[1]);
            } else {
                pb.line_to(p[0], p[1]);
            }
        }
        let mut ink = Paint::default();
        ink.set_color(colour);
        ink.anti_alias = true;
        if trail.len() > 1
            && let Some(path) = pb.finish()
        {
            let stroke = Stroke {
                width: width / scale,
                line_cap: LineCap::Round,
                line_join: LineJoin::Round,
                ..Stroke::default()
            };
            pixmap.stroke_path(&path, &ink, &stroke, to_px, None);
        }
        let p = world.position(body);
        let r = world.body_radius(body).max(2.5 / scale);
        if let Some(circle) = PathBuilder::from_circle(p[0], p[1], r) {
            let mut solid = ink.clone();
            let mut c = colour;
            c.set_alpha(1.0);
            solid.set_color(c);
            pixmap.fill_path(&circle, &solid, FillRule::Winding, to_px, None);
        }
        // Heading tick.
        let h = world.heading(body);
        let mut tick = PathBuilder::new();
        tick.move_to(p[0], p[1]);
        tick.line_to(p[0] + 2.0 * r * h.cos(), p[1] + 2.0 * r * h.sin());
        if let Some(path) = tick.finish() {
            let mut black = Paint::default();
            black.set_color_rgba8(0, 0, 0, 255);
            let stroke = Stroke {
                width: 1.5 / scale,
                ..Stroke::default()
            };
            pixmap.stroke_path(&path, &black, &stroke, to_px, None);
        }
    }

    Ok(pixmap)
}

/// Pixels per observation pixel in [`write_observation_png`].
const OBSERVATION_ZOOM: u32 = 6;
/// Gap between the panels of [`write_observation_png`], pixels.
const PANEL_GAP: u32 = 8;

/// Draws what agent `agent` observes (`World::observe_with` with `options`) as panels of grey levels, one
/// per image channel (black 0, white 1): the perception image's channels on the top row, the communication
/// image's below, each in the order of `tender_world::observe::channel` and drawn as the agent sees it
/// (ahead is up, its right is right).
pub fn write_observation_png(
    world: &World,
    agent: usize,
    options: tender_world::ObservationOptions,
    path: &std::path::Path,
) -> Result<()> {
    use tender_world::{COMMUNICATION_SIZE, PERCEPTION_SIZE};
    let layout = world.observation_layout_with(agent, options);
    let mut obs = vec![0.0; layout.len()];
    world.observe_with(agent, options, &mut obs);
    let rows = [
        (
            layout.perception_offset(),
            layout.perception_channels,
            PERCEPTION_SIZE,
        ),
        (
            layout.communication_offset(),
            layout.communication_channels,
            COMMUNICATION_SIZE,
        ),
    ];
    let panel = |size: usize| size as u32 * OBSERVATION_ZOOM;
    let width = rows
        .iter()
        .map(|&(_, channels, size)| channels as u32 * (panel(size) + PANEL_GAP) + PANEL_GAP)
        .max()
        .unwrap_or(0);
    let height = rows
        .iter()
        .map(|&(_, _, size)| panel(size) + PANEL_GAP)
        .sum::<u32>()
        + PANEL_GAP;
    let mut pixmap = Pixmap::new(width, height).context("observation picture too large")?;
    pixmap.fill(Color::from_rgba8(70, 70, 76, 255));
    let mut top = PANEL_GAP;
    for (offset, channels, size) in rows {
        let plane = size * size;
        for c in 0..channels {
            let left = PANEL_GAP + c as u32 * (panel(size) + PANEL_GAP);
            for (i, &v) in obs[offset + c * plane..][..plane].iter().enumerate() {
                let grey = (v.clamp(0.0, 1.0) * 255.0).round() as u8;
                let mut paint = Paint::default();
                paint.set_color(Color::from_rgba8(grey, grey, grey, 255));
                let (row, col) = ((i / size) as u32, (i % size) as u32);
                let rect = tiny_skia::Rect::from_xywh(
                    (left + col * OBSERVATION_ZOOM) as f32,
                    (top + row * OBSERVATION_ZOOM) as f32,
                    OBSERVATION_ZOOM as f32,
                    OBSERVATION_ZOOM as f32,
                )
                .context("observation pixel")?;
                pixmap.fill_rect(rect, &paint, Transform::identity(), None);
            }
        }
        top += panel(size) + PANEL_GAP;
    }
    let png = pixmap.encode_png().context("encoding the PNG")?;
    crate::write_atomically(path, &png)
}
