//! Learning curves as a PNG: four panels (evaluation T_finish, evaluation coverage, training return,
//! training coverage) against agent steps, one coloured line per run, drawn with tiny-skia and labelled
//! with the `font8x8` bitmap font (no system fonts needed).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use font8x8::UnicodeFonts;
use tiny_skia::{Color, FillRule, Paint, PathBuilder, Pixmap, Rect, Stroke, Transform};

const PANEL_W: f32 = 560.0;
const PANEL_H: f32 = 300.0;
const MARGIN_L: f32 = 70.0;
const MARGIN_B: f32 = 40.0;
const MARGIN_T: f32 = 28.0;
const MARGIN_R: f32 = 16.0;

const COLOURS: [(u8, u8, u8); 6] = [
    (31, 119, 180),
    (214, 39, 40),
    (44, 160, 44),
    (148, 103, 189),
    (255, 127, 14),
    (23, 190, 207),
];

/// (column name, panel title).
const PANELS: [(&str, &str); 4] = [
    ("eval_t_finish", "eval T_finish (s), hard energy"),
    ("eval_coverage", "eval coverage (fraction)"),
    ("mean_return", "training episode return"),
    ("mean_coverage", "training episode coverage"),
];

fn column(csv: &str, name: &str) -> Vec<(f64, f64)> {
    let mut lines = csv.lines();
    let Some(header) = lines.next() else {
        return Vec::new();
    };
    let cols: Vec<&str> = header.split(',').collect();
    let (Some(x), Some(y)) = (
        cols.iter().position(|c| *c == "agent_steps"),
        cols.iter().position(|c| *c == name),
    ) else {
        return Vec::new();
    };
    lines
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            Some((f.get(x)?.parse().ok()?, f.get(y)?.parse().ok()?))
        })
        .collect()
}

fn text(pixmap: &mut Pixmap, s: &str, x: f32, y: f32, scale: f32, colour: Color) {
    let mut paint = Paint::default();
    paint.set_color(colour);
    for (i, ch) in s.chars().enumerate() {
        let Some(glyph) = font8x8::BASIC_FONTS.get(ch) else {
            continue;
        };
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8 {
                if bits & (1 << col) != 0
                    && let Some(r) = Rect::from_xywh(
                        x + (i as f32 * 8.0 + col as f32) * scale,
                        y + row as f32 * scale,
                        scale,
                        scale,
                    )
                {
                    pixmap.fill_rect(r, &paint, Transform::identity(), None);
                }
            }
        }
    }
}

fn label(v: f64) -> String {
    let a = v.abs();
    if a >= 1e6 {
        format!("{:.1}M", v / 1e6)
    } else if a >= 1e4 {
        format!("{:.0}k", v / 1e3)
    } else if a >= 1e3 {
        format!("{:.2}k", v / 1e3)
    } else if a >= 10.0 || v == 0.0 {
        format!("{v:.0}")
    } else {
        format!("{v:.2}")
    }
}

/// Draws the runs' metrics (`(label, metrics.csv text)`) and returns the PNG bytes.
pub fn learning_curves(runs: &[(String, String)]) -> Result<Vec<u8>> {
    let x_extent = runs
        .iter()
        .flat_map(|(_, csv)| column(csv, "agent_steps"))
        .map(|p| p.0)
        .fold(1.0, f64::max);
    let width = (2.0 * PANEL_W) as u32;
    let height = (2.0 * PANEL_H + 30.0) as u32;
    let mut pixmap = Pixmap::new(width, height).context("curve picture")?;
    pixmap.fill(Color::WHITE);
    let black = Color::from_rgba8(30, 30, 30, 255);
    let grey = Color::from_rgba8(200, 200, 200, 255);
    for (p, (name, title)) in PANELS.iter().enumerate() {
        let ox = (p % 2) as f32 * PANEL_W;
        let oy = (p / 2) as f32 * PANEL_H;
        let series: Vec<Vec<(f64, f64)>> = runs.iter().map(|(_, csv)| column(csv, name)).collect();
        let all: Vec<(f64, f64)> = series.iter().flatten().copied().collect();
        let (plot_x, plot_y) = (ox + MARGIN_L, oy + MARGIN_T);
        let (plot_w, plot_h) = (PANEL_W - MARGIN_L - MARGIN_R, PANEL_H - MARGIN_T - MARGIN_B);
        text(&mut pixmap, title, plot_x, oy + 8.0, 1.5, black);
        let frame = Rect::from_xywh(plot_x, plot_y, plot_w, plot_h).context("frame")?;
        let mut paint = Paint::default();
        paint.set_color(grey);
        let frame_path = PathBuilder::from_rect(frame);
        pixmap.stroke_path(
            &frame_path,
            &paint,
            &Stroke {
                width: 1.0,
                ..Default::default()
            },
            Transform::identity(),
            None,
        );
        if all.is_empty() {
            text(
                &mut pixmap,
                "no data yet",
                plot_x + 10.0,
                plot_y + 10.0,
                1.0,
                black,
            );
            continue;
        }
        // One x-axis for every panel: the longest run's decisions.
        let x_max = x_extent;
        let mut y_min = all.iter().map(|p| p.1).fold(f64::MAX, f64::min);
        let mut y_max = all.iter().map(|p| p.1).fold(f64::MIN, f64::max);
        if (y_max - y_min).abs() < 1e-9 {
            y_min -= 0.5;
            y_max += 0.5;
        }
        let pad = 0.05 * (y_max - y_min);
        let (y_min, y_max) = (y_min - pad, y_max + pad);
        let sx = |x: f64| plot_x + (x / x_max) as f32 * plot_w;
        let sy = |y: f64| plot_y + plot_h - ((y - y_min) / (y_max - y_min)) as f32 * plot_h;
        for i in 0..=4 {
            let fy = y_min + (y_max - y_min) * i as f64 / 4.0;
            text(&mut pixmap, &label(fy), ox + 6.0, sy(fy) - 4.0, 1.0, black);
            let fx = x_max * i as f64 / 4.0;
            let s = label(fx);
            text(
                &mut pixmap,
                &s,
                sx(fx) - 4.0 * s.len() as f32,
                plot_y + plot_h + 6.0,
                1.0,
                black,
            );
        }
        text(
            &mut pixmap,
            "agent decisions",
            plot_x + plot_w - 88.0,
            plot_y + plot_h + 22.0,
            1.0,
            black,
        );
        for (k, points) in series.iter().enumerate() {
            let (r, g, b) = COLOURS[k % COLOURS.len()];
            let mut paint = Paint::default();
            paint.set_color_rgba8(r, g, b, 255);
            paint.anti_alias = true;
            if points.len() == 1 {
                if let Some(dot) =
                    Rect::from_xywh(sx(points[0].0) - 2.0, sy(points[0].1) - 2.0, 4.0, 4.0)
                {
                    pixmap.fill_rect(dot, &paint, Transform::identity(), None);
                }
                continue;
            }
            let mut pb = PathBuilder::new();
            for (i, &(x, y)) in points.iter().enumerate() {
                if i == 0 {
                    pb.move_to(sx(x), sy(y));
                } else {
                    pb.line_to(sx(x), sy(y));
                }
            }
            if let Some(path) = pb.finish() {
                pixmap.stroke_path(
                    &path,
                    &paint,
                    &Stroke {
                        width: 2.0,
                        ..Default::default()
                    },
                    Transform::identity(),
                    None,
                );
            }
        }
    }
    // Legend.
    let mut x = 10.0;
    for (k, (name, _)) in runs.iter().enumerate() {
        let (r, g, b) = COLOURS[k % COLOURS.len()];
        let mut paint = Paint::default();
        paint.set_color_rgba8(r, g, b, 255);
        if let Some(sw) = Rect::from_xywh(x, 2.0 * PANEL_H + 10.0, 14.0, 10.0) {
            let path = PathBuilder::from_rect(sw);
            pixmap.fill_path(
                &path,
                &paint,
                FillRule::Winding,
                Transform::identity(),
                None,
            );
        }
        text(
            &mut pixmap,
            name,
            x + 20.0,
            2.0 * PANEL_H + 11.0,
            1.0,
            Color::from_rgba8(30, 30, 30, 255),
        );
        x += 40.0 + 8.0 * name.len() as f32;
    }
    pixmap.encode_png().context("encoding the curves PNG")
}

#[derive(clap::Args)]
pub struct CurvesArgs {
    /// Runs as `label=folder` (each folder holds a metrics.csv), e.g. `poca=runs/a no-icm=runs/b`. A run of
    /// several stages is `label=stage1+stage2`: the later stages' agent decisions continue the earlier ones'.
    #[arg(required = true)]
    runs: Vec<String>,
    /// Where to write the PNG.
    #[arg(long, default_value = "curves.png")]
    out: PathBuf,
}

/// `tender curves`: learning curves of several runs on one set of axes.
pub fn command(args: CurvesArgs) -> Result<()> {
    let mut runs = Vec::new();
    for spec in &args.runs {
        let (label, dirs) = spec.split_once('=').with_context(|| {
            format!("run `{spec}`: give it as label=folder or label=folder1+folder2")
        })?;
        let mut stages = Vec::new();
        for dir in dirs.split('+') {
            let csv = Path::new(dir).join("metrics.csv");
            let text = std::fs::read_to_string(&csv)
                .with_context(|| format!("run `{label}`: cannot read {}", csv.display()))?;
            stages.push(text);
        }
        let text = chain_stages(&stages)
            .with_context(|| format!("run `{label}`: the stages' metrics.csv headers differ"))?;
        runs.push((label.to_string(), text));
    }
    let png = learning_curves(&runs)?;
    crate::write_atomically(&args.out, &png)?;
    println!("wrote {}", args.out.display());
    Ok(())
}

/// The metrics CSVs of consecutive stages as one: the first header, then every stage's rows with
/// `agent_steps` shifted by the decisions of the stages before it. `None` if the headers differ.
fn chain_stages(stages: &[String]) -> Option<String> {
    let header = stages.first()?.lines().next().unwrap_or("");
    let x = header.split(',').position(|c| c == "agent_steps");
    let mut out = format!("{header}\n");
    let mut offset = 0u64;
    for stage in stages {
        let mut lines = stage.lines();
        if lines.next().unwrap_or("") != header {
            return None;
        }
        let mut last = 0u64;
        for line in lines.filter(|l| !l.trim().is_empty()) {
            let mut fields: Vec<String> = line.split(',').map(str::to_string).collect();
            if let Some(x) = x
                && let Some(steps) = fields.get(x).and_then(|v| v.parse::<u64>().ok())
            {
                last = steps;
                fields[x] = (steps + offset).to_string();
            }
            out.push_str(&fields.join(","));
            out.push('\n');
        }
        offset += last;
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::chain_stages;

    #[test]
    fn later_stages_continue_the_agent_decisions() {
        let a = "update,agent_steps,mean_return\n1,100,0.5\n2,200,0.6\n".to_string();
        let b = "update,agent_steps,mean_return\n1,50,0.7\n".to_string();
        let chained = chain_stages(&[a.clone(), b]).unwrap();
        assert_eq!(
            chained,
            "update,agent_steps,mean_return\n1,100,0.5\n2,200,0.6\n1,250,0.7\n"
        );
        assert_eq!(chain_stages(std::slice::from_ref(&a)).unwrap(), a);
        assert!(chain_stages(&[a, "update,other\n1,2\n".to_string()]).is_none());
    }
}
