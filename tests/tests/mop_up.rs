//! The mop-up wrapper (`MopUp`, `--planner P+mop-up`): a worker that stops finding new ground follows
//! greedy's nearest-uncovered rule from then on; workers that keep covering stay with the inner planner.

use tender_agents::mop_up::{MOP_UP_IDLE_SECONDS, MopUp};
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
