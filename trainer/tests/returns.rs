//! λ-returns, the four bootstrap cases, advantages against the baseline, schedules, standardization.

use tender_trainer::nets::STREAMS;
use tender_trainer::poca::*;

#[test]
fn lambda_return_matches_a_hand_computation() {
    let (gamma, lambd) = (0.9f32, 0.5f32);
    let rewards = [1.0, 0.0, 2.0];
    let values = [0.5, 1.0, 1.5];
    let bootstrap = 3.0;
    let mut out = [0.0; 3];
    lambda_returns(&rewards, &values, bootstrap, gamma, lambd, &mut out);
    let g2 = 2.0 + 0.9 * 3.0;
    let g1 = 0.0 + 0.9 * (0.5 * 1.5 + 0.5 * g2);
    let g0 = 1.0 + 0.9 * (0.5 * 1.0 + 0.5 * g1);
    for (a, b) in out.iter().zip([g0, g1, g2]) {
        assert!((a - b).abs() < 1e-6, "{out:?}");
    }
    // λ = 1 is the Monte Carlo return with a bootstrap; λ = 0 is one-step TD.
    lambda_returns(&rewards, &values, bootstrap, gamma, 1.0, &mut out);
    assert!((out[0] - (1.0 + 0.9 * (0.0 + 0.9 * (2.0 + 0.9 * 3.0)))).abs() < 1e-5);
    lambda_returns(&rewards, &values, bootstrap, gamma, 0.0, &mut out);
    assert!((out[0] - (1.0 + 0.9 * 1.0)).abs() < 1e-6);
}

#[test]
fn bootstrap_is_zero_only_for_a_finished_uninterrupted_group() {
    let next = 4.2;
    // The whole group finished the task: no future value.
    assert_eq!(bootstrap_value(true, true, false, false, next), 0.0);
    // A cut at the time horizon: the agent is not done.
    assert_eq!(bootstrap_value(false, false, false, false, next), next);
    // A max-step interrupt: done, but interrupted.
    assert_eq!(bootstrap_value(true, true, true, false, next), next);
    // An individual death while groupmates go on: posthumous credit through the group value.
    assert_eq!(bootstrap_value(true, false, false, false, next), next);
    // Curiosity ignores done and always bootstraps.
    assert_eq!(bootstrap_value(true, true, false, true, next), next);
}

#[test]
fn advantage_subtracts_the_baseline_not_the_value() {
    // Two samples, two streams. Returns and baselines only; the value plays no part.
    let returns = [1.0, 0.5, 2.0, -1.0];
    let baselines = [0.25, 0.5, 1.0, 1.0];
    let mut adv = [0.0; 2];
    compute_advantages(&returns, &baselines, STREAMS, &mut adv);
    assert_eq!(
        adv,
        [
            ((1.0 - 0.25) + (0.5 - 0.5)) / 2.0,
            ((2.0 - 1.0) + (-1.0 - 1.0)) / 2.0
        ]
    );
    // One stream (no curiosity): only the extrinsic columns count.
    compute_advantages(&returns, &baselines, 1, &mut adv);
    assert_eq!(adv, [0.75, 1.0]);
}

#[test]
fn schedules_decay_linearly_to_their_floors() {
    assert_eq!(linear_schedule(0.2, EPSILON_FLOOR, 0, 100), 0.2);
    assert!((linear_schedule(0.2, EPSILON_FLOOR, 50, 100) - 0.15).abs() < 1e-6);
    assert_eq!(linear_schedule(0.2, EPSILON_FLOOR, 100, 100), EPSILON_FLOOR);
    assert_eq!(
        linear_schedule(0.2, EPSILON_FLOOR, 1000, 100),
        EPSILON_FLOOR
    );
    assert_eq!(
        linear_schedule(3e-4, LEARNING_RATE_FLOOR, 100, 100),
        LEARNING_RATE_FLOOR
    );
}

#[test]
fn standardization_gives_zero_mean_unit_std() {
    let mut v = vec![1.0, 2.0, 3.0, 10.0];
    standardize(&mut v);
    let mean: f32 = v.iter().sum::<f32>() / 4.0;
    let var: f32 = v.iter().map(|x| (x - mean) * (x - mean)).sum::<f32>() / 4.0;
    assert!(mean.abs() < 1e-6 && (var - 1.0).abs() < 1e-5);
}
