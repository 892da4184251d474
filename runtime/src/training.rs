//! The ports of distributed training: a learner publishes what it trains and its latest weights and takes
//! trajectory chunks; rollout workers do the reverse. Only shapes and headers are known here (see
//! [`crate::TrajectoryHeader`]); what the numbers mean is the trainer's business, and the tools layer wires
//! the two (`tools/src/distributed/`).

use std::time::Duration;

use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;

use crate::{
    MAX_ROLLOUT_WORKERS, MessageError, PubSub, RuntimeError, TrainingRunHeader, TrajectoryHeader,
    TrajectorySections, WeightsHeader, create_node, ipc, open_training_services,
    open_trajectory_service,
};

type Publisher<P, H> = iceoryx2::port::publisher::Publisher<ipc::Service, P, H>;
type Subscriber<P, H> = iceoryx2::port::subscriber::Subscriber<ipc::Service, P, H>;

/// The learner's side: run and weights publishers, one trajectory subscriber per rollout worker id (taken
/// in turn), and the chunk event.
pub struct LearnerPorts {
    node: Node<ipc::Service>,
    trajectory_services: Vec<PubSub<[f32], TrajectoryHeader>>,
    /// Published once: while it lives, its history gives late rollout workers the run description.
    run: Publisher<[u8], TrainingRunHeader>,
    weights: Publisher<[f32], WeightsHeader>,
    trajectories: Vec<Subscriber<[f32], TrajectoryHeader>>,
    /// The worker id whose chunks are offered first next time (round robin).
    next: usize,
    listener: iceoryx2::port::listener::Listener<ipc::Service>,
    learner_run: u64,
}

impl LearnerPorts {
    /// Opens the learner's ports of `cluster` and publishes the run description `run` (kept as history for
    /// rollout workers that join later). Weights samples hold `weight_floats` floats.
    pub fn open(
        cluster: &str,
        learner_run: u64,
        run: &[u8],
        weight_floats: usize,
    ) -> Result<LearnerPorts, RuntimeError> {
        let node = create_node("tender-learner")?;
        let services = open_training_services(&node, cluster)?;
        if services.run.dynamic_config().number_of_publishers() > 0 {
            return Err(RuntimeError::Cluster(
                cluster.to_string(),
                "another learner is running on this cluster (stop it, or give this one another --cluster)"
                    .into(),
            ));
        }
        let run_publisher = ipc(
            services
                .run
                .publisher_builder()
                .initial_max_slice_len(run.len().max(1))
                .create(),
            "run publisher",
        )?;
        let weights = ipc(
            services
                .weights
                .publisher_builder()
                .initial_max_slice_len(weight_floats.max(1))
                .create(),
            "weights publisher",
        )?;
        let trajectory_services = (0..MAX_ROLLOUT_WORKERS as u32)
            .map(|id| open_trajectory_service(&node, cluster, id))
            .collect::<Result<Vec<_>, _>>()?;
        let trajectories = trajectory_services
            .iter()
            .map(|service| {
                ipc(
                    service.subscriber_builder().create(),
                    "trajectory subscriber",
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        let listener = ipc(services.chunk.listener_builder().create(), "chunk listener")?;
        let mut sample = ipc(run_publisher.loan_slice_uninit(run.len()), "loan run")?;
        *sample.user_header_mut() = TrainingRunHeader::new(learner_run);
        ipc(sample.write_from_slice(run).send(), "send run")?;
        Ok(LearnerPorts {
            node,
            trajectory_services,
            run: run_publisher,
            weights,
            trajectories,
            next: 0,
            listener,
            learner_run,
        })
    }

    /// Publishes weights: `write` fills the sample's `header.floats` floats (the previous weights are
    /// replaced as the history every rollout worker gets). The protocol fields and the learner run are set
    /// here; the rest of `header` (version, agent steps, goal level, shutdown, quota) is the caller's.
    pub fn publish_weights(
        &self,
        header: WeightsHeader,
        write: impl FnOnce(&mut [f32]),
    ) -> Result<(), RuntimeError> {
        let floats = header.floats as usize;
        let mut sample = ipc(self.weights.loan_slice(floats), "loan weights")?;
        *sample.user_header_mut() = WeightsHeader {
            protocol_version: crate::PROTOCOL_VERSION,
            header_size: size_of::<WeightsHeader>() as u32,
            learner_run: self.learner_run,
            ..header
        };
        write(sample.payload_mut());
        ipc(sample.send(), "send weights")?;
        Ok(())
    }

    /// Takes the next chunk, if one waits (the workers' chunks in turn), and hands it to `read` in place
    /// (zero-copy): its header, its sections or why the header or the length is wrong, and its bytes.
    pub fn receive_chunk<R>(
        &mut self,
        read: impl FnOnce(
            &TrajectoryHeader,
            Result<TrajectorySections<&[f32]>, MessageError>,
            usize,
        ) -> R,
    ) -> Result<Option<R>, RuntimeError> {
        for k in 0..self.trajectories.len() {
            let id = (self.next + k) % self.trajectories.len();
            let Some(sample) = ipc(self.trajectories[id].receive(), "receive chunk")? else {
                continue;
            };
            self.next = id + 1;
            let header = *sample.user_header();
            let payload = sample.payload();
            let bytes = size_of_val(payload) + size_of::<TrajectoryHeader>();
            return Ok(Some(read(&header, header.split(payload), bytes)));
        }
        Ok(None)
    }

    /// Waits up to `timeout` for a rollout worker's chunk event. First it hands the run description and
    /// the latest weights to workers that joined since the last publication: iceoryx2 delivers a
    /// publisher's history only when that publisher looks for new subscribers, and a learner waiting for
    /// chunks publishes nothing (without this, a worker started after the learner would wait forever).
    pub fn wait_for_chunk(&self, timeout: Duration) -> Result<(), RuntimeError> {
        self.serve_late_joiners()?;
        ipc(
            self.listener.timed_wait(|_| {}, timeout),
            "wait for a chunk",
        )?;
        Ok(())
    }

    /// Hands the run description and the latest weights to rollout workers that joined since the last
    /// call (iceoryx2 delivers a publisher's history when that publisher looks for new subscribers). Call it
    /// every few milliseconds while the learner is busy, so that a restarted worker does not wait for an
    /// update or an evaluation to end.
    pub fn serve_late_joiners(&self) -> Result<(), RuntimeError> {
        ipc(self.run.update_connections(), "serve late joiners (run)")?;
        ipc(
            self.weights.update_connections(),
            "serve late joiners (weights)",
        )
    }

    /// Rollout worker processes connected now, per worker id (after removing killed ones); more than one
    /// on an id means two workers were given the same `--id`.
    pub fn rollout_workers(&self) -> Vec<usize> {
        let _ = self.node.try_cleanup_dead_nodes();
        self.trajectory_services
            .iter()
            .map(|service| service.dynamic_config().number_of_publishers())
            .collect()
    }
}

/// Newest run description a rollout worker has seen: the learner's run id and the description's bytes.
pub struct RunSample {
    pub learner_run: u64,
    pub description: Vec<u8>,
}

/// A rollout worker's side: run and weights subscribers, the trajectory publisher and the chunk event.
pub struct RolloutPorts {
    node: Node<ipc::Service>,
    trajectory_service: PubSub<[f32], TrajectoryHeader>,
    run: Subscriber<[u8], TrainingRunHeader>,
    weights: Subscriber<[f32], WeightsHeader>,
    trajectories: Publisher<[f32], TrajectoryHeader>,
    notifier: iceoryx2::port::notifier::Notifier<ipc::Service>,
}

/// What [`RolloutPorts::try_send_chunk`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SendOutcome {
    /// The learner has the chunk.
    Delivered,
    /// The learner's buffer for this worker is full: try again shortly.
    Full,
    /// No learner is connected.
    NoLearner,
}

impl RolloutPorts {
    /// Opens a rollout worker's ports of `cluster`. The trajectory publisher's memory grows to the chunks'
    /// size on the first send (the shape is known only once the learner's run description is in).
    pub fn open(cluster: &str, rollout_id: u32) -> Result<RolloutPorts, RuntimeError> {
        let node = create_node(&format!("tender-rollout-{rollout_id}"))?;
        let services = open_training_services(&node, cluster)?;
        let run = ipc(services.run.subscriber_builder().create(), "run subscriber")?;
        let weights = ipc(
            services.weights.subscriber_builder().create(),
            "weights subscriber",
        )?;
        let trajectory_service = open_trajectory_service(&node, cluster, rollout_id)?;
        let trajectories = ipc(
            trajectory_service
                .publisher_builder()
                .initial_max_slice_len(1)
                .allocation_strategy(AllocationStrategy::PowerOfTwo)
                .backpressure_strategy(BackpressureStrategy::DiscardData)
                .max_loaned_samples(1)
                .create(),
            "trajectory publisher",
        )?;
        let notifier = ipc(services.chunk.notifier_builder().create(), "chunk notifier")?;
        Ok(RolloutPorts {
            node,
            trajectory_service,
            run,
            weights,
            trajectories,
            notifier,
        })
    }

    /// The newest run description published since the last call, if any (a header of another protocol
    /// version is an error: the two builds cannot work together).
    pub fn newest_run(&self) -> Result<Option<RunSample>, RuntimeError> {
        let mut newest = None;
        while let Some(sample) = ipc(self.run.receive(), "receive run")? {
            let header = *sample.user_header();
            header
                .check()
                .map_err(|e| RuntimeError::Cluster("training run".into(), e.to_string()))?;
            newest = Some(RunSample {
                learner_run: header.learner_run,
                description: sample.payload().to_vec(),
            });
        }
        Ok(newest)
    }

    /// Hands the newest weights published since the last call to `read`, in place, if any.
    pub fn newest_weights<R>(
        &self,
        read: impl FnOnce(&WeightsHeader, Result<&[f32], MessageError>) -> R,
    ) -> Result<Option<R>, RuntimeError> {
        let mut newest = None;
        while let Some(sample) = ipc(self.weights.receive(), "receive weights")? {
            newest = Some(sample);
        }
        Ok(newest.map(|sample| {
            let header = *sample.user_header();
            let payload = sample.payload();
            read(&header, header.check(payload.len()).map(|_| payload))
        }))
    }

    /// Whether a learner is connected (after removing killed processes' ports).
    pub fn learner_present(&self) -> bool {
        let _ = self.node.try_cleanup_dead_nodes();
        self.trajectory_service
            .dynamic_config()
            .number_of_subscribers()
            > 0
    }

    /// Loans a sample of the header's length, lets `write` fill its sections, and sends it unless the
    /// learner has no room for it (then nothing is sent: the caller keeps its chunk and retries).
    pub fn try_send_chunk(
        &self,
        header: TrajectoryHeader,
        write: impl FnOnce(TrajectorySections<&mut [f32]>),
    ) -> Result<SendOutcome, RuntimeError> {
        if self
            .trajectory_service
            .dynamic_config()
            .number_of_subscribers()
            == 0
        {
            return Ok(SendOutcome::NoLearner);
        }
        let len = header
            .payload_len()
            .map_err(|e| RuntimeError::Cluster("trajectory chunk".into(), e.to_string()))?;
        let mut sample = ipc(self.trajectories.loan_slice(len), "loan chunk")?;
        *sample.user_header_mut() = header;
        let sections = header
            .split_mut(sample.payload_mut())
            .map_err(|e| RuntimeError::Cluster("trajectory chunk".into(), e.to_string()))?;
        write(sections);
        let delivered = ipc(sample.send(), "send chunk")?;
        if delivered == 0 {
            return Ok(SendOutcome::Full);
        }
        ipc(self.notifier.notify(), "notify chunk")?;
        Ok(SendOutcome::Delivered)
    }

    /// Sends `header` with `payload` as they are, well formed or not: for tests of how a learner refuses
    /// damaged chunks (a worker sends with [`RolloutPorts::try_send_chunk`]).
    #[doc(hidden)]
    pub fn send_unchecked(
        &self,
        header: TrajectoryHeader,
        payload: &[f32],
    ) -> Result<SendOutcome, RuntimeError> {
        let mut sample = ipc(self.trajectories.loan_slice(payload.len()), "loan chunk")?;
        *sample.user_header_mut() = header;
        sample.payload_mut().copy_from_slice(payload);
        let delivered = ipc(sample.send(), "send chunk")?;
        ipc(self.notifier.notify(), "notify chunk")?;
        Ok(if delivered == 0 {
            SendOutcome::Full
        } else {
            SendOutcome::Delivered
        })
    }
}
