//! A `Follower` turns worlds that another loop steps (as a world-server does) into chunk rows: the rows'
//! rewards are the owner's, the chunk passes the learner's check, an episode that ends is a truncation or
//! termination with its final observation, and an action the follower did not answer, or a skipped step,
//! cuts the row.

use tender_trainer::follow::Follower;
use tender_trainer::poca::{Chunk, Hyperparameters, Networks, Team};
use tender_world::{Action, EnergyMode, Scenario, World};

const TINY: &str = include_str!("data/tiny-square.toml");
const ENVS: usize = 2;
const PERIOD: u64 = 5;
const HORIZON: usize = 40;

fn setup() -> (Scenario, Hyperparameters) {
    let scenario = Scenario::from_toml(TINY, "tiny.toml").expect("tiny scenario is valid");
    let hyper = Hyperparameters {
        envs: 8,
        time_horizon: HORIZON,
        decision_period: PERIOD as u32,
        ..Default::default()
    };
    (scenario, hyper)
}

/// What an owner loop did.
struct Owned {
    chunk: Chunk,
    /// The owner's reward of every step, per world.
    rewards: Vec<Vec<f32>>,
    follower: Follower,
}

/// Steps `ENVS` worlds as a world-server does (answers applied, ended episodes reset) for `steps` steps,
/// with a follower answering; `tamper(step, world, actions)` may change what is applied, and `skip(step)`
/// hides that step's state from the follower. Returns the first whole chunk.
fn own(
    steps: u64,
    tamper: impl Fn(u64, usize, &mut [Action]),
    skip: impl Fn(u64) -> bool,
) -> Owned {
    let (scenario, hyper) = setup();
    let team = Team::of(&scenario);
    let mut follower =
        Follower::new(&scenario, EnergyMode::Soft, &hyper, team, ENVS, 3).expect("same team");
    let actors = Networks::new(1).actors;
    let mut worlds: Vec<World> = (0..ENVS)
        .map(|i| {
            let mut w = World::new(scenario.clone(), EnergyMode::Soft);
            w.reset(i as u64);
            w
        })
        .collect();
    let agents = worlds[0].agent_count();
    let mut applied = vec![vec![[0.0f32, 0.0]; agents]; ENVS];
    let mut answers = vec![vec![[0.0f32, 0.0]; agents]; ENVS];
    let mut rewards = vec![Vec::new(); ENVS];
    let mut next_seed = 100;
    let mut chunk = None;
    for step in 0..steps {
        if !skip(step) {
            let snapshots: Vec<Vec<u8>> = worlds
                .iter()
                .map(|w| {
                    let mut bytes = vec![0; w.snapshot_len()];
                    w.write_snapshot(&mut bytes);
                    bytes
                })
                .collect();
            let blocks: Vec<(&[u8], Vec<Action>)> = snapshots
                .iter()
                .zip(&applied)
                .map(|(s, a)| (s.as_slice(), a.clone()))
                .collect();
            follower.step(step, &blocks, &actors, Some(0), &mut answers);
            if chunk.is_none()
                && let Some((c, version)) = follower.take_chunk()
            {
                assert_eq!(version, 0);
                chunk = Some(c.clone());
                follower.chunk_taken();
            }
        }
        for (e, world) in worlds.iter_mut().enumerate() {
            applied[e].copy_from_slice(&answers[e]);
            tamper(step, e, &mut applied[e]);
            let result = world.step(&applied[e]);
            rewards[e].push(result.reward);
            if result.terminated || result.truncated {
                world.reset(next_seed);
                next_seed += 1;
            }
        }
    }
    Owned {
        chunk: chunk.expect("a whole chunk within the steps"),
        rewards,
        follower,
    }
}

#[test]
fn a_followed_owner_gives_the_owners_rewards_in_checked_rows() {
    let (scenario, _) = setup();
    let team = Team::of(&scenario);
    let steps = HORIZON as u64 * PERIOD + 1;
    let owned = own(steps, |_, _, _| {}, |_| false);
    let chunk = &owned.chunk;
    chunk
        .view()
        .check(team)
        .expect("the learner accepts the chunk");
    assert_eq!(owned.follower.stats.foreign, 0);
    assert_eq!(owned.follower.stats.resynced, 0);
    // Rows start at the owner's step 0 and cover PERIOD steps each; the tiny square's episodes end at
    // step 150, on a decision, so every step of the chunk belongs to a row.
    for e in 0..ENVS {
        for t in 0..HORIZON {
            let row: f32 = owned.rewards[e][t * PERIOD as usize..(t + 1) * PERIOD as usize]
                .iter()
                .sum();
            let got = chunk.rewards[t * ENVS + e];
            assert!(
                (got - row).abs() < 1e-5,
                "world {e}, row {t}: the chunk has {got}, the owner earned {row}"
            );
        }
    }
    // The episodes (150 steps) truncate at the end of row 29, with a final observation each.
    let ended = 150 / PERIOD as usize - 1;
    for e in 0..ENVS {
        let i = ended * ENVS + e;
        assert_eq!(
            chunk.truncated[i], 1.0,
            "world {e} ends its episode in row {ended}"
        );
        assert!(chunk.final_index[i] >= 0.0);
    }
    assert_eq!(chunk.view().finals(), ENVS);
    let ends: usize = chunk
        .truncated
        .iter()
        .chain(&chunk.terminated)
        .filter(|&&f| f == 1.0)
        .count();
    assert_eq!(ends, ENVS, "no other row ends");
    assert_eq!(owned.follower.stats.episodes, ENVS as u64);
}

#[test]
fn an_action_not_answered_cuts_its_row() {
    let (scenario, _) = setup();
    let team = Team::of(&scenario);
    let steps = HORIZON as u64 * PERIOD + 1;
    // At step 12 (the third step of row 2), world 1's worker is driven by someone else.
    let owned = own(
        steps,
        |step, e, actions| {
            if step == 12 && e == 1 {
                actions[0] = [0.123, -0.456];
            }
        },
        |_| false,
    );
    let chunk = &owned.chunk;
    chunk
        .view()
        .check(team)
        .expect("a cut chunk is still whole");
    assert_eq!(owned.follower.stats.foreign, 1);
    let i = 2 * ENVS + 1;
    assert_eq!(chunk.truncated[i], 1.0, "the row is cut as a truncation");
    // The cut row keeps only the steps before the foreign one (the owner's steps 10 and 11).
    let before: f32 = owned.rewards[1][10..12].iter().sum();
    assert!((chunk.rewards[i] - before).abs() < 1e-5);
    assert_eq!(chunk.truncated[2 * ENVS], 0.0, "world 0 is not touched");
}

#[test]
fn a_skipped_state_cuts_the_rows_and_the_follower_resyncs() {
    let (scenario, _) = setup();
    let team = Team::of(&scenario);
    let steps = HORIZON as u64 * PERIOD + 10;
    // The follower never sees state 7: both worlds' rows of decision 5 end there, and later rows are whole.
    let owned = own(steps, |_, _, _| {}, |step| step == 7);
    let chunk = &owned.chunk;
    chunk.view().check(team).expect("the chunk is whole");
    assert_eq!(owned.follower.stats.resynced, ENVS as u64);
    for e in 0..ENVS {
        assert_eq!(chunk.truncated[ENVS + e], 1.0);
        assert_eq!(chunk.truncated[2 * ENVS + e], 0.0);
    }
}
