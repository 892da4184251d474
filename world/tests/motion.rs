//! Motion and collisions: in a long random-action run no body ever overlaps a wall, an obstacle or another
//! body, interferers stay inside, collisions are counted; same seed and actions give the same trajectory.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tender_world::{Action, EnergyMode, Restored, Scenario, World};

fn assert_no_overlap(world: &World, step: u32) {
    let walls = &world.map().walls;
    for b in 0..world.body_count() {
        let p = world.position(b);
        let r = world.body_radius(b);
        assert!(
            walls.inside(p),
            "step {step}: body {b} at {p:?} left the area"
        );
        let d = walls.distance(p);
        assert!(
            d >= r - 1e-4,
            "step {step}: body {b} at {p:?} overlaps a wall: clearance {d} < {r}"
        );
        for o in 0..b {
            let q = world.position(o);
            let dist = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt();
            let reach = r + world.body_radius(o);
            assert!(
                dist >= reach - 1e-4,
                "step {step}: bodies {o} and {b} overlap: {dist} < {reach}"
            );
        }
    }
}

fn random_run(name: &str, steps: u32, seed: u64) -> World {
    let mut world = World::new(Scenario::load(name).unwrap(), EnergyMode::Soft);
    world.reset(seed);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut actions: Vec<Action> = vec![[0.0, 0.0]; world.agent_count()];
    for step in 0..steps {
        // Mostly forward, so that bodies reach the walls and each other.
        for a in actions.iter_mut() {
            *a = [rng.random_range(-0.2..1.0), rng.random_range(-1.0..1.0)];
        }
        world.step(&actions);
        assert_no_overlap(&world, step);
    }
    world
}

#[test]
fn random_actions_never_penetrate_on_star() {
    let world = random_run("star", 6000, 3);
    assert!(
        world.total_collisions() > 0,
        "a long random run should bump into something"
    );
}

#[test]
fn random_actions_never_penetrate_on_the_campus_with_two_teams() {
    random_run("cuhksz-2", 3000, 5);
}

#[test]
fn interferers_stay_inside_and_keep_moving() {
    let mut world = World::new(Scenario::load("corridor").unwrap(), EnergyMode::Hard);
    world.reset(11);
    let agents = world.agent_count();
    let first = agents;
    let start = world.position(first);
    let mut travelled = 0.0;
    let mut last = start;
    for step in 0..20_000 {
        world.step(&vec![[0.0, 0.0]; agents]);
        if world.truncated() {
            break;
        }
        if step % 10 == 0 {
            assert_no_overlap(&world, step);
        }
        let p = world.position(first);
        travelled += ((p[0] - last[0]).powi(2) + (p[1] - last[1]).powi(2)).sqrt();
        last = p;
    }
    // 0.6 m/s for up to 2000 s: it must have covered a good distance, not be stuck on a wall.
    assert!(travelled > 300.0, "interferer travelled only {travelled} m");
}

fn trajectory(seed: u64) -> Vec<[f32; 2]> {
    let mut world = World::new(Scenario::load("star").unwrap(), EnergyMode::Hard);
    world.reset(seed);
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let mut out = Vec::new();
    for _ in 0..600 {
        let actions: Vec<Action> = (0..world.agent_count())
            .map(|_| [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)])
            .collect();
        world.step(&actions);
        out.extend((0..world.body_count()).map(|b| world.position(b).to_array()));
    }
    out.push([
        world.covered_count() as f32,
        world.total_collisions() as f32,
    ]);
    out
}

#[test]
fn same_seed_same_trajectory_other_seed_other_interferers() {
    let a = trajectory(4);
    assert_eq!(a, trajectory(4));
    assert_ne!(a, trajectory(5));
}

#[test]
fn reset_restores_the_start() {
    let mut world = World::new(Scenario::load("star").unwrap(), EnergyMode::Hard);
    world.reset(1);
    let start: Vec<[f32; 2]> = (0..world.body_count())
        .map(|b| world.position(b).to_array())
        .collect();
    let covered = world.covered_count();
    for _ in 0..100 {
        world.step(&[[1.0, 0.3], [1.0, -0.3], [1.0, 0.0]]);
    }
    world.reset(1);
    let again: Vec<[f32; 2]> = (0..world.body_count())
        .map(|b| world.position(b).to_array())
        .collect();
    assert_eq!(start, again);
    assert_eq!(world.covered_count(), covered);
    assert_eq!(world.steps(), 0);
}

#[test]
fn a_restored_snapshot_continues_bit_for_bit() {
    let scenario = Scenario::load("corridor").unwrap();
    let mut original = World::new(scenario.clone(), EnergyMode::Soft);
    original.reset(8);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let step = |w: &mut World, rng: &mut ChaCha8Rng| {
        let actions: Vec<Action> = (0..w.agent_count())
            .map(|_| [rng.random_range(-0.2..1.0), rng.random_range(-1.0..1.0)])
            .collect();
        w.step(&actions);
    };
    for _ in 0..700 {
        step(&mut original, &mut rng);
    }
    let mut bytes = vec![0u8; original.snapshot_len()];
    original.write_snapshot(&mut bytes);
    let mut mirror = World::new(scenario, EnergyMode::Soft);
    mirror.restore_snapshot(&bytes).unwrap();
    assert_eq!(mirror.snapshot_steps(&bytes), Some(700));
    // What is derived from the snapshot, not in it (each coarse cell's uncovered fraction), agrees too:
    // the observations are the same.
    let observations = observations_of;
    assert_eq!(observations(&original), observations(&mirror));
    assert_eq!(mirror.snapshot_steps(&bytes[1..]), None);
    let mut rng_b = rng.clone();
    for _ in 0..700 {
        step(&mut original, &mut rng);
        step(&mut mirror, &mut rng_b);
    }
    let (mut a, mut b) = (vec![0u8; bytes.len()], vec![0u8; bytes.len()]);
    original.write_snapshot(&mut a);
    mirror.write_snapshot(&mut b);
    assert_eq!(
        a, b,
        "the mirror diverged (interferer turns come from the restored generator)"
    );
    // Back to the earlier state, onto a mirror 700 steps further on: every coverage count changes back.
    mirror.restore_snapshot(&bytes).unwrap();
    let mut again = World::new(Scenario::load("corridor").unwrap(), EnergyMode::Soft);
    again.restore_snapshot(&bytes).unwrap();
    assert_eq!(observations(&again), observations(&mirror));
    assert!(observations(&again) != observations(&original));
    assert!(mirror.restore_snapshot(&bytes[1..]).is_err());
    let mut bad = bytes.clone();
    bad[0] ^= 1;
    assert!(mirror.restore_snapshot(&bad).is_err());
    let mut other = World::new(Scenario::load("star").unwrap(), EnergyMode::Soft);
    assert!(other.restore_snapshot(&bytes).is_err());
}

/// Snapshots come from other processes: one that no world could be in is refused, naming what is wrong,
/// and the world is left as it was.
#[test]
fn an_impossible_snapshot_is_refused_and_changes_nothing() {
    let scenario = Scenario::load("star").unwrap();
    let mut source = World::new(scenario.clone(), EnergyMode::Hard);
    source.reset(3);
    for _ in 0..50 {
        source.step(&vec![[1.0, 0.2]; source.agent_count()]);
    }
    let mut good = vec![0u8; source.snapshot_len()];
    source.write_snapshot(&mut good);
    let mut mirror = World::new(scenario, EnergyMode::Hard);
    mirror.reset(9);
    let mut before = vec![0u8; good.len()];
    mirror.write_snapshot(&mut before);
    let header = 5 * 4;
    let bodies = mirror.body_count();
    let worker_block = header + bodies * 5 * 4;
    // The coverage words follow the workers' blocks and the interferers' timers; the coarse cells' uncovered
    // counts follow the words and the covered count.
    let words_at = worker_block + mirror.worker_count() * 21 + mirror.interferer_count() * 4;
    let map = source.map();
    let (word, outside_bit) = map
        .coverable
        .words
        .iter()
        .enumerate()
        .find_map(|(i, &w)| (w != u64::MAX).then(|| (i, (!w).trailing_zeros())))
        .expect("a raster word with a point outside the area");
    let mut covered_word = [0u8; 8];
    covered_word.copy_from_slice(&good[words_at + word * 8..words_at + word * 8 + 8]);
    let covered_word = u64::from_le_bytes(covered_word) | (1u64 << outside_bit);
    let cells_at = words_at + map.coverable.words.len() * 8 + 8;
    let cases: [(&str, usize, Vec<u8>); 6] = [
        ("not finite", header, f32::NAN.to_le_bytes().to_vec()),
        // Once an overflow: a body a billion metres away.
        ("bounding box", header, 1e9f32.to_le_bytes().to_vec()),
        // The first worker's docked byte: station 200 of one.
        ("does not exist", worker_block + 4, vec![200]),
        // The covered count (after the coverage words): one more than the bits say.
        ("covered count", 0, Vec::new()),
        // A covered bit where there is nothing to cover.
        (
            "outside the coverable area",
            words_at + word * 8,
            covered_word.to_le_bytes().to_vec(),
        ),
        // The first coarse cell: more uncovered points than it has.
        (
            "more uncovered points than points",
            cells_at,
            (map.comm_coverable[0] + 1).to_le_bytes().to_vec(),
        ),
    ];
    for (expected, at, patch) in cases {
        let mut bad = good.clone();
        if patch.is_empty() {
            // Find the covered count: it follows the covered words; change it by one.
            let count = source.covered_count();
            let needle = count.to_le_bytes();
            let at = bad
                .windows(8)
                .rposition(|w| w == needle)
                .expect("the covered count in the snapshot");
            bad[at..at + 8].copy_from_slice(&(count + 1).to_le_bytes());
        } else {
            bad[at..at + patch.len()].copy_from_slice(&patch);
        }
        let err = mirror
            .restore_snapshot(&bad)
            .expect_err(expected)
            .to_string();
        assert!(err.contains(expected), "{err}");
        let mut after = vec![0u8; good.len()];
        mirror.write_snapshot(&mut after);
        assert_eq!(
            after, before,
            "a refused snapshot changed the world ({expected})"
        );
    }
    mirror.restore_snapshot(&good).unwrap();
}

/// Every agent's observation of `world`.
fn observations_of(world: &World) -> Vec<f32> {
    let mut out = vec![0.0f32; world.observations_len()];
    world.observe_all(&mut out);
    out
}

fn snapshot_of(world: &World) -> Vec<u8> {
    let mut bytes = vec![0u8; world.snapshot_len()];
    world.write_snapshot(&mut bytes);
    bytes
}

/// A mirror that follows a world step by step (as an agent process does) derives each step's coverage
/// instead of reading it, and ends every step byte for byte the world's state (hard energy, cuhksz-2's
/// eight agents), through an episode's reset.
#[test]
fn a_mirror_one_step_behind_derives_the_coverage_and_stays_the_same_world() {
    let scenario = Scenario::load("cuhksz-2").unwrap();
    let mut world = World::new(scenario.clone(), EnergyMode::Hard);
    world.reset(11);
    let mut mirror = World::new(scenario, EnergyMode::Hard);
    assert_eq!(
        mirror.restore_snapshot(&snapshot_of(&world)),
        Ok(Restored::Full),
        "a mirror of another episode reads everything"
    );
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (mut derived, mut credited, mut full) = (0, 0, 0);
    for step in 0..1500 {
        if step == 900 {
            // A new episode: the mirror is not one step behind it.
            world.reset(12);
        }
        let actions: Vec<Action> = (0..world.agent_count())
            .map(|_| [rng.random_range(0.2..1.0), rng.random_range(-1.0..1.0)])
            .collect();
        if step != 900 {
            world.step(&actions);
        }
        let bytes = snapshot_of(&world);
        match mirror.restore_snapshot(&bytes).unwrap() {
            Restored::NextStep => derived += 1,
            Restored::Full => full += 1,
        }
        credited += u32::from(world.coverage_credit().iter().any(|&c| c > 0));
        assert_eq!(snapshot_of(&mirror), bytes, "step {step}");
        assert_eq!(mirror.coverage_digest(), world.coverage_digest());
        if step % 100 == 0 {
            assert_eq!(
                observations_of(&mirror),
                observations_of(&world),
                "step {step}"
            );
        }
    }
    assert_eq!(full, 1, "only the new episode's start is read in full");
    assert_eq!(derived, 1499);
    assert!(
        credited > 500,
        "steps that covered new points: {credited} (the derivation must be exercised)"
    );
}

/// A snapshot of the next step that disagrees with the coverage the mirror derives is restored in full
/// (and refused there if it is impossible), and a refused one changes nothing.
#[test]
fn a_next_step_snapshot_that_disagrees_is_read_in_full_or_refused_unchanged() {
    let scenario = Scenario::load("corridor").unwrap();
    let mut world = World::new(scenario.clone(), EnergyMode::Soft);
    world.reset(2);
    let mut mirror = World::new(scenario, EnergyMode::Soft);
    let forward = vec![[1.0, 0.1]; world.agent_count()];
    for _ in 0..30 {
        world.step(&forward);
    }
    // The next step in which some worker covers new points.
    let mut next = world.clone();
    next.step(&forward);
    while next.coverage_credit().iter().all(|&c| c == 0) {
        world = next.clone();
        next.step(&forward);
    }
    mirror.restore_snapshot(&snapshot_of(&world)).unwrap();
    let before = snapshot_of(&mirror);
    let good = snapshot_of(&next);
    let worker = next.coverage_credit().iter().position(|&c| c > 0).unwrap();
    let header = 5 * 4;
    let credit_at = header + next.body_count() * 5 * 4 + worker * 21 + 17;
    let digest_at = {
        // The digest follows the coarse counts, which follow the covered count.
        let needle = next.coverage_digest().to_le_bytes();
        good.windows(8).rposition(|w| w == needle).unwrap()
    };
    let count_at = {
        let needle = next.covered_count().to_le_bytes();
        good.windows(8).rposition(|w| w == needle).unwrap()
    };

    // Another digest: the derived coverage does not match it, so the snapshot is read in full, as it is.
    let mut other_digest = good.clone();
    other_digest[digest_at] ^= 1;
    let mut copy = mirror.clone();
    assert_eq!(copy.restore_snapshot(&other_digest), Ok(Restored::Full));
    assert_eq!(snapshot_of(&copy), other_digest);

    // One more point credited and counted than the bits hold: derived coverage disagrees, and the full
    // read refuses it; the mirror is as it was.
    let mut overclaimed = good.clone();
    let credit = u32::from_le_bytes(overclaimed[credit_at..credit_at + 4].try_into().unwrap());
    overclaimed[credit_at..credit_at + 4].copy_from_slice(&(credit + 1).to_le_bytes());
    let count = next.covered_count() + 1;
    overclaimed[count_at..count_at + 8].copy_from_slice(&count.to_le_bytes());
    let err = mirror
        .restore_snapshot(&overclaimed)
        .unwrap_err()
        .to_string();
    assert!(err.contains("covered count"), "{err}");
    assert_eq!(
        snapshot_of(&mirror),
        before,
        "a refused snapshot changed the mirror"
    );

    // The true snapshot still derives.
    assert_eq!(mirror.restore_snapshot(&good), Ok(Restored::NextStep));
    assert_eq!(snapshot_of(&mirror), good);
}

#[test]
fn a_snapshot_of_the_first_layout_is_refused_by_name() {
    let world = World::new(Scenario::load("star").unwrap(), EnergyMode::Hard);
    let mut old = snapshot_of(&world);
    old[..4].copy_from_slice(b"TWS1");
    old.truncate(old.len() - 8);
    let mut mirror = world.clone();
    let err = mirror.restore_snapshot(&old).unwrap_err().to_string();
    assert!(err.contains("TWS1") && err.contains("TWS2"), "{err}");
}
