//! Wait-and-move: a robot whose way is blocked by an interferer stops and waits; with the way clear, it
//! drives.

use glam::Vec2;
use tender_agents::route::Mover;
use tender_world::{EnergyMode, Scenario, World};

fn world(interferer_x: f32) -> World {
    let text = format!(
        r#"
name = "wait"
[area]
outer = [[0.0, 0.0], [40.0, 0.0], [40.0, 40.0], [0.0, 40.0]]
[workers]
count = 1
start = [[10.0, 10.0, 0.0]]
cover_radius = 2.0
discharge_rate = 0.1
charge_rate = 10.0
[stations]
count = 0
start = []
[interferers]
count = 1
start = [[{interferer_x}, 10.0]]
speed = 0.0
"#
    );
    World::new(
        Scenario::from_toml(&text, "wait.toml").unwrap(),
        EnergyMode::Hard,
    )
}

#[test]
fn waits_for_an_interferer_ahead_and_drives_when_clear() {
    let blocked = world(11.2);
    let mut mover = Mover::new(&blocked, 0.35);
    let action = mover.drive(&blocked, 0, Vec2::new(20.0, 10.0), 0.0, &[]);
    assert_eq!(action[0], 0.0, "must wait, got {action:?}");
    assert_eq!(mover.waits, 1);
    // Waiting again is the same wait event.
    mover.drive(&blocked, 0, Vec2::new(20.0, 10.0), 0.0, &[]);
    assert_eq!(mover.waits, 1);

    // An interferer behind the robot does not block it.
    let behind = world(8.8);
    let mut mover = Mover::new(&behind, 0.35);
    let action = mover.drive(&behind, 0, Vec2::new(20.0, 10.0), 0.0, &[]);
    assert!(action[0] > 0.5, "must drive, got {action:?}");
    assert_eq!(mover.waits, 0);
}
