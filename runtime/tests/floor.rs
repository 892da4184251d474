//! The transport floor: a ping over the cluster's services with two echo threads answers every step, and
//! the echoes stop at the ping's shutdown state.

use std::time::Duration;

use tender_runtime::floor;
use tender_world::Role;

#[test]
fn the_floor_pings_both_roles_every_step_and_its_echoes_stop_with_it() {
    let cluster = format!("test-floor-{}", std::process::id());
    let (stats, answered) = std::thread::scope(|scope| {
        let echoes: Vec<_> = [Role::Worker, Role::Station]
            .into_iter()
            .map(|role| {
                let cluster = cluster.clone();
                scope.spawn(move || floor::echo(&cluster, role, Duration::from_secs(20)).unwrap())
            })
            .collect();
        let stats = floor::ping(&cluster, 200).unwrap();
        let answered: Vec<u64> = echoes.into_iter().map(|e| e.join().unwrap()).collect();
        (stats, answered)
    });
    assert_eq!(stats.lost, 0, "every step answered by both roles");
    assert_eq!(
        stats.round_trips_us.len(),
        200,
        "the attaching step is left out"
    );
    assert!(
        stats.round_trips_us.windows(2).all(|w| w[0] <= w[1]),
        "sorted"
    );
    assert!(stats.quantile(0.0) > 0.0 && stats.quantile(0.5) <= stats.quantile(0.99));
    // Each echo answered the attaching step and the 200 timed ones, then stopped at the shutdown state
    // (well before its 20-s idle limit: the scope would otherwise take that long).
    assert_eq!(answered, vec![201, 201]);
}
