//! Every bad scenario gets a clear error naming the file, the key and the value, and nothing panics.

use tender_world::{Scenario, ScenarioError, scenario::builtin_names};

const GOOD: &str = include_str!("../../scenarios/star.toml");

fn error_of(text: &str) -> String {
    match Scenario::from_toml(text, "bad.toml") {
        Ok(_) => panic!("accepted a bad scenario"),
        Err(e) => e.to_string(),
    }
}

fn assert_mentions(message: &str, parts: &[&str]) {
    for part in parts {
        assert!(
            message.contains(part),
            "`{message}` does not mention `{part}`"
        );
    }
}

#[test]
fn builtins_load() {
    for name in builtin_names() {
        let s = Scenario::load(name).unwrap();
        assert_eq!(s.name, name);
    }
    Scenario::from_toml(GOOD, "star.toml").unwrap();
}

#[test]
fn unknown_key() {
    let text = GOOD.replace(
        "cover_radius = 4.0",
        "cover_radius = 4.0\ncover_radios = 3.0",
    );
    assert_mentions(&error_of(&text), &["bad.toml", "cover_radios"]);
}

#[test]
fn syntax_error_names_the_file_and_line() {
    let text = GOOD.replace("dt = 0.1", "dt = = 0.1");
    assert_mentions(&error_of(&text), &["bad.toml", "line"]);
}

#[test]
fn self_intersecting_polygon() {
    let text = GOOD.replace(
        "outer = [[15.0, 29.0], [11.2, 21.58]",
        "outer = [[15.0, 29.0], [30.0, 0.0], [0.0, 0.0], [30.0, 29.0], [11.2, 21.58]",
    );
    assert_mentions(
        &error_of(&text),
        &["bad.toml", "area.outer", "self-intersecting"],
    );
}

#[test]
fn start_inside_an_obstacle() {
    let text = GOOD.replace(
        "obstacles = []",
        "obstacles = [[[12.5, 14.0], [14.5, 14.0], [14.5, 16.0], [12.5, 16.0]]]",
    );
    assert_mentions(
        &error_of(&text),
        &["bad.toml", "workers.start[0]", "[13.5, 15, 90]", "obstacle"],
    );
}

#[test]
fn start_outside_the_area() {
    let text = GOOD.replace(
        "start = [[15.0, 13.0, 90.0]]",
        "start = [[29.0, 29.0, 90.0]]",
    );
    assert_mentions(
        &error_of(&text),
        &["bad.toml", "stations.start[0]", "[29, 29, 90]", "outside"],
    );
}

#[test]
fn start_overlapping_a_wall_or_another_robot() {
    let text = GOOD.replace("[16.5, 15.0, 90.0]", "[13.8, 15.0, 90.0]");
    assert_mentions(
        &error_of(&text),
        &["workers.start[1]", "overlaps workers.start[0]"],
    );
    let text = GOOD.replace("[20.0, 11.0]", "[15.0, 2.6]");
    assert_mentions(&error_of(&text), &["interferers.start[0]", "clearance"]);
}

#[test]
fn negative_radius() {
    let text = GOOD.replace("cover_radius = 4.0", "cover_radius = -4.0");
    assert_mentions(
        &error_of(&text),
        &["bad.toml", "workers.cover_radius", "-4"],
    );
    let text = GOOD.replace("body_radius = 0.5", "body_radius = -0.5");
    assert_mentions(&error_of(&text), &["stations.body_radius", "-0.5"]);
}

#[test]
fn count_does_not_match_the_start_list() {
    let text = GOOD.replace("count = 2", "count = 3");
    assert_mentions(
        &error_of(&text),
        &["bad.toml", "workers.start", "2 poses", "workers.count is 3"],
    );
    let text = GOOD.replace("start = [[20.0, 11.0]]", "start = []");
    assert_mentions(&error_of(&text), &["interferers.start", "0 positions"]);
}

#[test]
fn other_bad_values() {
    for (from, to, key) in [
        ("dt = 0.1", "dt = 0.0", "sim.dt"),
        (
            "exhausted_threshold = 0.25",
            "exhausted_threshold = 1.5",
            "workers.exhausted_threshold",
        ),
        (
            "rendezvous_radius = 1.5",
            "rendezvous_radius = 0.5",
            "workers.rendezvous_radius",
        ),
        (
            "raster_resolution = 0.25",
            "raster_resolution = -1.0",
            "sim.raster_resolution",
        ),
        (
            "max_linear_speed = 1.0",
            "max_linear_speed = 5.0",
            "workers.max_linear_speed",
        ),
        (
            "communication_range = 30.0",
            "communication_range = -1.0",
            "observation.communication_range",
        ),
    ] {
        assert!(GOOD.contains(from), "{from}");
        assert_mentions(&error_of(&GOOD.replace(from, to)), &["bad.toml", key]);
    }
}

/// Keys whose values are valid numbers but would take the machine's memory or hours per step: each has a
/// bound, named in the error with the value.
#[test]
fn values_that_would_eat_memory_or_time_are_bounded() {
    for (from, to, key, value) in [
        // Once a `capacity overflow` panic: a coarse grid of 1e12 cells.
        (
            "communication_resolution = 1.0",
            "communication_resolution = 0.000001",
            "observation.communication_resolution",
            "0.000001",
        ),
        ("dt = 0.1", "dt = 5.0", "sim.dt", "5"),
        (
            "max_steps = 6000",
            "max_steps = 4000000000",
            "sim.max_steps",
            "4000000000",
        ),
        (
            "cover_radius = 4.0",
            "cover_radius = 400.0",
            "workers.cover_radius",
            "400",
        ),
    ] {
        assert!(GOOD.contains(from), "{from}");
        assert_mentions(
            &error_of(&GOOD.replace(from, to)),
            &["bad.toml", key, value, "at "],
        );
    }
    // An outer boundary of 20,000 vertices (a fine circle).
    let circle: Vec<String> = (0..20_000)
        .map(|i| {
            let a = i as f32 / 20_000.0 * std::f32::consts::TAU;
            format!(
                "[{:.4}, {:.4}]",
                15.0 + 14.0 * a.cos(),
                15.0 + 14.0 * a.sin()
            )
        })
        .collect();
    let start = GOOD.find("outer = ").expect("an outer line");
    let end = start + GOOD[start..].find("]]").expect("end of the outer list") + 2;
    let text = format!(
        "{}outer = [{}]{}",
        &GOOD[..start],
        circle.join(", "),
        &GOOD[end..]
    );
    assert_mentions(&error_of(&text), &["bad.toml", "area", "20", "vertices"]);
}

#[test]
fn wrong_types_and_missing_files() {
    let text = GOOD.replace("count = 2", "count = \"two\"");
    assert_mentions(&error_of(&text), &["bad.toml", "count"]);
    match Scenario::load("/nonexistent/dir/x.toml") {
        Err(ScenarioError::Io { file, .. }) => assert_eq!(file, "/nonexistent/dir/x.toml"),
        other => panic!("{other:?}"),
    }
    assert!(matches!(
        Scenario::load("starr"),
        Err(ScenarioError::Unknown(_))
    ));
}

#[test]
fn fuzzed_scenarios_never_panic() {
    // Cut the good file at every 37th byte and flip characters: errors are fine, panics are not.
    let bytes = GOOD.as_bytes();
    for cut in (0..bytes.len()).step_by(37) {
        let text = String::from_utf8_lossy(&bytes[..cut]).to_string();
        let _ = Scenario::from_toml(&text, "cut.toml");
        let mut flipped = bytes.to_vec();
        flipped[cut] = b'9';
        let _ = Scenario::from_toml(&String::from_utf8_lossy(&flipped), "flip.toml");
    }
}
