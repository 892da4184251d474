//! The decision period (held actions, summed rewards, decisions counted), the training-only episode ends
//! and how each bootstraps, the coverage-goal curriculum, and the learned planner's held actions.

use tender_agents::Planner;
use tender_trainer::episodes::{
    EpisodeClock, EpisodeRules, GOAL_WINDOW, GoalCurriculum, step_decision,
};
use tender_trainer::planner::{Acting, LearnedPlanner};
use tender_trainer::poca::{Hyperparameters, Networks, Trainer, bootstrap_value};
use tender_world::{EnergyMode, Scenario, World};

const TINY: &str = include_str!("data/tiny-square.toml");

fn tiny() -> Scenario {
    Scenario::from_toml(TINY, "tiny.toml").unwrap()
}

fn rules(decision_period: u32) -> EpisodeRules {
    EpisodeRules {
        decision_period,
        episode_decisions: 0,
        stall_decisions: 0,
    }
}

#[test]
fn a_decision_holds_the_action_for_k_steps_and_sums_their_rewards() {
    let mut world = World::new(Scenario::load("star").unwrap(), EnergyMode::Soft);
    world.reset(3);
    let mut by_steps = world.clone();
    let actions = [[1.0, 0.3], [0.7, -0.5], [0.5, 0.0]];
    let mut clock = EpisodeClock::default();
    let decision = step_decision(&mut world, &actions, rules(5), 1.0, &mut clock);
    let mut sum = 0.0;
    for _ in 0..5 {
        sum += by_steps.step(&actions).reward;
    }
    assert_eq!(decision.steps, 5);
    assert_eq!(world.steps(), 5);
    assert!(
        (decision.reward - sum).abs() < 1e-6,
        "{} vs {sum}",
        decision.reward
    );
    for body in 0..world.body_count() {
        assert_eq!(world.position(body), by_steps.position(body), "body {body}");
    }
    assert_eq!(clock.decisions, 1);
    assert!(!decision.ended());
}

#[test]
fn a_decision_stops_at_the_end_of_the_episode() {
    let mut scenario = tiny();
    scenario.sim.max_steps = 7;
    let mut world = World::new(scenario, EnergyMode::Soft);
    world.reset(0);
    let actions = [[0.0, 0.0], [0.0, 0.0]];
    let mut clock = EpisodeClock::default();
    let first = step_decision(&mut world, &actions, rules(5), 1.0, &mut clock);
    assert_eq!((first.steps, first.truncated), (5, false));
    let second = step_decision(&mut world, &actions, rules(5), 1.0, &mut clock);
    assert_eq!(second.steps, 2, "only the two steps left before max_steps");
    assert!(second.truncated && !second.terminated);
    assert_eq!(
        clock,
        EpisodeClock::default(),
        "the clock restarts with the episode"
    );
}

#[test]
fn no_new_coverage_cuts_the_episode_as_a_truncation() {
    let mut world = World::new(tiny(), EnergyMode::Soft);
    world.reset(0);
    let still = [[0.0, 0.0], [0.0, 0.0]];
    let rules = EpisodeRules {
        decision_period: 2,
        episode_decisions: 0,
        stall_decisions: 3,
    };
    let mut clock = EpisodeClock::default();
    for i in 0..2 {
        let d = step_decision(&mut world, &still, rules, 1.0, &mut clock);
        assert!(!d.ended(), "decision {i}");
    }
    let d = step_decision(&mut world, &still, rules, 1.0, &mut clock);
    assert!(d.truncated && !d.terminated, "{d:?}");
    // A cut bootstraps on the value of the state where it happened; a success does not.
    assert_eq!(bootstrap_value(true, true, d.truncated, false, 2.5), 2.5);
}

#[test]
fn moving_resets_the_no_progress_count() {
    let mut world = World::new(tiny(), EnergyMode::Soft);
    world.reset(0);
    let rules = EpisodeRules {
        decision_period: 5,
        episode_decisions: 0,
        stall_decisions: 2,
    };
    let mut clock = EpisodeClock::default();
    let forward = [[1.0, 0.0], [0.0, 0.0]];
    for _ in 0..6 {
        let d = step_decision(&mut world, &forward, rules, 1.0, &mut clock);
        assert!(
            !d.ended(),
            "a worker driving into uncovered area is never cut"
        );
        assert_eq!(clock.decisions_without_coverage, 0);
    }
}

#[test]
fn the_decision_cap_cuts_the_episode_as_a_truncation() {
    let mut world = World::new(tiny(), EnergyMode::Soft);
    world.reset(0);
    let rules = EpisodeRules {
        decision_period: 1,
        episode_decisions: 4,
        stall_decisions: 0,
    };
    let mut clock = EpisodeClock::default();
    let forward = [[1.0, 0.2], [0.0, 0.0]];
    let ends: Vec<bool> = (0..4)
        .map(|_| step_decision(&mut world, &forward, rules, 1.0, &mut clock).truncated)
        .collect();
    assert_eq!(ends, [false, false, false, true]);
}

#[test]
fn reaching_the_coverage_goal_is_a_success_with_the_finish_bonus() {
    let scenario = tiny();
    let finish = scenario.reward.finish;
    let mut world = World::new(scenario, EnergyMode::Soft);
    world.reset(0);
    let mut plain = world.clone();
    let goal = world.coverage() + 0.002;
    let forward = [[1.0, 0.0], [0.0, 0.0]];
    let mut clock = EpisodeClock::default();
    let d = step_decision(&mut world, &forward, rules(5), goal, &mut clock);
    let reward: f32 = (0..5).map(|_| plain.step(&forward).reward).sum();
    assert!(world.coverage() >= goal);
    assert!(d.terminated && !d.truncated, "{d:?}");
    assert!((d.reward - (reward + finish)).abs() < 1e-5);
    assert_eq!(
        bootstrap_value(d.terminated, d.terminated, d.truncated, false, 2.5),
        0.0
    );
    // At goal 1.0 the same decision is no success: full coverage is far away.
    let mut world = plain.clone();
    world.reset(0);
    let d = step_decision(
        &mut world,
        &forward,
        rules(5),
        1.0,
        &mut EpisodeClock::default(),
    );
    assert!(!d.ended());
}

#[test]
fn the_goal_curriculum_rises_after_a_window_of_successes() {
    let mut goals = GoalCurriculum::new(&[0.9, 0.97], 0.75, 0);
    assert_eq!(goals.goal(), 0.9);
    for i in 0..GOAL_WINDOW - 1 {
        assert!(
            !goals.record(true),
            "episode {i}: the window is not full yet"
        );
    }
    assert!(goals.record(true));
    assert_eq!(goals.goal(), 0.97);
    // Failures keep it where it is.
    for _ in 0..3 * GOAL_WINDOW {
        assert!(!goals.record(false));
    }
    assert_eq!(goals.goal(), 0.97);
    // A rate just under the threshold does not promote; the last goal is full coverage and stays.
    let mut goals = GoalCurriculum::new(&[0.9], 0.75, 0);
    let successes = (GOAL_WINDOW as f64 * 0.75).ceil() as usize - 1;
    for i in 0..GOAL_WINDOW {
        assert!(!goals.record(i < successes));
    }
    assert_eq!(goals.goal(), 0.9);
    let mut top = GoalCurriculum::new(&[0.9], 0.5, 1);
    assert_eq!(top.goal(), 1.0);
    for _ in 0..2 * GOAL_WINDOW {
        top.record(true);
    }
    assert_eq!((top.goal(), top.level()), (1.0, 1));
}

#[test]
fn the_trainer_counts_decisions_and_steps_the_world_k_times_per_decision() {
    let mut scenario = tiny();
    scenario.sim.max_steps = 100_000;
    let hyper = Hyperparameters {
        envs: 2,
        time_horizon: 8,
        buffer_size: 40,
        batch_size: 16,
        decision_period: 4,
        use_curiosity: false,
        ..Default::default()
    };
    let mut trainer = Trainer::new(&scenario, hyper, Networks::new(1), 0, 2);
    trainer.step();
    // Chunks of 8 decisions x 2 envs x 2 agents = 32 agent decisions; the update runs after 64 > 40.
    assert_eq!(trainer.learner.agent_steps, 64);
    for world in &trainer.rollout.worlds {
        assert_eq!(world.steps(), 16 * 4, "16 decisions of 4 world steps");
    }
}

#[test]
fn the_learned_planner_decides_every_k_steps_and_holds_in_between() {
    let mut world = World::new(Scenario::load("star").unwrap(), EnergyMode::Hard);
    world.reset(0);
    let [worker, station] = Networks::new(4).actors;
    let acting = Acting::of(&Hyperparameters {
        decision_period: 5,
        ..Default::default()
    });
    let mut planner = LearnedPlanner::new([worker, station], acting, "star".into());
    planner.reset(&world);
    let mut fresh = planner.clone();
    let mut actions = vec![[0.0f32; 2]; world.agent_count()];
    let mut fresh_actions = actions.clone();
    planner.act(&world, &mut actions);
    let decided = actions.clone();
    for step in 1..5 {
        world.step(&actions);
        planner.act(&world, &mut actions);
        assert_eq!(actions, decided, "step {step} holds the decision of step 0");
    }
    world.step(&actions);
    planner.act(&world, &mut actions);
    fresh.reset(&world);
    fresh.act(&world, &mut fresh_actions);
    assert_eq!(
        actions, fresh_actions,
        "step 5 is a new decision on the current state"
    );
    assert_ne!(
        actions, decided,
        "the state moved on, and so did the decision"
    );
}
