//! Coverage by rasterized sample points: a lone disc's area, unreachable points dropped, finishing.

mod common;

use tender_world::{EnergyMode, World};

#[test]
fn a_lone_disc_covers_its_area_within_raster_error() {
    let text = common::square("[[20.0, 20.0, 0.0]]", "[]", "", "");
    let world = World::new(common::load(&text), EnergyMode::Hard);
    let area = world.covered_count() as f32 * world.map().point_area;
    let exact = std::f32::consts::PI * 2.0 * 2.0;
    // Raster error is about one cell of perimeter: 2 * pi * r * res = 3.1 m2 at most; far less on average.
    assert!(
        (area - exact).abs() < 0.5,
        "covered {area} m2 vs pi r^2 = {exact}"
    );
    assert_eq!(
        world.coverage(),
        world.covered_count() as f64 / world.map().coverable_count as f64
    );
}

#[test]
fn points_in_a_slot_too_narrow_for_a_worker_are_dropped() {
    // A 0.5 m wide, 10 m deep slot at the top of a 20 x 20 square; worker bodies are 0.7 m across.
    let text = r#"
name = "slot"
[area]
outer = [[0.0, 0.0], [20.0, 0.0], [20.0, 20.0], [10.25, 20.0], [10.25, 30.0], [9.75, 30.0], [9.75, 20.0], [0.0, 20.0]]
[workers]
count = 1
start = [[5.0, 5.0, 0.0]]
cover_radius = 1.0
discharge_rate = 1.0
charge_rate = 1.0
[stations]
count = 0
start = []
"#;
    let world = World::new(common::load(text), EnergyMode::Hard);
    let map = world.map();
    let dropped_area = map.dropped_count as f32 * map.point_area;
    // Only the slot's first ~1 m (within cover radius of the square's top edge) is coverable: about 4.5 of
    // its 5 m2 is dropped.
    assert!(
        dropped_area > 4.0 && dropped_area < 5.0,
        "dropped {dropped_area} m2"
    );
    let total_inside = map.inside.count() as f32 * map.point_area;
    assert!((total_inside - 405.0).abs() < 2.0, "inside {total_inside}");
}

#[test]
fn covering_everything_terminates_with_the_finish_reward() {
    // A 6 x 6 m room the worker's 4 m cover radius reaches from the middle after a short drive.
    let text = r#"
name = "room"
[area]
outer = [[0.0, 0.0], [6.0, 0.0], [6.0, 6.0], [0.0, 6.0]]
[workers]
count = 1
start = [[1.5, 3.0, 0.0]]
cover_radius = 4.0
discharge_rate = 1.0
charge_rate = 1.0
[stations]
count = 0
start = []
[reward]
finish = 7.0
time = -0.5
"#;
    let mut world = World::new(common::load(text), EnergyMode::Hard);
    assert!(!world.terminated());
    let mut last = None;
    for _ in 0..100 {
        let r = world.step(&[[1.0, 0.0]]);
        if r.terminated {
            last = Some(r);
            break;
        }
        assert_eq!(r.parts.finish, 0.0);
        assert_eq!(r.parts.time, -0.5);
    }
    let r = last.expect("room covered");
    assert_eq!(r.parts.finish, 7.0);
    assert_eq!(world.coverage(), 1.0);
    assert_eq!(world.t_finish(), Some(world.steps() as f32 * 0.1));
    // Stepping a finished world changes nothing.
    let again = world.step(&[[1.0, 0.0]]);
    assert!(again.terminated && again.reward == 0.0);
}

#[test]
fn truncates_at_max_steps() {
    let text = common::square("[[20.0, 20.0, 0.0]]", "[]", "", "")
        .replace("max_steps = 1000", "max_steps = 5");
    let mut world = World::new(common::load(&text), EnergyMode::Hard);
    let flags: Vec<bool> = (0..5)
        .map(|_| world.step(&[[0.0, 0.0]]).truncated)
        .collect();
    assert_eq!(flags, [false, false, false, false, true]);
    assert!(!world.terminated());
}

/// Uncovered points counted from the raster, and the coarse uncovered fractions recomputed from it.
fn recount(world: &World) -> (u64, Vec<f32>) {
    let map = world.map();
    let (raster, comm) = (map.raster, map.comm);
    let mut uncovered = 0;
    let mut per_cell = vec![0u32; comm.len()];
    for row in 0..raster.rows {
        for col in 0..raster.cols {
            if world.is_uncovered(col, row) {
                uncovered += 1;
                let (c, r) = comm
                    .cell_of(raster.centre(col, row))
                    .expect("inside the comm grid");
                per_cell[r * comm.cols + c] += 1;
            }
        }
    }
    let fractions = per_cell
        .iter()
        .zip(&map.comm_coverable)
        .map(|(&u, &c)| if c > 0 { u as f32 / c as f32 } else { 0.0 })
        .collect();
    (uncovered, fractions)
}

#[test]
fn an_end_game_start_leaves_only_the_holes_and_keeps_the_counts_exact() {
    let text = common::square("[[5.0, 5.0, 0.0]]", "[]", "", "");
    let mut world = World::new(common::load(&text), EnergyMode::Soft);
    world.reset(3);
    let holes = [
        (glam::Vec2::new(30.0, 30.0), 1.5),
        (glam::Vec2::new(10.0, 32.0), 0.6),
    ];
    world.precover_except(&holes);
    let (uncovered, fractions) = recount(&world);
    assert_eq!(
        uncovered,
        world.map().coverable_count - world.covered_count(),
        "covered_count agrees with the raster"
    );
    // Every uncovered point lies in a hole, and the holes' points are all still uncovered.
    let raster = world.map().raster;
    let mut in_holes = 0;
    for row in 0..raster.rows {
        for col in 0..raster.cols {
            let p = raster.centre(col, row);
            let inside = holes.iter().any(|&(c, r)| p.distance(c) <= r - 0.01);
            if world.map().coverable.get(col, row) && inside {
                in_holes += 1;
                assert!(
                    world.is_uncovered(col, row),
                    "a hole point at {p} was covered"
                );
            }
            if world.is_uncovered(col, row) {
                assert!(
                    holes.iter().any(|&(c, r)| p.distance(c) <= r + 0.01),
                    "{p} is uncovered outside every hole"
                );
            }
        }
    }
    let exact = std::f32::consts::PI * (1.5f32.powi(2) + 0.6f32.powi(2)) / 0.0625;
    assert!(
        (in_holes as f32 - exact).abs() < 0.2 * exact,
        "{in_holes} hole points, about {exact} expected"
    );
    for (got, want) in world.uncovered_fraction_grid().iter().zip(&fractions) {
        assert!((got - want).abs() < 1e-6, "coarse fraction {got} vs {want}");
    }
    assert!(!world.terminated());
    // Pre-covering again with no holes leaves nothing: the episode ends.
    let before = world.covered_count();
    world.precover_except(&[]);
    assert!(world.terminated(), "no holes: nothing is left");
    assert!(world.covered_count() > before);
    assert_eq!(world.coverage(), 1.0);
}
