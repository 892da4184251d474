//! The geodesic distance to the nearest uncovered point (`tender_world::frontier`): along a strip, around a
//! wall that the straight line crosses, zero once everything is covered, and the world's sum.

use std::sync::Arc;

use glam::Vec2;
use tender_world::map::RowBits;
use tender_world::{EnergyMode, Frontier, FrontierGraph, Map, Scenario, World};

fn load(text: &str) -> Scenario {
    Scenario::from_toml(text, "test-frontier.toml").unwrap()
}

fn scenario(outer: &str, start: [f32; 2], cover_radius: f32) -> String {
    format!(
        r#"
name = "test-frontier"
[area]
outer = {outer}
[sim]
dt = 0.1
max_steps = 1000
raster_resolution = 0.25
[workers]
count = 1
start = [[{}, {}, 0.0]]
cover_radius = {cover_radius}
discharge_rate = 1.0
charge_rate = 20.0
energy_capacity = 100.0
exhausted_threshold = 0.5
rendezvous_radius = 1.5
[stations]
count = 1
start = [[{}, {}, 0.0]]
[observation]
perception_resolution = 0.5
communication_resolution = 1.0
communication_range = 5.0
"#,
        start[0],
        start[1],
        start[0],
        start[1] + 1.0,
        cover_radius = cover_radius
    )
}

/// Every coverable point covered except those for which `left(p)` holds.
fn covered_except(map: &Map, left: impl Fn(Vec2) -> bool) -> RowBits {
    let mut covered = map.coverable.clone();
    let wpr = covered.words_per_row;
    for row in 0..map.raster.rows {
        for col in 0..map.raster.cols {
            if left(map.raster.centre(col, row)) {
                covered.words[row * wpr + col / 64] &= !(1u64 << (col % 64));
            }
        }
    }
    covered
}

fn distance(map: &Map, covered: &RowBits, from: Vec2) -> f32 {
    let mut frontier = Frontier::new(Arc::new(FrontierGraph::build(map)));
    let mut out = Vec::new();
    frontier.distances(map, covered, &[from], &mut out);
    out[0]
}

#[test]
fn along_a_strip_the_distance_is_the_way_to_the_uncovered_end() {
    let text = scenario(
        "[[0.0, 0.0], [40.0, 0.0], [40.0, 4.0], [0.0, 4.0]]",
        [2.0, 2.0],
        1.0,
    );
    let map = Map::build(&load(&text));
    let covered = covered_except(&map, |p| p.x > 30.0);
    let d = distance(&map, &covered, Vec2::new(2.0, 2.0));
    assert!((d - 28.0).abs() < 1.0, "from x = 2 to x = 30: {d}");
    let d = distance(&map, &covered, Vec2::new(20.0, 1.0));
    assert!((d - 10.0).abs() < 1.0, "from x = 20 to x = 30: {d}");
    let inside = distance(&map, &covered, Vec2::new(35.0, 2.0));
    assert!(inside < 0.75, "in an uncovered cell: {inside}");
    assert_eq!(
        distance(&map, &map.coverable.clone(), Vec2::new(2.0, 2.0)),
        0.0,
        "nothing left"
    );
    assert_eq!(
        distance(&map, &covered, Vec2::new(-5.0, 2.0)),
        f32::INFINITY,
        "outside the grid"
    );
}

#[test]
fn a_wall_between_worker_and_work_is_driven_around() {
    // A 20 x 20 m square with a 2-m wall slot from the bottom edge up to y = 16.
    let outer = "[[0.0, 0.0], [9.0, 0.0], [9.0, 16.0], [11.0, 16.0], [11.0, 0.0], [20.0, 0.0], [20.0, 20.0], [0.0, 20.0]]";
    let map = Map::build(&load(&scenario(outer, [5.0, 2.0], 1.0)));
    let covered = covered_except(&map, |p| p.x > 15.0 && p.y < 4.0);
    let d = distance(&map, &covered, Vec2::new(5.0, 2.0));
    // Straight line: 10 m; around the wall's end (10, 16): 15.8 + 13.9 = 29.7 m.
    assert!((26.0..34.0).contains(&d), "around the wall: {d}");
    let beside = distance(&map, &covered, Vec2::new(12.5, 2.0));
    assert!(
        (1.5..4.0).contains(&beside),
        "on the work's side of the wall: {beside}"
    );
}

#[test]
fn the_worlds_sum_is_each_workers_distance_and_falls_as_a_worker_drives_to_the_work() {
    // A cover radius wider than the strip: what the worker drives over is covered from wall to wall.
    let text = scenario(
        "[[0.0, 0.0], [40.0, 0.0], [40.0, 4.0], [0.0, 4.0]]",
        [2.0, 2.0],
        3.0,
    );
    let mut world = World::new(load(&text), EnergyMode::Hard);
    world.reset(0);
    let mut frontier = Frontier::new(Arc::new(FrontierGraph::build(world.map())));
    let (mut each, mut scratch) = (Vec::new(), Vec::new());
    frontier.worker_distances(&world, &mut each);
    let before = frontier.distance_sum(&world, &mut scratch);
    assert_eq!(each.len(), 1);
    assert_eq!(before, each[0]);
    // Everything beyond the cover disc is uncovered at reset: the nearest uncovered point is within about
    // a cover radius.
    assert!((0.0..3.5).contains(&before), "{before}");
    // Drive along the strip: the worker covers as it goes and stays next to the uncovered part.
    for _ in 0..100 {
        world.step(&[[1.0, 0.0], [0.0, 0.0]]);
    }
    let after = frontier.distance_sum(&world, &mut scratch);
    assert!((0.0..3.5).contains(&after), "{after}");
    // Turn round and drive back over covered ground: the distance grows.
    while world.heading(0).cos() > -0.99 {
        world.step(&[[0.0, 1.0], [0.0, 0.0]]);
    }
    for _ in 0..60 {
        world.step(&[[1.0, 0.0], [0.0, 0.0]]);
    }
    let back = frontier.distance_sum(&world, &mut scratch);
    assert!(
        back > after + 3.0,
        "{back} after driving back, {after} before"
    );
}
