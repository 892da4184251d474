//! Small scenarios for tests.

use tender_world::Scenario;

/// A 40 x 40 m square with the given workers / stations sections' start lists and extra TOML appended.
pub fn square(
    workers_start: &str,
    stations_start: &str,
    extra_worker_keys: &str,
    tail: &str,
) -> String {
    let workers = workers_start.matches('[').count() - 1;
    let stations = stations_start.matches('[').count().saturating_sub(1);
    format!(
        r#"
name = "test-square"
[area]
outer = [[0.0, 0.0], [40.0, 0.0], [40.0, 40.0], [0.0, 40.0]]
[sim]
dt = 0.1
max_steps = 1000
raster_resolution = 0.25
[workers]
count = {workers}
start = {workers_start}
cover_radius = 2.0
discharge_rate = 10.0
charge_rate = 20.0
energy_capacity = 100.0
exhausted_threshold = 0.5
rendezvous_radius = 1.5
{extra_worker_keys}
[stations]
count = {stations}
start = {stations_start}
{tail}
"#
    )
}

pub fn load(text: &str) -> Scenario {
    Scenario::from_toml(text, "test.toml").expect("valid test scenario")
}
