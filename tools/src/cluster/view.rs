//! `tender view`: serves a running cluster live to Foxglove over its WebSocket protocol (the `foxglove`
//! crate's server, <https://github.com/foxglove/ws-protocol/blob/main/docs/spec.md>): the channels of a
//! recording (`/map`, `/tf`, `/scene`, `/coverage`, `/metrics`, built by [`crate::scene`]) as the
//! world-server steps. Like `tender record` it only observes the state stream, so it never slows the world;
//! unlike the recorder it does not re-simulate: each frame is the server's own snapshot, and states it falls
//! behind on are skipped.

use std::io::Write as _;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context as _, Result, bail};
use foxglove::schemas::{FrameTransforms, Grid, SceneUpdate};
use foxglove::websocket::Capability;
use foxglove::{
    Channel, ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer,
};

use tender_runtime::observer::StateObserver;
use tender_world::World;

use crate::scene::{self, SceneFrames, time_nanos};

#[derive(clap::Args)]
pub struct ViewArgs {
    /// Cluster to observe.
    #[arg(long)]
    cluster: String,
    /// Address to listen on: the loopback address by default, so only this machine can connect.
    #[arg(long, default_value = "127.0.0.1")]
    host: String,
    /// Port to listen on (Foxglove's default is 8765; 0 takes any free port, printed at the start).
    #[arg(long, default_value_t = 8765)]
    port: u16,
    /// Which world of the batch to show.
    #[arg(long, default_value_t = 0)]
    world: usize,
    /// Steps of the world between frames.
    #[arg(long, default_value_t = 5)]
    frame_every: u32,
    /// Exit after this many seconds without a state.
    #[arg(long, default_value_t = 30.0)]
    idle_exit: f64,
    /// Exit after this many episodes have ended (0: run until the server shuts down or goes idle).
    #[arg(long, default_value_t = 0)]
    episodes: u32,
}

/// The live channels, on a context of their own (no process-wide default context).
struct LiveChannels {
    map: Channel<SceneUpdate>,
    tf: Channel<FrameTransforms>,
    scene: Channel<SceneUpdate>,
    coverage: Channel<Grid>,
    metrics: Arc<RawChannel>,
}

impl LiveChannels {
    fn new(context: &Arc<Context>) -> Result<LiveChannels> {
        let metrics_schema = serde_json::to_vec(&crate::recording::json_schema("tender.Metrics"))?;
        Ok(LiveChannels {
            map: ChannelBuilder::new("/map").context(context).build(),
            tf: ChannelBuilder::new("/tf").context(context).build(),
            scene: ChannelBuilder::new("/scene").context(context).build(),
            coverage: ChannelBuilder::new("/coverage").context(context).build(),
            metrics: ChannelBuilder::new("/metrics")
                .context(context)
                .message_encoding("json")
                .schema(Schema::new("tender.Metrics", "jsonschema", metrics_schema))
                .build_raw()
                .context("cannot create the /metrics channel")?,
        })
    }
}

pub fn run(args: ViewArgs) -> Result<()> {
    let idle = Some(Duration::from_secs_f64(args.idle_exit.max(0.1)));
    let frame_every = u64::from(args.frame_every.max(1));
    let mut observer = StateObserver::attach(&args.cluster, idle)?;
    let context = Context::new();
    let channels = LiveChannels::new(&context)?;
    let server = WebSocketServer::new()
        .name(format!("tender cluster {}", args.cluster))
        .bind(args.host.clone(), args.port)
        .capabilities([Capability::Time])
        .context(&context)
        .start_blocking()
        .with_context(|| format!("cannot serve on {}:{}", args.host, args.port))?;
    println!(
        "serving cluster {} to Foxglove on ws://{}:{} (open connection: Foxglove WebSocket)",
        args.cluster,
        args.host,
        server.port()
    );
    std::io::stdout().flush()?;

    let mut world: Option<World> = None;
    let mut frames: Option<SceneFrames> = None;
    let (mut served, mut skipped, mut episodes) = (0u64, 0u64, 0u32);
    let ended = loop {
        let Some(observed) = observer.next(args.world)? else {
            break "no more states (idle)";
        };
        skipped += observed.missed;
        if observed.shutdown {
            break "server shut down";
        }
        let world =
            world.get_or_insert_with(|| World::new(observer.scenario().clone(), observed.mode));
        // A frame every `frame_every` steps of the world, as in a recording (not of the server: a pipelining
        // server's `server_step` counts both halves of its batch), read before restoring.
        if world
            .snapshot_steps(&observed.snapshot)
            .is_some_and(|steps| !u64::from(steps).is_multiple_of(frame_every))
        {
            continue;
        }
        let before = world.steps();
        world
            .restore_snapshot(&observed.snapshot)
            .map_err(|e| anyhow::anyhow!("cluster {}: {e}", args.cluster))?;
        let frames = match &mut frames {
            Some(frames) if world.steps() >= before => frames,
            Some(frames) => {
                // The server reset the world: a new episode. Clear the old one's trails and bodies.
                episodes += 1;
                if args.episodes > 0 && episodes >= args.episodes {
                    break "episodes done";
                }
                channels
                    .scene
                    .log_with_time(&frames.reset(world), time_nanos(world));
                frames
            }
            None => frames.insert(SceneFrames::new(world, args.frame_every)),
        };
        let nanos = time_nanos(world);
        // The map and the coverage again every few frames, for viewers that connect later.
        if frames.frames().is_multiple_of(scene::COVERAGE_EVERY_FRAMES) {
            channels.map.log_with_time(&scene::map(world), nanos);
            channels
                .coverage
                .log_with_time(&frames.coverage(world), nanos);
        }
        channels.tf.log_with_time(&scene::transforms(world), nanos);
        channels.scene.log_with_time(&frames.frame(world), nanos);
        let metrics = crate::recording::metrics(world, None);
        channels.metrics.log_with_meta(
            &serde_json::to_vec(&metrics)?,
            PartialMetadata {
                log_time: Some(nanos),
            },
        );
        server.broadcast_time(nanos);
        served += 1;
    };
    let clients = server.client_count();
    server.stop().wait_blocking();
    if served == 0 && ended != "server shut down" {
        bail!(
            "cluster {}: no state of world {} arrived within {} s",
            args.cluster,
            args.world,
            args.idle_exit
        );
    }
    println!(
        "view of cluster {} ended ({ended}): {served} frames served, {skipped} states skipped, {episodes} episodes ended, {clients} clients connected at the end, {} rejected samples",
        args.cluster, observer.rejected
    );
    Ok(())
}
