//! The centralized-PPO ablation's map-wide observation: outside pixels, uncovered area and bodies land
//! where they should.

use tender_trainer::central::{GLOBAL_SIDE, GlobalView};
use tender_world::{EnergyMode, Scenario, World};

#[test]
fn global_image_marks_outside_uncovered_and_bodies() {
    let mut world = World::new(Scenario::load("star").unwrap(), EnergyMode::Hard);
    world.reset(0);
    let view = GlobalView::new(&world);
    let plane = GLOBAL_SIDE * GLOBAL_SIDE;
    let mut image = vec![0.0; 6 * plane];
    let mut vector = vec![0.0; world.agent_count() * 8];
    view.observe(&world, &mut image, &mut vector);
    // The star's corners of the bounding square are outside; its centre is inside and mostly uncovered.
    assert_eq!(image[0], 1.0, "top-left corner is outside");
    let centre = (GLOBAL_SIDE / 2) * GLOBAL_SIDE + GLOBAL_SIDE / 2;
    assert_eq!(image[centre], 0.0, "centre is inside");
    let outside = image[..plane].iter().filter(|&&v| v == 1.0).count();
    let uncovered = image[plane..2 * plane]
        .iter()
        .filter(|&&v| v == 1.0)
        .count();
    assert!(
        outside > plane / 5 && uncovered > plane / 5,
        "outside {outside}, uncovered {uncovered}"
    );
    // Two workers, one station, one interferer (one pixel each unless two share a pixel).
    let count = |c: usize| {
        image[c * plane..(c + 1) * plane]
            .iter()
            .filter(|&&v| v == 1.0)
            .count()
    };
    assert!((1..=2).contains(&count(2)), "workers");
    assert_eq!(count(3), 0, "nobody exhausted at the start");
    assert_eq!(count(4), 1, "station");
    assert_eq!(count(5), 1, "interferer");
    // Zero-range vectors: the charge of a worker at the start is full.
    assert_eq!(vector[6], 1.0);
}
