//! Turning a wanted direction into unicycle actions, with a little local avoidance of nearby bodies.

use glam::Vec2;

use tender_world::world::wrap_angle;
use tender_world::{Action, World};

/// Gain from heading error (radians) to the angular action.
const TURN_GAIN: f32 = 2.0;
/// Heading errors above this turn in place.
const TURN_IN_PLACE: f32 = 0.6;
/// How much of a step along a wall also moves away from it (a fraction of the step).
const WALL_SLIDE_AWAY: f32 = 0.2;
/// Extra gap (metres) within which other bodies push the robot away.
const AVOID_GAP: f32 = 0.8;

/// Action steering `body` towards `target`, slowing to stop within `stop_distance` of it, and bending away
/// from bodies closer than [`AVOID_GAP`] (except those in `ignore`).
pub fn steer_to(
    world: &World,
    body: usize,
    target: Vec2,
    stop_distance: f32,
    ignore: &[usize],
) -> Action {
    let p = world.position(body);
    let to = [target[0] - p[0], target[1] - p[1]];
    let dist = (to[0] * to[0] + to[1] * to[1]).sqrt();
    if dist <= stop_distance {
        return [0.0, 0.0];
    }
    let mut dir = [to[0] / dist, to[1] / dist];
    let radius = world.body_radius(body);
    let mut blocked_ahead = false;
    let heading = world.heading(body);
    let facing = [heading.cos(), heading.sin()];
    for other in 0..world.body_count() {
        if other == body || ignore.contains(&other) {
            continue;
        }
        // Workers riding on this station move with it: nothing to avoid.
        let station = body.checked_sub(world.worker_count());
        if other < world.worker_count() && station.is_some() && world.docked_on(other) == station {
            continue;
        }
        let q = world.position(other);
        let rel = [q[0] - p[0], q[1] - p[1]];
        let d = (rel[0] * rel[0] + rel[1] * rel[1]).sqrt().max(1e-4);
        let gap = d - radius - world.body_radius(other);
        if gap < AVOID_GAP {
            let push = (AVOID_GAP - gap) / AVOID_GAP * 1.5;
            dir[0] -= rel[0] / d * push;
            dir[1] -= rel[1] / d * push;
            let ahead = (rel[0] * facing[0] + rel[1] * facing[1]) / d;
            if gap < 0.25 && ahead > 0.5 {
                blocked_ahead = true;
            }
        }
    }
    // The wanted direction runs into a wall (a corner the path grazes): slide along the wall instead, the
    // wanted direction without its part into the wall plus a little away from it. Turning to the blocked
    // direction again would hold the body there for good.
    let step = (world.max_linear_speed(body) * world.scenario().sim.dt).max(0.05);
    let here = Vec2::new(p[0], p[1]);
    let want = Vec2::new(dir[0], dir[1]).normalize_or_zero();
    if !world.map().disc_is_free(here + want * step, radius + 0.01) {
        let away = (here - world.map().walls.nearest_point(here)).normalize_or_zero();
        let slide = want + away * (want.dot(-away).max(0.0) + WALL_SLIDE_AWAY);
        if slide.length_squared() > 1e-6 {
            dir = [slide.x, slide.y];
        }
    }
    let wanted = dir[1].atan2(dir[0]);
    let error = wrap_angle(wanted - heading);
    let a_w = (TURN_GAIN * error).clamp(-1.0, 1.0);
    let mut a_v = if blocked_ahead || error.abs() > TURN_IN_PLACE {
        0.0
    } else {
        let slow = (dist / 1.0).min(1.0);
        error.cos() * slow
    };
    // A wall right ahead: turn in place rather than push against it.
    let step = (a_v * world.max_linear_speed(body) * world.scenario().sim.dt).max(0.05);
    let next = Vec2::new(p[0] + facing[0] * step, p[1] + facing[1] * step);
    if a_v > 0.0 && !world.map().disc_is_free(next, radius + 0.01) {
        a_v = 0.0;
    }
    [a_v, a_w]
}
