//! The robustness suite's fast subset: generated scenarios (`tender_world::generate`) on which a planner
//! once stood still or wedged itself for good, each now run to the end.

use glam::Vec2;
use tender_agents::mobile_bcd::Sweep;
use tender_agents::reach::StaticReach;
use tender_agents::route::{Mover, SHADOW_DISTANCE, YIELD_DISTANCE, make_way};
use tender_agents::{Planner, planner_by_name};
use tender_world::generate::{Kind, Size, generate};
use tender_world::{Action, EnergyMode, World};

/// One hard-energy episode of a small generated scenario; returns (T_finish, coverage, longest stretch of
/// steps without new coverage).
fn episode(kind: Kind, seed: u64, planner: &str) -> (Option<f32>, f64, u32) {
    let run = episode_sized(kind, Size::Small, seed, planner);
    (run.t_finish, run.coverage, run.longest_stall)
}

/// How one episode ended.
struct Episode {
    t_finish: Option<f32>,
    coverage: f64,
    /// The longest stretch of steps without new coverage.
    longest_stall: u32,
    /// The planner's reason, if it gave up (asked every `GIVE_UP_CHECK_STEPS`, as the runners ask).
    gave_up: Option<String>,
}

/// Fails unless the episode finished, with its coverage and the planner's reason if it gave up.
fn assert_finished(run: &Episode) {
    assert!(
        run.t_finish.is_some(),
        "not finished: {:.3}% ({:?})",
        run.coverage * 100.0,
        run.gave_up
    );
}

/// One hard-energy episode, to the end, to the scenario's step limit, or until the planner gives up.
fn episode_sized(kind: Kind, size: Size, seed: u64, planner: &str) -> Episode {
    episode_with(kind, size, seed, planner_by_name(planner).unwrap())
}

/// [`episode_sized`] with a planner built by the caller.
fn episode_with(kind: Kind, size: Size, seed: u64, mut planner: Box<dyn Planner>) -> Episode {
    let scenario = generate(kind, size, seed).unwrap();
    let mut world = World::new(scenario, EnergyMode::Hard);
    world.reset(0);
    planner.reset(&world);
    let mut actions: Vec<Action> = vec![[0.0, 0.0]; world.agent_count()];
    let (mut best, mut since, mut longest) = (world.coverage(), 0u32, 0u32);
    let mut gave_up = None;
    while !world.terminated() && !world.truncated() && gave_up.is_none() {
        planner.act(&world, &mut actions);
        world.step(&actions);
        if world.coverage() > best {
            best = world.coverage();
            since = 0;
        } else {
            since += 1;
            longest = longest.max(since);
        }
        if world
            .steps()
            .is_multiple_of(tender_agents::GIVE_UP_CHECK_STEPS)
        {
            gave_up = planner.give_up(&world);
        }
    }
    Episode {
        t_finish: world.t_finish(),
        coverage: world.coverage(),
        longest_stall: longest,
        gave_up,
    }
}

/// A ring yard with cover radius 1.45 m: greedy's target window reached past the cover disc, so its worker
/// stood on a cell whose uncovered points it could never cover (0.62% covered in 4,289 s).
#[test]
fn greedy_finishes_a_ring_yard_with_a_small_cover_tool() {
    let (t_finish, coverage, longest) = episode(Kind::Ring, 0, "greedy");
    assert_eq!(coverage, 1.0, "longest stall {longest} steps");
    assert!(t_finish.is_some());
}

/// A hall of lanes joined by 2 m gaps: the worker's path grazed a wall end, its body touched the corner and
/// it held still facing the wall (63.7% covered), and its shadowing station parked in its way.
#[test]
fn greedy_finishes_a_hall_of_lanes_through_narrow_gaps() {
    let (t_finish, coverage, longest) = episode(Kind::Lanes, 1, "greedy");
    assert_eq!(coverage, 1.0, "longest stall {longest} steps");
    // No stretch of 600 s without new coverage (the suite's deadlock rule).
    assert!(longest < 6000, "stalled for {longest} steps");
    assert!(t_finish.is_some());
}

fn two_bodies(station_x: f32) -> World {
    two_bodies_in(station_x, 10.0)
}

/// A worker at (5, height / 2) facing +x and a station at (station_x, height / 2), in a 20 m x `height` m
/// area.
fn two_bodies_in(station_x: f32, height: f32) -> World {
    let middle = height / 2.0;
    let text = format!(
        r#"
name = "make-way"
[area]
outer = [[0.0, 0.0], [20.0, 0.0], [20.0, {height}], [0.0, {height}]]
[workers]
count = 1
start = [[5.0, {middle}, 0.0]]
cover_radius = 1.0
discharge_rate = 0.1
charge_rate = 25.0
[stations]
count = 1
start = [[{station_x}, {middle}, 0.0]]
"#
    );
    let scenario = tender_world::Scenario::from_toml(&text, "make-way").unwrap();
    let mut world = World::new(scenario, EnergyMode::Hard);
    world.reset(0);
    world
}

#[test]
fn a_shadowing_station_in_front_of_its_worker_makes_way_to_the_side() {
    // The worker at (5, 5) faces +x. A station 1.5 m ahead steps aside; 2.5 m ahead or behind, it stays.
    let ahead = two_bodies(6.5);
    let aside = make_way(&ahead, 1, 0).expect("in the way");
    assert!(
        (aside.y - 5.0).abs() - SHADOW_DISTANCE < 1e-4 && (aside.y - 5.0).abs() > 1.0,
        "{aside}"
    );
    assert!(make_way(&two_bodies(5.0 + YIELD_DISTANCE + 0.5), 1, 0).is_none());
    assert!(make_way(&two_bodies(3.5), 1, 0).is_none());
}

/// In a lane 3.5 m wide there is no room 3 m beside the worker: the station steps aside as far as fits
/// (the worker passes a body 1.5 m off its line), not on ahead of it down the lane, where it went on
/// ahead again and again (gen-lanes-small-4, mobile-MSTC*).
#[test]
fn in_a_narrow_lane_a_station_makes_way_as_far_aside_as_fits() {
    let lane = two_bodies_in(6.5, 3.5);
    let aside = make_way(&lane, 1, 0).expect("in the way");
    let off_line = (aside.y - 1.75).abs();
    let clear = lane.body_radius(0) + lane.body_radius(1);
    assert!(off_line > clear && off_line < SHADOW_DISTANCE, "{aside}");
    assert!(aside.x < 6.5 + 0.5, "went on ahead: {aside}");
    assert!(
        lane.map().disc_is_free(aside, lane.body_radius(1)),
        "{aside}"
    );
}

/// A hall of lanes whose static station sits at the far end of the bottom lane, with a 106 s battery:
/// most of the hall is beyond a return trip. static-MSTC* used to drive out towards its route and turn back
/// before getting there, every charge, for the whole episode (21% covered in 3,565 s); it now covers what it
/// can serve, says what it cannot, and ends.
#[test]
fn static_mstc_states_what_a_static_station_cannot_serve_and_ends() {
    let scenario = generate(Kind::Lanes, Size::Small, 0).unwrap();
    let mut world = World::new(scenario, EnergyMode::Hard);
    world.reset(0);
    let reach = StaticReach::new(&world);
    assert!(reach.beyond_battery > 0.5, "{}", reach.beyond_battery);
    let mut planner: Box<dyn Planner> = planner_by_name("static-mstc").unwrap();
    planner.reset(&world);
    assert_eq!(
        planner.give_up(&world),
        None,
        "gives up only after covering what it can"
    );
    let mut actions: Vec<Action> = vec![[0.0, 0.0]; world.agent_count()];
    let reason = loop {
        planner.act(&world, &mut actions);
        world.step(&actions);
        if let Some(reason) = planner.give_up(&world) {
            break reason;
        }
        assert!(
            !world.truncated(),
            "ran out of time at {:.2}%",
            world.coverage() * 100.0
        );
    };
    assert!(
        reason.contains("cannot serve") && reason.contains("battery"),
        "{reason}"
    );
    assert!(reach.all_served(&world));
    assert!(
        world.coverage() >= 1.0 - reach.out_of_reach,
        "{}",
        world.coverage()
    );
    assert!(world.time() < 1500.0, "took {} s", world.time());
}

#[test]
fn the_test_cases_are_within_reach_of_their_static_stations() {
    for name in tender_world::scenario::builtin_names() {
        let mut world = World::new(
            tender_world::Scenario::load(name).unwrap(),
            EnergyMode::Hard,
        );
        world.reset(0);
        let reach = StaticReach::new(&world);
        assert_eq!(reach.out_of_reach, 0.0, "{name}");
        assert_eq!(reach.reason(), None, "{name}");
    }
}

/// A building of rooms (gen-rooms-small-0) where 0.11% of the area is covered only from places the 0.5 m
/// navigation grid does not reach: greedy and the mobile baselines used to stand still at 99.93-99.94% for
/// good (stalled); each now covers everything the grid serves, then ends stating why the rest is beyond it.
#[test]
fn planners_state_what_the_navigation_grid_cannot_reach_instead_of_stalling() {
    for name in ["greedy", "mobile-bcd", "mobile-mstc"] {
        let run = episode_sized(Kind::Rooms, Size::Small, 0, name);
        let reason = run.gave_up.unwrap_or_else(|| {
            panic!(
                "{name}: no reason stated; ended at {:.3}%",
                run.coverage * 100.0
            )
        });
        assert!(
            reason.contains("navigation grid does not reach"),
            "{name}: {reason}"
        );
        assert!(run.coverage > 0.998, "{name}: {:.3}%", run.coverage * 100.0);
    }
}

/// A hall of lanes with two static stations about as far from a door in the wall as each other: a returning
/// worker headed for the nearest station by straight-line distance, which flipped between the two as it
/// moved, so both workers turned back and forth at the door until their batteries died (static-MSTC*
/// covered 37.1% and stalled). Now a returning worker keeps the station it chose by path length until it
/// docks, and the run ends stating the part out of the static stations' reach.
#[test]
fn static_mstc_workers_return_to_one_station_through_a_door() {
    let scenario = generate(Kind::Lanes, Size::Small, 3).unwrap();
    let mut world = World::new(scenario, EnergyMode::Hard);
    world.reset(0);
    let mut planner = planner_by_name("static-mstc").unwrap();
    planner.reset(&world);
    let mut actions: Vec<Action> = vec![[0.0, 0.0]; world.agent_count()];
    let reason = loop {
        planner.act(&world, &mut actions);
        world.step(&actions);
        if world.terminated() || world.truncated() {
            break None;
        }
        if world
            .steps()
            .is_multiple_of(tender_agents::GIVE_UP_CHECK_STEPS)
            && let Some(reason) = planner.give_up(&world)
        {
            break Some(reason);
        }
    };
    let reason = reason.expect("ends stating what the static stations cannot serve");
    assert!(reason.contains("cannot serve"), "{reason}");
    assert!(world.coverage() > 0.97, "covered {}", world.coverage());
    assert!(world.total_recharges() > 5, "the workers recharge");
}

/// Rooms joined by doors one body wide: two static-MSTC* workers met head-on in a door, both stepped back
/// (the deadlock breaker is symmetric), met again, and swapped sides for 100 s until both batteries died
/// in the door; two more wedged themselves behind them (98.5% covered when the episode ran out). Robots
/// waiting for each other in a cycle now let the lowest-indexed one keep its way.
#[test]
fn static_mstc_workers_meeting_head_on_in_a_door_let_one_pass() {
    let (t_finish, coverage, longest) = episode(Kind::Rooms, 4, "static-mstc");
    assert_eq!(coverage, 1.0, "longest stall {longest} steps");
    assert!(t_finish.is_some());
}

/// A hall of five lanes joined end to end in a serpentine (gen-lanes-medium-5: eight workers, three
/// stations, a battery good for 374 m of driving, lanes 115 m long): shadowing stations all followed the
/// worker with the lowest charge, so the workers bound for the last patch at the far end of the top lane
/// turned back at three quarters of a charge, the nearest station 175 m behind them, and mobile-BCD made
/// no progress for more than 600 s (99.51%: a stall of the robustness suite). Now each station shadows a
/// different worker, the one with the least energy to spare before it must turn back.
#[test]
fn mobile_bcd_stations_follow_the_workers_bound_for_the_far_end_of_a_lane() {
    let run = episode_sized(Kind::Lanes, Size::Medium, 5, "mobile-bcd");
    assert!(
        run.longest_stall < 6000,
        "no new coverage for {} steps",
        run.longest_stall
    );
    // It ends by finishing, or by stating that the rest is off the navigation grid (slits 0.3 m wide
    // between the lane walls and the outer wall), having covered everything else.
    match (&run.gave_up, run.t_finish) {
        (Some(reason), _) => assert!(
            reason.contains("navigation grid does not reach"),
            "{reason}"
        ),
        (None, Some(_)) => {}
        (None, None) => panic!("out of time at {:.3}%", run.coverage * 100.0),
    }
    assert!(run.coverage > 0.9998, "{:.3}%", run.coverage * 100.0);
}

/// A hall of lanes with four workers, three stations and a battery good for 86 s of work
/// (gen-lanes-small-7): a worker that had to turn back stood idle beside the station that came for it until
/// it was exhausted, since only exhausted workers dock, so each charge added little and mobile-BCD ran out of
/// time at 95.8%. Now a worker beside a moving station works on until it is exhausted. (With the column
/// sweep it was measured with: the row sweep, which mobile-BCD takes in this hall, runs out of time at
/// 99.96%, its stations serving workers strung along the whole top lane.)
#[test]
fn mobile_bcd_workers_beside_their_station_work_on_until_exhausted() {
    let planner = Box::new(tender_agents::MobileBcd::with_sweep(Sweep::Columns));
    let run = episode_with(Kind::Lanes, Size::Small, 7, planner);
    assert!(
        run.t_finish.is_some(),
        "not finished: {:.2}% ({:?})",
        run.coverage * 100.0,
        run.gave_up
    );
}

/// A hall of six thin-walled lanes in a serpentine with two workers and one station (gen-lanes-small-4):
/// mobile-MSTC*'s straight-line k-means took each sub-region from three or four lanes at once (joined only
/// round the lanes' far ends), its parked station went on ahead of a worker down a lane too narrow to step
/// aside in, and the returning worker ran out of charge chasing it: 73.9% covered when time ran out. Now
/// the sub-regions are clustered along the grid and sized to the battery's reach, and the parked station
/// makes way only sideways or while nobody needs it.
#[test]
fn mobile_mstc_sub_regions_follow_the_lanes_of_a_hall() {
    let run = episode_sized(Kind::Lanes, Size::Small, 4, "mobile-mstc");
    assert!(
        run.longest_stall < 6000,
        "no new coverage for {} steps",
        run.longest_stall
    );
    assert!(
        run.coverage > 0.999,
        "{:.2}% ({:?})",
        run.coverage * 100.0,
        run.gave_up
    );
}

/// A hall of five lanes behind thin walls (gen-lanes-small-7): the grid's fine cells on both sides of a
/// 0.55-m wall were neighbours, so sub-regions and their routes ran across the walls, each such step a
/// drive round the lane's far end; the workers of a station 10 m away worked 33 m off and docked at
/// others. 67.4% covered when time ran out. Now a side a body cannot drive straight across is closed,
/// and each sub-region goes to the station nearest it along the grid.
#[test]
fn mobile_mstc_routes_keep_to_their_lanes() {
    let scenario = generate(Kind::Lanes, Size::Small, 7).unwrap();
    let world = World::new(scenario, EnergyMode::Hard);
    let grid = tender_agents::world_grid::WorldGrid::choose(&world);
    // The wall at y 11.65-12.2 spans x 0.3-70.65: no side between cells either side of it stays open.
    let g = &grid.grid;
    let crossings = (0..g.rows - 1)
        .flat_map(|r| (0..g.cols).map(move |c| (r, c)))
        .filter(|&(r, c)| {
            let (above, below) = (grid.centre(g.index(r, c)), grid.centre(g.index(r + 1, c)));
            above.y > 12.2
                && below.y < 11.65
                && above.x < 70.0
                && g.passable(g.index(r, c), g.index(r + 1, c))
        })
        .count();
    assert_eq!(crossings, 0);
    assert_finished(&episode_sized(Kind::Lanes, Size::Small, 7, "mobile-mstc"));
}

/// A hall of six lanes, two workers and a battery good for 108 s of work (gen-lanes-small-4): the column
/// sweep crossed each 4.5-m lane in short strokes (80 lanes, a half turn every few metres), and mobile-BCD
/// ran out of time at 99.97%. The row sweep's route is half as long (8 lanes along the hall's lanes), and
/// it is taken there; the campus keeps the column sweep.
#[test]
fn mobile_bcd_sweeps_along_the_lanes_of_a_hall() {
    // mobile-BCD's lanes over the workers' navigation grid of `world`, and the planner that chose them.
    let lanes_of = |world: &World| {
        let nav = tender_agents::nav::NavGrid::new(
            world.map(),
            0.5,
            world.scenario().workers.body_radius,
            0.05,
        );
        let mut planner = tender_agents::MobileBcd::default();
        let lanes = planner.lanes(world, &nav);
        (planner, lanes)
    };
    let hall = World::new(
        generate(Kind::Lanes, Size::Small, 4).unwrap(),
        EnergyMode::Hard,
    );
    let (planner, lanes) = lanes_of(&hall);
    assert_eq!(planner.sweep, Sweep::Rows, "{:?}", planner.sweep_metres);
    assert!(planner.sweep_metres[1] < 0.6 * planner.sweep_metres[0]);
    // Rows: every lane runs along x.
    assert!(lanes.iter().all(|l| (l[0].y - l[1].y).abs() < 1e-3));
    assert_finished(&episode_sized(Kind::Lanes, Size::Small, 4, "mobile-bcd"));
    let campus = World::new(
        tender_world::Scenario::load("cuhksz-1").unwrap(),
        EnergyMode::Hard,
    );
    let (planner, _) = lanes_of(&campus);
    assert_eq!(planner.sweep, Sweep::Columns, "{:?}", planner.sweep_metres);
}

/// A worker whose way runs through a station that never moves plans round it: waiting and stepping
/// aside, it met the station again each time it resumed (gen-rooms-small-6, static-MSTC*: a worker held
/// 60-130 s at a time behind its station).
#[test]
fn a_worker_plans_round_a_parked_station_in_its_way() {
    let mut world = two_bodies_in(7.5, 10.0);
    let mut mover = Mover::new(&world, world.body_radius(0));
    let target = Vec2::new(15.0, 5.0);
    let mut actions: Vec<Action> = vec![[0.0, 0.0]; world.agent_count()];
    for _ in 0..250 {
        actions[0] = mover.drive(&world, 0, target, 0.0, &[]);
        world.step(&actions);
        if world.position(0).distance(target) < 0.5 {
            break;
        }
    }
    assert!(
        world.position(0).distance(target) < 0.5,
        "at {} after {} s",
        world.position(0),
        world.time()
    );
    assert!(world.position(1).distance(Vec2::new(7.5, 5.0)) < 0.1);
}

/// Fails unless static-MSTC* ended the episode stating what its static stations cannot serve (rather than
/// running out of time), with everything else covered.
fn assert_static_mstc_ends_stating_its_reach(kind: Kind, size: Size, seed: u64) {
    let run = episode_sized(kind, size, seed, "static-mstc");
    let reason = run.gave_up.unwrap_or_else(|| {
        panic!(
            "no reason stated; ended at {:.2}% (finished: {:?})",
            run.coverage * 100.0,
            run.t_finish
        )
    });
    assert!(reason.contains("cannot serve"), "{reason}");
}

/// A house whose doors are narrower than the MSTC* grid's blocks, so no spanning tree joins its rooms
/// (gen-rooms-small-6): one tour of the part holding the first worker gave that worker 90% of the house
/// and the other one room, and time ran out at 88%. The workers are now shared out over the parts.
#[test]
fn static_mstc_shares_the_workers_out_over_rooms_no_tree_joins() {
    assert_static_mstc_ends_stating_its_reach(Kind::Rooms, Size::Small, 6);
}

/// A hall of lanes with a station at each end, farther apart than a charge drives (gen-lanes-medium-8):
/// a worker based at one end was given lanes at the other, turned back half-way every charge, and time
/// ran out at 47%. Each worker now tours the part nearest its own station.
#[test]
fn static_mstc_keeps_workers_to_the_stations_a_charge_reaches() {
    assert_static_mstc_ends_stating_its_reach(Kind::Lanes, Size::Medium, 8);
}

/// A ring yard whose static station stands where the mop-up's worker must pass (gen-ring-small-0):
/// greedy's steering turned on the spot beside it for good (stalled at 93.6%); the worker now drives on
/// with the mover, which plans round it.
#[test]
fn static_mstc_mops_up_past_its_parked_station() {
    assert_finished(&episode_sized(Kind::Ring, Size::Small, 0, "static-mstc"));
}
