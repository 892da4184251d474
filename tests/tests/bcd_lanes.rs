//! mobile-BCD's lanes reach every free cell: each reachable navigation cell lies within the cover radius of a
//! lane, on every test case (column sweeps) and in a generated hall of lanes (a row sweep).

use glam::Vec2;
use tender_agents::MobileBcd;
use tender_agents::nav::NavGrid;
use tender_world::{EnergyMode, Scenario, World};

fn segment_distance(p: Vec2, a: Vec2, b: Vec2) -> f32 {
    let ab = b - a;
    let len2 = ab.length_squared();
    let t = if len2 > 0.0 {
        ((p - a).dot(ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    p.distance(a + ab * t)
}

#[test]
fn lanes_reach_every_free_cell() {
    let hall = tender_world::generate::generate(
        tender_world::generate::Kind::Lanes,
        tender_world::generate::Size::Small,
        4,
    )
    .unwrap();
    let scenarios = ["star", "corridor", "cuhksz-1"]
        .map(|name| Scenario::load(name).unwrap())
        .into_iter()
        .chain([hall]);
    for scenario in scenarios {
        let name = scenario.name.clone();
        let world = World::new(scenario, EnergyMode::Hard);
        let s = world.scenario();
        let nav = NavGrid::new(world.map(), 0.5, s.workers.body_radius, 0.05);
        let mut planner = MobileBcd::default();
        let lanes = planner.lanes(&world, &nav);
        assert!(planner.cells > 0 && !lanes.is_empty());
        let reach = s.workers.cover_radius;
        let mut far = 0;
        let mut total = 0;
        for (cell, &free) in nav.free_cells().iter().enumerate() {
            if !free {
                continue;
            }
            total += 1;
            let p = nav.centre_of(cell);
            let nearest = lanes
                .iter()
                .map(|l| segment_distance(p, l[0], l[1]))
                .fold(f32::INFINITY, f32::min);
            if nearest > reach {
                far += 1;
            }
        }
        assert_eq!(
            far, 0,
            "{name}: {far} of {total} free cells farther than {reach} m from every lane"
        );
    }
}
