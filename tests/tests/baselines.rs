//! Every baseline finishes every test case with 100% coverage in hard energy mode with interferers, never
//! strands a worker with an empty battery, and never beats the lower bound.

use tender_agents::planner_by_name;
use tender_world::lower_bound;
use tender_world::{Action, EnergyMode, Scenario, World};

fn finishes(scenario: &str, planner: &str) {
    let mut world = World::new(Scenario::load(scenario).unwrap(), EnergyMode::Hard);
    world.reset(1);
    assert!(world.interferer_count() > 0);
    let mut p = planner_by_name(planner).unwrap();
    p.reset(&world);
    let mut actions: Vec<Action> = vec![[0.0, 0.0]; world.agent_count()];
    while !world.terminated() && !world.truncated() {
        p.act(&world, &mut actions);
        world.step(&actions);
        for w in 0..world.worker_count() {
            assert!(
                world.energy(w) > 0.0 || world.docked_on(w).is_some(),
                "{planner} on {scenario}: worker {w} stranded with an empty battery at step {}",
                world.steps()
            );
        }
    }
    assert_eq!(
        world.coverage(),
        1.0,
        "{planner} on {scenario}: coverage {}",
        world.coverage()
    );
    let t = world.t_finish().expect("finished") as f64;
    let lb = lower_bound(world.scenario(), world.map());
    assert!(
        lb.sweep <= lb.with_recharge && lb.with_recharge <= t,
        "{planner} on {scenario}: T {t} vs {lb:?}"
    );
}

macro_rules! cases {
    ($($name:ident: $scenario:literal, $planner:literal;)*) => {
        $(#[test] fn $name() { finishes($scenario, $planner); })*
    };
}

cases! {
    static_mstc_star: "star", "static-mstc";
    static_mstc_corridor: "corridor", "static-mstc";
    static_mstc_cuhksz_1: "cuhksz-1", "static-mstc";
    static_mstc_cuhksz_2: "cuhksz-2", "static-mstc";
    mobile_mstc_star: "star", "mobile-mstc";
    mobile_mstc_corridor: "corridor", "mobile-mstc";
    mobile_mstc_cuhksz_1: "cuhksz-1", "mobile-mstc";
    mobile_mstc_cuhksz_2: "cuhksz-2", "mobile-mstc";
    mobile_bcd_star: "star", "mobile-bcd";
    mobile_bcd_corridor: "corridor", "mobile-bcd";
    mobile_bcd_cuhksz_1: "cuhksz-1", "mobile-bcd";
    mobile_bcd_cuhksz_2: "cuhksz-2", "mobile-bcd";
}
