//! The built-in greedy planner drives a real scenario to the end, deterministically.

use tender_agents::{Planner, planner_by_name};
use tender_world::{Action, EnergyMode, Scenario, World};

fn episode(name: &str, seed: u64) -> (Option<f32>, f64, u32) {
    let mut world = World::new(Scenario::load(name).unwrap(), EnergyMode::Hard);
    world.reset(seed);
    let mut planner: Box<dyn Planner> = planner_by_name("greedy").unwrap();
    planner.reset(&world);
    let mut actions: Vec<Action> = vec![[0.0, 0.0]; world.agent_count()];
    while !world.terminated() && !world.truncated() {
        planner.act(&world, &mut actions);
        assert!(
            actions
                .iter()
                .flatten()
                .all(|a| a.is_finite() && a.abs() <= 1.0)
        );
        world.step(&actions);
    }
    (world.t_finish(), world.coverage(), world.total_recharges())
}

#[test]
fn greedy_finishes_star_in_hard_energy_mode_with_recharges() {
    let (t_finish, coverage, recharges) = episode("star", 0);
    assert_eq!(coverage, 1.0);
    let t = t_finish.expect("finished");
    assert!(t > 20.0 && t < 600.0, "T_finish {t}");
    // The star's batteries last 50 s of work before p_e: stations must matter.
    assert!(recharges >= 2, "only {recharges} recharges");
}

#[test]
fn greedy_is_deterministic() {
    assert_eq!(episode("star", 2), episode("star", 2));
}

#[test]
fn unknown_planner_is_named() {
    let err = planner_by_name("grredy").err().unwrap();
    assert!(err.contains("grredy") && err.contains("greedy"), "{err}");
}

/// The actions of a whole episode of seed `seed` on `world` (reset to it), planned by `planner` after its
/// reset.
fn actions_of_episode(world: &mut World, planner: &mut dyn Planner, seed: u64) -> Vec<Action> {
    world.reset(seed);
    planner.reset(world);
    let mut actions: Vec<Action> = vec![[0.0, 0.0]; world.agent_count()];
    let mut all = Vec::new();
    while !world.terminated() && !world.truncated() {
        planner.act(world, &mut actions);
        all.extend_from_slice(&actions);
        world.step(&actions);
    }
    all
}

#[test]
fn a_greedy_planner_reset_for_another_episode_plans_as_a_new_one() {
    // It keeps its navigation grids across resets onto the same map: its second episode must be a fresh
    // planner's, action for action.
    let mut world = World::new(Scenario::load("star").unwrap(), EnergyMode::Hard);
    let mut kept = planner_by_name("greedy").unwrap();
    let first = actions_of_episode(&mut world, kept.as_mut(), 1);
    let second = actions_of_episode(&mut world, kept.as_mut(), 2);
    let mut fresh = planner_by_name("greedy").unwrap();
    let again = actions_of_episode(&mut world, fresh.as_mut(), 2);
    assert!(!first.is_empty());
    let bits = |a: &[Action]| a.iter().flatten().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&second), bits(&again));
}
