//! The reward's optional shapes: the `log` cover reward (same episode total as Eq. 4, more for the last
//! points) and the `deficit` energy penalty (grows as the charge falls, where Eq. 6 shrinks).

mod common;

use tender_world::{CoverReward, EnergyMode, EnergyPenalty, World};

#[test]
fn the_log_cover_reward_pays_the_area_total_and_more_for_the_last_points() {
    let (per_m2, floor, area) = (0.1, 0.001, 300.0);
    // Any partition of 1 -> 0 sums to the same total as the area form.
    let cuts = [1.0, 0.7, 0.31, 0.05, 0.012, 0.0004, 0.0];
    let log: f32 = cuts
        .windows(2)
        .map(|w| CoverReward::Log.reward(per_m2, floor, area, w[0], w[1]))
        .sum();
    let plain: f32 = cuts
        .windows(2)
        .map(|w| CoverReward::Area.reward(per_m2, floor, area, w[0], w[1]))
        .sum();
    assert!((plain - 30.0).abs() < 1e-4, "{plain}");
    assert!((log - plain).abs() < 1e-3, "log {log} vs area {plain}");
    // The last 1% pays far more than its area, the first 10% less.
    let last = CoverReward::Log.reward(per_m2, floor, area, 0.01, 0.0);
    let first = CoverReward::Log.reward(per_m2, floor, area, 1.0, 0.9);
    assert!(last > 10.0 * CoverReward::Area.reward(per_m2, floor, area, 0.01, 0.0));
    assert!(first < CoverReward::Area.reward(per_m2, floor, area, 1.0, 0.9));
    assert!(last > first, "last 1% {last} vs first 10% {first}");
}

#[test]
fn the_world_pays_the_log_cover_reward_step_by_step() {
    let text = common::square(
        "[[5.0, 5.0, 0.0]]",
        "[[30.0, 30.0, 0.0]]",
        "",
        "[reward]\ncover_form = \"log\"\ncover_floor = 0.01\ncover_per_m2 = 0.2\n",
    );
    let scenario = common::load(&text);
    let mut world = World::new(scenario, EnergyMode::Soft);
    world.reset(0);
    let start = 1.0 - world.coverage();
    let mut paid = 0.0f64;
    for i in 0..200 {
        let turn = if i % 50 < 25 { 0.0 } else { 0.6 };
        paid += world.step(&[[1.0, turn], [0.0, 0.0]]).parts.cover as f64;
    }
    let end = 1.0 - world.coverage();
    assert!(end < start, "the worker covered something");
    let area = world.map().point_area as f64 * world.map().coverable_count as f64;
    let expected = CoverReward::Log.reward(0.2, 0.01, area as f32, start, end) as f64;
    assert!(
        (paid - expected).abs() < 1e-3 * expected.abs().max(1.0),
        "paid {paid}, the telescoped sum {expected}"
    );
}

#[test]
fn the_deficit_energy_penalty_grows_as_the_charge_falls() {
    let p_e = 0.25;
    let paper: Vec<f32> = [0.2, 0.0, -0.5]
        .iter()
        .map(|&p| EnergyPenalty::Paper.magnitude(p, p_e))
        .collect();
    let deficit: Vec<f32> = [0.2, 0.0, -0.5, -5.0]
        .iter()
        .map(|&p| EnergyPenalty::Deficit.magnitude(p, p_e))
        .collect();
    assert!(paper[0] > paper[1] && paper[1] > paper[2], "{paper:?}");
    assert!((deficit[0] - 0.2).abs() < 1e-6 && (deficit[1] - 1.0).abs() < 1e-6);
    assert!(
        deficit[2] > deficit[1] && (deficit[3] - 4.0).abs() < 1e-6,
        "{deficit:?}"
    );
}
