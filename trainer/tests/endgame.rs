//! End-game starts (`Hyperparameters::endgame_starts`): a drawn share of training episodes begins with the
//! area covered but a few holes; the draws follow the episode seed, and off means a plain reset. Part
//! starts (`Hyperparameters::region_starts`): the area covered but one region, the team inside it.

use tender_trainer::poca::{Hyperparameters, Rollout};
use tender_trainer::rollout::{EndgameStarts, begin_episode};
use tender_world::{EnergyMode, Scenario, World};

#[test]
fn every_episode_starts_late_at_fraction_one_and_the_same_seed_gives_the_same_start() {
    let scenario = Scenario::load("corridor").unwrap();
    let hyper = Hyperparameters {
        envs: 6,
        endgame_starts: 1.0,
        endgame_holes: 4,
        ..Hyperparameters::default()
    };
    let a = Rollout::new(&scenario, &hyper, 11);
    let b = Rollout::new(&scenario, &hyper, 11);
    for (e, (wa, wb)) in a.worlds.iter().zip(&b.worlds).enumerate() {
        let coverage = wa.coverage();
        assert!(
            coverage > 0.95 && coverage < 1.0,
            "env {e}: an end-game start covers all but its holes ({coverage})"
        );
        assert!(!wa.terminated(), "env {e}: a hole is left");
        assert!(
            a.clocks[e].late_start,
            "env {e}: its clock knows it started late"
        );
        assert_eq!(
            wa.covered().words,
            wb.covered().words,
            "env {e}: same seed, same start"
        );
        for agent in 0..wa.agent_count() {
            assert_eq!(
                wa.position(agent),
                wb.position(agent),
                "env {e}: same poses"
            );
            assert!(
                wa.spot_is_free(agent, wa.position(agent)),
                "env {e}: agent {agent} fits"
            );
        }
    }
    // The team is spread out and its batteries drawn: not the scenario's start.
    let start = &scenario.workers.start;
    let moved = a.worlds.iter().all(|w| {
        (0..w.worker_count()).any(|k| {
            w.position(k)
                .distance(glam::Vec2::new(start[k][0], start[k][1]))
                > 1.0
        })
    });
    assert!(moved, "every late start moves the workers");
    let charges: Vec<f32> = a
        .worlds
        .iter()
        .flat_map(|w| (0..w.worker_count()).map(|k| w.charge(k)))
        .collect();
    assert!(charges.iter().all(|c| (0.0..=1.0).contains(c)));
    assert!(
        charges.iter().any(|&c| c < 0.5) && charges.iter().any(|&c| c > 0.5),
        "charges drawn from empty to full: {charges:?}"
    );
    let off = Hyperparameters {
        endgame_starts: 0.0,
        ..hyper.clone()
    };
    let plain = Rollout::new(&scenario, &off, 11);
    for world in &plain.worlds {
        assert!(world.coverage() < 0.05, "off: the scenario's own start");
    }
}

#[test]
fn a_fraction_draws_about_that_share_of_late_starts_and_off_is_a_plain_reset() {
    let scenario = Scenario::load("star").unwrap();
    let mut world = World::new(scenario.clone(), EnergyMode::Soft);
    let mut reference = World::new(scenario, EnergyMode::Soft);
    let endgame = EndgameStarts {
        fraction: 0.5,
        holes: 3,
        ..EndgameStarts::default()
    };
    let late = (0..80u64)
        .filter(|&seed| {
            let late = begin_episode(&mut world, seed, endgame);
            assert_eq!(
                late,
                world.coverage() > 0.5,
                "seed {seed}: said late as it is"
            );
            late
        })
        .count();
    assert!(
        (25..=55).contains(&late),
        "{late} of 80 episodes started late at 0.5"
    );
    for seed in 0..5 {
        assert!(!begin_episode(&mut world, seed, EndgameStarts::default()));
        reference.reset(seed);
        assert_eq!(
            world.covered().words,
            reference.covered().words,
            "seed {seed}"
        );
        assert_eq!(world.coverage(), reference.coverage());
    }
}

#[test]
fn an_endgame_fraction_out_of_range_is_refused_by_name() {
    for bad in [-0.1, 1.5, f32::NAN] {
        let hyper = Hyperparameters {
            endgame_starts: bad,
            ..Hyperparameters::default()
        };
        let (field, _, _) = hyper.validate().expect_err("refused");
        assert_eq!(field, "endgame_starts");
    }
    let hyper = Hyperparameters {
        endgame_holes: 0,
        ..Hyperparameters::default()
    };
    assert_eq!(hyper.validate().expect_err("refused").0, "endgame_holes");
}

#[test]
fn a_part_start_leaves_one_region_with_the_whole_team_inside_at_full_charge() {
    let scenario = Scenario::load("cuhksz-2").unwrap();
    let radius = 20.0;
    let hyper = Hyperparameters {
        envs: 4,
        region_starts: 1.0,
        region_radius: radius,
        ..Hyperparameters::default()
    };
    let a = Rollout::new(&scenario, &hyper, 5);
    let b = Rollout::new(&scenario, &hyper, 5);
    for (e, (wa, wb)) in a.worlds.iter().zip(&b.worlds).enumerate() {
        assert!(a.clocks[e].late_start, "env {e}: capped as a late start");
        assert_eq!(wa.covered().words, wb.covered().words, "env {e}: same seed");
        // What is left lies in one disc: every uncovered point within `radius` of every other's
        // disc centre, so no two are more than a diameter apart.
        let raster = wa.map().raster;
        let uncovered: Vec<glam::Vec2> = (0..raster.rows)
            .flat_map(|row| (0..raster.cols).map(move |col| (col, row)))
            .filter(|&(col, row)| wa.is_uncovered(col, row))
            .map(|(col, row)| raster.centre(col, row))
            .collect();
        assert!(
            !uncovered.is_empty() && !wa.terminated(),
            "env {e}: a region is left"
        );
        let cell_area = (raster.resolution as f64).powi(2);
        let left = uncovered.len() as f64 * cell_area;
        let disc = std::f64::consts::PI * (radius as f64).powi(2);
        assert!(
            left <= disc * 1.05,
            "env {e}: at most a disc's worth left ({left} m2 of {disc})"
        );
        for p in &uncovered {
            for q in uncovered.iter().step_by(97) {
                assert!(p.distance(*q) <= 2.0 * radius + 0.5, "env {e}: one region");
            }
        }
        // The team stands in that region, every worker full.
        let near = |p: glam::Vec2| uncovered.iter().any(|u| u.distance(p) <= 2.0 * radius);
        for agent in 0..wa.agent_count() {
            assert!(
                near(wa.position(agent)),
                "env {e}: agent {agent} in the region"
            );
            assert!(wa.spot_is_free(agent, wa.position(agent)), "env {e}: fits");
        }
        for worker in 0..wa.worker_count() {
            assert_eq!(wa.charge(worker), 1.0, "env {e}: worker {worker} full");
        }
    }
    let off = Rollout::new(
        &scenario,
        &Hyperparameters {
            region_starts: 0.0,
            ..hyper.clone()
        },
        5,
    );
    assert!(off.worlds.iter().all(|w| w.coverage() < 0.05));
}

#[test]
fn part_and_end_game_shares_together_are_at_most_one_and_the_radius_is_checked() {
    let both = Hyperparameters {
        endgame_starts: 0.6,
        region_starts: 0.6,
        ..Hyperparameters::default()
    };
    assert_eq!(both.validate().expect_err("refused").0, "region_starts");
    for bad in [0.0, -3.0, f32::NAN] {
        let hyper = Hyperparameters {
            region_starts: 0.5,
            region_radius: bad,
            ..Hyperparameters::default()
        };
        assert_eq!(hyper.validate().expect_err("refused").0, "region_radius");
    }
    let fine = Hyperparameters {
        endgame_starts: 0.3,
        region_starts: 0.7,
        ..Hyperparameters::default()
    };
    assert!(fine.validate().is_ok());
}
