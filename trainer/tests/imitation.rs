//! The imitation term (`imitation_expert`): a collected chunk carries the expert's actions on the states
//! the policy visited, and training with the term brings the actors' means towards them, against the same
//! run without it.

use glam::Vec2;
use tender_agents::planner_by_name;
use tender_trainer::expert::{Expert, GREEDY_IN_VIEW};
use tender_trainer::nets::{ACTIONS, ActorCache};
use tender_trainer::poca::{
    Chunk, Hyperparameters, Networks, Rollout, Team, Trainer, collect_chunk,
};
use tender_world::{Action, EnergyMode, Role, Scenario, World};

const TINY: &str = include_str!("data/tiny-square.toml");

fn setup(expert: &str) -> (Scenario, Hyperparameters) {
    let scenario = Scenario::from_toml(TINY, "tiny.toml").expect("tiny scenario is valid");
    let hyper = Hyperparameters {
        envs: 4,
        time_horizon: 32,
        buffer_size: 1000,
        batch_size: 256,
        max_steps: 8_000,
        learning_rate: 1e-3,
        use_curiosity: false,
        imitation_expert: expert.to_string(),
        imitation_strength: 5.0,
        ..Default::default()
    };
    hyper.validate().expect("valid settings");
    (scenario, hyper)
}

#[test]
fn a_chunk_carries_the_experts_actions_on_the_visited_states() {
    let (scenario, hyper) = setup("greedy");
    let team = Team::of(&scenario);
    let slots = team.slots();
    let mut rollout = Rollout::new(&scenario, &hyper, 7);
    // What a fresh greedy planner does on each world's first state: the first row's labels.
    let expected: Vec<Vec<Action>> = rollout
        .worlds
        .iter()
        .map(|world| {
            let mut greedy = planner_by_name("greedy").unwrap();
            greedy.reset(world);
            let mut actions = vec![[0.0; 2]; slots];
            greedy.act(world, &mut actions);
            actions
        })
        .collect();
    let mut chunk = Chunk::default();
    collect_chunk(&mut rollout, &Networks::new(1).actors, &hyper, &mut chunk);
    chunk
        .view()
        .check(team)
        .expect("a labelled chunk is well formed");
    assert_eq!(
        chunk.expert.len(),
        hyper.time_horizon * hyper.envs * slots * ACTIONS
    );
    let mapping = hyper.action_mapping;
    for (e, actions) in expected.iter().enumerate() {
        for (s, action) in actions.iter().enumerate() {
            let at = (e * slots + s) * ACTIONS;
            assert_eq!(
                &chunk.expert[at..at + ACTIONS],
                &[mapping.invert(action[0]), mapping.invert(action[1])],
                "world {e}, slot {s}"
            );
        }
    }
    // The greedy workers drive: their labels are not all zero.
    assert!(chunk.expert.iter().any(|&a| a.abs() > 0.1));
    // Without an expert there are no labels.
    let (_, plain) = setup("");
    let mut rollout = Rollout::new(&scenario, &plain, 7);
    collect_chunk(&mut rollout, &Networks::new(1).actors, &plain, &mut chunk);
    assert!(chunk.expert.is_empty());
}

/// Mean squared distance between the actors' means and greedy's actions on a labelled chunk of states the
/// actors themselves visit.
fn distance_to_greedy(nets: &Networks, scenario: &Scenario) -> f64 {
    let (_, hyper) = setup("greedy");
    let team = Team::of(scenario);
    let mut rollout = Rollout::new(scenario, &hyper, 99);
    let mut chunk = Chunk::default();
    collect_chunk(&mut rollout, &nets.actors, &hyper, &mut chunk);
    let rows = hyper.time_horizon * hyper.envs;
    let (mut sum, mut n) = (0.0f64, 0usize);
    for role in Role::ALL {
        let r = role.index();
        let count = team.count(role);
        let width = count * team.obs_len(role);
        let mut cache = ActorCache::default();
        nets.actors[r].forward(&chunk.obs[r][..rows * width], rows * count, &mut cache);
        for row in 0..rows * count {
            let (i, k) = (row / count, row % count);
            let slot = team.slot(role, k);
            for a in 0..ACTIONS {
                let expert = chunk.expert[(i * team.slots() + slot) * ACTIONS + a];
                let d = (cache.mean.out[row * ACTIONS + a] - expert) as f64;
                sum += d * d;
                n += 1;
            }
        }
    }
    sum / n as f64
}

#[test]
fn training_with_the_term_brings_the_actors_towards_the_expert() {
    let scenario = Scenario::from_toml(TINY, "tiny.toml").unwrap();
    let start = distance_to_greedy(&Networks::new(3), &scenario);
    let mut after = Vec::new();
    for expert in ["greedy", ""] {
        let (_, hyper) = setup(expert);
        let mut trainer = Trainer::new(&scenario, hyper.clone(), Networks::new(3), 0, 5);
        while trainer.learner.agent_steps < hyper.max_steps {
            trainer.step();
        }
        after.push(distance_to_greedy(&trainer.learner.nets, &scenario));
    }
    println!(
        "distance to greedy: start {start:.3}, with imitation {:.3}, without {:.3}",
        after[0], after[1]
    );
    // Measured: 0.535 at the start, 0.282 with the term, 0.563 without.
    assert!(
        after[0] < 0.7 * start && after[0] < 0.7 * after[1],
        "imitation did not pull the actors towards greedy: start {start:.3}, with {:.3}, without {:.3}",
        after[0],
        after[1]
    );
}

/// Labels of one world's state from a fresh expert, `[agent][ACTIONS]`.
fn labels(name: &str, from_coverage: f32, world: &World) -> Vec<f32> {
    let hyper = Hyperparameters::default();
    let mut expert = Expert::new(name, from_coverage).expect("a known expert");
    expert.reset(world);
    let mut out = vec![0.0; world.agent_count() * ACTIONS];
    expert.label(world, hyper.action_mapping, &mut out);
    out
}

#[test]
fn greedy_in_view_labels_a_worker_only_when_its_target_is_in_its_perception_image() {
    let (scenario, _) = setup("");
    let fresh = || {
        let mut world = World::new(scenario.clone(), EnergyMode::Hard);
        world.reset(3);
        world
    };
    let worker = |labels: &[f32]| labels[..ACTIONS].to_vec();
    let station = |labels: &[f32]| labels[ACTIONS..2 * ACTIONS].to_vec();
    // At the start uncovered ground is all around the worker: its label is greedy's action.
    let world = fresh();
    let all = labels("greedy", 0.0, &world);
    let in_view = labels(GREEDY_IN_VIEW, 0.0, &world);
    assert!(all.iter().all(|a| a.is_finite()));
    assert_eq!(in_view, all, "target in view: the same labels as greedy's");
    // Only a hole in the far corner left: greedy heads there, 11 m ahead and to the left of a worker at
    // (1, 1) facing +x, beyond the perception image's 5 m: no label for the worker; the station keeps its.
    let mut world = fresh();
    world.precover_except(&[(Vec2::new(11.0, 11.0), 0.6)]);
    world.place_agent(0, Vec2::new(1.0, 1.0), 0.0);
    let far = labels(GREEDY_IN_VIEW, 0.0, &world);
    assert!(worker(&far).iter().all(|a| a.is_nan()), "{far:?}");
    assert!(station(&far).iter().all(|a| a.is_finite()), "{far:?}");
    assert!(labels("greedy", 0.0, &world).iter().all(|a| a.is_finite()));
    // The same hole 3 m away (beside the station at (9, 9)): labelled.
    world.place_agent(0, Vec2::new(8.0, 10.0), 0.0);
    let near = labels(GREEDY_IN_VIEW, 0.0, &world);
    assert!(near.iter().all(|a| a.is_finite()), "{near:?}");
    // An exhausted worker heads for a station, which is not uncovered ground in view: no label.
    world.set_charge(0, 0.0);
    let exhausted = labels(GREEDY_IN_VIEW, 0.0, &world);
    assert!(
        worker(&exhausted).iter().all(|a| a.is_nan()),
        "{exhausted:?}"
    );
    // Below `imitation_from_coverage` no agent is labelled, whatever the expert.
    let world = fresh();
    assert!(world.coverage() < 0.5);
    for name in ["greedy", GREEDY_IN_VIEW] {
        assert!(
            labels(name, 0.5, &world).iter().all(|a| a.is_nan()),
            "{name}"
        );
    }
}
