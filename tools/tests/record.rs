//! Recordings: record then replay gives the same result; `--verify` passes on every test case and fails on
//! altered actions; the channels, schemas and message counts are what the episode implies; a cut file still
//! replays what is complete; a file of the previous recording version still replays.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::process::Command;

use foxglove::schemas::SceneUpdate;

mod common;
use common::{temp_dir, tender};

fn record(dir: &Path, scenario: &str, planner: &str, max_steps: Option<u32>) -> (PathBuf, String) {
    let mcap = dir.join(format!("{scenario}-{planner}.mcap"));
    let png = dir.join(format!("{scenario}-{planner}.png"));
    let mut args = vec![
        "run",
        "--scenario",
        scenario,
        "--planner",
        planner,
        "--seed",
        "3",
        "--out",
        png.to_str().unwrap(),
        "--record",
        mcap.to_str().unwrap(),
    ];
    let max = max_steps.map(|m| m.to_string());
    if let Some(m) = &max {
        args.extend(["--max-steps", m.as_str()]);
    }
    let (ok, stdout, stderr) = tender(&args);
    assert!(ok, "{stderr}");
    assert!(mcap.exists() && !dir.join(format!("{scenario}-{planner}.mcap.part")).exists());
    (mcap, stdout)
}

fn between<'a>(text: &'a str, start: &str, end: &str) -> &'a str {
    let rest = &text[text
        .find(start)
        .unwrap_or_else(|| panic!("no `{start}` in {text}"))
        + start.len()..];
    &rest[..rest.find(end).unwrap_or(rest.len())]
}

#[test]
fn record_then_replay_gives_the_same_t_finish_and_coverage() {
    let dir = temp_dir("same");
    let (mcap, run) = record(&dir, "star", "mobile-bcd", None);
    let png = dir.join("replay.png");
    let gif = dir.join("replay.gif");
    let (ok, replay, stderr) = tender(&[
        "replay",
        mcap.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
        "--gif",
        gif.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    assert_eq!(
        between(&run, "T_finish ", " |"),
        between(&replay, "T_finish ", " |")
    );
    assert_eq!(
        between(&run, "coverage ", "%"),
        between(&replay, "coverage ", "%")
    );
    assert_eq!(&std::fs::read(&png).unwrap()[..4], b"\x89PNG");
    assert_eq!(&std::fs::read(&gif).unwrap()[..6], b"GIF89a");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn verify_passes_on_all_four_test_cases() {
    let dir = temp_dir("verify");
    for (scenario, planner, steps) in [
        ("star", "static-mstc", None),
        ("corridor", "greedy", Some(3000)),
        ("cuhksz-1", "mobile-mstc", Some(3000)),
        ("cuhksz-2", "mobile-bcd", Some(3000)),
    ] {
        let (mcap, _) = record(&dir, scenario, planner, steps);
        let (ok, stdout, stderr) = tender(&["replay", mcap.to_str().unwrap(), "--verify"]);
        assert!(
            ok && stdout.contains("verify: OK"),
            "{scenario}: {stdout}{stderr}"
        );
    }
    std::fs::remove_dir_all(dir).unwrap();
}

/// Copies a recording, changing the first action of step `step` on the way.
fn alter_actions(from: &Path, to: &Path, step: u64) {
    let bytes = std::fs::read(from).unwrap();
    let mut writer =
        mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(to).unwrap())).unwrap();
    let mut channels: HashMap<u16, u16> = HashMap::new();
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let message = message.unwrap();
        let channel = &message.channel;
        let id = *channels.entry(channel.id).or_insert_with(|| {
            let schema = channel.schema.as_ref().unwrap();
            let schema_id = writer
                .add_schema(&schema.name, &schema.encoding, &schema.data)
                .unwrap();
            writer
                .add_channel(
                    schema_id,
                    &channel.topic,
                    &channel.message_encoding,
                    &BTreeMap::new(),
                )
                .unwrap()
        });
        let mut data = message.data.to_vec();
        if channel.topic == "/actions" {
            // One message per frame: the steps from `first_step` on.
            let mut value: serde_json::Value = serde_json::from_slice(&data).unwrap();
            let first = value["first_step"].as_u64().unwrap();
            let count = value["steps"].as_array().unwrap().len() as u64;
            if (first..first + count).contains(&step) {
                value["steps"][(step - first) as usize][0][1] = serde_json::json!(-0.987);
                data = serde_json::to_vec(&value).unwrap();
            }
        }
        writer
            .write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: id,
                    sequence: message.sequence,
                    log_time: message.log_time,
                    publish_time: message.publish_time,
                },
                &data,
            )
            .unwrap();
    }
    writer.finish().unwrap();
}

#[test]
fn verify_fails_when_an_action_was_altered() {
    let dir = temp_dir("altered");
    let (mcap, _) = record(&dir, "star", "greedy", None);
    let copy = dir.join("same.mcap");
    alter_actions(&mcap, &copy, u64::MAX);
    let (ok, _, stderr) = tender(&["replay", copy.to_str().unwrap(), "--verify"]);
    assert!(ok, "an unaltered copy verifies: {stderr}");
    let altered = dir.join("altered.mcap");
    alter_actions(&mcap, &altered, 10);
    let (ok, stdout, stderr) = tender(&["replay", altered.to_str().unwrap(), "--verify"]);
    assert!(!ok && stderr.contains("verify FAILED"), "{stdout}{stderr}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn channels_schemas_and_counts_match_the_episode() {
    let dir = temp_dir("counts");
    let (mcap, run) = record(&dir, "star", "static-mstc", None);
    let steps: u64 = between(&run, "| steps ", " |").trim().parse().unwrap();
    let bytes = std::fs::read(&mcap).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
    let stats = summary.stats.as_ref().expect("statistics");
    let mut by_topic: BTreeMap<String, (String, u64)> = BTreeMap::new();
    for (id, channel) in &summary.channels {
        let schema = channel.schema.as_ref().expect("every channel has a schema");
        // Foxglove's schemas in protobuf (with the descriptor set), our own in JSON.
        let encoding = if schema.name.starts_with("foxglove.") {
            assert!(
                !schema.data.is_empty(),
                "{}: a descriptor set",
                channel.topic
            );
            "protobuf"
        } else {
            "json"
        };
        assert_eq!(schema.encoding, encoding.replace("json", "jsonschema"));
        assert_eq!(channel.message_encoding, encoding);
        let count = stats.channel_message_counts.get(id).copied().unwrap_or(0);
        by_topic.insert(channel.topic.clone(), (schema.name.clone(), count));
    }
    let schema_of = |t: &str| by_topic[t].0.as_str();
    let count_of = |t: &str| by_topic[t].1;
    assert_eq!(schema_of("/tf"), "foxglove.FrameTransforms");
    assert_eq!(schema_of("/scene"), "foxglove.SceneUpdate");
    assert_eq!(schema_of("/map"), "foxglove.SceneUpdate");
    assert_eq!(schema_of("/coverage"), "foxglove.Grid");
    assert_eq!(schema_of("/paths"), "foxglove.SceneUpdate");
    assert_eq!(schema_of("/metrics"), "tender.Metrics");
    // Star: a frame at reset and every 5 steps, all bodies' transforms in one message; the actions of the
    // steps since the last frame with each frame, and the rest at the end.
    let frames = 1 + steps / 5;
    assert_eq!(count_of("/actions"), steps.div_ceil(5));
    assert_eq!(count_of("/episode"), 1);
    assert_eq!(count_of("/final"), 1);
    assert_eq!(count_of("/map"), 1);
    assert_eq!(count_of("/tf"), frames);
    assert_eq!(count_of("/scene"), frames);
    assert_eq!(count_of("/metrics"), frames);
    assert_eq!(count_of("/coverage"), frames.div_ceil(10) + 1);
    assert!(count_of("/paths") > 0, "static-MSTC* has planned paths");
    // The scene decodes with Foxglove's schemas: every frame each body's marker; every 4th frame after the
    // first, one trail segment per body (the positions since the last one), kept for 50 segments' time.
    let (mut bodies, mut segments) = (0, 0);
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let message = message.unwrap();
        if message.channel.topic != "/scene" {
            continue;
        }
        let update = <SceneUpdate as foxglove::Decode>::decode(&message.data[..]).unwrap();
        for entity in &update.entities {
            if entity.id.contains("/trail/") {
                assert_eq!(entity.lines[0].points.len(), 5, "{entity:?}");
                assert_eq!(entity.lifetime.unwrap().sec(), 100);
                segments += 1;
            } else {
                assert_eq!(entity.cylinders.len(), 1, "{entity:?}");
                // In the body's own frame, which `/tf` moves.
                assert_eq!(entity.frame_id, entity.id, "{entity:?}");
                assert!(entity.frame_locked, "{entity:?}");
                bodies += 1;
            }
        }
    }
    let body_count = bodies / frames;
    assert_eq!(bodies, body_count * frames);
    assert_eq!(segments, body_count * ((frames - 1) / 4));
    let metadata = summary
        .metadata_indexes
        .iter()
        .map(|m| m.name.as_str())
        .collect::<Vec<_>>();
    assert_eq!(metadata, ["tender.episode"]);
    // Chunk indexes for seeking by chunk, no per-message indexes (README, "Recordings": the size target).
    assert!(!summary.chunk_indexes.is_empty());
    assert!(
        summary
            .chunk_indexes
            .iter()
            .all(|c| c.message_index_offsets.is_empty()),
        "no message indexes are written"
    );
    assert!(
        bytes.len() < 159_000,
        "star / static-MSTC* seed 0 in under a third of the 477 KB of recording version 1 (127 KB since version 3): {} bytes",
        bytes.len()
    );

    // The official Python reader agrees, where it is installed (CI installs it).
    let python = Command::new("python3").args(["-c", "import mcap"]).status();
    if python.is_ok_and(|s| s.success()) {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/mcap_check.py");
        let out = Command::new("python3")
            .arg(script)
            .arg(&mcap)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    } else {
        assert!(
            std::env::var_os("TENDER_REQUIRE_PY_MCAP").is_none(),
            "python mcap reader required but missing"
        );
    }
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_cut_recording_replays_what_is_complete_with_a_warning() {
    let dir = temp_dir("cut");
    let (mcap, run) = record(&dir, "cuhksz-2", "greedy", Some(4000));
    let bytes = std::fs::read(&mcap).unwrap();
    let cut = dir.join("cut.mcap.part");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let (ok, stdout, stderr) = tender(&["replay", cut.to_str().unwrap()]);
    assert!(ok, "{stderr}");
    assert!(
        stderr.contains("warning") && stderr.contains("ends early"),
        "{stderr}"
    );
    let replayed: u64 = between(&stdout, "seed 3: ", " steps")
        .trim()
        .parse()
        .unwrap();
    let total: u64 = between(&run, "| steps ", " |").trim().parse().unwrap();
    assert!(
        replayed > 0 && replayed < total,
        "replayed {replayed} of {total}"
    );
    let (ok, _, stderr) = tender(&["replay", cut.to_str().unwrap(), "--verify"]);
    assert!(!ok && stderr.contains("cut short"), "{stderr}");
    // Garbage is refused clearly.
    let junk = dir.join("junk.mcap");
    std::fs::write(&junk, b"not an mcap file at all").unwrap();
    let (ok, _, stderr) = tender(&["replay", junk.to_str().unwrap()]);
    assert!(
        !ok && stderr.contains("junk.mcap") && !stderr.contains("panicked"),
        "{stderr}"
    );
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_version_1_recording_still_replays_and_verifies() {
    // Written by recording version 1 (one `/actions` message per step, one `/tf` message per body); kept
    // as a fuzzing seed.
    let dir = temp_dir("version-1");
    let v1 = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz/corpus/recording/seed-mirror");
    let file = dir.join("v1.mcap");
    std::fs::copy(&v1, &file).unwrap();
    let (ok, stdout, stderr) = tender(&["replay", file.to_str().unwrap(), "--verify"]);
    assert!(ok, "{stdout}{stderr}");
    assert!(
        stdout.contains("12 steps") && stdout.contains("verify: OK"),
        "{stdout}"
    );
    std::fs::remove_dir_all(dir).unwrap();
}
