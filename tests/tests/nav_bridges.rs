//! Narrow doors on the navigation grid: a 1.2 m door that a 0.35 m body passes but whose band of possible
//! centres (0.4 m) falls between the 0.5 m cells' centres gets bridge cells, the path through it is clear
//! for the body step by step, and every planner covers the room beyond it. On the four test cases the
//! stations' grids and all but one worker cell of star are unchanged (the README's table stands).

use tender_agents::nav::NavGrid;
use tender_agents::route::{NAV_RESOLUTION, WALL_MARGIN};
use tender_agents::{Planner, planner_by_name};
use tender_world::{Action, EnergyMode, Scenario, World};

/// Two 10 x 10 m rooms joined only by a door 1.2 m wide (y 4.4-5.6) in a 0.4 m wall at x = 10; the team
/// starts in the left room.
const TWO_ROOMS: &str = r#"
name = "two-rooms"
[area]
outer = [[0.0, 0.0], [9.8, 0.0], [9.8, 4.4], [10.2, 4.4], [10.2, 0.0], [20.0, 0.0], [20.0, 10.0],
         [10.2, 10.0], [10.2, 5.6], [9.8, 5.6], [9.8, 10.0], [0.0, 10.0]]
[sim]
dt = 0.1
max_steps = 20000
raster_resolution = 0.25
[workers]
count = 1
start = [[2.0, 2.0, 0.0]]
body_radius = 0.35
cover_radius = 2.0
discharge_rate = 0.05
charge_rate = 25.0
energy_capacity = 100.0
exhausted_threshold = 0.25
rendezvous_radius = 1.5
[stations]
count = 1
start = [[2.0, 4.0, 0.0]]
body_radius = 0.3
[observation]
perception_resolution = 0.5
communication_resolution = 1.0
communication_range = 20.0
"#;

fn two_rooms() -> World {
    let scenario = Scenario::from_toml(TWO_ROOMS, "two-rooms.toml").unwrap();
    let mut world = World::new(scenario, EnergyMode::Hard);
    world.reset(0);
    world
}

#[test]
fn a_narrow_door_gets_a_bridge_and_its_path_is_clear_for_the_body() {
    let world = two_rooms();
    let radius = world.scenario().workers.body_radius + WALL_MARGIN;
    let mut nav = NavGrid::new(world.map(), NAV_RESOLUTION, 0.35, WALL_MARGIN);
    assert!(nav.bridge_count() > 0, "the door needs bridge cells");
    let start = nav.nearest_free(glam::Vec2::new(2.0, 2.0)).unwrap();
    let goal = nav.nearest_free(glam::Vec2::new(18.0, 8.0)).unwrap();
    let path = nav
        .search(start, |c| c == goal, usize::MAX)
        .expect("a path into the right room");
    let points: Vec<glam::Vec2> = path.iter().map(|&c| nav.centre_of(c)).collect();
    assert!(
        points.iter().any(|p| (9.8..10.2).contains(&p.x)),
        "the path passes the door: {points:?}"
    );
    for pair in points.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        for i in 0..=20 {
            let q = a + (b - a) * (i as f32 / 20.0);
            assert!(
                world.map().disc_is_free(q, radius - WALL_MARGIN),
                "the body fits all the way from {a} to {b} (at {q})"
            );
        }
    }
}

#[test]
fn every_planner_covers_the_room_beyond_a_narrow_door() {
    for name in ["greedy", "mobile-bcd", "static-mstc", "mobile-mstc"] {
        let mut world = two_rooms();
        let mut planner: Box<dyn Planner> = planner_by_name(name).unwrap();
        planner.reset(&world);
        let mut actions: Vec<Action> = vec![[0.0, 0.0]; world.agent_count()];
        while !world.terminated() && !world.truncated() && planner.give_up(&world).is_none() {
            planner.act(&world, &mut actions);
            world.step(&actions);
        }
        assert_eq!(
            world.coverage(),
            1.0,
            "{name}: covered {:.2}% ({:?})",
            world.coverage() * 100.0,
            planner.give_up(&world)
        );
    }
}

#[test]
fn the_test_cases_grids_are_unchanged_but_for_one_cell_of_star() {
    for name in ["star", "corridor", "cuhksz-1", "cuhksz-2"] {
        let scenario = Scenario::load(name).unwrap();
        let world = World::new(scenario.clone(), EnergyMode::Hard);
        let bridges =
            |r: f32| NavGrid::new(world.map(), NAV_RESOLUTION, r, WALL_MARGIN).bridge_count();
        let expected = if name == "star" { 1 } else { 0 };
        assert_eq!(
            bridges(scenario.workers.body_radius),
            expected,
            "{name} workers"
        );
        assert_eq!(bridges(scenario.stations.body_radius), 0, "{name} stations");
    }
}
