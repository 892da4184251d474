//! The transport floor: a ping over the cluster's services with two echo threads answers every step, and
//! the echoes stop at the ping's shutdown state.

use std::time::Duration;

use tender_runtime::{WakeUp, floor};
use tender_world::Role;

#[test]
fn the_floor_pings_both_roles_every_step_and_its_echoes_stop_with_it() {
    // Every way of waiting carries every step.
    for wake_up in ["event", "waitset", "spin:50"] {
        round_trips_with(wake_up.parse().unwrap());
    }
}

#[test]
fn wake_up_modes_parse_and_print_back_and_bad_ones_are_named() {
    for text in ["event", "waitset", "spin:1", "spin:100000"] {
        assert_eq!(text.parse::<WakeUp>().unwrap().to_string(), text);
    }
    for bad in ["", "spin", "spin:0", "spin:-3", "spin:100001", "busy"] {
        let e = bad.parse::<WakeUp>().unwrap_err();
        assert!(e.contains(&format!("{bad:?}")), "{e}");
    }
}

fn round_trips_with(wake_up: WakeUp) {
    let cluster = format!(
        "test-floor-{}-{}",
        std::process::id(),
        wake_up.to_string().replace(':', "-")
    );
    let (stats, answered) = std::thread::scope(|scope| {
        let echoes: Vec<_> = [Role::Worker, Role::Station]
            .into_iter()
            .map(|role| {
                let cluster = cluster.clone();
                scope.spawn(move || {
                    floor::echo(&cluster, role, Duration::from_secs(20), wake_up).unwrap()
                })
            })
            .collect();
        let stats = floor::ping(&cluster, 200, wake_up).unwrap();
        let answered: Vec<u64> = echoes.into_iter().map(|e| e.join().unwrap()).collect();
        (stats, answered)
    });
    assert_eq!(
        stats.lost, 0,
        "{wake_up}: every step answered by both roles"
    );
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
    assert_eq!(answered, vec![201, 201], "{wake_up}");
}
