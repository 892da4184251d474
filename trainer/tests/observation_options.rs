//! The observation a policy was trained with is the one it acts on: the training rollout and the learned
//! planner both observe with `Hyperparameters::mark_uncovered`.

use tender_agents::Planner;
use tender_trainer::LearnedPlanner;
use tender_trainer::planner::Acting;
use tender_trainer::poca::{Hyperparameters, Networks, Rollout, Team};
use tender_world::{EnergyMode, ObservationOptions, Role, Scenario, World};

fn marked() -> Hyperparameters {
    Hyperparameters {
        mark_uncovered: true,
        envs: 2,
        ..Hyperparameters::default()
    }
}

#[test]
fn the_rollout_observes_with_the_option_it_is_given() {
    let scenario = Scenario::load("star").unwrap();
    let hyper = marked();
    let rollout = Rollout::new(&scenario, &hyper, 7);
    let team = Team::of(&scenario);
    let len = Team::obs_len(Role::Worker);
    let options = ObservationOptions {
        mark_uncovered: true,
    };
    let mut paper_differs = false;
    for (e, world) in rollout.worlds.iter().enumerate() {
        for k in 0..team.workers {
            let mut expected = vec![0.0; len];
            world.observe_with(k, options, &mut expected);
            let row = &rollout.obs[Role::Worker.index()][(e * team.workers + k) * len..][..len];
            assert_eq!(row, &expected[..], "env {e} worker {k}");
            let mut paper = vec![0.0; len];
            world.observe(k, &mut paper);
            paper_differs |= paper != expected;
        }
    }
    assert!(
        paper_differs,
        "on star at reset the marked image differs from the paper's"
    );
}

#[test]
fn the_learned_planner_acts_on_the_observation_its_checkpoint_records() {
    let mut world = World::new(Scenario::load("star").unwrap(), EnergyMode::Hard);
    world.reset(3);
    let actions_with = |hyper: &Hyperparameters| {
        let [worker, station] = Networks::new(0).actors;
        let mut planner = LearnedPlanner::new([worker, station], Acting::of(hyper), "star".into());
        planner.reset(&world);
        let mut actions = vec![[0.0f32; 2]; world.agent_count()];
        planner.act(&world, &mut actions);
        actions
    };
    let paper = actions_with(&Hyperparameters::default());
    let with_marks = actions_with(&marked());
    let workers = world.worker_count();
    assert_eq!(
        paper[workers..],
        with_marks[workers..],
        "stations see the same either way"
    );
    assert_ne!(
        paper[..workers],
        with_marks[..workers],
        "workers act on the marked image"
    );
}
