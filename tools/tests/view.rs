//! `tender view` as Foxglove sees it: a WebSocket client speaking Foxglove's protocol (subprotocol
//! `foxglove.sdk.v1`, <https://github.com/foxglove/ws-protocol/blob/main/docs/spec.md>) subscribes to a live
//! star cluster's channels and decodes the protobuf messages with the `foxglove` crate's schemas.

use std::collections::HashMap;
use std::io::{BufRead, BufReader};
use std::time::{Duration, Instant};

use foxglove::Decode;
use foxglove::schemas::{FrameTransforms, SceneUpdate};
use tungstenite::client::IntoClientRequest;
use tungstenite::{Message, stream::MaybeTlsStream};

mod common;
use common::{agents, finish, json, spawn};

#[test]
fn a_live_view_serves_the_cluster_to_a_foxglove_client() {
    serves_a_foxglove_client("view", &[], 5);
}

#[test]
fn a_live_view_of_a_pipelined_cluster_paces_frames_by_the_world() {
    // World 0 is the first half: its samples carry every other `server_step`, all odd, so a view paced by
    // the server's count with an even `--frame-every` never drew a frame.
    serves_a_foxglove_client("view-pipeline", &["--worlds", "2", "--pipeline"], 2);
}

/// A live view of a star cluster (`server_args` added to the world-server's), drawing a frame every
/// `frame_every` steps, seen by a Foxglove WebSocket client.
fn serves_a_foxglove_client(label: &str, server_args: &[&str], frame_every: u64) {
    let name = format!("test-{label}-{}", std::process::id());
    let mut args = vec![
        "world-server",
        "--cluster",
        &name,
        "--scenario",
        "star",
        "--action-timeout",
        "5000",
        "--json",
    ];
    args.extend_from_slice(server_args);
    let server = spawn(&args);
    let frame_every_arg = frame_every.to_string();
    let mut view = spawn(&[
        "view",
        "--cluster",
        &name,
        "--port",
        "0",
        "--idle-exit",
        "30",
        "--frame-every",
        &frame_every_arg,
    ]);
    // The first line names the port it took.
    let mut view_out = BufReader::new(view.stdout.take().unwrap());
    let mut line = String::new();
    view_out.read_line(&mut line).unwrap();
    let port: u16 = line
        .split("ws://")
        .nth(1)
        .and_then(|address| address.split_whitespace().next())
        .and_then(|address| address.rsplit(':').next())
        .and_then(|p| p.parse().ok())
        .unwrap_or_else(|| panic!("no port in {line:?}"));

    let mut request = format!("ws://127.0.0.1:{port}")
        .into_client_request()
        .unwrap();
    request
        .headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    let (mut socket, response) = tungstenite::connect(request).expect("connect to tender view");
    assert_eq!(
        response.headers()["Sec-WebSocket-Protocol"],
        "foxglove.sdk.v1"
    );
    if let MaybeTlsStream::Plain(stream) = socket.get_mut() {
        stream
            .set_read_timeout(Some(Duration::from_millis(200)))
            .unwrap();
    }

    // serverInfo, then the channels' advertisement; subscribe to /scene, /tf and /metrics.
    let mut capabilities = Vec::new();
    let mut topics: HashMap<String, (u64, String, String)> = HashMap::new();
    let deadline = Instant::now() + Duration::from_secs(20);
    while topics.len() < 5 && Instant::now() < deadline {
        let Ok(Message::Text(text)) = socket.read() else {
            continue;
        };
        let message = json(&text);
        match message["op"].as_str() {
            Some("serverInfo") => {
                capabilities = message["capabilities"].as_array().unwrap().clone()
            }
            Some("advertise") => {
                for channel in message["channels"].as_array().unwrap() {
                    topics.insert(
                        channel["topic"].as_str().unwrap().to_string(),
                        (
                            channel["id"].as_u64().unwrap(),
                            channel["schemaName"].as_str().unwrap().to_string(),
                            channel["encoding"].as_str().unwrap().to_string(),
                        ),
                    );
                }
            }
            _ => {}
        }
    }
    assert!(capabilities.iter().any(|c| c == "time"), "{capabilities:?}");
    for (topic, schema, encoding) in [
        ("/map", "foxglove.SceneUpdate", "protobuf"),
        ("/tf", "foxglove.FrameTransforms", "protobuf"),
        ("/scene", "foxglove.SceneUpdate", "protobuf"),
        ("/coverage", "foxglove.Grid", "protobuf"),
        ("/metrics", "tender.Metrics", "json"),
    ] {
        let (_, s, e) = topics
            .get(topic)
            .unwrap_or_else(|| panic!("{topic} not advertised: {topics:?}"));
        assert_eq!((s.as_str(), e.as_str()), (schema, encoding), "{topic}");
    }
    let subscriptions = serde_json::json!({"op": "subscribe", "subscriptions": [
        {"id": 1, "channelId": topics["/scene"].0},
        {"id": 2, "channelId": topics["/tf"].0},
        {"id": 3, "channelId": topics["/metrics"].0},
    ]});
    socket
        .send(Message::Text(subscriptions.to_string().into()))
        .unwrap();
    // Only now do the agents start: the episode is all in front of the client.
    std::thread::sleep(Duration::from_millis(300));
    let agents = agents(&name, "greedy");

    let mut scene_times = Vec::new();
    let mut worker_positions = Vec::new();
    let mut trail_segments = 0;
    let mut transforms = 0;
    let mut coverage = Vec::new();
    let mut clock_messages = 0;
    let deadline = Instant::now() + Duration::from_secs(60);
    while (scene_times.len() < 40 || trail_segments < 5) && Instant::now() < deadline {
        let Ok(Message::Binary(data)) = socket.read() else {
            continue;
        };
        match data[0] {
            // Message data: subscription id (u32), log time (u64), payload.
            1 => {
                let subscription = u32::from_le_bytes(data[1..5].try_into().unwrap());
                let log_time = u64::from_le_bytes(data[5..13].try_into().unwrap());
                let payload = &data[13..];
                match subscription {
                    1 => {
                        let update = SceneUpdate::decode(payload).expect("a SceneUpdate");
                        if update.entities.is_empty() {
                            continue;
                        }
                        scene_times.push(log_time);
                        for entity in &update.entities {
                            if entity.id == "worker_0" {
                                // Drawn in the body's own frame, which `/tf` moves.
                                assert_eq!(entity.frame_id, "worker_0", "{entity:?}");
                                assert!(entity.frame_locked, "{entity:?}");
                                assert_eq!(entity.cylinders.len(), 1, "{entity:?}");
                            }
                            if entity.id.starts_with("worker_0/trail/") {
                                assert!(entity.lifetime.is_some_and(|l| l.sec() > 0), "{entity:?}");
                                assert!(entity.lines[0].points.len() >= 2, "{entity:?}");
                                trail_segments += 1;
                            }
                        }
                    }
                    2 => {
                        let tf = FrameTransforms::decode(payload).expect("FrameTransforms");
                        let worker = tf
                            .transforms
                            .iter()
                            .find(|t| {
                                t.child_frame_id == "worker_0" && t.parent_frame_id == "world"
                            })
                            .unwrap_or_else(|| panic!("no worker_0 in {tf:?}"));
                        let p = worker.translation.unwrap();
                        worker_positions.push((p.x, p.y));
                        transforms += 1;
                    }
                    3 => {
                        let metrics: serde_json::Value = serde_json::from_slice(payload).unwrap();
                        coverage.push(metrics["coverage_percent"].as_f64().unwrap());
                    }
                    other => panic!("a message for subscription {other}"),
                }
            }
            // Time: the simulated clock the view broadcasts.
            2 => clock_messages += 1,
            _ => {}
        }
    }
    drop(socket);
    let (ok, served, stderr) = finish(server, Duration::from_secs(120));
    assert!(ok, "{stderr}");
    for agent in agents {
        finish(agent, Duration::from_secs(30));
    }
    let (ok, _, stderr) = finish(view, Duration::from_secs(60));
    assert!(ok, "{stderr}");
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut view_out, &mut rest).unwrap();

    assert!(
        scene_times.len() >= 40,
        "{} scene updates, {served}",
        scene_times.len()
    );
    assert!(trail_segments >= 5, "{trail_segments} trail segments");
    // The clock follows each frame's messages: the last frames' may still be on their way.
    assert!(
        transforms >= 39 && clock_messages >= 30,
        "{transforms} tf, {clock_messages} clock"
    );
    // Log times are the simulated clock: a frame at every `frame_every`-th step of 0.1 s (a view that fell
    // behind skips states, never sends them out of order).
    let frame_nanos = frame_every * 100_000_000;
    assert!(
        scene_times.iter().all(|t| t % frame_nanos == 0),
        "{scene_times:?}"
    );
    assert!(
        scene_times.windows(2).all(|w| w[1] > w[0]),
        "{scene_times:?}"
    );
    worker_positions.dedup();
    assert!(
        worker_positions.len() > 10,
        "worker_0 hardly moved: {worker_positions:?}"
    );
    assert!(
        coverage.windows(2).all(|w| w[0] <= w[1]) && coverage.last() > coverage.first(),
        "{coverage:?}"
    );
    assert!(
        rest.contains("view of cluster") && rest.contains("server shut down"),
        "{rest}"
    );
}
