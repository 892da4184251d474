//! A real learning signal on a tiny scenario: after a test-sized budget of MA-POCA updates, the
//! deterministic policy covers clearly more of an open square than the same networks did at the start.

use tender_trainer::planner::{Acting, evaluate_actors};
use tender_trainer::poca::{Hyperparameters, Networks, Trainer};
use tender_world::Scenario;

const TINY: &str = include_str!("data/tiny-square.toml");

fn mean_coverage(nets: &Networks, hyper: &Hyperparameters, scenario: &Scenario) -> f64 {
    let seeds: Vec<u64> = (0..4).collect();
    let outcomes = evaluate_actors(&nets.actors, Acting::of(hyper), scenario, &seeds);
    outcomes.iter().map(|o| o.coverage).sum::<f64>() / outcomes.len() as f64
}

#[test]
fn poca_learns_to_cover_a_tiny_square() {
    let scenario = Scenario::from_toml(TINY, "tiny.toml").expect("tiny scenario is valid");
    let hyper = Hyperparameters {
        envs: 8,
        time_horizon: 32,
        buffer_size: 1000,
        batch_size: 256,
        max_steps: 24_000,
        learning_rate: 1e-3,
        use_curiosity: false,
        ..Default::default()
    };
    let nets = Networks::new(3);
    let before = mean_coverage(&nets, &hyper, &scenario);
    let mut trainer = Trainer::new(&scenario, hyper.clone(), nets, 0, 5);
    while trainer.learner.agent_steps < hyper.max_steps {
        trainer.step();
    }
    let after = mean_coverage(&trainer.learner.nets, &hyper, &scenario);
    println!(
        "coverage before {before:.3}, after {after:.3} ({} agent steps)",
        trainer.learner.agent_steps
    );
    assert!(
        after > before + 0.05 && after > 1.3 * before,
        "no learning: coverage {before:.3} -> {after:.3}"
    );
}
