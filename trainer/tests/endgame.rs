//! End-game starts (`Hyperparameters::endgame_starts`): a drawn share of training episodes begins with the
//! area covered but a few holes; the draws follow the episode seed, and off means a plain reset.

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
