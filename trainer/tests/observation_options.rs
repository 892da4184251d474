//! The observation a policy was trained with is the one it acts on: the training rollout and the learned
//! planner both observe with `Hyperparameters::mark_uncovered`.

use tender_agents::Planner;
use tender_trainer::LearnedPlanner;
use tender_trainer::planner::Acting;
use tender_trainer::poca::{Hyperparameters, Networks, Rollout, Team};
use tender_world::{EnergyMode, ObservationOptions, Role, Scenario, World};

/// Two training worlds observing with `options`.
fn observing(options: ObservationOptions) -> Hyperparameters {
    Hyperparameters {
        mark_uncovered: options.mark_uncovered,
        middle_scale: options.middle_scale,
        envs: 2,
        ..Hyperparameters::default()
    }
}

fn marked() -> Hyperparameters {
    observing(ObservationOptions {
        mark_uncovered: true,
        ..ObservationOptions::default()
    })
}

#[test]
fn the_rollout_observes_with_the_option_it_is_given() {
    let scenario = Scenario::load("star").unwrap();
    let hyper = marked();
    let rollout = Rollout::new(&scenario, &hyper, 7);
    let team = Team::of(&scenario);
    let len = team.obs_len(Role::Worker);
    let options = ObservationOptions {
        mark_uncovered: true,
        ..ObservationOptions::default()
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

fn middle() -> Hyperparameters {
    observing(ObservationOptions {
        middle_scale: true,
        ..ObservationOptions::default()
    })
}

#[test]
fn the_rollout_observes_the_middle_scale_in_a_wider_worker_row() {
    let scenario = Scenario::load("star").unwrap();
    let hyper = middle();
    let rollout = Rollout::new(&scenario, &hyper, 7);
    let team = rollout.team;
    assert_eq!(team.observation, hyper.observation_options());
    let paper = Team::of(&scenario);
    let len = team.obs_len(Role::Worker);
    assert_eq!(
        len,
        paper.obs_len(Role::Worker) + tender_world::COMMUNICATION_SIZE.pow(2)
    );
    assert_eq!(
        team.obs_len(Role::Station),
        paper.obs_len(Role::Station),
        "stations see as in the paper"
    );
    assert_eq!(
        rollout.obs[Role::Worker.index()].len(),
        hyper.envs * team.workers * len
    );
    for (e, world) in rollout.worlds.iter().enumerate() {
        for k in 0..team.workers {
            let mut expected = vec![0.0; len];
            world.observe_with(k, hyper.observation_options(), &mut expected);
            let row = &rollout.obs[Role::Worker.index()][(e * team.workers + k) * len..][..len];
            assert_eq!(row, &expected[..], "env {e} worker {k}");
        }
    }
}

#[test]
fn a_policy_given_the_middle_scale_acts_as_before_until_trained() {
    use tender_trainer::checkpoint::{Checkpoint, CheckpointMeta};
    let mut world = World::new(Scenario::load("star").unwrap(), EnergyMode::Hard);
    world.reset(3);
    let act = |actors: [tender_trainer::nets::Actor; 2], hyper: &Hyperparameters| {
        let mut planner = LearnedPlanner::new(actors, Acting::of(hyper), "star".into());
        planner.reset(&world);
        let mut actions = vec![[0.0f32; 2]; world.agent_count()];
        planner.act(&world, &mut actions);
        actions
    };
    let mut nets = Networks::new(5);
    let paper_actions = act(nets.actors.clone(), &Hyperparameters::default());
    let meta = CheckpointMeta {
        scenario: "star".into(),
        stage: 2,
        agent_steps: 10,
        updates: 1,
        seed: 5,
        hyperparameters: Some(Hyperparameters::default()),
        coverage_goal_level: 0,
    };
    let mut checkpoint = Checkpoint::training(&mut nets, meta);
    // The worker's actor, the critic's worker encoder, the worker's curiosity, and the two Adam moments
    // of each.
    assert_eq!(checkpoint.add_middle_scale_channel().unwrap(), 9);
    assert!(
        checkpoint.add_middle_scale_channel().is_err(),
        "a widened file is not widened again"
    );
    assert!(checkpoint.header.acting().observation.middle_scale);
    // The widened file loads into networks for the wider observation, and only into those.
    let mut wide = Networks::observing(9, middle().observation_options());
    checkpoint.load_networks(&mut wide).unwrap();
    assert!(checkpoint.load_networks(&mut Networks::new(9)).is_err());
    // It survives a write and read.
    let bytes = checkpoint.to_bytes();
    let again = Checkpoint::from_bytes(&bytes, std::path::Path::new("widened.tck")).unwrap();
    assert_eq!(again.tensors, checkpoint.tensors);
    let widened_actions = act(wide.actors.clone(), &middle());
    assert_eq!(
        widened_actions, paper_actions,
        "zero weights on the new channel: the same actions"
    );
    // Weights on the new channel change what the workers do.
    let w = &mut wide.actors[0].encoder.communication.conv1.weight.value;
    let n = w.len();
    for v in &mut w[n * 3 / 4..] {
        *v = 0.5;
    }
    assert_ne!(act(wide.actors, &middle()), paper_actions);
}
