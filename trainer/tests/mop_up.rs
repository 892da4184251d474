//! The mop-up in the training worlds (`Hyperparameters::mop_up_seconds`): it drives a switched worker as
//! the evaluated `+mop-up` planner does, the chunk says which samples it drove, and training episodes
//! that the policy alone would not finish end as successes.

use tender_agents::Planner;
use tender_agents::mop_up::{MopUp, MopUpRule, MopUpTakeover};
use tender_trainer::episodes::{EpisodeClock, EpisodeRules, step_decision_with};
use tender_trainer::poca::{Chunk, Hyperparameters, Networks, collect_chunk};
use tender_trainer::rollout::{EpisodeEnd, Rollout};
use tender_world::{Action, EnergyMode, Scenario, World};

const TINY: &str = include_str!("data/tiny-square.toml");

fn tiny() -> Scenario {
    let mut scenario = Scenario::from_toml(TINY, "tiny.toml").unwrap();
    scenario.sim.max_steps = 20_000;
    scenario
}

/// A rule that switches a worker after one simulated second whatever it covers.
fn eager() -> MopUpRule {
    MopUpRule {
        idle_seconds: 1.0,
        area: 1e6,
    }
}

/// The inner planner of the comparison: every agent turns on the spot.
struct Turning;

impl Planner for Turning {
    fn name(&self) -> &'static str {
        "turning"
    }
    fn reset(&mut self, _world: &World) {}
    fn act(&mut self, _world: &World, actions: &mut [Action]) {
        actions.fill([0.0, 0.6]);
    }
}

#[test]
fn the_training_mop_up_drives_as_the_evaluated_planner_does() {
    let rules = EpisodeRules {
        decision_period: 5,
        episode_decisions: 0,
        stall_decisions: 0,
        endgame_decisions: 0,
        frontier_shaping: 0.0,
        gamma: 0.99,
    };
    let mut trained = World::new(tiny(), EnergyMode::Hard);
    trained.reset(3);
    let mut evaluated = trained.clone();
    let mut takeover = MopUpTakeover::new(eager());
    takeover.reset(&trained);
    let mut planner = MopUp::with_rule(Box::new(Turning), eager());
    planner.reset(&evaluated);
    let mut clock = EpisodeClock::default();
    let mut actions: Vec<Action> = vec![[0.0; 2]; evaluated.agent_count()];
    for _ in 0..40 {
        let mut held = vec![[0.0, 0.6]; trained.agent_count()];
        step_decision_with(
            &mut trained,
            &mut held,
            rules,
            1.0,
            &mut clock,
            None,
            Some(&mut takeover),
        );
        for _ in 0..5 {
            planner.act(&evaluated, &mut actions);
            evaluated.step(&actions);
        }
    }
    assert_eq!(takeover.switched(), planner.switched());
    assert_eq!(takeover.switched(), &[true], "the worker switched");
    for body in 0..trained.agent_count() {
        assert_eq!(
            trained.position(body),
            evaluated.position(body),
            "body {body}"
        );
    }
    assert_eq!(trained.coverage(), evaluated.coverage());
    assert!(
        trained.coverage() > 0.1,
        "greedy drove the worker out: {}, charge {}",
        trained.coverage(),
        trained.charge(0)
    );
}

fn hyper(mop_up_seconds: f32) -> Hyperparameters {
    Hyperparameters {
        envs: 2,
        time_horizon: 64,
        use_curiosity: false,
        mop_up_seconds,
        mop_up_area: 1e6,
        // Greedy leaves 0.17% of the tiny square, whose corners its navigation grid does not reach
        // (`tender run --planner greedy` says so).
        success_coverage: 0.995,
        ..Default::default()
    }
}

#[test]
fn a_chunk_marks_the_mop_ups_samples_and_its_episodes_finish() {
    let scenario = tiny();
    let nets = Networks::new(5);
    let h = hyper(1.0);
    let mut rollout = Rollout::new(&scenario, &h, 7);
    let mut chunk = Chunk::default();
    let slots = 2;
    let mut ends = Vec::new();
    // Greedy covers 99.5% of the tiny square in about 1,000 decisions from the start (its nearest-uncovered
    // targets leave slivers that it comes back for).
    for _ in 0..24 {
        collect_chunk(&mut rollout, &nets.actors, &h, &mut chunk);
        chunk
            .view()
            .check(tender_trainer::team::Team::of(&scenario))
            .unwrap();
        assert_eq!(chunk.acting.len(), 64 * 2 * slots);
        // Slot 0 is the worker, slot 1 the station: only the worker is ever the mop-up's.
        assert!(
            chunk
                .acting
                .iter()
                .skip(1)
                .step_by(slots)
                .all(|&a| a == 1.0)
        );
        assert!(chunk.acting.iter().step_by(slots).any(|&a| a == 0.0));
        for (i, &acting) in chunk.acting.iter().enumerate() {
            if acting == 0.0 {
                let raw = &chunk.actions[i * 2..i * 2 + 2];
                assert!(raw.iter().all(|a| (-1.0..=1.0).contains(a)), "{raw:?}");
            }
        }
        ends.extend(
            chunk
                .episodes
                .chunks_exact(EpisodeEnd::FLOATS)
                .map(EpisodeEnd::from_floats),
        );
        if ends.iter().any(|e| e.success) {
            break;
        }
    }
    assert!(
        ends.iter().any(|e| e.success && e.coverage >= 0.995),
        "greedy finished a training episode: {ends:?}, coverage now {:?}",
        rollout
            .worlds
            .iter()
            .map(|w| w.coverage())
            .collect::<Vec<_>>()
    );
    // Off, no sample is marked.
    let off = hyper(0.0);
    let mut rollout = Rollout::new(&scenario, &off, 7);
    collect_chunk(&mut rollout, &nets.actors, &off, &mut chunk);
    assert!(chunk.acting.is_empty());
}

#[test]
fn the_mop_up_hyperparameters_are_checked_by_name() {
    for (seconds, area, key) in [
        (-1.0, 20.0, "mop_up_seconds"),
        (f32::NAN, 20.0, "mop_up_seconds"),
        (40.0, 0.0, "mop_up_area"),
        (40.0, f32::INFINITY, "mop_up_area"),
    ] {
        let h = Hyperparameters {
            mop_up_seconds: seconds,
            mop_up_area: area,
            ..Default::default()
        };
        assert_eq!(h.validate().unwrap_err().0, key, "{seconds} {area}");
    }
    let on = Hyperparameters {
        mop_up_seconds: 40.0,
        ..Default::default()
    };
    assert_eq!(on.mop_up_rule(), Some(MopUpRule::default()));
    assert_eq!(Hyperparameters::default().mop_up_rule(), None);
}
