//! Paper Eq. 1 with docking: discharge away from stations, charge only when exhausted and near, release
//! only when full, and the hard and soft energy modes.

mod common;

use tender_world::{EnergyMode, World};

const DT: f32 = 0.1;

#[test]
fn discharges_away_from_stations_and_not_near_one_while_normal() {
    // Worker 0 far from the station, worker 1 next to it; both start full (p = 1 > p_e = 0.5).
    let text = common::square(
        "[[5.0, 5.0, 0.0], [20.0, 21.0, 0.0]]",
        "[[20.0, 20.0, 0.0]]",
        "",
        "",
    );
    let mut world = World::new(common::load(&text), EnergyMode::Hard);
    for _ in 0..10 {
        world.step(&[[0.0, 0.0]; 3]);
    }
    // 10 steps x 0.1 s x 10 per second = 10 energy lost by both: being near a station does not charge a
    // worker that is not exhausted.
    assert!(
        (world.energy(0) - 90.0).abs() < 1e-3,
        "far worker: {}",
        world.energy(0)
    );
    assert!(
        (world.energy(1) - 90.0).abs() < 1e-3,
        "near worker: {}",
        world.energy(1)
    );
    assert_eq!(world.docked_on(1), None);
}

#[test]
fn exhausted_worker_near_station_docks_charges_and_is_released_only_when_full() {
    let text = common::square("[[20.0, 21.0, 0.0]]", "[[20.0, 20.0, 0.0]]", "", "");
    let mut world = World::new(common::load(&text), EnergyMode::Hard);
    let mut docked_at = None;
    let mut last_docked_energy = 0.0;
    for step in 0..200 {
        world.step(&[[0.0, 0.0]; 2]);
        if world.docked_on(0).is_some() && docked_at.is_none() {
            docked_at = Some(step);
            // It docked on the first step its charge fell below p_e = 0.5.
            assert!(
                world.charge(0) < 0.5,
                "docked at charge {}",
                world.charge(0)
            );
            assert!(world.charge(0) > 0.5 - 10.0 * DT / 100.0 - 1e-4);
        }
        if let Some(at) = docked_at {
            if step > at && world.docked_on(0).is_some() {
                // Still docked means not yet full, and charging at 20 per second.
                assert!(world.energy(0) < 100.0);
                assert!((world.energy(0) - last_docked_energy - 2.0).abs() < 1e-3);
            }
            if world.docked_on(0).is_some() {
                last_docked_energy = world.energy(0);
            } else {
                assert!(
                    (world.energy(0) - 100.0).abs() < 1e-4,
                    "released at {}",
                    world.energy(0)
                );
                // Released on the first step the charge reached full, not before.
                assert!(
                    last_docked_energy + 2.0 >= 100.0 - 1e-3,
                    "released early from {last_docked_energy}"
                );
                assert_eq!(world.recharges(0), 1);
                return;
            }
        }
    }
    panic!("worker never docked and was released (docked at {docked_at:?})");
}

#[test]
fn exhausted_worker_out_of_reach_keeps_discharging() {
    let text = common::square("[[20.0, 22.0, 0.0]]", "[[20.0, 20.0, 0.0]]", "", "");
    let mut world = World::new(common::load(&text), EnergyMode::Hard);
    for _ in 0..80 {
        world.step(&[[0.0, 0.0]; 2]);
    }
    // 2 m > eps = 1.5: never docks, charge keeps falling below p_e.
    assert_eq!(world.docked_on(0), None);
    assert!((world.energy(0) - 20.0).abs() < 1e-3, "{}", world.energy(0));
}

#[test]
fn a_worker_flat_away_from_a_station_is_stranded_and_one_docked_is_not() {
    // Worker 0 2 m from the station (beyond eps = 1.5), worker 1 beside it; 10 per second from 100.
    let text = common::square(
        "[[20.0, 22.0, 0.0], [20.0, 21.0, 0.0]]",
        "[[20.0, 20.0, 0.0]]",
        "",
        "",
    );
    let mut world = World::new(common::load(&text), EnergyMode::Hard);
    for _ in 0..99 {
        world.step(&[[0.0, 0.0]; 3]);
    }
    assert!(world.energy(0) > 0.0);
    assert_eq!(world.stranded_workers(), 0, "one step of charge is left");
    world.step(&[[0.0, 0.0]; 3]);
    assert_eq!(world.energy(0), 0.0);
    assert_eq!(world.docked_on(0), None);
    assert!(world.docked_on(1).is_some() || world.energy(1) > 0.0);
    assert_eq!(world.stranded_workers(), 1);
}

#[test]
fn docked_worker_rides_with_its_station_and_ignores_its_actions() {
    let text = common::square("[[20.0, 21.2, 0.0]]", "[[20.0, 20.0, 0.0]]", "", "");
    let mut world = World::new(common::load(&text), EnergyMode::Hard);
    while world.docked_on(0).is_none() {
        world.step(&[[0.0, 0.0]; 2]);
    }
    let offset = [
        world.position(0)[0] - world.position(1)[0],
        world.position(0)[1] - world.position(1)[1],
    ];
    let station_before = world.position(1);
    // The station drives along +x (heading 0); the worker asks to turn and drive away.
    for _ in 0..5 {
        world.step(&[[1.0, 1.0], [1.0, 0.0]]);
        assert!(world.docked_on(0).is_some());
        let (w, s) = (world.position(0), world.position(1));
        assert!((w[0] - s[0] - offset[0]).abs() < 1e-4 && (w[1] - s[1] - offset[1]).abs() < 1e-4);
    }
    assert!(
        world.position(1)[0] > station_before[0] + 0.5,
        "the station moved"
    );
}

fn drain(mode: EnergyMode) -> World {
    // One worker, no station; 10 energy per second drains 100 in 10 s = 100 steps.
    let text = common::square("[[10.0, 10.0, 0.0]]", "[]", "", "");
    let mut world = World::new(common::load(&text), mode);
    for _ in 0..110 {
        world.step(&[[0.0, 0.0]]);
    }
    world
}

#[test]
fn hard_mode_empty_worker_cannot_move_or_cover() {
    let mut world = drain(EnergyMode::Hard);
    assert_eq!(world.energy(0), 0.0);
    let before = world.position(0);
    let covered = world.covered_count();
    for _ in 0..20 {
        world.step(&[[1.0, 0.0]]);
    }
    assert_eq!(world.position(0), before);
    assert_eq!(world.covered_count(), covered);
    assert_eq!(world.energy(0), 0.0);
}

#[test]
fn soft_mode_charge_goes_negative_worker_moves_without_covering_and_is_penalized() {
    let mut world = drain(EnergyMode::Soft);
    assert!(world.energy(0) < 0.0, "{}", world.energy(0));
    let before = world.position(0);
    let covered = world.covered_count();
    let mut energy_penalty = 0.0;
    for _ in 0..30 {
        let r = world.step(&[[1.0, 0.0]]);
        energy_penalty += r.parts.energy;
        assert_eq!(r.newly_covered, 0);
    }
    assert!(
        world.position(0)[0] > before[0] + 2.0,
        "moved from {before:?} to {:?}",
        world.position(0)
    );
    assert_eq!(world.covered_count(), covered);
    assert!(energy_penalty < 0.0);
}

#[test]
fn energy_penalty_follows_the_truncated_exponential() {
    let text = common::square("[[10.0, 10.0, 0.0]]", "[]", "", "[reward]\nenergy = 1.0\n");
    let mut world = World::new(common::load(&text), EnergyMode::Soft);
    loop {
        let r = world.step(&[[0.0, 0.0]]);
        let p = world.charge(0);
        if p < 0.5 {
            let expected = -(p - 0.5f32).exp().min(1.0);
            assert!(
                (r.parts.energy - expected).abs() < 1e-5,
                "p {p}: {} vs {expected}",
                r.parts.energy
            );
            break;
        }
        assert_eq!(r.parts.energy, 0.0);
    }
}

#[test]
fn dock_reward_is_paid_once_per_docking() {
    let text = common::square(
        "[[20.0, 21.0, 0.0]]",
        "[[20.0, 20.0, 0.0]]",
        "",
        "[reward]\ndock = 3.0\n",
    );
    let mut world = World::new(common::load(&text), EnergyMode::Hard);
    let (mut paid, mut paying_steps) = (0.0, 0);
    for _ in 0..300 {
        let r = world.step(&[[0.0, 0.0]; 2]);
        if r.parts.dock != 0.0 {
            paid += r.parts.dock;
            paying_steps += 1;
        }
    }
    let dockings = world.recharges(0);
    assert!(dockings >= 2, "dockings {dockings}");
    assert_eq!(paying_steps, dockings);
    assert!((paid - 3.0 * dockings as f32).abs() < 1e-4, "paid {paid}");
}

#[test]
fn rendezvous_shaping_pays_the_approach_and_telescopes_to_zero_from_start_to_docking() {
    // The worker starts 15 m from the station in x and y, heading straight at it; it becomes exhausted
    // after 5 s (p_e = 0.5 at 10 per second) and docks when it reaches the station.
    let shaping = 0.2;
    let text = common::square(
        "[[5.0, 5.0, 45.0]]",
        "[[20.0, 20.0, 0.0]]",
        "",
        &format!("[reward]\nrendezvous = {shaping}\n"),
    );
    let mut world = World::new(common::load(&text), EnergyMode::Soft);
    let (mut total, mut exhausted_seen) = (0.0f32, false);
    for _ in 0..400 {
        let r = world.step(&[[1.0, 0.0], [0.0, 0.0]]);
        total += r.parts.rendezvous;
        if world.charge(0) < 0.5 && world.docked_on(0).is_none() {
            let distance = (world.position(0) - world.position(1)).length();
            if !exhausted_seen {
                // The step it became exhausted: the potential fell from 0 to -shaping * distance (the step's
                // move of 0.1 m is paid back at once, hence the tolerance).
                assert!(
                    (r.parts.rendezvous + shaping * distance).abs() < shaping * 0.11,
                    "{} at {distance} m",
                    r.parts.rendezvous
                );
                exhausted_seen = true;
            } else {
                // Driving at the station at 1 m/s for 0.1 s closes 0.1 m.
                assert!(
                    (r.parts.rendezvous - shaping * 0.1).abs() < 1e-3,
                    "{} at {distance} m",
                    r.parts.rendezvous
                );
            }
        }
        if world.docked_on(0).is_some() {
            break;
        }
    }
    assert!(exhausted_seen);
    assert!(world.docked_on(0).is_some(), "never docked");
    // Φ is 0 before exhaustion and after docking: the shaping sums to zero.
    assert!(total.abs() < 1e-3, "total shaping {total}");
}

#[test]
fn without_the_new_terms_no_dock_or_shaping_reward_is_paid() {
    let text = common::square("[[20.0, 21.0, 0.0]]", "[[20.0, 20.0, 0.0]]", "", "");
    let mut world = World::new(common::load(&text), EnergyMode::Hard);
    for _ in 0..300 {
        let r = world.step(&[[0.0, 0.0]; 2]);
        assert_eq!((r.parts.dock, r.parts.rendezvous), (0.0, 0.0));
    }
    assert!(world.recharges(0) >= 2);
}
