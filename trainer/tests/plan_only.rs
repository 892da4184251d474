//! `Planner::plan_only`: an agent process of one role plans only that role, and the actions it writes for
//! its role are exactly those of the whole team's planner, step for step (greedy and the learned planner
//! split their work; the others plan the whole team either way).

use std::path::Path;

use tender_agents::{PLANNER_NAMES, Planner, planner_by_name};
use tender_trainer::planner::LearnedPlanner;
use tender_world::{Action, EnergyMode, Role, Scenario, World};

fn learned() -> Box<dyn Planner> {
    let policy = Path::new(env!("CARGO_MANIFEST_DIR")).join("../policies/star.tck");
    Box::new(LearnedPlanner::from_checkpoint(&policy).expect("the shipped star policy"))
}

fn planner(name: &str) -> Box<dyn Planner> {
    if name == "learned" {
        learned()
    } else {
        planner_by_name(name).unwrap()
    }
}

#[test]
fn each_role_alone_writes_what_the_team_planner_writes_for_it() {
    let names = PLANNER_NAMES.iter().copied().chain(["learned"]);
    for name in names {
        let mut world = World::new(Scenario::load("star").unwrap(), EnergyMode::Hard);
        world.reset(3);
        let mut team = planner(name);
        let mut alone = [planner(name), planner(name)];
        for (planner, role) in alone.iter_mut().zip(Role::ALL) {
            planner.plan_only(role);
        }
        team.reset(&world);
        alone.iter_mut().for_each(|p| p.reset(&world));
        let (m, agents) = (world.worker_count(), world.agent_count());
        let mut actions = vec![[0.0f32; 2]; agents];
        // Filled with a marker, so an entry a role planner leaves alone cannot pass for a written one.
        let mut role_actions: Vec<Vec<Action>> = vec![vec![[9.0; 2]; agents]; 2];
        for step in 0..800 {
            team.act(&world, &mut actions);
            for ((planner, role), out) in alone.iter_mut().zip(Role::ALL).zip(&mut role_actions) {
                planner.act(&world, out);
                let range = if role == Role::Worker {
                    0..m
                } else {
                    m..agents
                };
                for agent in range {
                    assert_eq!(
                        out[agent].map(f32::to_bits),
                        actions[agent].map(f32::to_bits),
                        "{name}, {role:?} alone, agent {agent}, step {step}"
                    );
                }
            }
            world.step(&actions);
            if world.terminated() || world.truncated() {
                break;
            }
        }
        assert!(world.steps() > 100, "{name}: the episode ran");
    }
}
