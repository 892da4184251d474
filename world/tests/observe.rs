//! Observations: a station placed at a known offset from a rotated ego worker shows at the predicted pixel.

mod common;

use tender_world::observe::channel::{station_perception, worker_communication, worker_perception};
use tender_world::{COMMUNICATION_SIZE, EnergyMode, PERCEPTION_SIZE, World, ZERO_RANGE_LEN};

fn world_with(worker: [f32; 3], station: [f32; 2], tail: &str) -> World {
    let text = common::square(
        &format!("[[{}, {}, {}]]", worker[0], worker[1], worker[2]),
        &format!("[[{}, {}, 0.0]]", station[0], station[1]),
        "",
        tail,
    );
    World::new(common::load(&text), EnergyMode::Hard)
}

fn pixel(obs: &[f32], offset: usize, size: usize, channel: usize, row: usize, col: usize) -> f32 {
    obs[offset + channel * size * size + row * size + col]
}

/// Perception at 0.5 m per pixel, communication at 1 m per pixel.
const TAIL: &str = "[observation]\nperception_resolution = 0.5\ncommunication_resolution = 1.0\ncommunication_range = 30.0\n";

#[test]
fn station_ahead_and_to_the_right_of_a_worker_facing_north() {
    // Facing +y (90 degrees): ahead is +y, right is +x. Station 3 m ahead, 2 m right.
    let world = world_with([10.0, 10.0, 90.0], [12.0, 13.0], TAIL);
    let layout = world.observation_layout(0);
    let mut obs = vec![0.0; layout.len()];
    world.observe(0, &mut obs);
    // Perception: row = 10 - 3 / 0.5 = 4, col = 10 + 2 / 0.5 = 14.
    let p = layout.perception_offset();
    assert_eq!(
        pixel(&obs, p, PERCEPTION_SIZE, worker_perception::STATION, 4, 14),
        1.0
    );
    // Mirror images of that offset must be empty: the rotation and handedness are right.
    assert_eq!(
        pixel(&obs, p, PERCEPTION_SIZE, worker_perception::STATION, 4, 5),
        0.0
    );
    assert_eq!(
        pixel(&obs, p, PERCEPTION_SIZE, worker_perception::STATION, 15, 14),
        0.0
    );
    let station_pixels: f32 = obs[p + worker_perception::STATION * 400..][..400]
        .iter()
        .sum();
    assert!(
        (1.0..=9.0).contains(&station_pixels),
        "footprint of {station_pixels} pixels"
    );
    // Communication: row = 15 - 3 = 12, col = 15 + 2 = 17.
    let c = layout.communication_offset();
    assert_eq!(
        pixel(
            &obs,
            c,
            COMMUNICATION_SIZE,
            worker_communication::STATION,
            12,
            17
        ),
        1.0
    );
    let comm_station: f32 = obs[c + worker_communication::STATION * 900..][..900]
        .iter()
        .sum();
    assert_eq!(comm_station, 1.0);
    // Zero-range vector: position scaled to the 40 m box, heading (cos, sin), full charge.
    assert_eq!(ZERO_RANGE_LEN, 8);
    assert!((obs[0] - 0.25).abs() < 1e-6 && (obs[1] - 0.25).abs() < 1e-6);
    assert!(obs[2].abs() < 1e-6 && (obs[3] - 1.0).abs() < 1e-6);
    assert_eq!(obs[6], 1.0);
}

#[test]
fn the_same_offset_in_the_ego_frame_moves_with_the_heading() {
    // Facing +x (0 degrees): ahead is +x, right is -y. Station 3 m ahead, 2 m right = (13, 8).
    let world = world_with([10.0, 10.0, 0.0], [13.0, 8.0], TAIL);
    let layout = world.observation_layout(0);
    let mut obs = vec![0.0; layout.len()];
    world.observe(0, &mut obs);
    let p = layout.perception_offset();
    assert_eq!(
        pixel(&obs, p, PERCEPTION_SIZE, worker_perception::STATION, 4, 14),
        1.0
    );
}

#[test]
fn walls_uncovered_area_and_communication_range() {
    // Worker 1 m from the west wall, facing north: the wall is on the left, at columns 0..8.
    let tail = "[observation]\nperception_resolution = 0.5\ncommunication_resolution = 1.0\ncommunication_range = 5.0\n";
    let world = world_with([1.0, 20.0, 90.0], [30.0, 20.0], tail);
    let layout = world.observation_layout(0);
    let mut obs = vec![0.0; layout.len()];
    world.observe(0, &mut obs);
    let p = layout.perception_offset();
    // Column 0 is 5 m left of the worker: outside the area.
    assert_eq!(
        pixel(&obs, p, PERCEPTION_SIZE, worker_perception::OBSTACLE, 10, 0),
        1.0
    );
    assert_eq!(
        pixel(
            &obs,
            p,
            PERCEPTION_SIZE,
            worker_perception::OBSTACLE,
            10,
            12
        ),
        0.0
    );
    // Next to the worker is covered (cover radius 2); 4.5 m ahead is not yet.
    assert_eq!(
        pixel(
            &obs,
            p,
            PERCEPTION_SIZE,
            worker_perception::UNCOVERED,
            9,
            11
        ),
        0.0
    );
    assert_eq!(
        pixel(
            &obs,
            p,
            PERCEPTION_SIZE,
            worker_perception::UNCOVERED,
            1,
            11
        ),
        1.0
    );
    // The station, 29 m away, is beyond the 5 m communication range: not in the communication image.
    let c = layout.communication_offset();
    let comm_station: f32 = obs[c + worker_communication::STATION * 900..][..900]
        .iter()
        .sum();
    assert_eq!(comm_station, 0.0);
    // The uncovered fraction far ahead is 1, under the worker below 1.
    assert_eq!(
        pixel(
            &obs,
            c,
            COMMUNICATION_SIZE,
            worker_communication::UNCOVERED,
            2,
            16
        ),
        1.0
    );
    assert!(
        pixel(
            &obs,
            c,
            COMMUNICATION_SIZE,
            worker_communication::UNCOVERED,
            15,
            15
        ) < 1.0
    );
}

/// A station at (10, 10) facing north, worker 0 2 m ahead of it and worker 1 2 m behind.
fn station_between_two_workers() -> World {
    let text = common::square(
        "[[10.0, 12.0, 0.0], [10.0, 8.0, 0.0]]",
        "[[10.0, 10.0, 90.0]]",
        "",
        TAIL,
    );
    World::new(common::load(&text), EnergyMode::Hard)
}

#[test]
fn station_sees_normal_and_exhausted_workers_in_their_channels() {
    let mut world = station_between_two_workers();
    let station = 2;
    let layout = world.observation_layout(station);
    let mut obs = vec![0.0; layout.len()];
    world.observe(station, &mut obs);
    let p = layout.perception_offset();
    // Facing north: worker 0 is 2 m ahead (row 6), worker 1 2 m behind (row 14), both at column 10.
    assert_eq!(
        pixel(
            &obs,
            p,
            PERCEPTION_SIZE,
            station_perception::NORMAL_WORKER,
            6,
            10
        ),
        1.0
    );
    assert_eq!(
        pixel(
            &obs,
            p,
            PERCEPTION_SIZE,
            station_perception::NORMAL_WORKER,
            14,
            10
        ),
        1.0
    );
    // Drain both below p_e = 0.5 (5 s): they turn exhausted. They are 2 m away, beyond eps, so not docked.
    for _ in 0..60 {
        world.step(&[[0.0, 0.0]; 3]);
    }
    assert!(world.is_exhausted(0) && world.docked_on(0).is_none());
    world.observe(station, &mut obs);
    assert_eq!(
        pixel(
            &obs,
            p,
            PERCEPTION_SIZE,
            station_perception::NORMAL_WORKER,
            6,
            10
        ),
        0.0
    );
    assert_eq!(
        pixel(
            &obs,
            p,
            PERCEPTION_SIZE,
            station_perception::EXHAUSTED_WORKER,
            6,
            10
        ),
        1.0
    );
}

#[test]
fn a_station_that_sees_need_sees_each_workers_nearness_to_exhaustion() {
    use tender_world::observe::channel::station_communication;
    // The workers are 4 m apart: separate pixels at 1 m per pixel.
    let mut world = station_between_two_workers();
    let station = 2;
    let layout = world.observation_layout(station);
    let plane = COMMUNICATION_SIZE * COMMUNICATION_SIZE;
    let normal_pixels = |world: &World, sees_need: bool| {
        let mut obs = vec![0.0; layout.len()];
        let options = tender_world::ObservationOptions {
            station_sees_need: sees_need,
            ..Default::default()
        };
        world.observe_with(station, options, &mut obs);
        let start = layout.communication_offset() + station_communication::NORMAL_WORKER * plane;
        let mut lit: Vec<f32> = obs[start..start + plane]
            .iter()
            .copied()
            .filter(|&v| v > 0.0)
            .collect();
        lit.sort_by(f32::total_cmp);
        lit
    };
    let p_e = world.scenario().workers.exhausted_threshold;
    let expected = |world: &World, w: usize| {
        let need = (1.0 - (world.charge(w) - p_e) / (1.0 - p_e)).clamp(0.0, 1.0);
        tender_world::observe::NEED_FLOOR + (1.0 - tender_world::observe::NEED_FLOOR) * need
    };
    // Full: both show the floor; the paper's pixel is 1.
    assert_eq!(
        normal_pixels(&world, true),
        vec![tender_world::observe::NEED_FLOOR; 2]
    );
    assert_eq!(normal_pixels(&world, false), vec![1.0, 1.0]);
    // Three seconds later (both drain at the same rate, standing): the pixels rise with the need.
    for _ in 0..30 {
        world.step(&[[0.0, 0.0]; 3]);
    }
    assert!(!world.is_exhausted(0) && world.charge(0) < 0.8);
    let lit = normal_pixels(&world, true);
    assert_eq!(lit.len(), 2);
    for v in &lit {
        assert!((v - expected(&world, 0)).abs() < 1e-6, "{lit:?}");
    }
    assert!(
        lit[0] > tender_world::observe::NEED_FLOOR + 0.3 && lit[0] < 1.0,
        "{lit:?}"
    );
    assert_eq!(normal_pixels(&world, false), vec![1.0, 1.0]);
}

#[test]
fn global_state_lists_every_body() {
    let world = world_with([10.0, 10.0, 90.0], [12.0, 13.0], TAIL);
    let mut state = vec![0.0; world.global_state_len()];
    world.global_state(&mut state);
    assert_eq!(state.len(), 2 * 11 + 2);
    assert_eq!(&state[8..11], &[1.0, 0.0, 0.0]);
    assert_eq!(&state[19..22], &[0.0, 1.0, 0.0]);
    assert!((state[22] as f64 - world.coverage()).abs() < 1e-6);
}

/// A 40 x 4 m strip, communication at 0.25 m per pixel (the image spans 7.5 m), and a cover radius that
/// covers everything the image shows at reset: what is left lies beyond the image.
fn strip_world(heading_deg: f32) -> World {
    let text = format!(
        r#"
name = "test-strip"
[area]
outer = [[0.0, 0.0], [40.0, 0.0], [40.0, 4.0], [0.0, 4.0]]
[sim]
dt = 0.1
max_steps = 1000
raster_resolution = 0.25
[workers]
count = 1
start = [[2.0, 2.0, {heading_deg}]]
cover_radius = 6.0
discharge_rate = 10.0
charge_rate = 20.0
energy_capacity = 100.0
exhausted_threshold = 0.5
rendezvous_radius = 1.5
[stations]
count = 1
start = [[2.0, 3.0, 0.0]]
[observation]
perception_resolution = 0.5
communication_resolution = 0.25
communication_range = 5.0
"#
    );
    World::new(common::load(&text), EnergyMode::Hard)
}

fn uncovered_plane(world: &World, options: tender_world::ObservationOptions) -> Vec<f32> {
    let layout = world.observation_layout(0);
    let mut obs = vec![0.0; layout.len()];
    world.observe_with(0, options, &mut obs);
    let plane = COMMUNICATION_SIZE * COMMUNICATION_SIZE;
    obs[layout.communication_offset() + worker_communication::UNCOVERED * plane..][..plane].to_vec()
}

#[test]
fn marked_uncovered_area_beyond_the_image_shows_on_its_border_in_its_direction() {
    let marked = tender_world::ObservationOptions {
        mark_uncovered: true,
        ..Default::default()
    };
    // Facing east: the uncovered rest of the strip (x > 8 m) is straight ahead, row 0, middle columns.
    let world = strip_world(0.0);
    assert!(world.coverage() < 0.3, "most of the strip is uncovered");
    let paper = uncovered_plane(&world, Default::default());
    assert!(
        paper.iter().all(|&v| v == 0.0),
        "the paper's image shows nothing: all it spans is covered"
    );
    let hinted = uncovered_plane(&world, marked);
    let lit: Vec<usize> = (0..hinted.len()).filter(|&i| hinted[i] > 0.0).collect();
    assert_eq!(lit.len(), 1, "one border pixel: {lit:?}");
    let (row, col) = (lit[0] / COMMUNICATION_SIZE, lit[0] % COMMUNICATION_SIZE);
    assert_eq!(row, 0, "ahead");
    // The nearest uncovered cells are at the rim of the disc by the strip's edges, about 20 degrees
    // off straight ahead: columns 15 +- 14.5 * tan(20).
    assert!((9..=21).contains(&col), "ahead, column {col}");
    assert_eq!(hinted[lit[0]], 1.0);
    // Facing north: east is to the right, the last column.
    let world = strip_world(90.0);
    let hinted = uncovered_plane(&world, marked);
    let lit: Vec<usize> = (0..hinted.len()).filter(|&i| hinted[i] > 0.0).collect();
    assert_eq!(lit.len(), 1);
    let (row, col) = (lit[0] / COMMUNICATION_SIZE, lit[0] % COMMUNICATION_SIZE);
    assert_eq!(col, COMMUNICATION_SIZE - 1, "to the right");
    assert!((9..=21).contains(&row), "level with the worker, row {row}");
}

#[test]
fn marked_uncovered_cells_show_at_least_the_floor_and_keep_their_order() {
    // At reset nothing near the west wall of the square is covered beyond the worker's disc: the image
    // shows cells of fraction 1 and partly covered cells at the disc's rim.
    let world = world_with([10.0, 10.0, 90.0], [30.0, 30.0], TAIL);
    let paper = uncovered_plane(&world, Default::default());
    let marked = uncovered_plane(
        &world,
        tender_world::ObservationOptions {
            mark_uncovered: true,
            ..Default::default()
        },
    );
    let mut partial = 0;
    for (&p, &m) in paper.iter().zip(&marked) {
        if p == 0.0 {
            assert_eq!(m, 0.0, "covered or outside stays 0");
        } else {
            assert!((tender_world::observe::MARKED_FLOOR..=1.0).contains(&m));
            assert!((m - (0.5 + 0.5 * p)).abs() < 1e-6);
            if p < 1.0 {
                partial += 1;
            }
        }
    }
    assert!(partial > 0, "the disc's rim gives partly covered cells");
}

/// The middle-scale channel of worker 0's communication image, and the paper's three channels before it.
fn middle_plane(world: &World, mark_uncovered: bool) -> (Vec<f32>, Vec<f32>) {
    let options = tender_world::ObservationOptions {
        mark_uncovered,
        middle_scale: true,
        ..Default::default()
    };
    let layout = world.observation_layout_with(0, options);
    let paper = world.observation_layout(0);
    let plane = COMMUNICATION_SIZE * COMMUNICATION_SIZE;
    assert_eq!(layout.len(), paper.len() + plane, "one more plane");
    let mut obs = vec![0.0; layout.len()];
    world.observe_with(0, options, &mut obs);
    let middle = obs
        [layout.communication_offset() + worker_communication::MIDDLE_UNCOVERED * plane..][..plane]
        .to_vec();
    (obs[..paper.len()].to_vec(), middle)
}

#[test]
fn the_middle_scale_shows_a_small_uncovered_patch_where_it_lies() {
    // Facing north: ahead is +y, right is +x. Everything is covered but a 1-m disc 6 m ahead and 4 m to
    // the right. The middle scale here is sqrt(0.5 x 1.0) = 0.707 m per pixel (21 m across).
    let mut world = world_with([10.0, 10.0, 90.0], [30.0, 30.0], TAIL);
    world.precover_except(&[(glam::Vec2::new(14.0, 16.0), 1.0)]);
    let res = tender_world::observe::middle_resolution(&world.scenario().observation);
    assert!((res - 0.5f32.sqrt()).abs() < 1e-6);
    let (head, middle) = middle_plane(&world, false);
    // The paper's channels are as they were.
    let mut paper = vec![0.0; world.observation_layout(0).len()];
    world.observe(0, &mut paper);
    assert_eq!(head, paper);
    // The patch's centre pixel: row 15 - 6 / 0.707 = 6.5, column 15 + 4 / 0.707 = 20.7.
    let at = |row: usize, col: usize| middle[row * COMMUNICATION_SIZE + col];
    assert_eq!(
        at(6, 20),
        1.0,
        "the pixel at the patch's centre is all uncovered"
    );
    assert_eq!(at(6, 9), 0.0, "its mirror image to the left is empty");
    assert_eq!(at(23, 20), 0.0, "its mirror image behind is empty");
    // About pi x 1^2 / 0.5 = 6.3 pixels of area: every lit pixel near the patch, some only in part.
    let lit: Vec<usize> = (0..middle.len()).filter(|&i| middle[i] > 0.0).collect();
    assert!((4..=16).contains(&lit.len()), "{} lit pixels", lit.len());
    for &i in &lit {
        let (row, col) = (i / COMMUNICATION_SIZE, i % COMMUNICATION_SIZE);
        assert!(
            row.abs_diff(6) <= 2 && col.abs_diff(20) <= 2,
            "pixel ({row}, {col})"
        );
    }
    assert!(
        lit.iter().any(|&i| middle[i] < 1.0),
        "the rim is partly covered"
    );
    // The middle channel is not a copy of the paper's coarse one (1 m per pixel here).
    let plane = COMMUNICATION_SIZE * COMMUNICATION_SIZE;
    let coarse = &paper[world.observation_layout(0).communication_offset()
        + worker_communication::UNCOVERED * plane..][..plane];
    assert_ne!(coarse, &middle[..]);
    // Marked, the rim shows at least the floor, in the same order.
    let (_, marked) = middle_plane(&world, true);
    for (&m, &v) in marked.iter().zip(&middle) {
        if v == 0.0 {
            assert_eq!(m, 0.0);
        } else {
            assert!((m - (0.5 + 0.5 * v)).abs() < 1e-6);
        }
    }
}

#[test]
fn the_middle_scale_turns_with_the_worker() {
    // The same patch (+4 m in x, +6 m in y from the worker) seen facing east, where ahead is +x and right
    // is -y: 4 m ahead and 6 m to the left, row 15 - 4 / 0.707 = 9.3, column 15 - 6 / 0.707 = 6.5.
    let mut world = world_with([10.0, 10.0, 0.0], [30.0, 30.0], TAIL);
    world.precover_except(&[(glam::Vec2::new(14.0, 16.0), 1.0)]);
    let (_, middle) = middle_plane(&world, false);
    assert_eq!(middle[9 * COMMUNICATION_SIZE + 6], 1.0);
    assert_eq!(middle[9 * COMMUNICATION_SIZE + 23], 0.0);
}
