//! A malformed or wrong-version message is rejected and counted, never used.

use std::time::Duration;

use tender_runtime::server::{self, ServerConfig};
use tender_runtime::{ActionHeader, PROTOCOL_VERSION, create_node, open_services};
use tender_world::{EnergyMode, Scenario};

#[test]
fn wrong_version_and_wrong_shape_actions_are_rejected_and_counted() {
    let cluster = format!("test-protocol-{}", std::process::id());
    let mut scenario = Scenario::load("star").unwrap();
    scenario.sim.max_steps = 60;
    let config = ServerConfig {
        cluster: cluster.clone(),
        scenario,
        mode: EnergyMode::Hard,
        worlds: 1,
        seed: 0,
        episodes: 1,
        action_timeout: Duration::from_millis(3),
        startup_timeout: Duration::from_millis(3),
        max_steps: None,
        publish_observations: true,
        wake_up: Default::default(),
        pipeline: false,
    };
    let node = create_node("tender-protocol-test").unwrap();
    let services = open_services(&node, &cluster).unwrap();
    let publisher = services.actions[0]
        .publisher_builder()
        .initial_max_slice_len(4)
        .create()
        .unwrap();
    let done = std::sync::atomic::AtomicBool::new(false);
    let (stats, episodes) = std::thread::scope(|scope| {
        let handle = scope.spawn(|| {
            let mut episodes = Vec::new();
            let stats = server::run(&config, |e| episodes.push(e.clone())).unwrap();
            done.store(true, std::sync::atomic::Ordering::SeqCst);
            (stats, episodes)
        });
        let mut flip = false;
        while !done.load(std::sync::atomic::Ordering::SeqCst) {
            let mut sample = publisher.loan_slice(4).unwrap();
            *sample.user_header_mut() = ActionHeader {
                // Alternately another protocol version, and a shape that does not fit star's two workers.
                protocol_version: if flip {
                    PROTOCOL_VERSION + 1
                } else {
                    PROTOCOL_VERSION
                },
                header_size: size_of::<ActionHeader>() as u32,
                role: 0,
                worlds: 1,
                agents: if flip { 2 } else { 1 },
                first_world: 0,
                server_step: 1,
            };
            sample.payload_mut().copy_from_slice(&[1.0, 0.0, 1.0, 0.0]);
            sample.send().unwrap();
            flip = !flip;
            std::thread::sleep(Duration::from_micros(500));
        }
        handle.join().unwrap()
    });
    assert!(stats.rejected > 10, "rejected {}", stats.rejected);
    assert_eq!(episodes.len(), 1);
    // No valid action ever arrived: every agent missed every step, and the robots never moved.
    assert!(
        episodes[0]
            .misses
            .iter()
            .all(|&m| m == episodes[0].steps as u64),
        "{:?}",
        episodes[0]
    );
}
