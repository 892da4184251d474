//! A team planned by two planners (`MixedTeam`): workers from one, stations from the other.

use tender_agents::mixed::MixedTeam;
use tender_agents::{Planner, planner_by_name};
use tender_world::{Action, EnergyMode, Scenario, World};

fn run(planner: &mut dyn Planner, steps: u32) -> World {
    run_with_paths(planner, steps).0
}

/// The world after `steps` steps of star seed 4, and how far each agent drove.
fn run_with_paths(planner: &mut dyn Planner, steps: u32) -> (World, Vec<f32>) {
    let mut world = World::new(Scenario::load("star").unwrap(), EnergyMode::Hard);
    world.reset(4);
    planner.reset(&world);
    let mut actions: Vec<Action> = vec![[0.0, 0.0]; world.agent_count()];
    let mut driven = vec![0.0f32; world.agent_count()];
    for _ in 0..steps {
        planner.act(&world, &mut actions);
        let before: Vec<_> = (0..world.agent_count())
            .map(|a| world.position(a))
            .collect();
        world.step(&actions);
        for (a, p) in before.iter().enumerate() {
            driven[a] += world.position(a).distance(*p);
        }
    }
    (world, driven)
}

fn state(world: &World) -> Vec<u8> {
    let mut bytes = vec![0; world.snapshot_len()];
    world.write_snapshot(&mut bytes);
    bytes
}

#[test]
fn greedy_workers_with_greedy_stations_are_the_greedy_team() {
    let mut whole = planner_by_name("greedy").unwrap();
    let mut mixed = MixedTeam::new(
        planner_by_name("greedy").unwrap(),
        planner_by_name("greedy").unwrap(),
    );
    assert_eq!(mixed.label(), "greedy/greedy");
    let (a, b) = (run(whole.as_mut(), 1500), run(&mut mixed, 1500));
    assert!(a.total_recharges() > 0, "the stations must have mattered");
    assert_eq!(state(&a), state(&b));
}

#[test]
fn the_stations_are_the_second_planners() {
    // Greedy workers with static-MSTC*'s stations, which never leave their spots, against the greedy
    // team, whose stations chase exhausted workers: same workers' planner, different stations.
    let mut mixed = MixedTeam::new(
        planner_by_name("greedy").unwrap(),
        planner_by_name("static-mstc").unwrap(),
    );
    let mut greedy = planner_by_name("greedy").unwrap();
    let ((mixed_end, mixed_paths), (_, greedy_paths)) = (
        run_with_paths(&mut mixed, 3000),
        run_with_paths(greedy.as_mut(), 3000),
    );
    let m = mixed_end.worker_count();
    let stations = |paths: &[f32]| paths[m..].iter().sum::<f32>();
    assert!(stations(&greedy_paths) > 20.0, "greedy's stations drive");
    assert!(
        stations(&mixed_paths) < stations(&greedy_paths) / 2.0,
        "static-MSTC*'s stations stay near their spots"
    );
    // ... and the workers are greedy's: they cover.
    assert!(
        mixed_end.coverage() > 0.3,
        "coverage {}",
        mixed_end.coverage()
    );
}
