//! `tender replay F.mcap`: re-simulates an episode from its recording alone (the embedded scenario text,
//! seed, energy mode and per-step actions), draws it as a PNG and optionally an animated GIF, and with
//! `--verify` checks that the final state matches the recorded one bit for bit.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use base64::Engine as _;
use serde_json::Value;

use tender_world::{Action, EnergyMode, Scenario, World};

use crate::recording::{OLDEST_READABLE_VERSION, RECORDING_VERSION, final_state};
use crate::render;

#[derive(clap::Args)]
pub struct ReplayArgs {
    /// The recording (`.mcap`; also a `.mcap.part` left by a killed run).
    file: PathBuf,
    /// PNG picture of the replayed episode.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Animated GIF of the replayed episode.
    #[arg(long)]
    gif: Option<PathBuf>,
    /// Re-simulate and check that the final state matches the recording bit for bit.
    #[arg(long)]
    verify: bool,
}

/// What a recording holds, as far as it could be read.
pub struct Recording {
    pub episode: Value,
    pub actions: Vec<Vec<Action>>,
    pub final_state: Option<Value>,
    /// Set when the file ended early: what went wrong after the last complete message.
    pub truncated: Option<String>,
    pub messages: usize,
}

fn field<'a>(value: &'a Value, key: &str, file: &str) -> Result<&'a Value> {
    value
        .get(key)
        .with_context(|| format!("{file}: /episode has no `{key}`"))
}

/// Reads the messages replay needs; a damaged or truncated tail is reported, not fatal.
pub fn read(path: &Path) -> Result<Recording> {
    let file = path.display().to_string();
    let bytes = std::fs::read(path).with_context(|| format!("{file}: cannot read"))?;
    read_bytes(&bytes, &file)
}

/// Largest record a recording may hold (a message, once decompressed): the `/episode` message of the
/// largest scenario the validator allows, with its start snapshot, is a few megabytes.
pub const MAX_RECORD_BYTES: usize = 64 << 20;

/// [`read`] on the bytes of a recording; `file` names it in errors.
pub fn read_bytes(bytes: &[u8], file: &str) -> Result<Recording> {
    let mut recording = Recording {
        episode: Value::Null,
        actions: Vec::new(),
        final_state: None,
        truncated: None,
        messages: 0,
    };
    // The mcap crate's `MessageStream` sets no record length limit inside chunks and allocates whatever a
    // record declares (found by fuzzing: a damaged length of 7.7e18 bytes aborted the process), so the
    // messages are read with its sans-io reader and a limit.
    // Its reader also subtracts an uncompressed chunk's record lengths from the chunk's size unchecked (an
    // overflow panic where overflow checks are on, found by fuzzing), so those chunks are checked first.
    if !uncompressed_chunks_fit(bytes) {
        bail!("{file}: a chunk's records run past its end: the file is damaged");
    }
    let mut reader = mcap::sans_io::LinearReader::new_with_options(
        mcap::sans_io::LinearReaderOptions::default().with_record_length_limit(MAX_RECORD_BYTES),
    );
    let mut topics: std::collections::HashMap<u16, String> = std::collections::HashMap::new();
    let mut rest = bytes;
    let mut records = 0usize;
    while let Some(event) = reader.next_event() {
        let (opcode, data) = match event {
            Ok(mcap::sans_io::LinearReadEvent::ReadRequest(need)) => {
                let n = need.min(rest.len());
                reader.insert(n).copy_from_slice(&rest[..n]);
                reader.notify_read(n);
                rest = &rest[n..];
                continue;
            }
            Ok(mcap::sans_io::LinearReadEvent::Record { opcode, data }) => (opcode, data),
            Err(e) if records == 0 => bail!("{file}: not an MCAP file: {e}"),
            Err(e) => {
                recording.truncated = Some(e.to_string());
                break;
            }
        };
        records += 1;
        // Only channels and messages are parsed: the mcap crate's parsers of other records can panic on
        // damaged input (fuzzing found an attachment whose lengths slice past its end), and replay needs
        // none of them.
        if !matches!(
            opcode,
            mcap::records::op::CHANNEL | mcap::records::op::MESSAGE
        ) {
            continue;
        }
        let (sequence, topic, payload) = match mcap::parse_record(opcode, data) {
            Ok(mcap::records::Record::Channel(channel)) => {
                topics.insert(channel.id, channel.topic);
                continue;
            }
            Ok(mcap::records::Record::Message { header, data }) => {
                match topics.get(&header.channel_id) {
                    Some(topic) => (header.sequence, topic.as_str(), data),
                    None => {
                        recording.truncated = Some(format!(
                            "message {} on channel {}, which no channel record declares",
                            header.sequence, header.channel_id
                        ));
                        break;
                    }
                }
            }
            Ok(_) => continue,
            Err(e) => {
                recording.truncated = Some(e.to_string());
                break;
            }
        };
        recording.messages += 1;
        if !matches!(topic, "/episode" | "/actions" | "/final") {
            continue;
        }
        let value: Value = serde_json::from_slice(&payload)
            .with_context(|| format!("{file}: message {sequence} on {topic} is not JSON"))?;
        match topic {
            "/episode" => recording.episode = value,
            "/final" => recording.final_state = Some(value),
            _ => {
                let start = recording
                    .episode
                    .get("start_step")
                    .and_then(Value::as_u64)
                    .unwrap_or(0);
                let expected = start + recording.actions.len() as u64 + 1;
                // Version 2: the steps since the last message; version 1: one step.
                let (step, steps) = match value.get("first_step") {
                    Some(first) => (first.as_u64(), value.get("steps").cloned()),
                    None => (
                        value.get("step").and_then(Value::as_u64),
                        value.get("actions").map(|a| Value::Array(vec![a.clone()])),
                    ),
                };
                if step != Some(expected) {
                    bail!(
                        "{file}: /actions message {sequence} has step {step:?}, expected {expected}"
                    );
                }
                let steps: Vec<Vec<Action>> =
                    serde_json::from_value(steps.unwrap_or(Value::Null)).with_context(|| {
                        format!("{file}: /actions message {sequence} (from step {expected}): bad actions")
                    })?;
                recording.actions.extend(steps);
            }
        }
    }
    if recording.episode.is_null() {
        bail!("{file}: no /episode message: not a tender recording, or cut before its first chunk");
    }
    let version = recording
        .episode
        .get("recording_version")
        .and_then(Value::as_u64);
    if !version
        .is_some_and(|v| (OLDEST_READABLE_VERSION as u64..=RECORDING_VERSION as u64).contains(&v))
    {
        bail!(
            "{file}: recording_version {version:?}; this tender reads versions {OLDEST_READABLE_VERSION} to {RECORDING_VERSION}"
        );
    }
    Ok(recording)
}

/// Whether every uncompressed chunk's records end within the chunk's declared size. Walks the MCAP
/// framing (magic, then records of opcode, little-endian u64 length, body); a file cut short passes (the
/// reader reports the cut itself).
fn uncompressed_chunks_fit(bytes: &[u8]) -> bool {
    const CHUNK: u8 = 0x06;
    let u64_at = |b: &[u8], at: usize| -> Option<u64> {
        Some(u64::from_le_bytes(
            b.get(at..at.checked_add(8)?)?.try_into().ok()?,
        ))
    };
    let mut at = 8; // the magic
    while let (Some(&opcode), Some(len)) = (bytes.get(at), u64_at(bytes, at + 1)) {
        let body_start = at + 9;
        let body_end = usize::try_from(len)
            .ok()
            .and_then(|l| body_start.checked_add(l));
        let body =
            &bytes[body_start.min(bytes.len())..body_end.unwrap_or(usize::MAX).min(bytes.len())];
        if opcode == CHUNK {
            // Start and end times, uncompressed size (3 x u64), CRC (u32), compression (u32 length, text),
            // compressed size (u64), then the records.
            let Some(name_len) = body.get(28..32) else {
                return true;
            };
            let name_len = u32::from_le_bytes(name_len.try_into().expect("4 bytes")) as usize;
            let Some(size_at) = 32usize.checked_add(name_len) else {
                return false;
            };
            let Some(declared) = u64_at(body, size_at) else {
                return true;
            };
            if name_len == 0 && !records_fit(declared, &body[size_at + 8..]) {
                return false;
            }
        }
        match body_end {
            Some(end) if end < bytes.len() => at = end,
            _ => return true,
        }
    }
    true
}

/// Whether records (opcode, u64 length, body) within `declared` bytes, of which `available` are present,
/// never run past `declared`.
fn records_fit(declared: u64, available: &[u8]) -> bool {
    let (mut remaining, mut at) = (declared, 0usize);
    while remaining > 0 {
        let Some(len) = available
            .get(at + 1..at + 9)
            .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")))
        else {
            return true; // cut short
        };
        match len.checked_add(9) {
            Some(size) if size <= remaining => {
                remaining -= size;
                at = at.saturating_add(size as usize);
            }
            _ => return false,
        }
    }
    true
}

/// Builds the recorded world, reset with the recorded seed.
pub fn world_of(recording: &Recording, file: &str) -> Result<World> {
    let e = &recording.episode;
    let text = field(e, "scenario_toml", file)?
        .as_str()
        .context("scenario_toml is not text")?;
    let source = format!("{file}:/episode");
    let scenario = Scenario::from_toml(text, &source)?;
    let seed = field(e, "seed", file)?
        .as_u64()
        .context("seed is not a whole number")?;
    let mode = match field(e, "energy", file)?.as_str() {
        Some("hard") => EnergyMode::Hard,
        Some("soft") => EnergyMode::Soft,
        other => bail!("{file}: /episode energy {other:?} is neither hard nor soft"),
    };
    let mut world = World::new(scenario, mode);
    world.reset(seed);
    if let Some(start) = e.get("start_snapshot").and_then(Value::as_str) {
        let bytes = base64::engine::general_purpose::STANDARD
            .decode(start)
            .with_context(|| format!("{file}: /episode start_snapshot is not base64"))?;
        world.restore_snapshot(&bytes).with_context(|| {
            format!("{file}: /episode start_snapshot does not fit the scenario")
        })?;
    }
    Ok(world)
}

pub fn replay(args: ReplayArgs) -> Result<()> {
    let file = args.file.display().to_string();
    let recording = read(&args.file)?;
    if let Some(problem) = &recording.truncated {
        eprintln!(
            "warning: {file} ends early ({problem}); replaying the {} complete steps before it",
            recording.actions.len()
        );
    }
    let mut world = world_of(&recording, &file)?;
    let agents = world.agent_count();
    let mut trails = render::Trails::new(&world, 5);
    let frames_wanted = 60usize;
    let frame_every = (recording.actions.len() / frames_wanted).max(1);
    let mut gif_frames: Vec<tiny_skia::Pixmap> = Vec::new();
    for (i, actions) in recording.actions.iter().enumerate() {
        if actions.len() != agents {
            bail!(
                "{file}: /actions step {} has {} actions for {agents} agents",
                i + 1,
                actions.len()
            );
        }
        world.step(actions);
        trails.record(&world, false);
        if args.gif.is_some() && i % frame_every == 0 {
            gif_frames.push(render::draw(&world, &trails, 480.0)?);
        }
    }
    trails.record(&world, true);
    let e = &recording.episode;
    println!(
        "replayed {file}: scenario {} planner {} seed {}: {} steps | T_finish {} | coverage {:.2}% | recharges {} | collisions {}",
        e["scenario"].as_str().unwrap_or("?"),
        e["planner"].as_str().unwrap_or("?"),
        e["seed"],
        world.steps(),
        world
            .t_finish()
            .map_or("unfinished".to_string(), |t| format!("{t:.1} s")),
        world.coverage() * 100.0,
        world.total_recharges(),
        world.total_collisions()
    );
    if let Some(out) = &args.out {
        render::write_png(&world, &trails, out)?;
        println!("wrote {}", out.display());
    }
    if let Some(gif_path) = &args.gif {
        gif_frames.push(render::draw(&world, &trails, 480.0)?);
        write_gif(gif_path, &mut gif_frames)?;
        println!("wrote {} ({} frames)", gif_path.display(), gif_frames.len());
    }
    if args.verify {
        let Some(recorded) = &recording.final_state else {
            bail!("{file}: cannot verify: the recording has no /final state (it was cut short)");
        };
        let replayed = final_state(&world);
        if &replayed != recorded {
            // The first field that differs, in the order `final_state` writes them.
            let keys = replayed
                .as_object()
                .map(|o| o.keys().cloned().collect::<Vec<_>>());
            let first = keys
                .unwrap_or_default()
                .into_iter()
                .find(|k| replayed[k.as_str()] != recorded[k.as_str()])
                .unwrap_or_else(|| "state".to_string());
            bail!(
                "{file}: verify FAILED: the re-simulated `{first}` differs from the recording ({} against {})",
                replayed[first.as_str()],
                recorded[first.as_str()]
            );
        }
        println!("verify: OK, the re-simulated final state matches the recording bit for bit");
    }
    Ok(())
}

fn write_gif(path: &Path, frames: &mut [tiny_skia::Pixmap]) -> Result<()> {
    let (w, h) = (frames[0].width() as u16, frames[0].height() as u16);
    let mut bytes = Vec::new();
    {
        let mut encoder = gif::Encoder::new(&mut bytes, w, h, &[]).context("starting the GIF")?;
        encoder
            .set_repeat(gif::Repeat::Infinite)
            .context("GIF repeat")?;
        for pixmap in frames.iter_mut() {
            // tiny-skia stores premultiplied RGBA; every pixel drawn here is opaque, so it is plain RGBA.
            let mut frame = gif::Frame::from_rgba_speed(w, h, pixmap.data_mut(), 10);
            frame.delay = 8;
            encoder.write_frame(&frame).context("writing a GIF frame")?;
        }
    }
    crate::write_atomically(path, &bytes)
}
