//! The mop-up wrapper (`MopUp`, `--planner P+mop-up`): a worker that stops finding new ground follows
//! greedy's nearest-uncovered rule from then on; workers that keep covering stay with the inner planner.

use tender_agents::mop_up::{MOP_UP_IDLE_SECONDS, MopUp, MopUpRule};
use tender_agents::{Planner, planner_by_name};
use tender_world::{Action, EnergyMode, Scenario, World};

/// A team that never moves: its workers find no new ground after the first step.
struct Parked;

impl Planner for Parked {
    fn name(&self) -> &'static str {
        "parked"
    }
    fn reset(&mut self, _world: &World) {}
    fn act(&mut self, _world: &World, actions: &mut [Action]) {
        actions.fill([0.0, 0.0]);
    }
}

fn world(name: &str) -> World {
    let mut world = World::new(Scenario::load(name).unwrap(), EnergyMode::Hard);
    world.reset(2);
    world
}

#[test]
fn parked_workers_switch_to_the_mop_up_after_the_idle_time_and_cover() {
    let patience = (MOP_UP_IDLE_SECONDS / 0.1).round() as u32;
    let mut parked = Parked;
    let mut wrapped = MopUp::new(Box::new(Parked));
    // Corridor: a charge lasts 940 s, so the parked workers stay free to work (an exhausted worker's
    // idle time does not count).
    let (mut alone, mut world) = (world("corridor"), world("corridor"));
    parked.reset(&alone);
    wrapped.reset(&world);
    let start = world.coverage();
    let mut actions = vec![[0.0, 0.0]; world.agent_count()];
    for step in 1..=patience + 600 {
        parked.act(&alone, &mut actions);
        alone.step(&actions);
        wrapped.act(&world, &mut actions);
        world.step(&actions);
        if step + 2 < patience {
            assert!(
                wrapped.switched().iter().all(|&s| !s),
                "step {step}: switched before the idle time"
            );
        }
    }
    assert!(wrapped.switched().iter().all(|&s| s));
    assert_eq!(alone.coverage(), start, "the parked team covers nothing");
    // 60 s of greedy's mop-up after the switch: three workers' sweep.
    assert!(
        world.coverage() > start + 0.03,
        "{start} -> {}",
        world.coverage()
    );
}

#[test]
fn workers_that_keep_covering_stay_with_the_inner_planner() {
    let mut greedy = planner_by_name("greedy").unwrap();
    let mut wrapped = MopUp::new(planner_by_name("greedy").unwrap());
    let (mut a, mut b) = (world("star"), world("star"));
    greedy.reset(&a);
    wrapped.reset(&b);
    let (mut x, mut y) = (
        vec![[0.0, 0.0]; a.agent_count()],
        vec![[0.0, 0.0]; b.agent_count()],
    );
    for step in 0..600 {
        greedy.act(&a, &mut x);
        wrapped.act(&b, &mut y);
        assert_eq!(x, y, "step {step}");
        a.step(&x);
        b.step(&y);
    }
    assert!(wrapped.switched().iter().all(|&s| !s));
}

#[test]
fn a_rule_asking_for_more_ground_sooner_switches_a_slow_worker_that_the_default_keeps() {
    // In 10 s, a quarter of the default window, the default rule cannot switch greedy's star workers; a
    // rule that asks for more ground than a worker can cover in its window switches every worker
    // once that window has passed.
    let (seconds, area) = (5.0, 1000.0);
    let strict = MopUpRule::parse(&format!(":{seconds}:{area}")).unwrap();
    assert_eq!(
        strict,
        MopUpRule {
            idle_seconds: seconds,
            area
        }
    );
    let mut default = MopUp::new(planner_by_name("greedy").unwrap());
    let mut wrapped = MopUp::with_rule(planner_by_name("greedy").unwrap(), strict);
    let (mut a, mut b) = (world("star"), world("star"));
    default.reset(&a);
    wrapped.reset(&b);
    let mut actions = vec![[0.0, 0.0]; a.agent_count()];
    for _ in 0..100 {
        default.act(&a, &mut actions);
        a.step(&actions);
        wrapped.act(&b, &mut actions);
        b.step(&actions);
    }
    assert!(default.switched().iter().all(|&s| !s));
    assert!(wrapped.switched().iter().all(|&s| s));
}

#[test]
fn a_mop_up_rule_is_two_positive_numbers() {
    assert_eq!(MopUpRule::parse("").unwrap(), MopUpRule::default());
    for bad in [
        ":30", ":30:5:1", "30:5", ":0:5", ":30:-1", ":x:5", ":30:inf", ":30:",
    ] {
        let err = MopUpRule::parse(bad).unwrap_err();
        assert!(err.contains(bad), "{bad}: {err}");
    }
}

/// An open 80 x 20 m yard, two workers side by side in its middle, one station.
const YARD: &str = r#"
name = "yard"
[area]
outer = [[0.0, 0.0], [80.0, 0.0], [80.0, 20.0], [0.0, 20.0]]
[workers]
count = 2
start = [[40.0, 9.0, 0.0], [40.0, 11.0, 0.0]]
cover_radius = 1.5
discharge_rate = 0.01
charge_rate = 25.0
[stations]
count = 1
start = [[40.0, 3.0, 0.0]]
"#;

/// Where the two workers are after 25 s of greedy's rule, with everything covered but a 13-m strip 20 m
/// east of them and a small patch 30 m west, with the mop-up's wider claims or greedy's own (cover radius
/// 1.5 m: the wider claims reach 15 m from a goal).
fn yard_positions(spread: bool) -> [f32; 2] {
    let scenario = Scenario::from_toml(YARD, "yard.toml").unwrap();
    let mut world = World::new(scenario, EnergyMode::Hard);
    world.reset(0);
    let east: Vec<(glam::Vec2, f32)> = (0..6)
        .map(|i| (glam::Vec2::new(60.0 + 2.0 * i as f32, 10.0), 1.5))
        .collect();
    let mut holes = east;
    holes.push((glam::Vec2::new(10.0, 10.0), 1.5));
    world.precover_except(&holes);
    let mut greedy = tender_agents::GreedyPlanner::default();
    greedy.plan_only(tender_world::Role::Worker);
    greedy.spread_claims(&[spread; 2]);
    greedy.reset(&world);
    let mut actions = vec![[0.0, 0.0]; world.agent_count()];
    for _ in 0..250 {
        greedy.act(&world, &mut actions);
        world.step(&actions);
    }
    [world.position(0).x, world.position(1).x]
}

#[test]
fn the_mop_up_sends_two_workers_to_two_patches_not_both_to_the_nearer() {
    // Greedy's own claims (a goal claims only what lies within 1.5 cover radii of it): the strip is
    // longer than that, so both workers head east for it.
    let own = yard_positions(false);
    assert!(
        own.iter().all(|&x| x > 45.0),
        "greedy's own claims: {own:?}"
    );
    // The mop-up's: the strip's far part is nearer the first worker's goal than the second worker, so the
    // second heads west for the patch.
    let spread = yard_positions(true);
    let (west, east) = (spread[0].min(spread[1]), spread[0].max(spread[1]));
    assert!(
        west < 30.0 && east > 50.0,
        "the mop-up's claims: {spread:?}"
    );
}
