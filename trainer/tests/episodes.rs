//! The decision period (held actions, summed rewards, decisions counted), the training-only episode ends
//! and how each bootstraps, the coverage-goal curriculum, and the learned planner's held actions.

use std::sync::Arc;
use tender_agents::Planner;

use tender_trainer::episodes::{
    EpisodeClock, EpisodeRules, FrontierShaping, GOAL_WINDOW, GoalCurriculum, step_decision,
};
use tender_trainer::planner::{Acting, LearnedPlanner};
use tender_trainer::poca::{Hyperparameters, Networks, Trainer, bootstrap_value};
use tender_world::{EnergyMode, Frontier, FrontierGraph, Scenario, World};

const TINY: &str = include_str!("data/tiny-square.toml");

fn tiny() -> Scenario {
    Scenario::from_toml(TINY, "tiny.toml").unwrap()
}

fn rules(decision_period: u32) -> EpisodeRules {
    EpisodeRules {
        decision_period,
        episode_decisions: 0,
        stall_decisions: 0,
        endgame_decisions: 0,
        frontier_shaping: 0.0,
        gamma: 0.99,
    }
}

#[test]
fn a_decision_holds_the_action_for_k_steps_and_sums_their_rewards() {
    let mut world = World::new(Scenario::load("star").unwrap(), EnergyMode::Soft);
    world.reset(3);
    let mut by_steps = world.clone();
    let actions = [[1.0, 0.3], [0.7, -0.5], [0.5, 0.0]];
    let mut clock = EpisodeClock::default();
    let decision = step_decision(&mut world, &actions, rules(5), 1.0, &mut clock, None);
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
    let first = step_decision(&mut world, &actions, rules(5), 1.0, &mut clock, None);
    assert_eq!((first.steps, first.truncated), (5, false));
    let second = step_decision(&mut world, &actions, rules(5), 1.0, &mut clock, None);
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
        ..rules(1)
    };
    let mut clock = EpisodeClock::default();
    for i in 0..2 {
        let d = step_decision(&mut world, &still, rules, 1.0, &mut clock, None);
        assert!(!d.ended(), "decision {i}");
    }
    let d = step_decision(&mut world, &still, rules, 1.0, &mut clock, None);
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
        ..rules(1)
    };
    let mut clock = EpisodeClock::default();
    let forward = [[1.0, 0.0], [0.0, 0.0]];
    for _ in 0..6 {
        let d = step_decision(&mut world, &forward, rules, 1.0, &mut clock, None);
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
        ..rules(1)
    };
    let mut clock = EpisodeClock::default();
    let forward = [[1.0, 0.2], [0.0, 0.0]];
    let ends: Vec<bool> = (0..4)
        .map(|_| step_decision(&mut world, &forward, rules, 1.0, &mut clock, None).truncated)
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
    let d = step_decision(&mut world, &forward, rules(5), goal, &mut clock, None);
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
        None,
    );
    assert!(!d.ended());
}

#[test]
fn the_goal_curriculum_rises_after_a_window_of_successes() {
    let mut goals = GoalCurriculum::new(&[0.9, 0.97], 1.0, 0.75, 0);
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
    let mut goals = GoalCurriculum::new(&[0.9], 1.0, 0.75, 0);
    let successes = (GOAL_WINDOW as f64 * 0.75).ceil() as usize - 1;
    for i in 0..GOAL_WINDOW {
        assert!(!goals.record(i < successes));
    }
    assert_eq!(goals.goal(), 0.9);
    let mut top = GoalCurriculum::new(&[0.9], 1.0, 0.5, 1);
    assert_eq!(top.goal(), 1.0);
    for _ in 0..2 * GOAL_WINDOW {
        top.record(true);
    }
    assert_eq!((top.goal(), top.level()), (1.0, 1));
}

#[test]
fn a_success_coverage_below_one_is_the_last_goal_and_stays() {
    // A sweep trained for a mop-up: goals at or above the success coverage are dropped, and every
    // success keeps the goal where it is (full coverage is never appended).
    let mut goals = GoalCurriculum::new(&[0.9, 0.98], 0.95, 0.5, 0);
    assert_eq!(goals.goal(), 0.9);
    for _ in 0..GOAL_WINDOW {
        goals.record(true);
    }
    assert_eq!((goals.goal(), goals.level()), (0.95, 1));
    for _ in 0..4 * GOAL_WINDOW {
        assert!(!goals.record(true));
    }
    assert_eq!(goals.goal(), 0.95);
    let hyper = Hyperparameters {
        success_coverage: 0.98,
        ..Hyperparameters::default()
    };
    assert_eq!(hyper.goal_curriculum(0).goal(), 0.98);
    for bad in [0.0, 1.5, f64::NAN] {
        let hyper = Hyperparameters {
            success_coverage: bad,
            ..Hyperparameters::default()
        };
        assert_eq!(hyper.validate().unwrap_err().0, "success_coverage", "{bad}");
    }
    let goals_above = Hyperparameters {
        coverage_goals: vec![0.99],
        success_coverage: 0.98,
        ..Hyperparameters::default()
    };
    assert_eq!(goals_above.validate().unwrap_err().0, "coverage_goals");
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

fn shaped(decision_period: u32, scale: f32, gamma: f32) -> EpisodeRules {
    EpisodeRules {
        frontier_shaping: scale,
        gamma,
        ..rules(decision_period)
    }
}

/// Σ over the workers of the geodesic distance to the nearest uncovered point, computed afresh.
fn frontier_sum(world: &World) -> f32 {
    let graph = Arc::new(FrontierGraph::build(world.map()));
    Frontier::new(graph).distance_sum(world, &mut Vec::new())
}

#[test]
fn frontier_shaping_adds_gamma_phi_next_minus_phi_and_keeps_the_start_between_decisions() {
    let (scale, gamma) = (0.05, 0.9);
    let mut world = World::new(tiny(), EnergyMode::Soft);
    world.reset(0);
    // Drive off, turn back over covered ground: the distance to the work left changes both ways.
    let mut plain = world.clone();
    let mut shaping = FrontierShaping::for_worlds(world.map(), scale, 1).remove(0);
    assert!(shaping.is_some());
    let (mut clock, mut plain_clock) = (EpisodeClock::default(), EpisodeClock::default());
    let moves = [
        [1.0, 0.0],
        [1.0, 0.0],
        [0.0, 1.0],
        [0.0, 1.0],
        [1.0, 0.0],
        [1.0, 0.0],
    ];
    let mut changed = false;
    for (i, &forward) in moves.iter().enumerate() {
        let actions = [forward, [0.0, 0.0]];
        let before = frontier_sum(&world);
        let d = step_decision(
            &mut world,
            &actions,
            shaped(5, scale, gamma),
            1.0,
            &mut clock,
            shaping.as_mut(),
        );
        let p = step_decision(&mut plain, &actions, rules(5), 1.0, &mut plain_clock, None);
        assert!(!d.ended());
        let after = frontier_sum(&world);
        let expected = scale * (before - gamma * after);
        assert!(
            (d.reward - p.reward - expected).abs() < 1e-5,
            "decision {i}: shaping {} vs {expected} (Φ distances {before} -> {after})",
            d.reward - p.reward
        );
        changed |= (before - after).abs() > 0.05;
    }
    assert!(changed, "the distances moved");
    // With the shaping scale 0 the state is ignored and the reward is the plain one.
    let mut a = plain.clone();
    let mut b = plain.clone();
    let off = step_decision(
        &mut a,
        &[[1.0, 0.0], [0.0, 0.0]],
        rules(5),
        1.0,
        &mut EpisodeClock::default(),
        shaping.as_mut(),
    );
    let none = step_decision(
        &mut b,
        &[[1.0, 0.0], [0.0, 0.0]],
        rules(5),
        1.0,
        &mut EpisodeClock::default(),
        None,
    );
    assert_eq!(off.reward, none.reward);
}

#[test]
fn frontier_shaping_telescopes_with_gamma_one_and_a_success_ends_at_potential_zero() {
    let scale = 0.1;
    let mut world = World::new(tiny(), EnergyMode::Soft);
    world.reset(0);
    let mut plain = world.clone();
    let mut shaping = FrontierShaping::for_worlds(world.map(), scale, 1).remove(0);
    let start = frontier_sum(&world);
    let (mut clock, mut plain_clock) = (EpisodeClock::default(), EpisodeClock::default());
    let mut total = 0.0f32;
    for i in 0..8 {
        let actions = [[1.0, if i % 3 == 2 { 1.0 } else { 0.0 }], [0.0, 0.0]];
        let d = step_decision(
            &mut world,
            &actions,
            shaped(5, scale, 1.0),
            1.0,
            &mut clock,
            shaping.as_mut(),
        );
        let p = step_decision(&mut plain, &actions, rules(5), 1.0, &mut plain_clock, None);
        total += d.reward - p.reward;
    }
    let end = frontier_sum(&world);
    assert!(
        (total - scale * (start - end)).abs() < 1e-4,
        "Σ shaping {total} vs scale (Φ distance start {start} - end {end})"
    );
    // A success (the coverage goal reached) is terminal: Φ(s') = 0, the term is -Φ(s) = scale · distance.
    let goal = world.coverage() + 0.001;
    let before = frontier_sum(&world);
    let d = step_decision(
        &mut world,
        &[[1.0, 0.0], [0.0, 0.0]],
        shaped(5, scale, 0.9),
        goal,
        &mut clock,
        shaping.as_mut(),
    );
    let p = step_decision(
        &mut plain,
        &[[1.0, 0.0], [0.0, 0.0]],
        rules(5),
        goal,
        &mut plain_clock,
        None,
    );
    assert!(d.terminated && p.terminated, "{d:?}");
    assert!(
        (d.reward - p.reward - scale * before).abs() < 1e-5,
        "{} vs {}",
        d.reward - p.reward,
        scale * before
    );
}

#[test]
fn frontier_shaping_out_of_range_is_refused_by_name() {
    for bad in [-0.1, f32::NAN, 11.0] {
        let hyper = Hyperparameters {
            frontier_shaping: bad,
            ..Hyperparameters::default()
        };
        let (field, value, _) = hyper.validate().unwrap_err();
        assert_eq!(field, "frontier_shaping");
        assert_eq!(value, bad.to_string());
    }
}

#[test]
fn a_late_start_is_cut_at_the_endgame_cap_and_a_normal_one_at_the_episode_cap() {
    let rules = EpisodeRules {
        episode_decisions: 6,
        endgame_decisions: 3,
        ..rules(1)
    };
    let still = [[0.0, 0.0], [0.0, 0.0]];
    for (late, cap) in [(true, 3), (false, 6)] {
        let mut world = World::new(tiny(), EnergyMode::Soft);
        world.reset(0);
        let mut clock = EpisodeClock {
            late_start: late,
            ..EpisodeClock::default()
        };
        let ends: Vec<bool> = (0..cap)
            .map(|_| step_decision(&mut world, &still, rules, 1.0, &mut clock, None).truncated)
            .collect();
        assert_eq!(
            ends.iter().filter(|&&e| e).count(),
            1,
            "late {late}: {ends:?}"
        );
        assert!(ends[cap - 1], "late {late}: cut at decision {cap}");
        assert!(!clock.late_start, "the clock is reset at the end");
    }
}
