//! mobile-BCD's lanes reach every free cell: each reachable navigation cell lies within the cover radius of a
//! lane, on every test case.

use tender_agents::MobileBcd;
use tender_agents::nav::NavGrid;
use tender_world::{EnergyMode, Scenario, World};

fn segment_distance(p: [f32; 2], a: [f32; 2], b: [f32; 2]) -> f32 {
    let ab = [b[0] - a[0], b[1] - a[1]];
    let len2 = ab[0] * ab[0] + ab[1] * ab[1];
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let q = [a[0] + ab[0] * t, a[1] + ab[1] * t];
    ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt()
}

#[test]
fn lanes_reach_every_free_cell() {
    for name in ["star", "corridor", "cuhksz-1"] {
        let world = World::new(Scenario::load(name).unwrap(), EnergyMode::Hard);
        let s = world.scenario();
        let nav = NavGrid::new(world.map(), 0.5, s.workers.body_radius, 0.05);
        let mut planner = MobileBcd::default();
        let lanes = planner.lanes(&world, &nav);
        assert!(planner.cells > 0 && !lanes.is_empty());
        let reach = s.workers.cover_radius;
        let mut far = 0;
        let mut total = 0;
        for (cell, &free) in nav.free.iter().enumerate() {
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
